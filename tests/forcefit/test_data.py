"""Tests of forcefit.data: the containers, the long CSV, idtracker.ai and Tracker readers."""

from __future__ import annotations

import io
import pickle
import re
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from forcefit.data import (
    READING_COLUMNS,
    MissingDataWarning,
    Trajectories,
    TrajectorySet,
    from_arrays,
    read_csv,
    read_idtracker,
    read_tracker,
    write_csv,
)


def _traj(n_frames=4, n_agents=3, **kwargs):
    rng = np.random.default_rng(0)
    kwargs.setdefault("fps", 30.0)
    return Trajectories(rng.normal(size=(n_frames, n_agents, 2)), **kwargs)


# ------------------------------------------------------------------------------ Trajectories


def test_defaults_and_derived_fields():
    t = Trajectories(np.zeros((5, 3, 2)), fps=10)
    assert t.ids == ("0", "1", "2")
    assert t.herder is None and t.herder_id is None
    assert t.instance == "0" and t.units == "BL" and t.body_length is None
    assert t.n_frames == 5 and t.n_agents == 3
    np.testing.assert_array_equal(t.followers, [0, 1, 2])
    np.testing.assert_allclose(t.times, [0.0, 0.1, 0.2, 0.3, 0.4])
    assert t.duration == pytest.approx(0.4)


def test_herder_by_id_or_index_and_ids_become_strings():
    positions = np.zeros((2, 3, 2))
    by_id = Trajectories(positions, fps=30, ids=["a", 3, "S"], herder="S", instance=7)
    by_index = Trajectories(positions, fps=30, ids=["a", 3, "S"], herder=2, instance=7)
    for t in (by_id, by_index):
        assert t.ids == ("a", "3", "S")
        assert t.herder == 2 and t.herder_id == "S"
        assert t.follower_ids == ("a", "3")
        np.testing.assert_array_equal(t.followers, [0, 1])
        assert t.instance == "7"
    assert by_id == by_index


def test_positions_are_a_read_only_copy_and_the_object_is_immutable():
    source = np.zeros((3, 2, 2))
    t = Trajectories(source, fps=30)
    source[0, 0, 0] = 5.0
    assert t.positions[0, 0, 0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        t.positions[0, 0, 0] = 1.0
    with pytest.raises(AttributeError, match="immutable"):
        t.fps = 25.0


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        (
            {"positions": np.zeros((500, 6))},
            ValueError,
            re.escape("positions must have shape (n_frames, n_agents, 2), got (500, 6)"),
        ),
        ({"positions": np.zeros((0, 2, 2))}, ValueError, "at least one frame and one agent"),
        ({"positions": [["a", "b"]]}, ValueError, "positions must be a numeric array"),
        ({"fps": 0}, ValueError, "fps must be a positive finite number, got 0"),
        ({"fps": float("nan")}, ValueError, "fps must be a positive finite number, got nan"),
        ({"fps": -30}, ValueError, "fps must be a positive finite number"),
        ({"fps": "fast"}, ValueError, "fps must be a positive finite number, got 'fast'"),
        (
            {"ids": ["a", "b", "a"]},
            ValueError,
            re.escape("ids must be unique, got duplicates ['a']"),
        ),
        ({"ids": ["a", "b"]}, ValueError, "positions has 3 agents, got 2 ids"),
        ({"ids": "abc"}, ValueError, "ids must be a sequence of 3 labels"),
        (
            {"ids": ["a", "b", "c"], "herder": "S"},
            ValueError,
            re.escape("herder 'S' is not among the ids ['a', 'b', 'c']"),
        ),
        ({"herder": 3}, ValueError, re.escape("herder index must be in [0, 3)")),
        ({"herder": 1.5}, TypeError, "herder must be None, an id"),
        ({"herder": True}, TypeError, "herder must be None, an id"),
        ({"units": ""}, ValueError, "units must be a non-empty string"),
        ({"body_length": 10.0}, ValueError, "body_length must be None when units is 'BL'"),
        ({"units": "px", "body_length": -1.0}, ValueError, "body_length must be None or a positive finite number, got -1.0"),
        ({"fps": True}, ValueError, "fps must be a positive finite number, got True"),
    ],
)
def test_constructor_validation_names_the_argument(kwargs, error, message):
    arguments = {"positions": np.zeros((4, 3, 2)), "fps": 30.0, **kwargs}
    with pytest.raises(error, match=message):
        Trajectories(**arguments)


def test_inf_positions_are_an_error_that_names_frame_and_agent():
    positions = np.zeros((4, 2, 2))
    positions[2, 1, 0] = np.inf
    with pytest.raises(ValueError, match="must not contain inf.*frame 2, agent 'b'"):
        Trajectories(positions, fps=30, ids=["a", "b"])


def test_velocities_are_forward_differences():
    # one agent at x = 0, 1, 3, 6 at 10 fps: v(t) = (x(t+1) - x(t)) * fps = 10, 20, 30, NaN
    positions = np.zeros((4, 1, 2))
    positions[:, 0, 0] = [0.0, 1.0, 3.0, 6.0]
    positions[:, 0, 1] = [0.0, 0.0, -0.4, -0.4]
    t = Trajectories(positions, fps=10)
    v = t.velocities()
    np.testing.assert_allclose(v[:3, 0, 0], [10.0, 20.0, 30.0])
    np.testing.assert_allclose(v[:3, 0, 1], [0.0, -4.0, 0.0])
    assert np.isnan(v[3]).all()
    np.testing.assert_allclose(t.speeds()[:3, 0], [10.0, np.hypot(20, 4), 30.0])
    assert np.isnan(t.speeds()[3, 0])


def test_velocity_next_to_a_missing_position_is_nan():
    positions = np.zeros((4, 1, 2))
    positions[2] = np.nan
    v = Trajectories(positions, fps=10).velocities()
    assert np.isfinite(v[0]).all()
    assert np.isnan(v[1:]).all()


def test_replace_validates_and_keeps_the_herder_index():
    t = _traj(ids=["S", "a", "b"], herder="S")
    r = t.replace(ids=["T", "a", "b"], units="px", body_length=2.0)
    assert r.herder_id == "T" and r.units == "px" and r.body_length == 2.0
    assert t.units == "BL"  # the original is unchanged
    with pytest.raises(TypeError, match=r"unknown fields \['colour'\]"):
        t.replace(colour="red")
    with pytest.raises(ValueError, match="positions has 2 agents, got 3 ids"):
        t.replace(positions=np.zeros((4, 2, 2)))


def test_select_agents_and_frames():
    t = _traj(n_frames=10, ids=["S", "a", "b"], herder="S")
    kept = t.select(agents=["b", "S"])
    assert kept.ids == ("b", "S") and kept.herder_id == "S"
    np.testing.assert_array_equal(kept.positions[:, 0], t.positions[:, 2])
    assert t.select(agents=["a", "b"]).herder is None
    every_other = t.select(frames=slice(2, 9, 2))
    assert every_other.n_frames == 4 and every_other.fps == 15.0
    np.testing.assert_array_equal(every_other.positions, t.positions[2:9:2])
    with pytest.raises(ValueError, match=r"agents \['z'\] are not among the ids"):
        t.select(agents=["a", "z"])
    with pytest.raises(ValueError, match="selects no frame"):
        t.select(frames=slice(20, 30))
    with pytest.raises(ValueError, match="positive step"):
        t.select(frames=slice(None, None, -1))


def test_repr_is_readable():
    t = Trajectories(np.zeros((31, 2, 2)), fps=30, ids=["S", "m"], herder="S", instance="h3")
    text = repr(t)
    for part in (
        "instance='h3'",
        "n_frames=31",
        "n_agents=2",
        "fps=30",
        "duration=1 s",
        "herder='S'",
        "units='BL'",
    ):
        assert part in text


def test_from_arrays_is_the_constructor():
    positions = np.ones((3, 2, 2))
    assert from_arrays(positions, 25, ids=["a", "b"], herder=0) == Trajectories(
        positions, 25, ids=["a", "b"], herder="a"
    )
    assert Trajectories.from_arrays(positions, 25) == Trajectories(positions, 25)


# ------------------------------------------------------------------------------ TrajectorySet


def _set():
    a = Trajectories(np.zeros((3, 3, 2)), fps=30, ids=["S", "m1", "m2"], herder="S", instance="1")
    b = Trajectories(np.ones((5, 3, 2)), fps=25, ids=["m3", "m1", "T"], herder="T", instance="2")
    c = Trajectories(np.ones((2, 1, 2)), fps=30, ids=["m4"], instance="3")
    return TrajectorySet([a, b, c])


def test_set_is_a_sequence_indexed_by_position_and_label():
    ts = _set()
    assert len(ts) == 3 and ts.instances == ("1", "2", "3")
    assert ts[1] is ts["2"] and ts[-1].instance == "3"
    assert isinstance(ts[1:], TrajectorySet) and ts[1:].instances == ("2", "3")
    assert [t.instance for t in ts] == ["1", "2", "3"]
    assert "2" in ts and "9" not in ts
    with pytest.raises(KeyError, match="no instance labelled '9'"):
        ts["9"]


def test_set_unions_of_ids_in_order_of_first_appearance():
    ts = _set()
    assert ts.individuals == ("S", "m1", "m2", "m3", "T", "m4")
    assert ts.followers == ("m1", "m2", "m3", "m4")
    assert ts.herders == ("S", "T")
    assert [t.fps for t in ts] == [30, 25, 30]


def test_set_rejects_duplicate_labels_and_other_objects():
    t = _traj(instance="x")
    with pytest.raises(ValueError, match="instance labels must be unique, got 'x' twice"):
        TrajectorySet([t, t])
    with pytest.raises(TypeError, match="got ndarray at position 0"):
        TrajectorySet([np.zeros((2, 2, 2))])
    with pytest.raises(TypeError, match="wrap a single one in a list"):
        TrajectorySet(t)


def test_map_and_subset():
    ts = _set()
    shifted = ts.map(lambda t: t.replace(positions=t.positions + 1))
    assert shifted.instances == ts.instances
    np.testing.assert_array_equal(shifted["1"].positions, 1.0)
    split = ts.map(
        lambda t: TrajectorySet(
            [t.replace(instance=t.instance + "/a"), t.replace(instance=t.instance + "/b")]
        )
    )
    assert split.instances == ("1/a", "1/b", "2/a", "2/b", "3/a", "3/b")
    with pytest.raises(TypeError, match="func must return Trajectories or TrajectorySet"):
        ts.map(lambda t: t.positions)
    assert ts.subset(["3", "1"]).instances == ("3", "1")
    with pytest.raises(ValueError, match=r"instances \['7'\] are not in the set"):
        ts.subset(["1", "7"])


def test_set_from_arrays_with_shared_or_per_instance_fields():
    arrays = [np.zeros((3, 2, 2)), np.ones((4, 2, 2))]
    shared = TrajectorySet.from_arrays(arrays, fps=30, ids=["S", "m"], herder="S")
    assert shared.instances == ("0", "1")
    assert all(t.ids == ("S", "m") and t.herder_id == "S" and t.fps == 30 for t in shared)
    per = TrajectorySet.from_arrays(
        arrays,
        fps=[30, 25],
        ids=[["S", "m"], ["m", "T"]],
        herder=["S", "T"],
        instances=["a", "b"],
        units="px",
        body_length=[10.0, 12.0],
    )
    assert per["b"].ids == ("m", "T") and per["b"].herder_id == "T" and per["b"].fps == 25
    assert per["a"].body_length == 10.0 and per["b"].units == "px"
    with pytest.raises(ValueError, match=r"fps must be one value or one per instance \(2\), got 3"):
        TrajectorySet.from_arrays(arrays, fps=[30, 25, 20])


def test_set_repr_and_equality():
    ts = _set()
    assert "3 instances" in repr(ts) and "'1' (3 frames, 3 agents)" in repr(ts)
    assert ts == TrajectorySet(list(ts)) and ts != ts[:2]


# ------------------------------------------------------------------------------ long CSV

HAND_CSV = """\
instance,frame,id,role,x,y
h1,10,S,herder,0.0,0.0
h1,10,03,follower,1.5,-2.0
h1,11,03,follower,1.75,-2.0
h1,13,S,Herder,0.5,0.25
h1,13,03,follower,2.0,-1.0
h2,0,03,follower,5.0,5.0
h2,1,03,follower,6.0,5.0
"""


@pytest.mark.filterwarnings("ignore::forcefit.data.MissingDataWarning")  # gaps on purpose
def test_hand_written_csv_is_read_correctly():
    ts = read_csv(io.StringIO(HAND_CSV), fps=30)
    assert ts.instances == ("h1", "h2")
    h1 = ts["h1"]
    assert h1.ids == ("S", "03") and h1.herder_id == "S" and h1.fps == 30.0
    assert h1.n_frames == 4  # frames 10..13, counted from the smallest
    expected = np.full((4, 2, 2), np.nan)
    expected[0, 0] = [0.0, 0.0]
    expected[0, 1] = [1.5, -2.0]
    expected[1, 1] = [1.75, -2.0]
    expected[3, 0] = [0.5, 0.25]
    expected[3, 1] = [2.0, -1.0]
    np.testing.assert_array_equal(h1.positions, expected)
    h2 = ts["h2"]
    assert h2.ids == ("03",) and h2.herder is None and h2.n_frames == 2


@pytest.mark.filterwarnings("ignore::forcefit.data.MissingDataWarning")  # gaps on purpose
def test_csv_round_trip_is_exact_with_gaps_ids_and_fps(tmp_path):
    rng = np.random.default_rng(1)
    a = rng.normal(scale=1e3, size=(6, 3, 2)) / 7.0
    a[2, 1] = np.nan  # a gap
    a[0, 2] = np.nan  # an agent missing at the start
    a[4, 0, 1] = np.nan  # half a position
    b = np.full((5, 2, 2), np.nan)
    b[1:3, 0] = [[0.1, 0.2], [1 / 3, 2 / 3]]  # first and last frame empty; agent "B2" never seen
    ts = TrajectorySet(
        [
            Trajectories(a, fps=29.97, ids=["S", "03", "3"], herder="S", instance="007"),
            Trajectories(b, fps=30, ids=["03", "B2"], instance="8", units="px", body_length=41.5),
        ]
    )
    path = tmp_path / "data.csv"
    write_csv(ts, path)
    back = read_csv(path)
    assert back == ts
    assert back["007"].ids == ("S", "03", "3") and back["8"].n_frames == 5
    header = path.read_text().splitlines()[0]
    assert header == "instance,frame,id,role,x,y,fps,units,body_length"
    buffer = io.StringIO()
    ts.to_csv(buffer)
    buffer.seek(0)
    assert TrajectorySet.from_csv(buffer) == ts


def test_csv_rows_with_nan_positions_are_left_out():
    positions = np.arange(12.0).reshape(3, 2, 2)
    positions[1, 1] = np.nan
    buffer = io.StringIO()
    write_csv(Trajectories(positions, fps=30, ids=["a", "b"]), buffer)
    lines = buffer.getvalue().splitlines()
    assert lines[0] == "instance,frame,id,role,x,y,fps"
    assert len(lines) == 1 + 5
    assert "0,1,b" not in "\n".join(line[:5] for line in lines)


@st.composite
def _trajectory_sets(draw):
    n_instances = draw(st.integers(1, 3))
    pool = ["S", "03", "3", "a b", "m1", "x"]
    instances = []
    for k in range(n_instances):
        n_frames = draw(st.integers(1, 6))
        ids = draw(st.lists(st.sampled_from(pool), min_size=1, max_size=4, unique=True))
        values = draw(
            st.lists(
                st.one_of(
                    st.floats(allow_nan=False, allow_infinity=False, width=64),
                    st.just(float("nan")),
                ),
                min_size=n_frames * len(ids) * 2,
                max_size=n_frames * len(ids) * 2,
            )
        )
        positions = np.array(values).reshape(n_frames, len(ids), 2)
        herder = draw(st.one_of(st.none(), st.integers(0, len(ids) - 1)))
        fps = draw(st.floats(0.5, 240.0))
        instances.append(Trajectories(positions, fps, ids=ids, herder=herder, instance=f"i{k}"))
    return TrajectorySet(instances)


@pytest.mark.filterwarnings("ignore::forcefit.data.MissingDataWarning")  # gaps on purpose
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_trajectory_sets())
def test_csv_round_trip_property(ts):
    buffer = io.StringIO()
    write_csv(ts, buffer)
    buffer.seek(0)
    assert read_csv(buffer) == ts


@pytest.mark.parametrize(
    ("text", "kwargs", "message"),
    [
        (
            "instance,frame,id,x\n1,0,a,0\n",
            {"fps": 30},
            re.escape("missing the columns ['role', 'y']"),
        ),
        ("instance,frame,id,role,x,y\n", {"fps": 30}, "has a header but no rows"),
        (
            "instance,frame,id,role,x,y\n1,0,a,leader,0,0\n",
            {"fps": 30},
            re.escape(
                "column 'role' must be 'herder' or 'follower', got ['leader'] (first at line 2)"
            ),
        ),
        (
            "instance,frame,id,role,x,y\n1,0,a,herder,0,0\n1,0,b,herder,1,1\n",
            {"fps": 30},
            re.escape("instance '1' has more than one herder: ['a', 'b']"),
        ),
        (
            "instance,frame,id,role,x,y\n1,0,a,herder,0,0\n1,1,a,follower,1,1\n",
            {"fps": 30},
            "id 'a' changes role within instance '1'",
        ),
        (
            "instance,frame,id,role,x,y\n1,0,a,follower,0,0\n1,0,a,follower,1,1\n",
            {"fps": 30},
            "duplicate rows for instance '1', frame 0, id 'a' \\(line 3",
        ),
        (
            "instance,frame,id,role,x,y\n1,0,a,follower,0,0\n1,1,a,follower,abc,1\n",
            {"fps": 30},
            "column 'x' must be numeric; line 3 has 'abc'",
        ),
        (
            "instance,frame,id,role,x,y\n1,0,a,follower,0,inf\n",
            {"fps": 30},
            "column 'y' must not contain inf.*line 2",
        ),
        (
            "instance,frame,id,role,x,y\n1,0.5,a,follower,0,0\n",
            {"fps": 30},
            "column 'frame' must hold integers; line 2 has '0.5'",
        ),
        (
            "instance,frame,id,role,x,y\n1,,a,follower,0,0\n",
            {"fps": 30},
            "column 'frame' must not be empty; line 2",
        ),
        (
            "instance,frame,id,role,x,y\n1,0,a,follower,0,0\n",
            {},
            "fps is required: the CSV has no 'fps' column",
        ),
        (
            "instance,frame,id,role,x,y,fps\n1,0,a,follower,0,0,30\n1,1,a,follower,0,0,25\n",
            {},
            re.escape(
                "column 'fps' must be constant within an instance; instance '1' has ['25.0', '30.0']"
            ),
        ),
        (
            "instance,frame,id,role,x,y,fps\n1,0,a,follower,0,0,30\n",
            {"fps": 25},
            "fps=25 disagrees with the file's fps column",
        ),
        (
            "instance,frame,id,role,x,y,fps\n1,0,a,follower,0,0,0\n",
            {},
            "fps of instance '1' must be a positive finite number",
        ),
    ],
)
def test_csv_validation_errors(text, kwargs, message):
    with pytest.raises(ValueError, match=message):
        read_csv(io.StringIO(text), **kwargs)


def test_csv_role_may_differ_between_instances_and_whitespace_is_ignored():
    text = "instance, frame, id, role, x, y\n1, 0, S, herder, 0, 0\n2, 0, S, follower, 1, 1\n"
    ts = read_csv(io.StringIO(text), fps=30)
    assert ts["1"].herder_id == "S" and ts["2"].herder is None
    assert ts.herders == ("S",) and ts.followers == ("S",)


# ------------------------------------------------------------------------------ idtracker.ai


def _idtracker_dict():
    trajectories = np.arange(24, dtype=np.float64).reshape(4, 3, 2)
    trajectories[1, 2] = np.nan
    return {
        "trajectories": trajectories,
        "version": "5.2.0",
        "video_paths": ["fish.avi"],
        "frames_per_second": 32,
        "body_length": 41.7,
        "stats": {},
        "areas": {},
        "setup_points": {},
        "identities_labels": None,
        "identities_groups": {},
        "id_probabilities": np.ones((4, 3)),
    }


def test_idtracker_dict_is_read_in_pixels():
    data = _idtracker_dict()
    t = read_idtracker(data, herder="3")
    assert t.units == "px" and t.body_length == 41.7 and t.fps == 32.0
    assert t.ids == ("1", "2", "3") and t.herder == 2 and t.instance == "0"
    np.testing.assert_array_equal(t.positions, data["trajectories"])
    assert np.isnan(t.positions[1, 2]).all()


def test_idtracker_npy_file_is_read_back(tmp_path):
    data = _idtracker_dict()
    data["identities_labels"] = ["stallion", "mare A", "mare B"]
    path = tmp_path / "without_gaps.npy"
    np.save(path, data, allow_pickle=True)
    t = read_idtracker(path, herder="stallion")
    assert t.instance == "without_gaps" and t.ids == ("stallion", "mare A", "mare B")
    assert t.herder_id == "stallion" and t.units == "px" and t.body_length == 41.7
    assert t.fps == 32.0
    np.testing.assert_array_equal(t.positions, data["trajectories"])
    assert Trajectories.from_idtracker(str(path), instance="h1", fps=30).fps == 30.0


def test_idtracker_validation():
    data = _idtracker_dict()
    del data["frames_per_second"]
    with pytest.raises(ValueError, match=r"no key \['frames_per_second'\] \(pass fps=\.\.\."):
        read_idtracker(data)
    assert read_idtracker(data, fps=50).fps == 50.0
    with pytest.raises(ValueError, match=r"no key \['trajectories'\]"):
        read_idtracker({"frames_per_second": 30})
    with pytest.raises(
        ValueError, match=re.escape("must have shape (n_frames, n_animals, 2), got (4, 3)")
    ):
        read_idtracker({"trajectories": np.zeros((4, 3)), "frames_per_second": 30})
    with pytest.raises(TypeError, match="path_or_dict must be a path"):
        read_idtracker(42)


def test_idtracker_bare_array_file_is_refused(tmp_path):
    path = tmp_path / "raw.npy"
    np.save(path, np.zeros((3, 2, 2)))
    with pytest.raises(
        ValueError, match=r"got ndarray of shape \(3, 2, 2\); read a bare positions"
    ):
        read_idtracker(path)


# ------------------------------------------------------------------------------ Tracker

MULTI_EXPORT = (
    "#multi:\n"
    "\tstallion\t\t\tmare 1\t\t\n"
    "t\tx\ty\tframe\tx\ty\tframe\n"
    "0.000000000E0\t1.25E0\t-3.5E0\t0\t4.0E0\t2.0E0\t0\n"
    "3.333333333E-2\t1.3E0\t-3.5E0\t1\t\t\t\n"
    "6.666666667E-2\t1.35E0\t-3.45E0\t2\t4.1E0\t2.0E0\t2\n"
)


@pytest.mark.filterwarnings("ignore::forcefit.data.MissingDataWarning")  # gaps on purpose
def test_tracker_multi_export():
    t = read_tracker(io.StringIO(MULTI_EXPORT), herder="stallion")
    assert t.ids == ("stallion", "mare 1") and t.herder_id == "stallion"
    assert t.fps == pytest.approx(30.0, rel=1e-8) and t.units == "BL" and t.instance == "0"
    expected = np.array(
        [[[1.25, -3.5], [4.0, 2.0]], [[1.3, -3.5], [np.nan, np.nan]], [[1.35, -3.45], [4.1, 2.0]]]
    )
    np.testing.assert_array_equal(t.positions, expected)


def test_tracker_single_object_export_with_its_name_on_the_first_line(tmp_path):
    path = tmp_path / "clip_07.csv"
    path.write_bytes("\ufeffmass A\nt,x,y\n0,0.5,1\n0.1,0.6,1\n0.2,0.7,1.1\n".encode())
    t = read_tracker(path, units="m", body_length=2.4)
    assert t.ids == ("mass A",) and t.instance == "clip_07"
    assert t.fps == pytest.approx(10.0) and t.units == "m" and t.body_length == 2.4
    np.testing.assert_array_equal(t.positions[:, 0, 0], [0.5, 0.6, 0.7])
    shifted = ",mass A,,\nt,x,y\n0,0.5,1\n0.1,0.6,1\n"
    assert read_tracker(io.StringIO(shifted)).ids == ("mass A",)


@pytest.mark.parametrize(
    "header",
    ["t,x_S,y_S,x_m1,y_m1", "t,S_x,S_y,m1_x,m1_y"],
)
def test_tracker_single_header_layouts(header):
    text = header + "\n0.0,0,0,5,5\n0.5,1,0,5,6\n1.0,2,0,5,7\n"
    t = read_tracker(io.StringIO(text), herder="S", instance="h1")
    assert t.ids == ("S", "m1") and t.herder == 0 and t.instance == "h1"
    assert t.fps == pytest.approx(2.0)
    np.testing.assert_array_equal(t.positions[:, 1, 1], [5.0, 6.0, 7.0])


@pytest.mark.filterwarnings("ignore::forcefit.data.MissingDataWarning")  # gaps on purpose
def test_tracker_plain_xy_columns_are_one_object_and_ids_rename():
    text = "t,x,y,vx\n0,0,0,\n1,1,1,1\n"
    assert read_tracker(io.StringIO(text)).ids == ("0",)
    assert read_tracker(io.StringIO(text), ids=["horse"]).ids == ("horse",)
    multi = read_tracker(io.StringIO(MULTI_EXPORT), ids={"stallion": "S"}, herder="S")
    assert multi.ids == ("S", "mare 1") and multi.herder == 0


@pytest.mark.filterwarnings("ignore::forcefit.data.MissingDataWarning")  # gaps on purpose
def test_tracker_rounded_times_give_the_frame_rate_and_missing_rows_become_nan():
    # times printed to 3 decimals (Tracker's "as formatted" export); the row of frame 3 is absent
    times = ["0.000", "0.033", "0.067", "0.133", "0.167"]
    text = "t;x;y\n" + "".join(f"{tt};{k},5;0\n" for k, tt in enumerate(times))
    t = read_tracker(io.StringIO(text))  # semicolons and decimal commas
    assert t.n_frames == 6 and t.fps == pytest.approx(30.0, rel=5e-3)
    np.testing.assert_array_equal(t.positions[:, 0, 0], [0.5, 1.5, 2.5, np.nan, 3.5, 4.5])
    assert read_tracker(io.StringIO(text), fps=29.97).fps == 29.97


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "t,x,y\n0,0,0\n0.1,1,1\n0.25,2,2\n0.3,3,3\n",
            "times in column 't' are not uniformly spaced: line 4 has t=0.25",
        ),
        ("t,x,y\n0,0,0\n0.2,1,1\n0.1,2,2\n", "times in column 't' must increase; line 4 has t=0.1"),
        ("frame,x,y\n0,0,0\n", "found no header row starting with the time column 't'"),
        ("t,a,b\n0,0,0\n1,1,1\n", "found no position columns"),
        ("t,x_A,y_B\n0,0,0\n1,1,1\n", "object 'A' has a 'x' column but no 'y' column"),
        ("t,x,y\n0,0,0\n0.1,abc,1\n", "column x of '0' must be numeric; line 3 has 'abc'"),
        ("t,x,y\n0,0,0\n,1,1\n", "column 't' must have a time on every row; line 3"),
        ("t,x,y\n0,0,0\n", "one row cannot give the frame rate; pass fps"),
        ("t,x,y\n", "header but no data rows"),
        (
            "\tA\t\tB\nt\tx\ty\tx\n0\t1\t2\t3\n1\t1\t2\t3\n",
            "object 'B' must have an 'x' and a 'y' column under its name",
        ),
    ],
)
def test_tracker_errors(text, message):
    with pytest.raises(ValueError, match=message):
        read_tracker(io.StringIO(text))


def test_to_dataframe_has_every_row_agent_by_agent():
    ts = _set()
    table = ts.to_dataframe()
    assert list(table.columns) == [
        "instance",
        "frame",
        "id",
        "role",
        "x",
        "y",
        "fps",
        "units",
        "body_length",
    ]
    assert len(table) == sum(t.n_frames * t.n_agents for t in ts)
    first = table[table["instance"] == "1"]
    assert first["id"].tolist() == ["S"] * 3 + ["m1"] * 3 + ["m2"] * 3
    assert first["role"].tolist()[:4] == ["herder"] * 3 + ["follower"]
    assert TrajectorySet([]).to_dataframe().empty


def test_idtracker_without_a_usable_body_length():
    data = _idtracker_dict()
    data["body_length"] = float("nan")
    assert read_idtracker(data).body_length is None
    del data["body_length"]
    assert read_idtracker(data).body_length is None


def test_trajectories_and_sets_pickle_and_copy():
    import copy
    import pickle

    traj = Trajectories(
        np.arange(24.0).reshape(4, 3, 2), fps=30, ids=["h", "a", "b"], herder="h", instance="i"
    )
    for clone_of in (lambda t: pickle.loads(pickle.dumps(t)), copy.deepcopy):
        back = clone_of(traj)
        assert back.equals(traj) and back.herder == 0
        assert not back.positions.flags.writeable
    tset = TrajectorySet([traj, traj.replace(instance="j")])
    assert pickle.loads(pickle.dumps(tset)).equals(tset)


def test_read_idtracker_rejects_a_file_that_is_not_a_pickled_dict(tmp_path):
    from forcefit.data import read_idtracker

    bad = tmp_path / "notes.npy"
    bad.write_text("these are not trajectories")
    with pytest.raises(ValueError, match="is not an idtracker.ai trajectories file"):
        read_idtracker(bad)


# ------------------------------------------------------------------------------ reading record


def _long_csv_with_a_gap(path, n_frames=500, blank=range(100, 496)):
    """Two agents over ``n_frames`` frames; agent "03" has an empty x cell at ``blank``."""
    rows = ["instance,frame,id,role,x,y"]
    for frame in range(n_frames):
        rows.append(f"1,{frame},S,herder,{frame * 0.01},0")
        x = "" if frame in blank else f"{frame * 0.01 + 3}"
        rows.append(f"1,{frame},03,follower,{x},1")
    path.write_text("\n".join(rows) + "\n")
    return path


def test_a_long_run_of_empty_x_cells_is_reported_and_kept_on_the_data(tmp_path):
    path = _long_csv_with_a_gap(tmp_path / "tracks.csv")
    with pytest.warns(
        MissingDataWarning,
        match=re.escape(
            "tracks.csv: 396 rows have no x or y value (an empty cell or NaN), read as missing "
            "(NaN): instance '1', id '03', 396 rows at frames 100-495 (one run)"
        ),
    ):
        ts = read_csv(path, fps=30)
    table = ts.reading
    assert list(table.columns) == list(READING_COLUMNS)
    assert table.to_dict(orient="records") == [
        {
            "source": str(path),
            "instance": "1",
            "id": "03",
            "issue": "no position",
            "action": "read as missing (NaN)",
            "rows": 396,
            "frames": 396,
            "first_frame": 100,
            "last_frame": 495,
            "longest_run": 396,
        }
    ]
    assert ts["1"].reading.equals(table)
    assert np.isnan(ts["1"].positions[100:496, 1, 0]).all()  # the numbers are as before


def test_frames_without_a_row_are_reported_with_the_file_numbering():
    text = (
        "instance,frame,id,role,x,y\n"
        "h,10,S,herder,0,0\nh,10,m,follower,1,1\n"
        "h,11,S,herder,0,0\n"
        "h,12,S,herder,0,0\n"
        "h,13,S,herder,0,0\nh,13,m,follower,1,1\n"
    )
    with pytest.warns(
        MissingDataWarning,
        match=re.escape(
            "the CSV: 2 frames have no row in the file, filled with NaN: instance 'h', id 'm', "
            "2 frames at frames 11-12 (one run)."
        ),
    ):
        ts = read_csv(io.StringIO(text), fps=30)
    (note,) = ts.reading.itertuples()
    assert (note.issue, note.rows, note.frames, note.first_frame, note.last_frame) == (
        "no row",
        0,
        2,
        11,
        12,
    )


def test_complete_data_carry_an_empty_record_and_do_not_warn():
    text = "instance,frame,id,role,x,y\n1,0,a,follower,0,0\n1,1,a,follower,1,0\n"
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingDataWarning)
        complete = read_csv(io.StringIO(text), fps=30)
    assert complete.reading.empty and list(complete.reading.columns) == list(READING_COLUMNS)
    assert _set().reading.empty and _set()[0].reading.empty  # data not read from a file


def test_the_record_survives_copies_and_is_not_part_of_equality(tmp_path):
    path = _long_csv_with_a_gap(tmp_path / "tracks.csv", n_frames=20, blank=range(5, 8))
    with pytest.warns(MissingDataWarning):
        ts = read_csv(path, fps=30)
    traj = ts["1"]
    copies = [
        traj.replace(instance="2"),
        traj.select(agents=["03"]),
        traj.select(frames=slice(0, 10)),
        pickle.loads(pickle.dumps(traj)),
    ]
    for copy in copies:
        assert copy.reading.equals(traj.reading)
    assert traj == traj.replace(reading=())
    assert traj.replace(reading=()).replace(reading=traj.reading).reading.equals(traj.reading)
    pieces = TrajectorySet([traj, traj.replace(instance="1/1")])
    assert len(pieces.reading) == 1  # one note, though two pieces carry it
    with pytest.raises(TypeError, match="reading must hold ReadNote records"):
        traj.replace(reading=["rows 5-7"])


def test_tracker_rows_off_the_grid_and_empty_cells_are_reported():
    with pytest.warns(
        MissingDataWarning,
        match=re.escape(
            "the Tracker export: 1 row has no x or y value (an empty cell or NaN), read as "
            "missing (NaN): instance '0', id 'mare 1', 1 row at frame 1."
        ),
    ):
        t = read_tracker(io.StringIO(MULTI_EXPORT), herder="stallion")
    assert t.reading[["id", "issue", "rows", "frames"]].values.tolist() == [
        ["mare 1", "no position", 1, 1]
    ]


# ------------------------------------------------------------------------------ files that are not


@pytest.fixture
def png(tmp_path):
    path = tmp_path / "tracks.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x01\x00\x00\x00\x01\x00")
    return path


def test_a_binary_file_given_to_the_csv_reader_is_named(png, tmp_path):
    with pytest.raises(
        ValueError,
        match=re.escape(
            f"{str(png)!r} is not a long CSV (instance,frame,id,role,x,y): it is not UTF-8 text"
        ),
    ):
        read_csv(png, fps=30)
    npy = tmp_path / "positions.npy"
    np.save(npy, np.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match=r"positions.npy' is not a long CSV \(instance,frame"):
        TrajectorySet.from_csv(npy, fps=30)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValueError, match=r"empty.csv' is not a long CSV .*: it is empty"):
        read_csv(empty, fps=30)
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    with pytest.raises(
        ValueError,
        match=re.escape(
            f"{str(other)!r} is not a long CSV (instance,frame,id,role,x,y): missing the columns "
            "['instance', 'frame', 'id', 'role', 'x', 'y']"
        ),
    ):
        read_csv(other, fps=30)


def test_every_error_of_a_reader_names_the_file(png, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("instance,frame,id,role,x,y\n1,0,a,follower,0,abc\n")
    with pytest.raises(ValueError, match=r"bad.csv': column 'y' must be numeric; line 2 has 'abc'"):
        read_csv(bad, fps=30)
    with pytest.raises(
        ValueError,
        match=r"tracks.png' is not a Tracker data export \(a text table with a time column 't'\): "
        r"it is not UTF-8 text",
    ):
        read_tracker(png)
    with pytest.raises(ValueError, match=r"tracks.png' is not an idtracker.ai trajectories file"):
        read_idtracker(png)
    with pytest.raises(ValueError, match=r"bad.csv': found no header row starting with the time"):
        read_tracker(bad)
    with pytest.raises(ValueError, match=r"^the idtracker.ai dictionary: no key \['trajectories'\]"):
        read_idtracker({"frames_per_second": 30})
