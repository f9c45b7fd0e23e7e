import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from forcefit.data import TrajectorySet
from forcefit.library import ForceLibrary, harem, instance_frames
from forcefit.model import ForceModel, simulate_models
from forcefit.regressors import NonNegativeRidge
from forcefit.synthetic import harem as synthetic_harem
from forcefit.terms import HerderRepulsion, Inertia


@pytest.fixture(scope="module")
def clean_harem():
    """Known coefficients, process noise, no measurement noise and no smoothing."""
    return synthetic_harem(
        n_instances=6,
        seed=3,
        durations=[8.0, 10.0, 12.0, 9.0, 11.0, 10.0],
        measurement_noise=0.0,
        smoothing_cutoff=0,
        resting_probability=0.0,
        process_noise=0.05,
    )


def _table(model):
    return model.coefficients_.pivot_table(index="individual", columns="term", values="value")


def test_shared_fit_recovers_the_truth_within_5_percent(clean_harem):
    data, truth = clean_harem
    model = ForceModel(library=truth.library, grouping="shared").fit(data)
    names = list(truth.library.names)
    got = _table(model)[names]
    want = truth.shared.pivot(index="individual", columns="term", values="value")[names]
    nonzero = want > 0
    rel = ((got - want).abs() / want)[nonzero]
    assert rel.max().max() < 0.05, rel
    assert ((got - want).abs()[~nonzero]).max().max() < 0.02


def test_specific_fits_recover_each_instance(clean_harem):
    data, truth = clean_harem
    model = ForceModel(library=truth.library, grouping="specific").fit(data)
    table = model.coefficients_
    assert list(table.columns[:4]) == ["instance", "individual", "term", "value"]
    assert len(model.groups_) == 6 * 6
    merged = table.merge(truth.specific, on=["instance", "individual", "term"], suffixes=("", "_true"))
    big = merged["value_true"] > 0.2
    rel = (merged["value"] - merged["value_true"]).abs()[big] / merged["value_true"][big]
    assert rel.median() < 0.05


def test_rollout_of_the_true_model_reproduces_noise_free_data():
    data, truth = synthetic_harem(
        n_instances=2, seed=1, durations=[4.0, 5.0], measurement_noise=0.0, smoothing_cutoff=0,
        process_noise=0.0, resting_probability=0.0,
    )
    model = ForceModel(library=truth.library, grouping="shared").fit(data)
    for rollout in model.simulate(data):
        assert rollout.rolled.all()
        assert np.nanmax(rollout.rmse()) < 1e-6
    for rollout in model.simulate(data, mode="one"):
        assert np.nanmax(rollout.rmse()) < 1e-6
    assert model.score(data) == pytest.approx(1.0, abs=1e-9)


def test_predict_velocity_shape_and_nan_edges(clean_harem):
    data, truth = clean_harem
    model = ForceModel(library=truth.library, grouping="pooled").fit(data)
    v = model.predict_velocity(data[0])
    assert len(v) == 1 and v[0].shape == (data[0].n_frames, 6, 2)
    assert np.isnan(v[0][0]).all() and np.isnan(v[0][-1]).all()
    assert np.isfinite(v[0][1:-1]).all()
    assert model.groups_ == [("*", "*")]


def test_print_shows_the_fitted_equations(clean_harem):
    data, truth = clean_harem
    model = ForceModel(library=truth.library, grouping="shared").fit(data)
    text = str(model)
    assert "shared coefficients" in text
    assert "mare1: v = " in text and "herder_repulsion" in text
    assert "(not fitted)" in str(ForceModel())


def test_from_coefficients_round_trip(clean_harem):
    data, truth = clean_harem
    model = ForceModel(library=truth.library, grouping="shared").fit(data)
    loaded = ForceModel.from_coefficients(model.coefficients_, library=truth.library)
    assert loaded.grouping == "shared"
    np.testing.assert_allclose(loaded.coef_, model.coef_)
    r1 = model.simulate(data[0])[0].simulated
    r2 = loaded.simulate(data[0])[0].simulated
    np.testing.assert_allclose(r1, r2)
    bad = model.coefficients_.drop(columns=["term"])
    with pytest.raises(ValueError, match="missing the column"):
        ForceModel.from_coefficients(bad, library=truth.library)


def test_regularised_and_cloned_models(clean_harem):
    data, truth = clean_harem
    model = ForceModel(library=truth.library, regressor=NonNegativeRidge(alpha=10.0), grouping="shared")
    copy = clone(model)
    assert copy.get_params()["regressor__alpha"] == 10.0
    plain = ForceModel(library=truth.library, grouping="shared").fit(data)
    ridge = model.fit(data)
    assert np.linalg.norm(ridge.coef_) < np.linalg.norm(plain.coef_)


def test_singular_design_names_the_dead_term(clean_harem):
    data, _ = clean_harem
    lib = ForceLibrary([Inertia(), HerderRepulsion(radius=1e-3)])
    with pytest.raises(ValueError, match=r"singular design: the term\(s\) \['herder_repulsion'\]"):
        ForceModel(library=lib, grouping="shared").fit(data)


def test_errors(clean_harem):
    data, _ = clean_harem
    with pytest.raises(NotFittedError):
        ForceModel().simulate(data)
    with pytest.raises(ValueError, match="grouping must be"):
        ForceModel(grouping="per-mare").fit(data)
    with pytest.raises(ValueError, match="mode must be"):
        ForceModel(grouping="pooled").fit(data).simulate(data, mode="all")
    with pytest.raises(TypeError, match="library must be a ForceLibrary"):
        ForceModel(library=[Inertia()]).fit(data)


def test_terms_that_never_act_in_a_fit_are_flagged():
    data, truth = synthetic_harem(n_instances=2, seed=5, durations=[5.0, 6.0], resting_probability=0.0)
    lib = harem(herder=9.0, width=1.0)
    model = ForceModel(library=lib, grouping="specific").fit(data)
    table = model.coefficients_
    assert isinstance(table, pd.DataFrame)
    assert (table.loc[~table["identified"], "value"] == 0).all()
    assert np.isfinite(table["value"]).all()


def test_the_fitted_model_keeps_what_reading_left_out(tmp_path):
    from forcefit.data import MissingDataWarning, read_csv

    data, _ = synthetic_harem(n_instances=2, seed=1, durations=[6.0, 6.0], resting_probability=0.0)
    path = tmp_path / "harem.csv"
    data.to_csv(path)
    complete = ForceModel(grouping="shared").fit(read_csv(path))
    assert complete.reading_.empty
    table = pd.read_csv(path, dtype=str, keep_default_na=False)
    rows = table.index[(table["instance"] == "1") & (table["id"] == "mare2")][10:60]
    table.loc[rows, "x"] = ""
    table.to_csv(path, index=False)
    with pytest.warns(MissingDataWarning, match="50 rows have no x or y value"):
        gappy = read_csv(path)
    model = ForceModel(grouping="shared").fit(gappy)
    pd.testing.assert_frame_equal(model.reading_, gappy.reading)
    assert model.reading_[["instance", "id", "rows"]].values.tolist() == [["1", "mare2", 50]]
    assert ForceModel(grouping="shared").fit_design(model.design(gappy)).reading_.empty
    assert ForceModel.from_coefficients(model.coefficients_).reading_.empty


# -- many models rolled in one batch ----------------------------------------------------------
@pytest.fixture(scope="module")
def three_instances():
    return synthetic_harem(n_instances=3, seed=5, durations=[5.0, 6.0, 5.0])


def test_simulate_models_gives_every_model_its_own_rollouts(three_instances):
    data, truth = three_instances
    shared = ForceModel(library=truth.library, grouping="shared").fit(data)
    specific = ForceModel(library=truth.library, grouping="specific").fit(data)
    batched = simulate_models({"shared": shared, "specific": specific}, data, predict=True)
    for name, model in (("shared", shared), ("specific", specific)):
        assert [r.instance for r in batched[name]] == [t.instance for t in data]
        own = model.simulate(data)
        for ours, theirs, p in zip(batched[name], own, model.predict_velocity(data), strict=True):
            np.testing.assert_array_equal(ours.simulated, theirs.simulated)
            np.testing.assert_array_equal(ours.rolled, theirs.rolled)
            np.testing.assert_array_equal(ours.predicted_velocity, p)
            assert theirs.predicted_velocity is None
    alone = simulate_models({"shared": shared}, data, mode="one")["shared"]
    for ours, theirs in zip(alone, shared.simulate(data, mode="one"), strict=True):
        np.testing.assert_array_equal(ours.simulated, theirs.simulated)
    # a model with fewer terms is rolled in the larger library with a zero coefficient
    reduced = ForceModel(library=truth.library.without("attraction"), grouping="shared").fit(data)
    together = simulate_models({"shared": shared, "reduced": reduced}, data)["reduced"]
    for ours, theirs in zip(together, reduced.simulate(data), strict=True):
        np.testing.assert_allclose(ours.simulated, theirs.simulated, rtol=1e-9, atol=1e-9)


def test_simulate_models_rolls_each_model_on_its_own_data(three_instances):
    data, truth = three_instances
    first = ForceModel(library=truth.library, grouping="shared").fit(TrajectorySet([data[0], data[1]]))
    second = ForceModel(library=truth.library, grouping="shared").fit(TrajectorySet([data[2]]))
    held = {"first": TrajectorySet([data[2]]), "second": TrajectorySet([data[0], data[1]])}
    out = simulate_models({"first": first, "second": second}, held)
    assert [r.instance for r in out["second"]] == [data[0].instance, data[1].instance]
    np.testing.assert_array_equal(out["first"][0].simulated, first.simulate(data[2])[0].simulated)
    with pytest.raises(ValueError, match=r"missing \['second'\], unknown \['third'\]"):
        simulate_models({"first": first, "second": second}, {"first": data, "third": data})


def test_roll_fitted_replays_a_follower_without_a_frame_that_would_be_fitted(three_instances):
    data, truth = three_instances
    traj = data[0]
    speeds = traj.speeds()[1:-1][:, list(traj.followers)]
    fastest = np.nanmax(speeds, axis=0)
    frames = instance_frames(traj)
    slow = int(np.argmin(np.where(frames.moving_individuals, fastest, np.inf)))
    # with min_speed above its top speed the follower still moves 2 BL but has no fitted frame
    threshold = float(fastest[slow]) * 1.001
    assert (fastest[frames.moving_individuals] > threshold).sum() >= 2
    shared = ForceModel(library=truth.library, grouping="shared").fit(data)
    loaded = ForceModel.from_coefficients(
        shared.coefficients_, library=truth.library, min_speed=threshold
    )
    moving = simulate_models({"m": loaded}, traj)["m"][0]
    fitted = simulate_models({"m": loaded}, traj, roll="fitted")["m"][0]
    assert moving.rolled[slow] and not fitted.rolled[slow]
    has_frame = instance_frames(traj, min_speed=threshold).fit_mask.any(axis=0)
    np.testing.assert_array_equal(fitted.rolled, moving.rolled & has_frame)
    np.testing.assert_array_equal(fitted.simulated[:, slow], fitted.observed[:, slow])


def test_simulate_models_refuses_what_it_cannot_batch(three_instances):
    data, truth = three_instances
    soft = ForceModel(library=truth.library, grouping="shared").fit(data)
    hard = ForceModel(library=harem(width=0.0), grouping="shared").fit(data)
    with pytest.raises(ValueError, match="which the library of model 'soft' lacks"):
        simulate_models({"soft": soft, "hard": hard}, data)
    with pytest.raises(ValueError, match="which library lacks"):
        simulate_models({"soft": soft}, data, library=harem(width=0.0))
    wider = ForceModel(library=truth.library, grouping="shared", min_displacement=1.0).fit(data)
    with pytest.raises(ValueError, match=r"models 'soft' and 'wider' differ in min_displacement"):
        simulate_models({"soft": soft, "wider": wider}, data)
    specific = ForceModel(library=truth.library, grouping="specific").fit(data[0])
    with pytest.raises(ValueError, match="nothing to simulate"):
        simulate_models({"specific": specific}, data[1])
    with pytest.raises(ValueError, match="models must be a non-empty mapping"):
        simulate_models({}, data)
    with pytest.raises(ValueError, match="roll must be 'moving' or 'fitted', got 'all'"):
        simulate_models({"soft": soft}, data, roll="all")
    with pytest.raises(NotFittedError):
        simulate_models({"soft": ForceModel()}, data)
