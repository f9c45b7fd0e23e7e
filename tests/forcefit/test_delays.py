"""Reaction delays: delayed terms against hand computations, and their estimation."""

import numpy as np
import pytest

from forcefit import synthetic
from forcefit.data import Trajectories, TrajectorySet
from forcefit.delays import delayable_terms, estimate_delays, with_delays
from forcefit.geometry import History
from forcefit.library import ForceLibrary, harem, instance_frames
from forcefit.terms import (
    CentreAttraction,
    HerderRepulsion,
    Inertia,
    NeighbourRepulsion,
    Scene,
    Synchronisation,
    force_term,
)


def _walk(n_frames=12, fps=1.0):
    """A herder and three followers on curved paths (every frame different)."""
    t = np.arange(n_frames, dtype=float)
    herder = np.stack([t - 6.0, np.sin(t)], axis=1)
    a = np.stack([t, 0.3 * t**1.5], axis=1)
    b = np.stack([t + 1.0, 2.0 + np.cos(t)], axis=1)
    c = np.stack([0.5 * t, 4.0 + 0.1 * t**2], axis=1)
    return Trajectories(
        np.stack([herder, a, b, c], axis=1), fps=fps, ids=["h", "a", "b", "c"], herder="h", instance="w"
    )


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_delay_zero_gives_exactly_the_undelayed_design():
    data, _ = synthetic.harem(n_instances=2, durations=[3.0, 4.0], seed=3)
    plain = harem(width=1.0).design(data)
    zero = with_delays(harem(width=1.0), {n: 0 for n in delayable_terms(harem())}).design(data)
    assert np.array_equal(plain.X, zero.X) and np.array_equal(plain.y, zero.y)
    # and equal to the features of scenes that have no history at all
    library = harem(width=1.0)
    frames = instance_frames(data[0])
    bare = Scene(frames.positions, frames.previous_velocity, herder=frames.herder, moving=frames.moving_before)
    assert np.array_equal(library.compute(bare), library.compute(library.scene(frames)), equal_nan=True)


def test_delayed_herder_repulsion_reads_the_herder_d_frames_earlier():
    traj = _walk()
    for d in (2, -3):
        lib = ForceLibrary([Inertia(), HerderRepulsion(radius=np.inf, delay=d)])
        design = lib.design(traj, min_speed=0.0, min_displacement=0.0)
        X = design.X[:, 1].reshape(-1, 2)
        frame = design.frame[::2]
        agent = design.agent[::2]
        column = {"a": 1, "b": 2, "c": 3}
        focal = traj.positions[frame, [column[a] for a in agent]]
        expected = _unit(focal - traj.positions[frame - d, 0])
        np.testing.assert_allclose(X, expected, rtol=0, atol=1e-12)
        # the frames whose delayed state lies outside the instance are left out, no others
        expected_frames = [t for t in range(1, traj.n_frames - 1) if 0 <= t - d < traj.n_frames]
        assert sorted(set(frame)) == expected_frames


def test_delayed_neighbour_terms_read_the_neighbours_earlier_and_the_focal_now():
    traj = _walk()
    d = 2
    lib = ForceLibrary(
        [
            Inertia(),
            NeighbourRepulsion(radius=100.0, delay=d),
            CentreAttraction(delay=d),
            Synchronisation(radius=100.0, delay=d),
        ]
    )
    frames = instance_frames(traj, min_speed=0.0, min_displacement=0.0)
    features = lib.compute(lib.scene(frames))  # (n, 3, 2, 4)
    x = traj.positions[:, 1:]
    v = traj.velocities()[:, 1:]
    t = 5
    row = t - 1  # frames start at 1
    for i in range(3):
        others = [j for j in range(3) if j != i]
        away = _unit(x[t, i] - x[t - d, others]).mean(axis=0)
        np.testing.assert_allclose(features[row, i, :, 1], away, atol=1e-12)
        np.testing.assert_allclose(features[row, i, :, 2], _unit(x[t - d].mean(axis=0) - x[t, i]), atol=1e-12)
        nearest = others[int(np.argmin(np.linalg.norm(x[t, i] - x[t - d, others], axis=1)))]
        np.testing.assert_allclose(features[row, i, :, 3], _unit(v[t - d - 1, nearest]), atol=1e-12)
    # inertia is the focal's own previous heading, whatever the delays
    np.testing.assert_allclose(features[row, :, :, 0], _unit(v[t - 1]), atol=1e-12)
    # the earliest frames have no delayed state: NaN, so never fitted
    assert np.isnan(features[0, :, :, 1:]).all()


def test_force_term_functions_take_a_delay():
    @force_term(requires_herder=True)
    def towards_herder(g, gain=1.0):
        return -g.unit(g.herder_offset()) * gain

    traj = _walk()
    lib = ForceLibrary([Inertia(), towards_herder(delay=1)])
    design = lib.design(traj, min_speed=0.0, min_displacement=0.0)
    frame, agent = design.frame[::2], design.agent[::2]
    focal = traj.positions[frame, [{"a": 1, "b": 2, "c": 3}[a] for a in agent]]
    np.testing.assert_allclose(
        design.X[:, 1].reshape(-1, 2), -_unit(focal - traj.positions[frame - 1, 0]), atol=1e-12
    )
    assert towards_herder().get_params()["delay"] == 0


def test_delay_errors_are_clear():
    traj = _walk()
    with pytest.raises(ValueError, match=r"'herder_repulsion' has delay=10 frames, longer than instance 'w'"):
        ForceLibrary([Inertia(), HerderRepulsion(delay=10)]).design(traj)
    with pytest.raises(ValueError, match="HerderRepulsion delay must be an integer, got 1.5"):
        HerderRepulsion(delay=1.5)
    with pytest.raises(TypeError, match="delay"):
        Inertia(delay=1)  # inertia reads the focal alone: no delay
    scene = Scene(np.zeros((1, 2, 2)), herder=np.ones((1, 2)))
    with pytest.raises(ValueError, match="reads the others' state 2 frame\\(s\\) earlier .* no history"):
        HerderRepulsion(delay=2)(scene)
    history = History(
        np.zeros((1, 3, 2, 2)), herder=np.ones((1, 3, 2)), track=[0], time=[2], clamp=True, last=2
    )
    with pytest.raises(ValueError, match="cannot read its future"):
        HerderRepulsion(delay=-1)(Scene(np.zeros((1, 2, 2)), herder=np.ones((1, 2)), history=history))


def test_repr_and_params_of_delayed_terms():
    assert repr(NeighbourRepulsion(2.0)) == "NeighbourRepulsion(radius=2.0, normalise='mean', width=0.0)"
    assert "delay=3" in repr(NeighbourRepulsion(2.0, delay=3))
    lib = harem()
    lib.set_params(repulsion__delay=4)
    assert lib.delays["repulsion"] == 4 and lib.delays["inertia"] == 0
    assert "inertia" not in delayable_terms(lib)


def test_synthetic_harem_defaults_unchanged_by_the_delay_option():
    a, truth = synthetic.harem(n_instances=2, durations=[2.0, 2.0], seed=5)
    b, _ = synthetic.harem(n_instances=2, durations=[2.0, 2.0], seed=5, delays={})
    for ta, tb in zip(a, b, strict=True):
        assert np.array_equal(ta.positions, tb.positions)
    assert truth.delays == {}
    with pytest.raises(ValueError, match="delays\\['repulsion'\\] must be a non-negative integer"):
        synthetic.harem(n_instances=2, durations=[2.0, 2.0], delays={"repulsion": -1})


def test_estimate_delays_recovers_known_delays_and_coefficients():
    true = {"herder_repulsion": 5, "repulsion": 0, "synchronisation": 2, "centre_attraction": 10}
    data, truth = synthetic.harem(
        n_instances=4, durations=[8.0, 9.0, 10.0, 8.0], seed=1, delays=true, resting_probability=0.0
    )
    fit = estimate_delays(
        data, harem(width=1.0), {n: range(0, 12) for n in true}, n_bootstrap=4, seed=0
    )
    # four short instances pin the herder's and the repulsion's delays; the headings and the
    # centre vary slowly, so their profiles are flat within a frame at this size (the study
    # measures exact recovery at the thesis's sizes)
    assert {n: fit.delays[n] for n in ("herder_repulsion", "repulsion")} == {"herder_repulsion": 5, "repulsion": 0}
    assert abs(fit.delays["synchronisation"] - 2) <= 1 and abs(fit.delays["centre_attraction"] - 10) <= 1
    assert set(fit.profile["term"]) == set(true)
    best = fit.profile.loc[fit.profile.groupby("term")["rss"].idxmin()].set_index("term")["delay"]
    assert best.to_dict() == fit.delays
    assert (fit.intervals["low"] <= fit.intervals["delay"]).all()
    assert (fit.intervals["delay"] <= fit.intervals["high"]).all()
    table = fit.table()
    assert {"delay", "delay_low", "delay_high"} <= set(table.columns)
    merged = table.merge(truth.shared, on=["individual", "term"], suffixes=("", "_true"))
    big = merged[merged["value_true"] > 0.2]
    relative = np.abs(big["value"] / big["value_true"] - 1.0)
    assert np.median(relative) < 0.05
    strong = big["term"].isin(["inertia", "herder_repulsion"])
    assert (relative[strong] < 0.2).all()
    assert fit.library.delays["herder_repulsion"] == 5


def test_estimate_delays_checks_its_arguments():
    data, _ = synthetic.harem(n_instances=2, durations=[2.0, 2.0], seed=5)
    with pytest.raises(ValueError, match="'inertia' .* takes no delay"):
        estimate_delays(data, harem(), {"inertia": [0, 1]}, n_bootstrap=0)
    with pytest.raises(ValueError, match="at least 2 instances"):
        estimate_delays(TrajectorySet([data[0]]), harem(), [0, 1], n_bootstrap=0)
    with pytest.raises(ValueError, match="delay=100 frames, longer than instance"):
        estimate_delays(data, harem(), {"repulsion": [0, 100]}, n_bootstrap=0)
    with pytest.raises(ValueError, match="not in the library"):
        estimate_delays(data, harem(), {"wall": [0, 1]}, n_bootstrap=0)


def test_cli_fit_reports_estimated_delays(tmp_path, capsys):
    import pandas as pd

    from forcefit.cli import main
    from forcefit.data import write_csv

    data, _ = synthetic.harem(n_instances=2, durations=[3.0, 3.0], seed=2, delays={"herder_repulsion": 2})
    path = tmp_path / "harem.csv"
    write_csv(data, path)
    out = tmp_path / "coef.csv"
    argv = ["fit", str(path), "--grouping", "shared", "--width", "1", "--delays", "0:3", "--bootstrap", "2", "-o", str(out)]
    assert main(argv) == 0
    assert "reaction delays" in capsys.readouterr().out
    table = pd.read_csv(out)
    assert {"delay", "delay_low", "delay_high"} <= set(table.columns)
    assert set(table.loc[table["term"] == "inertia", "delay"]) == {0}
    assert main(["fit", str(path), "--delays", "3"]) == 2
    assert "--delays must be LOW:HIGH (integer frames), got '3'" in capsys.readouterr().err


def test_simulate_rolls_delayed_terms_on_the_simulated_history():
    from forcefit.model import ForceModel

    true = {"herder_repulsion": 3}
    data, _ = synthetic.harem(n_instances=2, durations=[3.0, 3.0], seed=4, delays=true)
    plain = ForceModel(harem(width=1.0), grouping="shared").fit(data)
    delayed = ForceModel(with_delays(harem(width=1.0), true), grouping="shared").fit(data)
    for rollout in delayed.simulate(data):
        assert np.isfinite(rollout.simulated[:, rollout.rolled]).all()
    # the delayed model follows data made with that delay more closely than the undelayed one
    def error(model):
        return np.mean([np.nanmean(np.linalg.norm(r.simulated - r.observed, axis=-1)) for r in model.simulate(data)])

    assert error(delayed) < error(plain)
    # a simulation cannot read its future
    ahead = ForceModel(with_delays(harem(width=1.0), {"herder_repulsion": -1}), grouping="shared").fit(data)
    with pytest.raises(ValueError, match="cannot read its future"):
        ahead.simulate(data)
