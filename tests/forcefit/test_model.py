import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from forcefit.library import ForceLibrary, harem
from forcefit.model import ForceModel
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
