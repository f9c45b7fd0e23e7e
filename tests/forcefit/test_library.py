import numpy as np
import pytest
from sklearn.base import clone

from forcefit.data import Trajectories, TrajectorySet
from forcefit.library import ForceLibrary, harem, sheep
from forcefit.terms import CentreAttraction, HerderRepulsion, Inertia, NeighbourRepulsion


def _line_walk(n_frames=20, fps=10.0, with_herder=True):
    """Two followers walking east at 1 unit/s side by side, a herder behind them."""
    t = np.arange(n_frames) / fps
    a = np.stack([t, np.zeros_like(t)], axis=1)
    b = np.stack([t, np.full_like(t, 3.0)], axis=1)
    agents = [a, b]
    ids = ["a", "b"]
    herder = None
    if with_herder:
        agents.insert(0, np.stack([t - 5.0, np.full_like(t, 1.5)], axis=1))
        ids.insert(0, "h")
        herder = "h"
    return Trajectories(np.stack(agents, axis=1), fps=fps, ids=ids, herder=herder, instance="walk")


def test_presets_and_feature_names():
    assert list(harem().get_feature_names_out()) == [
        "inertia",
        "herder_repulsion",
        "repulsion",
        "attraction",
        "synchronisation",
        "centre_attraction",
    ]
    assert list(sheep().names) == ["inertia", "centre_attraction", "repulsion", "dog_repulsion"]
    assert harem()["repulsion"].radius == 4.0
    assert harem()["attraction"].inner == 4.0 and harem()["attraction"].outer == 7.0
    assert harem()["herder_repulsion"].radius == 9.0
    assert harem()["synchronisation"].radius == 10.0


def test_composition_and_ablation():
    lib = ForceLibrary([Inertia()]) + HerderRepulsion() + ForceLibrary([CentreAttraction()])
    assert lib.names == ("inertia", "herder_repulsion", "centre_attraction")
    assert (NeighbourRepulsion() + ForceLibrary([Inertia()])).names == ("repulsion", "inertia")
    ablated = harem().without("attraction")
    assert "attraction" not in ablated and len(ablated) == 5
    assert harem().without("attraction", "synchronisation").names[-1] == "centre_attraction"
    with pytest.raises(KeyError, match="unknown term"):
        harem().without("flocking")
    with pytest.raises(ValueError, match="duplicate term name 'inertia'"):
        ForceLibrary([Inertia(), Inertia()])
    with pytest.raises(TypeError, match="must be a ForceTerm"):
        ForceLibrary([Inertia(), "repulsion"])
    with pytest.raises(ValueError, match="cannot remove every term"):
        ForceLibrary([Inertia()]).without("inertia")


def test_nested_parameters_and_clone():
    lib = harem()
    params = lib.get_params()
    assert params["repulsion__radius"] == 4.0
    lib.set_params(repulsion__radius=3.5)
    assert lib["repulsion"].radius == 3.5
    copy = clone(lib)
    assert copy == lib and copy is not lib and copy["repulsion"] is not lib["repulsion"]
    with pytest.raises(ValueError, match="invalid parameter 'flocking__radius'"):
        lib.set_params(flocking__radius=2.0)
    with pytest.raises(ValueError, match="radius must be a positive finite number, got -1.0"):
        lib.set_params(repulsion__radius=-1.0)
    assert lib["repulsion"].radius == 3.5  # a rejected value leaves the term as it was


def test_velocity_design_rows_and_values():
    traj = _line_walk()
    lib = ForceLibrary([Inertia(), HerderRepulsion(radius=9.0), CentreAttraction()])
    d = lib.design(traj, min_speed=0.5, min_displacement=1.0)
    # frames 1 .. n-2 for 2 followers, 2 axes each
    assert d.X.shape == (18 * 2 * 2, 3)
    assert set(d.axis) == {"x", "y"}
    assert list(d.index.columns) == ["instance", "frame", "agent", "axis"]
    np.testing.assert_allclose(d.y[d.axis == "x"], 1.0)  # forward-difference velocity
    np.testing.assert_allclose(d.y[d.axis == "y"], 0.0, atol=1e-12)
    np.testing.assert_allclose(d.X[d.axis == "x", 0], 1.0)  # inertia = heading of v(t-1)
    # the herder 5 behind: unit(x - H) has a positive x component for both followers
    assert (d.X[d.axis == "x", 1] > 0).all()
    # centre between them: follower a (y=0) is pulled to +y, b to -y
    rows_a = (d.agent == "a") & (d.axis == "y")
    rows_b = (d.agent == "b") & (d.axis == "y")
    np.testing.assert_allclose(d.X[rows_a, 2], 1.0)
    np.testing.assert_allclose(d.X[rows_b, 2], -1.0)


def test_heading_design_is_perpendicular_and_relative_to_the_reference():
    traj = _line_walk()
    lib = ForceLibrary([Inertia(), CentreAttraction()])
    d = lib.design(traj, target="heading", min_speed=0.5, min_displacement=1.0)
    assert d.feature_names == ("centre_attraction",) and d.reference == "inertia"
    assert set(d.axis) == {"perp"}
    # heading east: u_perp = (0, 1); inertia is along u so its perpendicular part is zero
    np.testing.assert_allclose(d.y, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(d.X[:, 0]), 1.0)
    with pytest.raises(ValueError, match="reference term 'dog'"):
        lib.design(traj, target="heading", reference="dog", min_speed=0.5)


def test_moving_mask_drops_resting_individuals():
    traj = _line_walk()
    pos = traj.positions.copy()
    pos[:, 2] = pos[0, 2]  # follower b stands still
    d = ForceLibrary([Inertia()]).design(
        traj.replace(positions=pos), min_speed=0.5, min_displacement=1.0
    )
    assert set(d.agent) == {"a"}


def test_design_errors():
    traj = _line_walk(with_herder=False)
    with pytest.raises(ValueError, match="has no herder"):
        harem().design(traj, min_speed=0.5)
    single = Trajectories(np.zeros((10, 2, 2)), fps=10, ids=["h", "a"], herder="h")
    with pytest.raises(ValueError, match="at least 2"):
        harem().design(single)
    with pytest.raises(ValueError, match="target must be"):
        harem().design(_line_walk(), target="speed")
    standing = Trajectories(np.zeros((10, 3, 2)), fps=10, ids=["h", "a", "b"], herder="h")
    with pytest.raises(ValueError, match="no moving frames"):
        ForceLibrary([Inertia()]).design(standing)
    with pytest.raises(TypeError, match="TrajectorySet"):
        harem().design(np.zeros((10, 3, 2)))


def test_pixels_warn():
    traj = _line_walk().replace(units="px", body_length=10.0)
    with pytest.warns(UserWarning, match="pixels"):
        harem().design(TrajectorySet([traj]), min_speed=0.5, min_displacement=1.0)
