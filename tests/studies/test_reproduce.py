"""``python -m studies reproduce``: the registry, the combined report, resuming, and the backends."""

from __future__ import annotations

import inspect
import json
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

import studies.reproduce as entry
from studies._common import read_cell, split_run_facts, write_json_atomically, write_summary
from tests.studies import tiny

ROOT = Path(__file__).resolve().parents[2]


def summaries(out: Path) -> dict[str, str]:
    """Every summary.json under ``out``, by study, as text."""
    return {p.parent.name: p.read_text() for p in sorted(out.glob("*/summary.json"))}


@pytest.fixture
def tiny_registry(monkeypatch):
    monkeypatch.setattr(entry, "STUDIES", dict(tiny.REGISTRY))
    return tiny.REGISTRY


def test_every_registered_study_has_the_entry_signature():
    for name, study in entry.STUDIES.items():
        function = entry._resolve(study.entry)
        parameters = list(inspect.signature(function).parameters)
        assert parameters[:4] == ["out", "quick", "n_jobs", "verbose"], (name, parameters)
        assert study.thesis


def test_every_study_has_its_headline_rows_beside_it_and_no_copy_here():
    import importlib

    for name in entry.STUDIES:
        module = importlib.import_module(f"studies.{name}")
        assert module.STUDY.headline_rows is module.headline_rows and module.STUDY.name == name
        assert entry.STUDIES[name].entry == f"studies.{name}:reproduce"
        assert entry._resolve(entry.STUDIES[name].entry) == module.STUDY.reproduce
    assert not hasattr(entry, "UNCONVERTED_HEADLINES")


def test_the_run_facts_go_to_run_json_and_the_results_stay(tmp_path):
    summary = {
        "config": {"out": "/x", "n_jobs": 2, "seed": 0, "verbose": True},
        "rows": [{"success": 0.9, "seconds": 1.5}, {"success": 0.8, "cached": True}],
        "seconds": 3.0,
        "timings_s": {"fit": 1.0},
        "error_s": 0.1,
    }
    results, run = split_run_facts(summary)
    assert results == {"config": {"seed": 0}, "rows": [{"success": 0.9}, {"success": 0.8}], "error_s": 0.1}
    assert run == {"config": {"out": "/x", "n_jobs": 2, "verbose": True}, "rows": {"0": {"seconds": 1.5}, "1": {"cached": True}},
                   "seconds": 3.0, "timings_s": {"fit": 1.0}}
    write_summary(tmp_path, summary)
    assert json.loads((tmp_path / "summary.json").read_text()) == results
    assert json.loads((tmp_path / "run.json").read_text()) == run
    assert not list(tmp_path.glob("*.part"))


def test_a_cached_cell_is_read_back_only_for_its_own_key(tmp_path):
    path = tmp_path / "cell.json"
    assert read_cell(path, {"seed": 0}) is None  # no file yet
    write_json_atomically(path, {"key": {"seed": 0}, "value": 1.5})
    assert read_cell(path, {"seed": 0}) == {"key": {"seed": 0}, "value": 1.5}
    assert read_cell(path, {"seed": 1}) is None and read_cell(path, {"seed": 0}, field="spec") is None
    path.write_text('{"key": {"seed": 0}, "val')  # a file cut short is computed again, not an error
    assert read_cell(path, {"seed": 0}) is None


def test_a_cached_cell_is_computed_once_with_its_times_and_its_other_files(tmp_path):
    from studies._common.cells import cached_cell

    calls = []
    policy = tmp_path / "cell.joblib"

    def compute():
        calls.append(1)
        policy.write_text("weights")
        return {"value": 1.5}

    first = cached_cell(tmp_path / "cell.json", {"seed": 0}, compute, field="spec", files=(policy,))
    assert first["spec"] == {"seed": 0} and first["value"] == 1.5 and not first["cached"]
    assert first["seconds"] >= 0 and first["cpu_seconds"] >= 0
    again = cached_cell(tmp_path / "cell.json", {"seed": 0}, compute, field="spec", files=(policy,))
    assert again == {**first, "cached": True} and len(calls) == 1
    policy.unlink()  # a cell whose other files are gone is computed again
    assert not cached_cell(tmp_path / "cell.json", {"seed": 0}, compute, field="spec", files=(policy,))["cached"]
    assert len(calls) == 2


def test_a_study_report_becomes_a_section_with_its_paths_moved():
    text = "# Title\n\n![fig](a.png) [csv](b.csv) [web](https://x.org/a.png) [here](#top)\n```\n# not a heading\n```\n"
    moved = entry._relocate(text, "harem")
    assert moved.startswith("## Title")
    assert "![fig](harem/a.png)" in moved and "[csv](harem/b.csv)" in moved
    assert "(https://x.org/a.png)" in moved and "(#top)" in moved
    assert "\n# not a heading\n" in moved


def test_reproduce_writes_one_report_with_every_figure_embedded(tmp_path, tiny_registry):
    reproduction = entry.reproduce(tmp_path, jobs=1, verbose=False)
    assert reproduction.ok and list(reproduction) == ["heuristic", "time_varying"]
    report = (tmp_path / "report.md").read_text()
    assert "| [heuristic](#heuristic) |" in report and "![" in report
    assert "(heuristic/success.png)" in report and "(time_varying/paths.png)" in report
    assert "python -m studies reproduce --only heuristic" in report
    assert "## The thesis's numbers beside ours" in report
    assert "| [heuristic](#heuristic) | heuristic dog, success within 60 steps |" in report
    assert "| [time_varying](#time_varying) | change point recovered" in report
    page = (tmp_path / "report.html").read_text()
    assert page.count('src="data:image/png;base64,') == report.count("![") >= 2
    assert 'src="heuristic/' not in page
    index = json.loads((tmp_path / "studies.json").read_text())
    assert index["studies"]["heuristic"]["ok"] and index["missing_figures"] == []
    assert index["run"]["mode"] == "full" and index["run"]["backend"] == "loky"


def test_a_failing_study_is_reported_and_the_others_still_run(tmp_path, monkeypatch):
    broken = types.ModuleType("broken_study")

    def fails(out, quick, n_jobs, verbose):
        raise RuntimeError("the solver said no")

    broken.reproduce = fails
    monkeypatch.setitem(sys.modules, "broken_study", broken)
    monkeypatch.setattr(entry, "STUDIES", {
        "broken": entry.Study("broken_study:reproduce", "nothing"),
        "heuristic": tiny.REGISTRY["heuristic"],
    })
    reproduction = entry.reproduce(tmp_path, jobs=1, verbose=False)
    assert not reproduction.ok and reproduction.outcomes["heuristic"].ok
    assert "RuntimeError: the solver said no" in reproduction.outcomes["broken"].error
    report = (tmp_path / "report.md").read_text()
    assert "## broken: failed" in report and "the solver said no" in report
    assert entry.main(["reproduce", "--out", str(tmp_path), "--quiet", "--jobs", "1"]) == 1


def test_missing_figures_are_found(tmp_path):
    (tmp_path / "a.png").write_bytes(b"png")
    assert entry.missing_figures("![a](a.png) ![b](b.png) [c](c.png)", tmp_path) == ["b.png"]


def test_bad_settings_are_refused(tmp_path, tiny_registry):
    with pytest.raises(ValueError, match=r"unknown studies \['nope'\]"):
        entry.reproduce(tmp_path, only=["nope"])
    with pytest.raises(ValueError, match="backend must be one of"):
        entry.reproduce(tmp_path, backend_name="ray")
    with pytest.raises(ValueError, match="jobs must be a positive integer, got 0"):
        entry.reproduce(tmp_path, jobs=0)
    with pytest.raises(ValueError, match="scheduler is only used with backend 'dask'"):
        entry.reproduce(tmp_path, scheduler="tcp://localhost:8786")
    assert entry.main(["reproduce", "--out", str(tmp_path), "--only", "nope"]) == 2
    with pytest.raises(SystemExit):
        entry.main(["reproduce", "--quick", "--full"])


def test_progress_bars_and_messages_go_to_stderr(tmp_path, tiny_registry, capsys):
    entry.reproduce(tmp_path, jobs=1, only=["heuristic"], verbose=True)
    err = capsys.readouterr().err
    assert "== study 1/1: heuristic ==" in err and "episodes per flock size" in err
    assert "all studies done" in err


def _run_tiny(out: Path, kill_after: int = 0, jobs: int = 1, quiet: bool = True) -> subprocess.CompletedProcess:
    code = (
        "import sys; import studies.reproduce as r; from tests.studies import tiny; "
        "r.STUDIES = tiny.REGISTRY; sys.exit(r.main(sys.argv[1:]))"
    )
    env = {**os.environ, "TINY_KILL_AFTER": str(kill_after), "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-c", code, "reproduce", "--out", str(out), "--jobs", str(jobs),
         *(["--quiet"] if quiet else [])],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )


def test_studies_side_by_side_give_the_same_numbers_and_a_log_study_by_study(tmp_path, tiny_registry):
    entry.reproduce(tmp_path / "one", jobs=1, verbose=False)
    side = _run_tiny(tmp_path / "side", jobs=2, quiet=False)  # two at a time, each in its own process
    assert side.returncode == 0, side.stderr
    assert summaries(tmp_path / "side") == summaries(tmp_path / "one")
    index = json.loads((tmp_path / "side" / "studies.json").read_text())
    assert index["run"]["at_once"] == 2 and list(index["studies"]) == ["heuristic", "time_varying"]
    assert all(s["cpu_seconds"] > 0 for s in index["studies"].values())
    # each study's lines in one block, in the order they started (:func:`run_order`)
    assert entry.run_order(list(tiny_registry)) == ["heuristic", "time_varying"]
    lines = [line for line in side.stderr.splitlines() if line.startswith(("[", "=="))]
    studies = [line.partition("]")[0].strip("[") for line in lines if line.startswith("[")]
    assert studies == sorted(studies, key=["heuristic", "time_varying"].index) and len(set(studies)) == 2
    assert lines[0] == "== study 1/2: heuristic ==" and "== time_varying: done" in lines[-1]
    report = (tmp_path / "side" / "report.md").read_text()
    assert report.index("| [heuristic](#heuristic)") < report.index("| [time_varying](#time_varying)")
    with pytest.raises(ValueError, match="at_once must be 1 with backend 'dask'"):
        entry.reproduce(tmp_path, backend_name="dask", at_once=2)


def test_a_killed_run_resumes_and_writes_the_same_summaries(tmp_path):
    whole = _run_tiny(tmp_path / "whole")
    assert whole.returncode == 0, whole.stderr
    # killed (SIGKILL) after the 5th cell: the four heuristic cells and the first of time_varying
    killed = _run_tiny(tmp_path / "resumed", kill_after=5)
    assert killed.returncode == -9, killed.stderr
    assert (tmp_path / "resumed" / "heuristic" / "summary.json").is_file()
    assert not (tmp_path / "resumed" / "time_varying" / "summary.json").exists()
    assert not (tmp_path / "resumed" / "report.md").exists()
    cells = sorted((tmp_path / "resumed" / "time_varying" / "cells").glob("*.json"))
    assert len(cells) == 1
    stamp = cells[0].stat().st_mtime_ns
    resumed = _run_tiny(tmp_path / "resumed")
    assert resumed.returncode == 0, resumed.stderr
    assert cells[0].stat().st_mtime_ns == stamp  # the finished cell was reused, not recomputed
    assert summaries(tmp_path / "resumed") == summaries(tmp_path / "whole")
    assert set(summaries(tmp_path / "whole")) == {"heuristic", "time_varying"}


def test_a_changed_setting_recomputes_only_its_cells(tmp_path, tiny_registry, monkeypatch):
    entry.reproduce(tmp_path, jobs=1, only=["heuristic"], verbose=False)
    cells = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "heuristic" / "cells").glob("*.json")}
    bigger = types.ModuleType("bigger_study")

    def reproduce_more(out, quick, n_jobs, verbose):
        from studies.heuristic import HeuristicConfig, run

        return run(HeuristicConfig(out=Path(out) / "heuristic", flock_sizes=(3, 4, 5, 6, 7), n_episodes=4,
                                   time_limits=(60, 120), n_jobs=n_jobs, verbose=verbose))

    bigger.reproduce = reproduce_more
    monkeypatch.setitem(sys.modules, "bigger_study", bigger)
    monkeypatch.setattr(entry, "STUDIES", {"heuristic": entry.Study("bigger_study:reproduce", "more sizes")})
    entry.reproduce(tmp_path, jobs=1, verbose=False)
    after = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "heuristic" / "cells").glob("*.json")}
    assert set(after) - set(cells) == {"n7_e4_s0_t120.json"}
    assert all(after[name] == stamp for name, stamp in cells.items())


def test_the_same_numbers_on_a_dask_cluster_of_two_workers(tmp_path, tiny_registry):
    pytest.importorskip("dask.distributed")
    entry.reproduce(tmp_path / "one", jobs=1, verbose=False)
    on_dask = entry.reproduce(tmp_path / "dask", jobs=2, backend_name="dask", verbose=False)
    assert on_dask.ok
    run = json.loads((tmp_path / "dask" / "studies.json").read_text())["run"]
    assert run["backend"] == "dask" and run["workers"] == 2 and run["scheduler"].startswith("tcp://")
    assert summaries(tmp_path / "dask") == summaries(tmp_path / "one")
    assert set(summaries(tmp_path / "one")) == {"heuristic", "time_varying"}


def test_compare_finds_every_changed_number_and_nothing_else(tmp_path, capsys):
    from studies._common import write_json_atomically

    for run, value in (("old", 0.1 + 0.2), ("new", 0.3)):  # differ in the last bit
        write_json_atomically(tmp_path / run / "a" / "summary.json", {"x": [1, value], "n": 3})
        write_json_atomically(tmp_path / run / "b" / "summary.json", {"n": 3})
    assert entry.main(["compare", str(tmp_path / "old"), str(tmp_path / "new")]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out == ["a/x[1]: 0.30000000000000004 -> 0.3", "1 difference(s) in 2 summaries"]
    assert entry.main(["compare", str(tmp_path / "old"), str(tmp_path / "new"), "--skip", "a"]) == 0
    assert capsys.readouterr().out.strip() == "0 difference(s) in 1 summaries"
