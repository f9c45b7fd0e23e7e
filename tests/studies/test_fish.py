"""Tests of the fish study: its radius search on the study's library, and the study end to end
on the trajectorytools zebrafish and on any idtracker.ai file (the machinery it uses is tested in
tests/forcefit: test_arena, test_preprocess, test_splitters, test_search)."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest

from forcefit.arena import Arena, estimate_arena
from forcefit.datasets import zebrafish_path
from forcefit.library import ForceLibrary
from forcefit.model import ForceModel
from forcefit.search import BlockDesigns, held_out_errors
from forcefit.terms import Inertia
from studies import fish
from studies.fish import FishConfig, Variant, prepare_blocks

ROOT = Path(__file__).resolve().parents[2]


def _ring(n_frames=300, fps=25.0, n_fish=4, seed=0, body_length=20.0):
    """idtracker.ai's dictionary for fish circling in a ring of radius 10 BL around (20, 15) BL."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames)[:, None] / fps
    k = np.arange(n_fish)[None, :]
    angle = 0.3 * t + 0.35 * k + 0.15 * np.sin(0.7 * t + k)
    radius = 10.0 + 0.8 * np.sin(0.5 * t + 2 * k)
    positions = np.stack(
        [400 + body_length * radius * np.cos(angle), 300 + body_length * radius * np.sin(angle)],
        axis=-1,
    )
    positions += rng.normal(scale=0.5, size=positions.shape)
    positions[100:104, -1] = np.nan  # a short tracking gap, filled
    return {"trajectories": positions, "frames_per_second": fps, "body_length": body_length}


SMALL_GRID = ["--repulsion", "1,3", "--attraction", "5", "--synchronisation", "4",
              "--wall", "0.5,1", "--blocks", "3"]


# -- the study's radius search ----------------------------------------------------------------
@pytest.fixture(scope="module")
def ring_blocks(tmp_path_factory):
    path = tmp_path_factory.mktemp("ring") / "ring.npy"
    np.save(path, _ring(), allow_pickle=True)
    raw = fish.load_recording(path)
    return prepare_blocks(raw, n_blocks=3, cutoff=3.0, max_gap=8)


def test_blocks_are_contiguous_preprocessed_pieces(ring_blocks):
    assert [b.instances for b in ring_blocks] == [("block0",), ("block1",), ("block2",)]
    assert all(t.units == "BL" and np.isfinite(t.positions).all() for b in ring_blocks for t in b)


@pytest.mark.parametrize("target", ["heading", "velocity"])
@pytest.mark.parametrize("arena_from", ["training", "recording"])
def test_the_study_s_search_fits_what_forcemodel_fits(ring_blocks, target, arena_from):
    config = FishConfig(
        repulsion=(1.0, 3.0), attraction=(5.0,), synchronisation=(4.0,), wall=(0.5, 1.0)
    )
    designs = BlockDesigns(ring_blocks, min_speed=config.min_speed)
    variant = Variant(target, True, arena_from)
    search = fish.make_search(config, designs, variant, estimate_arena(ring_blocks))
    train, held = [1, 2], 0
    fit = search.fit(train, "pooled")
    errors = search.errors(fit, held)
    for c, params in enumerate(search.params):
        if np.isnan(fit.coef[c]).all():
            continue  # a zone that is never occupied: ForceModel refuses it too
        model = search.model(params, "pooled", train, heading_loss="perpendicular")
        wall = model.library_["wall"]  # the wall of the training blocks' arena, or the recording's
        expected = estimate_arena(designs.data(train) if arena_from == "training" else ring_blocks)
        assert {k: getattr(wall, k) for k in expected.params} == expected.params
        np.testing.assert_allclose(model.coef_, fit.coef[c], atol=1e-9)
        baseline = ForceModel(ForceLibrary([Inertia()]), grouping="pooled")
        scored = held_out_errors(model, baseline.fit(designs.data(train)), ring_blocks[held])
        assert len(scored) == np.isfinite(errors[c]).sum()


# -- configuration and bad input ----------------------------------------------------------------
def test_config_names_the_bad_setting():
    with pytest.raises(ValueError, match="n_blocks must be an integer >= 3, got 2"):
        FishConfig(n_blocks=2).validate()
    with pytest.raises(ValueError, match=r"turn_horizon must be one of the horizons \[0.1, 0.5\], got 1"):
        FishConfig(horizons=(0.1, 0.5)).validate()
    with pytest.raises(ValueError, match=r"horizons must be a non-empty sequence of positive"):
        FishConfig(horizons=(0.0, 1.0)).validate()
    with pytest.raises(ValueError, match=r"groupings must be a non-empty sequence of values among \['shared', 'pooled'\]"):
        FishConfig(groupings=("per-fish",)).validate()
    with pytest.raises(ValueError, match=r"wall must be a non-empty sequence of positive .*numbers, got \(0.5, -1.0\)"):
        FishConfig(wall=(0.5, -1.0)).validate()
    with pytest.raises(ValueError, match=r"arena_from must be one of \['recording', 'training'\], got 'video'"):
        FishConfig(arena_from="video").validate()
    with pytest.raises(ValueError, match="cutoff must be None or a positive .*number, got 0"):
        FishConfig(cutoff=0).validate()


def test_the_command_line_refuses_what_it_cannot_parse(capsys):
    with pytest.raises(SystemExit):
        fish.STUDY.parser().parse_args(["--wall", "0.5,x"])
    assert "argument --wall: expected a non-empty sequence of finite numbers, got '0.5,x'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        fish.STUDY.parser().parse_args(["--groupings", "shared,per-fish"])
    assert "argument --groupings: expected a non-empty sequence of values among ['shared', 'pooled'], got " \
        "('shared', 'per-fish')" in capsys.readouterr().err
    arguments = fish.STUDY.parser().parse_args(["--wall", "0.5, 1", "--groupings", "pooled"])
    assert (arguments.wall, arguments.groupings) == ((0.5, 1.0), ("pooled",))


def test_quick_mode_drops_the_comparison_variants_and_the_headline_reads_the_summary():
    assert FishConfig(quick=True).effective() == FishConfig(compare=False, second=False, kernel_bootstrap=5)
    assert fish.headline_rows({"directional_error_model": 0.0114, "directional_error_baseline": 0.0119,
                               "blocks_model_better": 4, "n_blocks": 5}) == [
        ("zebrafish held-out directional error, model vs inertia only", "not in the thesis",
         "0.0114 vs 0.0119 (better in 4 of 5 blocks)")]


def test_a_bad_file_gives_a_clear_error(tmp_path, capsys):
    text = tmp_path / "positions.csv"
    text.write_text("frame,x,y\n0,1,2\n")
    with pytest.raises(ValueError, match="positions.csv.* is not an idtracker.ai trajectories file"):
        fish.run(FishConfig(data=text, out=tmp_path / "out", verbose=False))
    assert fish.main(["--data", str(text), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "positions.csv' is not an idtracker.ai" in capsys.readouterr().err
    array = tmp_path / "array.npy"
    np.save(array, np.zeros((50, 3, 2)))
    with pytest.raises(ValueError, match=r"array.npy is a bare positions array \(50, 3, 2\), without a frame rate "
                                         r"or a body length: give --fps and --body-length PX"):
        fish.load_recording(array, fps=25.0)
    np.save(array, np.zeros((50, 3)))
    with pytest.raises(ValueError, match=r"array of shape \(50, 3\); a positions array must have shape"):
        fish.load_recording(array)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        fish.load_recording(tmp_path / "missing.npy")
    lonely = _ring(n_fish=1)
    np.save(tmp_path / "lonely.npy", lonely, allow_pickle=True)
    with pytest.raises(ValueError, match="has 1 animal; the neighbour terms need at least 2"):
        fish.load_recording(tmp_path / "lonely.npy")
    blind = {k: v for k, v in _ring().items() if k != "body_length"}
    np.save(tmp_path / "blind.npy", blind, allow_pickle=True)
    with pytest.raises(ValueError, match=r"no usable body_length .*\(--body-length PX\)"):
        fish.load_recording(tmp_path / "blind.npy")
    assert fish.load_recording(tmp_path / "blind.npy", body_length=20.0).body_length == 20.0
    short = _ring(n_frames=60)
    np.save(tmp_path / "short.npy", short, allow_pickle=True)
    with pytest.raises(ValueError, match="too few for 5 blocks"):
        fish.run(FishConfig(data=tmp_path / "short.npy", out=tmp_path / "o", verbose=False))


def test_missing_trajectorytools_says_what_to_install(monkeypatch):
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ModuleNotFoundError, match=r"pip install 'herding\[fish\]'"):
        zebrafish_path()
    with pytest.raises(ModuleNotFoundError, match=r"herding\[fish\]'.*\(or pass --data FILE.npy\)"):
        fish.run(FishConfig(verbose=False))


# -- end to end -----------------------------------------------------------------------------------
def test_a_bare_positions_array_reads_as_its_idtracker_file(tmp_path):
    ring = _ring()
    np.save(tmp_path / "ring.npy", ring, allow_pickle=True)
    np.save(tmp_path / "bare.npy", ring["trajectories"])
    from_file = fish.load_recording(tmp_path / "ring.npy")
    bare = fish.load_recording(tmp_path / "bare.npy", fps=ring["frames_per_second"],
                               body_length=ring["body_length"])
    np.testing.assert_array_equal(bare.positions, from_file.positions)
    assert (bare.fps, bare.body_length, bare.units, bare.n_agents) == (25.0, 20.0, "px", 4)


def test_any_idtracker_file_runs_from_the_command_line(tmp_path):
    path = tmp_path / "ring.npy"
    np.save(path, _ring(), allow_pickle=True)
    out = tmp_path / "out"
    status = fish.main(["--data", str(path), "--out", str(out), "--quiet", "--no-compare",
                        *SMALL_GRID, "--horizons", "0.2,1", "--kernel-bootstrap", "0",
                        "--kernel-smoothness", "0.1"])
    assert status == 0
    summary = json.loads((out / "summary.json").read_text())
    # the horizon forecasts of every model, and the turn over 1 s
    assert set(summary["heading_error_at"]) == set(summary["turn_accuracy"]) == {"inertia", "typed", "kernel"}
    assert set(summary["heading_error_at"]["typed"]) == {"0.2", "1"}
    assert summary["turn_accuracy"]["inertia"]["accuracy"] == 0.5  # inertia never turns
    assert summary["heading_error_at"]["inertia"]["1"]["improvement"] == 0.0
    # each horizon in whole frames, kept in summary.json (not taken for a run's timing)
    assert 0.9 <= summary["heading_error_at"]["typed"]["1"]["horizon_s"] <= 1.1
    assert set(summary["kernels"]["zones"]) == {"neighbours", "alignment"}
    for name in ("horizon", "turns", "kernels"):
        assert (out / f"{name}.png").stat().st_size > 0
    assert summary["arena"]["shape"] == "circle"  # a ring: the circle is the smaller enclosure
    np.testing.assert_allclose(
        [summary["arena"][k] for k in ("centre_x", "centre_y")], [20.0, 15.0], atol=0.3
    )
    assert 10.0 < summary["arena"]["arena_radius"] < 11.2  # the outermost fish at 10.8 BL
    assert summary["n_fish"] == 4 and summary["n_blocks"] == 3
    for name in ("arena", "coefficients", "errors", "cutoff"):
        assert (out / f"{name}.png").stat().st_size > 0


def test_zebrafish_study_beats_inertia_on_held_out_blocks(tmp_path):
    pytest.importorskip("trajectorytools")
    result = fish.run(FishConfig(out=tmp_path, compare=False, second=False, verbose=False))
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("directional_error_model", "directional_error_baseline", "radii", "arena",
                "body_length_px", "cutoff_hz", "folds"):
        assert key in summary
    assert summary["n_fish"] == 8 and summary["n_frames"] == 508 and summary["fps"] == 28
    assert summary["body_length_px"] == 58.0
    assert summary["directional_error_model"] < summary["directional_error_baseline"]
    assert set(summary["radii"]) == {
        "repulsion", "attraction_inner", "attraction_outer", "synchronisation", "wall_distance"
    }
    assert len(summary["folds"]) == 5
    assert result.model is not None and result.model.library_.names[-1] == "wall"
    assert isinstance(result.arena, Arena) and result.arena.shape == "rectangle"


def test_the_tutorial_runs_and_its_model_beats_inertia():
    pytest.importorskip("trajectorytools")
    text = (ROOT / "docs" / "tutorials" / "new_species.md").read_text()
    code = "\n".join(re.findall(r"```python\n(.*?)```", text, re.S))
    namespace: dict = {}
    exec(compile(code, "new_species.md", "exec"), namespace)  # noqa: S102 - our own tutorial
    assert namespace["arena"].shape == "rectangle"
    error = namespace["held_out_error"]
    assert error(namespace["model"]) < error(namespace["baseline"])
    np.testing.assert_allclose(namespace["wall"](namespace["scene"])[0, :, 0], [-1.0, 0.0, 0.0])
    assert "studies" not in code  # the tutorial uses forcefit only
