"""Tests of forcefit.nonlinear: fitted radii (casadi + IPOPT) and trajectory matching."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sklearn.exceptions import NotFittedError

from forcefit.data import Trajectories
from forcefit.library import ForceLibrary, harem
from forcefit.model import ForceModel
from forcefit.nonlinear import (
    fit_radii,
    library_radii,
    match_trajectories,
    radii_design,
    rollout_errors,
    rollout_features,
    window_rmse,
    with_radii,
)
from forcefit.regressors import SolverError
from forcefit.synthetic import THESIS_RADII
from forcefit.synthetic import harem as synthetic_harem
from forcefit.terms import Inertia, Scene, force_term

RADII = {"repulsion": 3.3, "attraction": 8.1, "herder": 7.7, "synchronisation": 11.2}


@pytest.fixture(scope="module")
def noise_free():
    """A small harem without process or measurement noise (and no smoothing)."""
    return synthetic_harem(
        n_instances=3,
        durations=[5.0, 5.0, 5.0],
        spreads=[5.0, 12.0, 22.0],
        seed=1,
        process_noise=0.0,
        measurement_noise=0.0,
        smoothing_cutoff=0,
        resting_probability=0.0,
    )


@pytest.fixture(scope="module")
def small_noisy():
    """A small harem with the default noise, one mare resting in one instance."""
    return synthetic_harem(
        n_instances=3, durations=[4.0, 4.0, 4.0], spreads=[5.0, 12.0, 8.0], seed=3
    )


def truth_model(truth) -> ForceModel:
    return ForceModel.from_coefficients(truth.shared.assign(instance="*"), library=truth.library)


# -- one definition of each force ----------------------------------------------------------------


@pytest.mark.parametrize("width", [0.5, 1.0, 2.0])
def test_radii_design_equals_library_design(noise_free, width):
    data, _ = noise_free
    library = harem(width=width)
    casadi_design = radii_design(data, library, RADII)
    reference = with_radii(library, RADII).design(data)
    assert casadi_design.X.shape == reference.X.shape
    np.testing.assert_allclose(casadi_design.X, reference.X, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(casadi_design.y, reference.y)
    np.testing.assert_array_equal(casadi_design.agent, reference.agent)
    np.testing.assert_array_equal(casadi_design.frame, reference.frame)


def test_radii_design_with_missing_data_and_a_resting_mare(small_noisy):
    data, truth = small_noisy
    traj = data[0]
    positions = np.array(traj.positions)
    positions[40:55, 2] = np.nan  # a mare lost by the tracker for half a second
    gappy = traj.replace(positions=positions)
    library = harem(width=1.0)
    casadi_design = radii_design([gappy, data[1]], library, RADII)
    reference = with_radii(library, RADII).design([gappy, data[1]])
    np.testing.assert_allclose(casadi_design.X, reference.X, rtol=0, atol=1e-12)


def test_rollout_features_equal_library_compute():
    rng = np.random.default_rng(4)
    positions = rng.uniform(-9.0, 9.0, (60, 7, 2))
    velocity = rng.normal(size=(60, 7, 2))
    velocity[:, 3] = 0.0  # a standing agent: zero inertia, never a synchronisation partner
    positions[5, 1] = positions[5, 2]  # two agents on the same spot
    herder = rng.uniform(-9.0, 9.0, (60, 2))
    library = with_radii(harem(width=1.0), RADII)
    from_casadi = rollout_features(Scene(positions, velocity, herder=herder), library)
    reference = library.compute(Scene(positions, velocity, herder=herder))
    np.testing.assert_allclose(from_casadi, reference, rtol=0, atol=1e-12)


def test_library_radii_and_with_radii():
    library = harem(width=1.0)
    assert library_radii(library) == THESIS_RADII
    moved = with_radii(library, {"repulsion": 8.5, "attraction": 9.0})
    assert moved["repulsion"].radius == 8.5
    assert moved["attraction"].inner == 8.5  # the attraction zone starts where repulsion ends
    assert moved["attraction"].outer == 9.0
    assert library["repulsion"].radius == 4.0  # the original is untouched
    with pytest.raises(ValueError, match=r"unknown radii \['wall'\]"):
        with_radii(library, {"wall": 3.0})


# -- fitted radii -----------------------------------------------------------------------------------


def test_fit_radii_recovers_the_true_radii(noise_free):
    data, truth = noise_free
    fit = fit_radii(data, harem(width=1.0), starts=2, seed=0)
    for name, value in truth.radii.items():
        assert abs(fit.radii[name] - value) < 0.25, (name, fit.radii[name])
    assert fit.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert len(fit.starts) == 2 and fit.starts["best"].sum() == 1
    best = fit.starts[fit.starts["best"]].iloc[0]
    assert best["rss"] == pytest.approx(fit.objective, rel=1e-6, abs=1e-9)
    assert fit.objective <= fit.starts["rss"].min() + 1e-9
    # the coefficients come back with the radii
    coef = fit.coefficients.pivot(index="individual", columns="term", values="value")
    for mare in coef.index:
        np.testing.assert_allclose(
            coef.loc[mare, list(truth.library.names)], truth.coefficients(mare), atol=0.02
        )
    # and the fitted library and model are ordinary forcefit objects
    assert fit.library["attraction"].inner == pytest.approx(fit.radii["repulsion"])
    refit = ForceModel(fit.library, grouping="shared").fit(data)
    np.testing.assert_allclose(
        refit.coefficients_["value"].to_numpy(),
        fit.model.coefficients_.set_index(["individual", "term"])
        .loc[list(zip(refit.coefficients_["individual"], refit.coefficients_["term"], strict=True)), "value"]
        .to_numpy(),
        atol=1e-4,
    )


def test_fit_radii_profile_has_its_minimum_at_the_fit(noise_free):
    data, _ = noise_free
    start = {"repulsion": 4.3, "attraction": 7.4, "herder": 8.6, "synchronisation": 10.4}
    fit = fit_radii(data, starts=[start], scan=0)
    values = np.linspace(2.0, 12.0, 21)
    profile = fit.profile("herder", np.append(values, fit.radii["herder"]))
    assert list(profile.columns) == ["herder", "rss"]
    at_fit = profile.loc[profile["herder"] == fit.radii["herder"], "rss"].iloc[0]
    assert at_fit == pytest.approx(fit.objective, rel=1e-5)
    lowest = profile.loc[profile["rss"].idxmin(), "herder"]
    assert abs(lowest - fit.radii["herder"]) <= 0.25
    assert profile["rss"].max() > 1e3 * at_fit
    with pytest.raises(ValueError, match="name must be one of the fitted radii"):
        fit.profile("wall", values)


def test_fit_radii_restarts_from_profile_points_until_none_is_lower(small_noisy):
    """From a bad start IPOPT stops where a one-radius profile is far lower; the fit goes on."""
    data, truth = small_noisy
    start = {"repulsion": 1.0, "attraction": 14.0, "herder": 19.0, "synchronisation": 2.0}
    fit = fit_radii(data, starts=[start], scan=0)
    steps = fit.refinements
    assert len(steps) >= 1 and (steps["rss"] < steps["rss_from"]).all()
    assert steps["rss_from"].iloc[0] == pytest.approx(fit.starts["rss"].iloc[0])
    assert fit.objective < 0.5 * fit.starts["rss"].iloc[0]  # 12.8 against 36.8 at IPOPT's stop
    assert fit.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    # no profile through the returned optimum finds a lower objective (beyond IPOPT's tolerance,
    # tol = 1e-8 on RSS / n_rows: a flat profile, synchronisation's above 10.5, stays level)
    floor = fit.objective - 1e-8 * fit.n_rows
    for name, (low, high) in fit.bounds.items():  # the fit's own profiles, and others between
        assert fit.profiles[name]["rss"].min() >= floor, name
        profile = fit.profile(name, np.arange(low + 0.25, high, 1.0))
        assert profile["rss"].min() >= floor, name
    # every radius has a profile interval around it; the zones the data see are identified
    table = fit.intervals.set_index("radius")
    assert list(table.index) == list(fit.radii)
    assert (table["low"] <= table["value"]).all() and (table["value"] <= table["high"]).all()
    for name in ("repulsion", "herder"):
        assert table.loc[name, "identified"] and abs(fit.radii[name] - truth.radii[name]) < 0.25
        assert table.loc[name, "low"] <= truth.radii[name] <= table.loc[name, "high"]
    assert fit.identified == dict(table["identified"])
    assert 1.0 <= fit.correlation_time < 50 and fit.objective < fit.threshold < 1.1 * fit.objective


def test_a_flat_profile_is_flagged_not_identified():
    """Mares that ignore attraction: its radius moves nothing, the data do not identify it."""
    from forcefit.synthetic import DEFAULT_COEFFICIENTS

    coefficients = DEFAULT_COEFFICIENTS.copy()
    coefficients[:, 3] = 0.0  # no mare is attracted
    data, truth = synthetic_harem(
        n_instances=2, durations=[4.0, 4.0], spreads=[5.0, 12.0], seed=1, coefficients=coefficients,
        process_noise=0.0, measurement_noise=0.0, smoothing_cutoff=0, resting_probability=0.0,
    )
    fit = fit_radii(data, starts=[truth.radii], scan=0, refine=0)
    table = fit.intervals.set_index("radius")
    assert not table.loc["attraction", "identified"]
    assert table.loc["attraction", "unbounded"] == "both"
    assert table.loc["attraction", "low"] == table.loc["attraction", "feasible_low"]
    assert table.loc["attraction", "high"] == table.loc["attraction", "feasible_high"] == 15.0
    assert table.loc["herder", "identified"]


def test_fit_radii_specific_grouping_and_bounds(noise_free):
    data, truth = noise_free
    bounds = {"herder": (8.0, 10.0), "synchronisation": (9.0, 11.0)}
    start = {"repulsion": 4.4, "attraction": 7.3, "herder": 8.5, "synchronisation": 10.5}
    fit = fit_radii(data, grouping="specific", starts=[start], bounds=bounds, scan=0)
    assert set(fit.coefficients["instance"]) == {t.instance for t in data}
    assert fit.bounds["herder"] == (8.0, 10.0)
    assert 8.0 <= fit.radii["herder"] <= 10.0
    assert abs(fit.radii["repulsion"] - truth.radii["repulsion"]) < 0.25


def test_fit_radii_bad_input(noise_free):
    data, _ = noise_free
    with pytest.raises(ValueError, match="fit_radii needs smooth zone edges"):
        fit_radii(data, harem(width=0.0))
    with pytest.raises(ValueError, match="grouping must be 'specific', 'shared' or 'pooled'"):
        fit_radii(data, grouping="per-mare")
    with pytest.raises(ValueError, match=r"bounds\['herder'\] must satisfy 0 < low < high"):
        fit_radii(data, bounds={"herder": (12.0, 3.0)})
    with pytest.raises(ValueError, match=r"bounds name unknown radii \['wall'\]"):
        fit_radii(data, bounds={"wall": (1.0, 2.0)})
    start = {"repulsion": 4.0, "attraction": 7.0, "herder": 30.0, "synchronisation": 10.0}
    with pytest.raises(ValueError, match=r"starts\[0\]\['herder'\] = 30.0 is outside its bounds"):
        fit_radii(data, starts=[start])
    start = {"repulsion": 6.5, "attraction": 7.0, "herder": 9.0, "synchronisation": 10.0}
    with pytest.raises(ValueError, match=r"starts\[0\] must satisfy repulsion \+ margin <= attraction"):
        fit_radii(data, starts=[start])
    with pytest.raises(ValueError, match="starts must be a positive integer or a list of radii"):
        fit_radii(data, starts=0)
    with pytest.raises(ValueError, match="max_iter must be a positive integer, got True"):
        fit_radii(data, max_iter=True)
    with pytest.raises(ValueError, match="tol must be a positive finite number, got inf"):
        fit_radii(data, tol=float("inf"))
    with pytest.raises(ValueError, match=r"scan must be a non-negative integer \(sweeps\), got -1"):
        fit_radii(data, scan=-1)


def test_a_numpy_only_term_keeps_its_radius_with_a_warning(noise_free):
    data, _ = noise_free

    @force_term(radius_params=("distance",))
    def numpy_wall(g, distance=3.0):
        """A constant drift, computed with numpy on the scene."""
        return np.full(g.scene.positions.shape, 0.01)

    library = ForceLibrary([*harem(width=1.0), numpy_wall()])
    assert "numpy_wall__distance" not in library_radii(library)
    with pytest.warns(UserWarning, match=r"the term 'numpy_wall' has no symbolic form .*held at distance=3.0"):
        design = radii_design(data, library, RADII)
    reference = with_radii(library, RADII).design(data)
    np.testing.assert_allclose(design.X, reference.X, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match=r"cannot roll the term 'numpy_wall' \(numpy_wall\): it has no symbolic form"):
        match_trajectories(data, ForceModel(library, grouping="shared").fit(data), horizon=10)


def test_fit_radii_raises_with_ipopt_status(noise_free):
    data, _ = noise_free
    start = {"repulsion": 5.0, "attraction": 9.0, "herder": 12.0, "synchronisation": 14.0}
    with pytest.raises(SolverError, match="Maximum_Iterations_Exceeded"):
        fit_radii(data, starts=[start], scan=0, max_iter=1)


# -- trajectory matching -----------------------------------------------------------------------------


def test_casadi_rollouts_equal_force_model_simulate(small_noisy):
    data, _ = small_noisy
    model = ForceModel(harem(width=1.0), grouping="shared").fit(data)
    result = match_trajectories(data, model, horizon=20, max_iter=3, passes=1, free_headings=False)
    # with neighbours re-evaluated in the rollout, the objective is ForceModel.simulate's
    assert result.rmse_before == pytest.approx(result.simulate_rmse_before, rel=1e-9)
    assert result.rmse_after == pytest.approx(result.simulate_rmse_after, rel=1e-9)
    assert result.rmse_after <= result.rmse_before
    assert result.n_windows == sum((t.n_frames - 20 - 2) // 20 + 1 for t in data)
    assert (result.model.coef_ >= 0).all()
    assert set(result.coefficients.columns) >= {"instance", "individual", "term", "value", "initial"}
    report = result.report()
    assert list(report.columns) == ["evaluation", "rmse_velocity_fit", "rmse_matched"]


def test_window_rmse_of_the_truth_is_zero_without_noise(noise_free):
    data, truth = noise_free
    assert window_rmse(truth_model(truth), data, horizon=30) < 1e-10


def perturbed_model(truth) -> ForceModel:
    """The true coefficients off by up to 25 % (a biased velocity fit)."""
    table = truth.shared.assign(instance="*")
    factor = 1.0 + 0.25 * np.cos(np.arange(len(table)))
    table["value"] = table["value"] * factor
    return ForceModel.from_coefficients(table, library=truth.library)


@pytest.fixture(scope="module")
def four_mares():
    """Four mares without noise: two instances to match, one held out."""
    return synthetic_harem(
        n_instances=3,
        n_mares=4,
        durations=[4.0, 4.0, 4.0],
        spreads=[5.0, 10.0, 8.0],
        seed=0,
        process_noise=0.0,
        measurement_noise=0.0,
        smoothing_cutoff=0,
        resting_probability=0.0,
    )


@pytest.mark.parametrize("free_headings", [False, True])
def test_matching_recovers_the_truth_from_a_biased_start(four_mares, free_headings):
    data, truth = four_mares
    train, test = data[:2], data[2:]
    start = perturbed_model(truth)
    # no noise: the objective falls to ~0, so ask IPOPT for the tighter relative tolerance
    result = match_trajectories(train, start, horizon=20, free_headings=free_headings, tol=1e-6)
    assert result.rmse_after < 0.01 * result.rmse_before
    assert result.simulate_rmse_after < 0.01 * result.simulate_rmse_before
    held_out_before = window_rmse(start, test, horizon=20)
    held_out_after = window_rmse(result.model, test, horizon=20)
    assert held_out_after < 0.5 * held_out_before
    full = rollout_errors(result.model, test)["rmse"].mean()
    assert full < 0.5 * rollout_errors(start, test)["rmse"].mean()
    # every coefficient whose term acts in the training instances is recovered (the stallion
    # never came near mare2 there, so her herder repulsion is not determined by them)
    acting = (
        ForceModel(truth.library, grouping="shared").fit(train).activity_
        .pivot(index="individual", columns="term", values="active_fraction")
        .loc[[key[1] for key in start.groups_], list(start.terms_)]
        .to_numpy()
        > 0
    )
    assert not acting.all()
    true = np.array([truth.coefficients(key[1]) for key in start.groups_])
    error_before = np.abs(start.coef_ - true)[acting]
    error_after = np.abs(result.model.coef_ - true)[acting]
    assert error_after.max() < 0.05 * error_before.max()


def test_matching_corrects_a_velocity_fit_biased_by_tracking_noise():
    # deterministic mares filmed with raw (unsmoothed) tracking noise: the noise in the features
    # biases the velocity fit, rollouts over windows see through it
    data, truth = synthetic_harem(
        n_instances=4,
        n_mares=4,
        durations=[4.0] * 4,
        spreads=[5.0, 10.0, 8.0, 6.0],
        seed=0,
        process_noise=0.0,
        measurement_noise=0.02,
        smoothing_cutoff=0,
        resting_probability=0.0,
    )
    train, test = data[:3], data[3:]
    velocity_fit = ForceModel(harem(width=1.0), grouping="shared").fit(train)
    result = match_trajectories(train, velocity_fit, horizon=20)
    assert result.rmse_after < 0.5 * result.rmse_before
    assert window_rmse(result.model, test, horizon=20) < window_rmse(velocity_fit, test, horizon=20)
    true = np.array([truth.coefficients(key[1]) for key in velocity_fit.groups_])
    error_before = np.abs(velocity_fit.coef_ - true).mean()
    error_after = np.abs(result.model.coef_ - true).mean()
    assert error_after < 0.2 * error_before


def test_rollout_errors_skip_resting_mares(small_noisy):
    data, truth = small_noisy
    errors = rollout_errors(truth_model(truth), data)
    for instance, resting in truth.resting.items():
        rolled = set(errors.loc[errors["instance"] == instance, "individual"])
        assert not rolled & set(resting)


def test_match_trajectories_bad_input(small_noisy):
    data, _ = small_noisy
    with pytest.raises(NotFittedError):
        match_trajectories(data, ForceModel())
    hard = ForceModel(harem(width=0.0), grouping="shared").fit(data)
    with pytest.raises(ValueError, match="match_trajectories needs smooth zone edges"):
        match_trajectories(data, hard)
    model = ForceModel(harem(width=1.0), grouping="shared").fit(data)
    with pytest.raises(ValueError, match=r"horizon must be a positive integer \(frames\), got 0"):
        match_trajectories(data, model, horizon=0)
    with pytest.raises(ValueError, match=r"stride must be a positive integer \(frames\), got 2.5"):
        match_trajectories(data, model, stride=2.5)
    with pytest.raises(ValueError, match="passes must be a positive integer, got True"):
        match_trajectories(data, model, passes=True)
    with pytest.raises(ValueError, match="no window of horizon=500 frames fits"):
        match_trajectories(data, model, horizon=500)
    with pytest.raises(ValueError, match=r"neighbours must be one of \['simulated', 'data'\], got 'nearest'"):
        match_trajectories(data, model, neighbours="nearest")
    with pytest.raises(ValueError, match="ridge must be a non-negative finite number, got -1.0"):
        match_trajectories(data, model, ridge=-1.0)
    heading = ForceModel(harem(width=1.0), grouping="shared", target="heading").fit(data)
    with pytest.raises(ValueError, match="needs a model of the velocity target"):
        match_trajectories(data, heading)
    with pytest.raises(TypeError, match="model must be a fitted forcefit.model.ForceModel"):
        match_trajectories(data, pd.DataFrame())


# -- a user's term, written once, in the radius fit and in trajectory matching ---------------------


@force_term(radius_params=("distance",))
def arena_wall(g, arena_radius=10.0, distance=3.0, width=1.0):
    """Towards the centre of a circular arena, gated by the distance to its wall."""
    to_wall = arena_radius - g.norm(g.positions)
    return -g.unit(g.positions, scale=g.gate(to_wall, distance, width))


WALL_COEFFICIENTS = np.array([1.0, 1.5])  # inertia, arena_wall (BL/s)


@pytest.fixture(scope="module")
def arena_data():
    """Eight agents in a circular arena, moved by inertia and ``arena_wall(distance=3)``."""
    rng = np.random.default_rng(0)
    fps, n_agents = 10.0, 8
    library = ForceLibrary([Inertia(), arena_wall(distance=3.0)])
    angle = rng.uniform(0.0, 2.0 * np.pi, (2, n_agents))
    x = 6.0 * np.sqrt(rng.uniform(size=n_agents))[:, None] * np.stack([np.cos(angle[0]), np.sin(angle[0])], -1)
    v = np.stack([np.cos(angle[1]), np.sin(angle[1])], -1)
    positions = [x]
    for _ in range(399):
        features = library.compute(Scene(x[None], v[None]))[0]  # (agents, 2, terms)
        v = features @ WALL_COEFFICIENTS + rng.normal(0.0, 0.05, x.shape)
        x = x + v / fps
        positions.append(x)
    return Trajectories(np.stack(positions), fps=fps, instance="arena")


def test_a_users_term_is_one_definition_in_numpy_and_casadi(arena_data):
    library = ForceLibrary([Inertia(), arena_wall(distance=2.2)])
    assert library_radii(library) == {"arena_wall__distance": 2.2}
    casadi_design = radii_design(arena_data, library, {"arena_wall__distance": 3.4})
    reference = with_radii(library, {"arena_wall__distance": 3.4}).design(arena_data)
    np.testing.assert_allclose(casadi_design.X, reference.X, rtol=0, atol=1e-12)
    frames = np.asarray(arena_data.positions[1:60])
    scene = Scene(frames, np.diff(np.asarray(arena_data.positions[:60]), axis=0))
    np.testing.assert_allclose(rollout_features(scene, library), library.compute(scene), rtol=0, atol=1e-12)


def test_fit_radii_recovers_the_radius_of_a_users_term(arena_data):
    library = ForceLibrary([Inertia(), arena_wall(distance=1.0)])
    fit = fit_radii(arena_data, library, grouping="pooled", starts=2, seed=0,
                    bounds={"arena_wall__distance": (0.5, 6.0)})
    assert abs(fit.radii["arena_wall__distance"] - 3.0) < 0.05, fit.radii
    assert fit.library["arena_wall"].distance == pytest.approx(fit.radii["arena_wall__distance"])
    np.testing.assert_allclose(fit.model.coef_[0], WALL_COEFFICIENTS, atol=0.05)


def test_trajectory_matching_rolls_a_users_term(arena_data):
    model = ForceModel(ForceLibrary([Inertia(), arena_wall(distance=3.0)]), grouping="pooled")
    model.fit(arena_data)
    result = match_trajectories(arena_data, model, horizon=10, max_iter=5, passes=1)
    assert result.rmse_after <= result.rmse_before
    assert result.simulate_rmse_after == pytest.approx(window_rmse(result.model, arena_data, 10), rel=1e-12)
    np.testing.assert_allclose(result.model.coef_[0], WALL_COEFFICIENTS, atol=0.1)
