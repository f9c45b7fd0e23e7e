"""Herder terms (forcefit.herding), the herder's rows, and fit_herder."""

import json

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from forcefit.cli import main
from forcefit.data import Trajectories, TrajectorySet, write_csv
from forcefit.geometry import ArrayGeometry, Scene, zone_gate
from forcefit.herding import Chase, Collect, Drive, herder_scene, switch_quantity
from forcefit.library import ForceLibrary, herder
from forcefit.nonlinear import radii_design
from forcefit.nonlinear.herder import fit_herder, herder_phases, threshold_exponent
from forcefit.nonlinear.symbolic import StateGeometry
from forcefit.terms import CentreAttraction, Inertia, NeighbourRepulsion


def one_scene(herd, followers, velocity=None, own=(0.0, 0.0)):
    followers = np.asarray([followers], dtype=float)
    velocity = np.zeros_like(followers) if velocity is None else np.asarray([velocity], dtype=float)
    return herder_scene(
        np.asarray([herd], dtype=float),
        followers,
        previous_velocity=np.asarray([own], dtype=float),
        followers_previous_velocity=velocity,
    )


FOLLOWERS = [[10.0, 0.0], [-5.0, 1.0], [-5.0, -1.0]]  # centre (0, 0); furthest (10, 0), 10 away


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


# -- each term against a hand computation ----------------------------------------------------------


def test_collect_heads_beyond_the_furthest_follower():
    scene = one_scene([3.0, 4.0], FOLLOWERS)
    # collect point (10, 0) + 2 * (1, 0) = (12, 0); spread 10 > 5: on
    np.testing.assert_allclose(Collect(threshold=5.0, offset=2.0, width=0.0)(scene)[0, 0], unit([9.0, -4.0]))
    # spread 10 < 12: off
    np.testing.assert_allclose(Collect(threshold=12.0, width=0.0)(scene)[0, 0], [0.0, 0.0])


def test_drive_heads_behind_the_centre_relative_to_the_goal_or_the_heading():
    scene = one_scene([3.0, 4.0], FOLLOWERS, velocity=[[0.0, 2.0]] * 3)
    # goal at (0, -50): behind the centre is +y; point (0, 6)
    np.testing.assert_allclose(
        Drive(threshold=20.0, offset=6.0, goal=(0.0, -50.0), width=0.0)(scene)[0, 0], unit([-3.0, 2.0])
    )
    # no goal: the group moves +y, so behind is -y; point (0, -6)
    np.testing.assert_allclose(Drive(threshold=20.0, offset=6.0, width=0.0)(scene)[0, 0], unit([-3.0, -10.0]))
    # on below the threshold only
    np.testing.assert_allclose(Drive(threshold=5.0, width=0.0)(scene)[0, 0], [0.0, 0.0])


def test_chase_heads_behind_the_rearmost_follower():
    # the group moves +x: the rearmost is (-5, 1) (ties to the lower index); point (-7, 1)
    scene = one_scene([-9.0, 1.0], FOLLOWERS, velocity=[[1.0, 0.0]] * 3)
    g = ArrayGeometry(scene)
    np.testing.assert_allclose(g.rearmost_follower().array[0, 0], [-5.0, 1.0])
    np.testing.assert_allclose(switch_quantity(g, "rear_distance")[0], 4.0)
    np.testing.assert_allclose(Chase(threshold=5.0, offset=2.0, width=0.0)(scene)[0, 0], [1.0, 0.0])
    np.testing.assert_allclose(Chase(threshold=3.0, offset=2.0, width=0.0)(scene)[0, 0], [0.0, 0.0])


def test_arrive_slows_the_herder_at_its_point():
    scene = one_scene([3.0, 4.0], FOLLOWERS)
    # collect point (12, 0), offset (9, -4), |.| = sqrt(97); a = 3: (9, -4) / sqrt(97 + 9)
    np.testing.assert_allclose(
        Collect(threshold=5.0, offset=2.0, width=0.0, arrive=3.0)(scene)[0, 0], np.array([9.0, -4.0]) / np.sqrt(106.0)
    )
    # arrive = 0 is exactly the unit heading of before
    for term in (Collect(threshold=5.0, width=0.0), Drive(threshold=20.0, goal=(0.0, -50.0), width=0.5),
                 Chase(threshold=20.0, width=0.0)):
        again = type(term)(**{**term.get_params(), "arrive": 0.0})
        np.testing.assert_array_equal(again(scene), term(scene))
    # at the point itself: zero, not NaN
    at = one_scene([12.0, 0.0], FOLLOWERS)
    np.testing.assert_array_equal(Collect(threshold=5.0, offset=2.0, width=0.0, arrive=1.0)(at)[0, 0], [0.0, 0.0])


def test_arrive_is_one_fitted_radius_of_the_library():
    from forcefit.nonlinear import library_radii

    assert "arrive" not in library_radii(herder())
    radii = library_radii(herder(arrive=1.5))
    assert radii["arrive"] == 1.5 and not any("__arrive" in name for name in radii)
    with pytest.raises(ValueError, match="arrive"):
        Collect(arrive=-1.0)


def test_inertia_and_centre_read_the_herders_scene():
    scene = one_scene([3.0, 4.0], FOLLOWERS, own=(0.0, -2.0))
    np.testing.assert_allclose(Inertia()(scene)[0, 0], [0.0, -1.0])
    np.testing.assert_allclose(CentreAttraction()(scene)[0, 0], [-0.6, -0.8])


def test_absent_followers_do_not_count():
    followers = [[10.0, 0.0], [-5.0, 1.0], [-5.0, -1.0], [np.nan, np.nan]]
    scene = one_scene([3.0, 4.0], followers)
    distance, far = scene.furthest_follower()
    np.testing.assert_allclose(distance, [10.0])
    np.testing.assert_allclose(far, [[10.0, 0.0]])


# -- the gate -----------------------------------------------------------------------------------


def test_smooth_and_hard_gates_agree_away_from_the_threshold():
    rng = np.random.default_rng(0)
    followers = rng.normal(size=(200, 5, 2)) * rng.uniform(1, 12, size=(200, 1, 1))
    scene = herder_scene(rng.normal(size=(200, 2)) * 20, followers)
    spread = scene.furthest_follower()[0]
    away = np.abs(spread - 10.0) > 0.5  # outside the smooth gate's width of 1
    assert away.sum() > 150
    for cls in (Collect, Drive):
        hard = cls(threshold=10.0, width=0.0, goal=(0.0, 0.0))(scene)
        smooth = cls(threshold=10.0, width=1.0, goal=(0.0, 0.0))(scene)
        np.testing.assert_array_equal(hard[away], smooth[away])
        assert not np.allclose(hard[~away], smooth[~away])


def test_phase_is_the_hard_gate():
    scene = one_scene([3.0, 4.0], FOLLOWERS)
    assert Collect(threshold=5.0).phase(scene).tolist() == [True]
    assert Drive(threshold=5.0).phase(scene).tolist() == [False]
    assert zone_gate(np.array([9.0]), 10.0, 0.0)[0] == 1.0


# -- the symbolic forms --------------------------------------------------------------------------


def test_state_geometry_follower_quantities_match_numpy():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(5, 2)) * 4
    V = rng.normal(size=(5, 2))
    xs, vs = ca.SX.sym("x", 5, 2), ca.SX.sym("v", 5, 2)
    g = StateGeometry(xs, vs, ca.SX.sym("h", 1, 2), ca.SX.sym("s", 5, 5), "test")
    distance, far = g.furthest_follower()
    rear = g.rearmost_follower()
    rear_goal = g.rearmost_follower((30.0, -4.0))
    heading = g.group_heading()
    f = ca.Function("f", [xs, vs], [distance, far.x, far.y, rear.x, rear.y, rear_goal.x, rear_goal.y,
                                    heading.x, heading.y])
    out = [float(v) for v in f(X, V)]
    scene = Scene(X[None], V[None])
    d_np, far_np = scene.furthest_follower()
    np.testing.assert_allclose(out[0], d_np[0])
    np.testing.assert_allclose(out[1:3], far_np[0])
    np.testing.assert_allclose(out[3:5], scene.rearmost_follower()[0])
    np.testing.assert_allclose(out[5:7], scene.rearmost_follower((30.0, -4.0))[0])
    np.testing.assert_allclose(out[7:9], scene.group_heading()[0])


# -- data with a herder that follows the rules -------------------------------------------------------


def rule_herder(n_frames=160, n_instances=2, threshold=6.0, offset=2.0, drive=4.0, seed=0):
    """Followers whose spread breathes in and out, a herder moved by Collect/Drive (hard gates)."""
    rng = np.random.default_rng(seed)
    library = ForceLibrary(
        [
            Collect(threshold=threshold, offset=offset, width=0.0),
            Drive(threshold=threshold, offset=drive, width=0.0),
        ]
    )
    instances = []
    for b in range(n_instances):
        base = rng.normal(size=(4, 2))
        base /= np.abs(base).max()
        t = np.arange(n_frames)
        scale = 6.0 + 4.0 * np.sin(2 * np.pi * t / 60.0 + b)
        walk = np.stack([0.3 * t, 0.05 * t], axis=1)
        followers = walk[:, None, :] + scale[:, None, None] * base[None] * 1.2
        followers += rng.normal(scale=0.05, size=followers.shape)
        h = np.zeros((n_frames, 2))
        h[0] = [-15.0, 3.0]
        prev = np.diff(followers, axis=0, prepend=followers[:1])
        for k in range(n_frames - 1):
            scene = herder_scene(h[k : k + 1], followers[k : k + 1], followers_previous_velocity=prev[k : k + 1])
            F = library.compute(scene)[0, 0]
            h[k + 1] = h[k] + F @ np.array([1.0, 1.0])
        positions = np.concatenate([h[:, None], followers], axis=1)
        instances.append(
            Trajectories(positions, fps=1.0, ids=("H", "a", "b", "c", "d"), herder="H", instance=f"i{b}")
        )
    return TrajectorySet(instances)


OPTIONS = {"min_speed": 0.05, "min_displacement": 1.0}


@pytest.fixture(scope="module")
def herd():
    return rule_herder()


def test_the_herders_rows_are_fitted(herd):
    design = herder(goal=None).design(herd, **OPTIONS)
    assert set(design.agent) == {"H"}
    assert design.feature_names == ("inertia", "collect", "drive", "centre_attraction")
    assert design.n_rows == 2 * int(herder_phases(herd, herder(), **OPTIONS)["fitted"].sum())


def test_casadi_design_matches_numpy(herd):
    for arrive in (0.0, 2.0):
        library = herder(threshold=6.5, collect_offset=1.5, drive_offset=3.0, arrive=arrive)
        numeric = library.design(herd, **OPTIONS)
        symbolic = radii_design(herd, library, **OPTIONS)
        np.testing.assert_allclose(symbolic.X, numeric.X, atol=1e-12)
        np.testing.assert_array_equal(symbolic.y, numeric.y)


@pytest.fixture(scope="module")
def fitted(herd):
    return fit_herder(herd, herder(width=0.5), starts=1, **OPTIONS)


def test_fit_herder_recovers_threshold_and_offsets(fitted):
    fit = fitted
    table = fit.table
    assert table["term"].str.contains("threshold").any()
    assert set(fit.parameters) == {"threshold", "collect_offset", "drive_offset"}
    assert fit.coefficient("collect") > 0.5 and fit.coefficient("drive") > 0.5
    assert (fit.predictive_library["collect"].width, fit.library["collect"].width) == (0.0, 0.5)


def test_fit_herder_phase_agreement_with_the_truth(herd, fitted):
    fit = fitted
    truth = herder_phases(herd, ForceLibrary([Collect(threshold=6.0), Drive(threshold=6.0)]), **OPTIONS)
    fitted = herder_phases(herd, fit.predictive_library, **OPTIONS)
    assert np.mean(truth["on_collect"] == fitted["on_collect"]) > 0.95
    assert fit.parameters["threshold"] == pytest.approx(6.0, rel=0.05)
    assert fit.parameters["collect_offset"] == pytest.approx(2.0, rel=0.1)
    assert fit.parameters["drive_offset"] == pytest.approx(4.0, rel=0.1)


# -- bad input -----------------------------------------------------------------------------------


def test_a_switch_that_never_crosses_its_threshold_is_refused(herd):
    with pytest.raises(ValueError, match=r"switch quantity 'spread' \(the furthest follower's distance"):
        fit_herder(herd, herder(), bounds={"threshold": (40.0, 50.0)}, starts=1, **OPTIONS)


def test_too_few_followers_for_a_herder_term():
    lone = Trajectories(np.random.default_rng(0).normal(size=(10, 2, 2)), fps=1.0, ids=("H", "a"), herder="H")
    with pytest.raises(ValueError, match=r"1 follower\(s\), but the term\(s\) \['collect', 'drive'\]|"
                                         r"1 follower\(s\), but the term\(s\) \['collect'\]"):
        herder().design(lone, **OPTIONS)
    scene = one_scene([0.0, 0.0], [[1.0, 0.0]])
    with pytest.raises(ValueError, match="'collect' needs at least 2 followers, the scene has 1"):
        Collect()(scene)


def test_herder_and_follower_terms_do_not_mix(herd):
    with pytest.raises(ValueError, match="steers either the followers or the herder"):
        (herder() + NeighbourRepulsion()).design(herd, **OPTIONS)
    with pytest.raises(ValueError, match="needs a herder's scene"):
        Collect()(Scene(np.zeros((1, 3, 2))))


def test_bad_parameters():
    with pytest.raises(ValueError, match="Collect threshold must be"):
        Collect(threshold=-1.0)
    with pytest.raises(ValueError, match="Drive switch must be one of"):
        Drive(switch="nearest")
    with pytest.raises(ValueError, match="goal must be None or a finite pair"):
        Drive(goal=(1.0,))
    with pytest.raises(ValueError, match="switch must be one of"):
        herder(switch="nope")


def test_threshold_exponent():
    n = np.array([10.0, 25.0, 50.0])
    slope, intercept = threshold_exponent(n, 2.0 * n ** (2 / 3))
    assert slope == pytest.approx(2 / 3) and np.exp(intercept) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="one length >= 2"):
        threshold_exponent([10.0], [3.0])


# -- the command line on a library-written and a hand-written long CSV -----------------------------


def test_cli_fits_the_herder_on_a_library_written_csv(herd, tmp_path, capsys):
    path = tmp_path / "herd.csv"
    write_csv(herd, path)
    out = tmp_path / "herder.csv"
    code = main(["fit", str(path), "--library", "herder", "--width", "0.5", "--min-speed", "0.05",
                 "--min-displacement", "1", "-o", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["parameters"]["threshold"] == pytest.approx(6.0, rel=0.05)
    table = pd.read_csv(out, dtype={"instance": str, "individual": str})
    assert table["term"].str.contains("threshold").any()
    assert set(table.loc[~table["term"].str.contains("offset|threshold"), "individual"]) == {"H"}


def test_cli_fits_the_herder_on_a_hand_written_csv(tmp_path, capsys):
    herd = rule_herder(n_instances=1, n_frames=130, seed=3)[0]
    lines = ["instance,frame,id,role,x,y,fps"]
    for k, ident in enumerate(herd.ids):
        role = "herder" if ident == "H" else "follower"
        for frame in range(herd.n_frames):
            x, y = herd.positions[frame, k]
            lines.append(f"walk,{frame},{ident},{role},{x:.4f},{y:.4f},1")
    path = tmp_path / "hand.csv"
    path.write_text("\n".join(lines) + "\n")
    code = main(["fit", str(path), "--library", "herder", "--width", "0.5", "--min-speed", "0.05",
                 "--min-displacement", "1"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "threshold" in printed and "collect_offset" in printed
    code = main(["fit", str(path), "--library", "herder", "--min-speed", "0.05", "--goal", "1"])
    assert code == 2
    assert "--goal must be X,Y" in capsys.readouterr().err
