"""The performance study at a tiny size: its files, its cache of measurements, its settings.

No test asserts a wall-clock time: only what was measured, where it went and what was reused.
"""

import copy
import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import pytest

from studies import performance
from studies.performance import STUDY_BENCHMARKS, PerformanceConfig

#: every benchmark, each at a size that takes a fraction of a second once compiled
TINY = dict(
    benchmarks=STUDY_BENCHMARKS,
    sim_sizes=(4, 8),
    sim_episodes=2,
    sim_steps=5,
    sim_runs=1,
    fit_runs=1,
    tv_frames=40,
    tv_runs=1,
    bc_encodings=("relative",),
    bc_sheep=4,
    bc_demos=1,
    bc_eval_episodes=2,
    bc_epochs=1,
    bc_max_steps=20,
    verbose=False,
)
BENCH_FUNCTIONS = ("bench_sim", "bench_fit", "bench_time_varying", "bench_bc")


def tiny(out, **changes):
    return PerformanceConfig(out=out, **{**TINY, **changes})


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    """One real run of every benchmark at the tiny size."""
    return performance.run(tiny(tmp_path_factory.mktemp("performance")))


@pytest.fixture
def copy_of(measured, tmp_path):
    """A copy of the measured directory (cache included), so each test may change it."""
    out = tmp_path / "performance"
    shutil.copytree(measured.out, out)
    return out


@pytest.fixture
def counted(measured, monkeypatch):
    """Stand-ins for the benchmarks: they count their calls and return the fixture's real numbers."""
    calls = dict.fromkeys(BENCH_FUNCTIONS, 0)
    real = {name: cell["measurement"] for name, cell in measured.cells.items()}

    def bench_sim(sizes, episodes, steps, runs, progress=True):
        calls["bench_sim"] += 1  # every dict of a sim result is keyed by the flock size
        return {k: {str(sizes[0]): v["4"]} if isinstance(v, dict) else v for k, v in copy.deepcopy(real["sim-n4"]).items()}

    def bench_fit(runs=7, tv_frames=10_000, time_varying=True, progress=False):
        calls["bench_fit"] += 1
        return copy.deepcopy(real["fit"])

    def bench_time_varying(frames=10_000, runs=3, progress=False):
        calls["bench_time_varying"] += 1
        return {**copy.deepcopy(real["tv"]), "T": frames}

    def bench_bc(n_sheep, n_demos, eval_episodes, epochs, encoding, **kwargs):
        calls["bench_bc"] += 1
        return {**copy.deepcopy(real["bc-relative"]), "encoding": encoding}

    for function in (bench_sim, bench_fit, bench_time_varying, bench_bc):
        monkeypatch.setattr(performance, function.__name__, function)
    return calls


def read(out, name):
    return json.loads((Path(out) / name).read_text())


def keys(value):
    """Every key of nested dicts and lists."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield key
            yield from keys(item)
    elif isinstance(value, list):
        for item in value:
            yield from keys(item)


def test_the_study_writes_its_summary_report_and_figures(measured):
    out = measured.out
    for name in ("summary.json", "run.json", "report.md"):
        assert (out / name).is_file()
    for name in ("targets.png", "sim_throughput.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    assert set(measured.figures) == {"targets", "sim"}
    summary = read(out, "summary.json")
    assert summary["config"]["sim_sizes"] == [4, 8] and summary["config"]["quick"] is False
    assert summary["threads"]["blas_threads_limit"] == 1
    assert all(pool["threads"] == 1 for pool in summary["threads"]["threadpools"])
    assert summary["machine"]["cpus"] >= 1 and summary["machine"]["platform"]
    assert set(summary["sim"]["sheep_steps_per_s"]) == {"4", "8"}
    assert summary["sim"]["sheep_steps_per_s"]["8"] > 0
    assert summary["fit"]["n_fits"] == {"specific": 72, "shared": 6} and summary["fit"]["max_coef_diff"] < 1e-6
    assert summary["time_varying"]["T"] == 40 and summary["time_varying"]["K"] == 6
    assert set(summary["bc"]) == {"relative"} and summary["bc"]["relative"]["n_demos"] == 1
    # the run's facts are in run.json, not in summary.json
    assert not [key for key in keys(summary) if "seconds" in key]
    assert "out" not in summary and "cached" not in summary and "timings" not in summary
    run = read(out, "run.json")
    assert run["out"] == str(out) and run["seconds"] > 0
    assert run["cached"] == {name: False for name in ("sim-n4", "sim-n8", "fit", "tv", "bc-relative")}
    # every target is there, none at its own size, so each says so
    targets = {row["name"]: row for row in summary["targets"]}
    assert len(targets) == 3
    sim = targets["simulator throughput at N = 100"]
    assert sim["measured"] is None and sim["verdict"] == "not run"  # N = 100 is not among the sizes
    for row in targets.values():
        assert row["at_target_size"] is False
        assert row["verdict"] in ("MET", "MISSED", "not run")
    tv = targets["time-varying TV fit, T = 10,000, K = 6"]
    assert tv["target"] == 1.5 and tv["measured"] == summary["time_varying"]["wall_s"]
    assert tv["verdict"] == ("MET" if tv["measured"] <= 1.5 else "MISSED")
    report = (out / "report.md").read_text()
    for text in ("| target | measured | target | verdict |", "1,000,000 sheep-steps/s", "1.50 s", "60.00 s",
                 "threadpool_limits(1)", "vary with the machine's load", "CPUs",
                 "python -m studies reproduce --only performance --full", "python -m studies.performance report",
                 "(targets.png)", "(sim_throughput.png)", "smaller size"):
        assert text in report, text


def test_the_headline_rows_of_the_combined_report(measured):
    from studies.reproduce import headline_rows

    rows = headline_rows("performance", measured.summary)
    assert [row[0] for row in rows] == [row["name"] for row in measured.summary["targets"]]
    assert all(len(row) == 3 and "not in the thesis" in row[1] for row in rows)
    assert rows[0][2] == "n/a: no verdict (smaller size)"


def test_a_cell_holds_the_benchmarks_full_result_and_its_key(measured):
    cells = sorted((measured.out / "cache").glob("*.json"))
    assert [p.name.split("-")[0] for p in cells].count("sim") == 2 and len(cells) == 5
    record = json.loads(next(p for p in cells if p.name.startswith("tv-")).read_text())
    assert record["key"]["frames"] == 40 and record["key"]["blas_threads"] == 1
    assert record["measurement"]["seconds"] == measured.summary["time_varying"]["wall_s"]
    assert record["threads"]["blas_threads_limit"] == 1


def test_a_second_run_reuses_every_cell_and_writes_the_same_summary(measured, copy_of, counted):
    before = (copy_of / "summary.json").read_bytes()
    again = performance.run(tiny(copy_of))
    assert counted == {name: 0 for name in BENCH_FUNCTIONS}
    assert (copy_of / "summary.json").read_bytes() == before
    assert all(read(copy_of, "run.json")["cached"].values())
    assert (copy_of / "report.md").read_text() == (measured.out / "report.md").read_text()
    assert again.summary["targets"] == measured.summary["targets"]


def test_a_changed_setting_measures_only_its_cell(measured, copy_of, counted):
    performance.run(tiny(copy_of, tv_frames=50))
    assert counted == {"bench_sim": 0, "bench_fit": 0, "bench_time_varying": 1, "bench_bc": 0}
    cached = read(copy_of, "run.json")["cached"]
    assert cached == {"sim-n4": True, "sim-n8": True, "fit": True, "tv": False, "bc-relative": True}
    summary = read(copy_of, "summary.json")
    assert summary["time_varying"]["T"] == 50 and summary["sim"] == measured.summary["sim"]
    assert summary["config"]["tv_frames"] == 50
    assert len(list((copy_of / "cache").glob("tv-*.json"))) == 2  # the old cell stays for a later rerun


def test_a_killed_run_resumes_from_the_finished_cells(copy_of, counted):
    cache = copy_of / "cache"
    # killed while measuring the behavioural cloning: its cell is missing, a partial file is left
    [bc] = cache.glob("bc-relative-*.json")
    bc.rename(bc.with_name(bc.name + ".part"))
    # a cell whose file is broken, and one whose key is not the run's (measured on another machine)
    [sim] = cache.glob("sim-n4-*.json")
    sim.write_text("{ not json")
    [fit] = cache.glob("fit-*.json")
    record = json.loads(fit.read_text())
    record["key"]["machine"]["cpus"] = -1
    fit.write_text(json.dumps(record))
    performance.run(tiny(copy_of))
    assert counted == {"bench_sim": 1, "bench_fit": 1, "bench_time_varying": 0, "bench_bc": 1}
    cached = read(copy_of, "run.json")["cached"]
    assert cached == {"sim-n4": False, "sim-n8": True, "fit": False, "tv": True, "bc-relative": False}
    assert bc.is_file() and json.loads(sim.read_text())["key"]["n_sheep"] == 4


def command_line(changes):
    """The options of ``report`` that give the settings ``changes`` (TINY's, say)."""
    argv = []
    for name, value in changes.items():
        if name == "verbose":
            argv += [] if value else ["--quiet"]
        else:
            argv += [f"--{name.replace('_', '-')}", *map(str, value if isinstance(value, tuple) else (value,))]
    return argv


def test_the_report_command_runs_the_selected_benchmarks(copy_of, counted, capsys):
    argv = ["report", "--out", str(copy_of), *command_line({**TINY, "benchmarks": ("sim",)})]
    assert performance.main(argv) == 0
    assert sum(counted.values()) == 0  # the cells of the first run
    assert "simulator throughput at N = 100" in capsys.readouterr().out
    summary = read(copy_of, "summary.json")
    assert "fit" not in summary and "bc" not in summary and "time_varying" not in summary
    assert [row["name"] for row in summary["targets"]] == ["simulator throughput at N = 100"]
    assert list(read(copy_of, "run.json")["cached"]) == ["sim-n4", "sim-n8"]


def test_reproduce_runs_into_its_subdirectory(tmp_path):
    seen = []
    replace(performance.STUDY, run=seen.append).reproduce(tmp_path, quick=True, n_jobs=2, verbose=False)
    [config] = seen
    assert Path(config.out) == tmp_path / "performance" and config.quick and not config.verbose
    assert performance.reproduce == performance.STUDY.reproduce
    with pytest.raises(ValueError, match="n_jobs must be a non-zero integer, got 0"):
        performance.reproduce(tmp_path, n_jobs=0)
    assert not (tmp_path / "performance").exists()


def test_quick_mode_keeps_the_target_sizes_that_are_cheap():
    quick = PerformanceConfig(quick=True).effective()
    assert quick.sim_sizes == (25, 100) and quick.sim_episodes == 125 and quick.sim_steps == 100
    assert quick.tv_frames == 10_000 and quick.tv_runs == 1 and quick.fit_runs == 1
    assert quick.bc_encodings == ("thesis",) and (quick.bc_demos, quick.bc_eval_episodes, quick.bc_epochs) == (5, 10, 5)
    assert quick.effective() == quick and quick.quick
    assert PerformanceConfig(quick=True, sim_sizes=(400, 1000)).effective().sim_sizes == (400,)
    assert PerformanceConfig(quick=True, bc_epochs=3).effective().bc_epochs == 3


def test_full_mode_uses_the_benchmarks_defaults():
    full = PerformanceConfig().effective()
    parser = performance.STUDY.parser()
    sim = parser.parse_args(["sim"])
    assert full.sim_sizes == tuple(sim.sizes) and full.sim_episodes == sim.episodes
    assert (full.sim_steps, full.sim_runs) == (sim.steps, sim.runs)
    fit = parser.parse_args(["fit"])
    assert (full.fit_runs, full.tv_frames, full.tv_runs) == (fit.runs, fit.tv_frames, 3)
    bc = parser.parse_args(["bc"])
    assert full.bc_encodings == tuple(bc.encodings) and full.bc_epochs == bc.epochs
    assert (full.bc_sheep, full.bc_demos, full.bc_eval_episodes) == (bc.sheep, bc.demos, bc.episodes)


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"benchmarks": ()}, "benchmarks"),
        ({"benchmarks": ("sim", "gpu")}, "benchmarks"),
        ({"benchmarks": "sim"}, "benchmarks"),
        ({"sim_sizes": ()}, "sim_sizes"),
        ({"sim_sizes": (25, 0)}, "sim_sizes"),
        ({"sim_sizes": (25, 25)}, "sim_sizes"),
        ({"sim_episodes": 0}, "sim_episodes"),
        ({"sim_steps": 2.5}, "sim_steps"),
        ({"sim_runs": True}, "sim_runs"),
        ({"fit_runs": 0}, "fit_runs"),
        ({"tv_frames": 10}, "tv_frames"),
        ({"tv_runs": -1}, "tv_runs"),
        ({"bc_encodings": ()}, "bc_encodings"),
        ({"bc_encodings": ("braille",)}, "bc_encodings"),
        ({"bc_sheep": 0}, "bc_sheep"),
        ({"bc_demos": 0}, "bc_demos"),
        ({"bc_eval_episodes": 0}, "bc_eval_episodes"),
        ({"bc_epochs": 0}, "bc_epochs"),
    ],
)
def test_bad_settings_are_refused_by_name(changes, name, tmp_path):
    with pytest.raises(ValueError, match=name):
        performance.run(PerformanceConfig(out=tmp_path, **changes))
    assert not (tmp_path / "summary.json").exists()


def test_the_report_subcommand_refuses_bad_input_with_status_2(tmp_path, capsys):
    assert performance.main(["report", "--out", str(tmp_path), "--quiet", "--sim-runs", "0"]) == 2
    assert "studies.performance: error: sim_runs must be a positive integer, got 0" in capsys.readouterr().err
    assert not tmp_path.joinpath("summary.json").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        ("sim --episodes 0", "episodes must be a positive integer, got 0"),
        ("sim --sizes 4 0", "sizes must be a non-empty sequence of positive integers, got (4, 0)"),
        ("fit --tv-frames 10", "tv_frames must be an integer >= 20, got 10"),
        ("bc --encodings braille", "encodings must be a sequence of encoding names, got ('braille',)"),
        ("all --blas-threads -1", "blas_threads must be a non-negative integer, got -1"),
    ],
)
def test_the_benchmark_commands_refuse_bad_settings_before_they_run(argv, message, capsys):
    assert performance.main(argv.split()) == 2
    assert f"studies.performance: error: {message}" in capsys.readouterr().err


def test_the_benchmark_commands_still_print_their_json(capsys):
    argv = ["sim", "--sizes", "4", "8", "--episodes", "2", "--steps", "3", "--runs", "1", "--json"]
    assert performance.main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["sheep_steps_per_s"]) == {"4", "8"} and math.isfinite(result["exponent"])
    assert result["threads"]["blas_threads_limit"] == 1


def test_the_benchmark_commands_print_their_tables_and_all_runs_every_one(capsys, monkeypatch):
    from studies.performance import benchmarks

    argv = ["sim", "--sizes", "4", "--episodes", "2", "--steps", "3", "--runs", "1"]
    assert performance.main(argv) == 0
    out = capsys.readouterr().out
    assert "sheep-steps/s" in out and "cost per step grows as N^" in out and "threads: BLAS limit 1" in out
    seen = {}
    fakes = {name: benchmarks.Benchmark(b.settings, lambda s, name=name: seen.setdefault(name, s) and {"ran": name},
                                        lambda result: f"table of {result['ran']}")
             for name, b in benchmarks.BENCHMARKS.items()}
    monkeypatch.setattr(benchmarks, "BENCHMARKS", fakes)
    assert performance.main(["all", "--json", "--blas-threads", "0"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert set(printed) == {"sim", "fit", "bc"} and printed["fit"]["threads"]["blas_threads_limit"] is None
    assert seen == {name: b.settings(as_json=True, blas_threads=1) for name, b in fakes.items()}


def test_the_slopes_and_verdicts():
    assert performance.loglog_slope([10, 100], [1.0, 10.0]) == pytest.approx(1.0)
    assert math.isnan(performance.loglog_slope([10], [1.0]))
    assert math.isnan(performance.n_log_n_exponent([1, 10]))
    assert performance.n_log_n_exponent([25, 1000]) > 1
    assert performance._verdict(None, 1.5, "<=") == "not run"
    assert performance._verdict(1.5, 1.5, "<=") == "MET" and performance._verdict(1.6, 1.5, "<=") == "MISSED"
    assert performance._verdict(1e6, 1e6, ">=") == "MET" and performance._verdict(9e5, 1e6, ">=") == "MISSED"


def test_the_bc_benchmark_trains_the_previous_defaults_in_the_same_run_and_reports_the_ratio():
    from studies.performance.benchmarks import PREVIOUS_TRAINING, bench_bc

    r = bench_bc(4, 1, 2, 1, "relative", max_steps=20, previous=True, success_sizes=(4, 6))
    assert r["previous"]["epochs"] == PREVIOUS_TRAINING["relative"]["max_iter"] and r["epochs"] == 1
    assert r["speedup_vs_previous"] == pytest.approx(r["previous"]["total"]["wall_s"] / r["total"]["wall_s"])
    assert set(r["success_by_size"]) == {"current", "previous", "heuristic"}
    assert set(r["success_by_size"]["previous"]) == {"4", "6"}


def test_the_bc_benchmark_epoch_curve_ends_at_the_timed_dog():
    from studies.performance.benchmarks import bench_bc

    r = bench_bc(4, 2, 3, 5, "relative", max_steps=20, success_sizes=(4, 6), curve_every=2)
    assert [p["epochs"] for p in r["epoch_curve"]] == [2, 4, 5]  # the last chunk is what is left
    # K epochs at a time are the timed fit's epochs: the last point is the timed dog
    assert r["epoch_curve"][-1]["success"] == r["success_by_size"]["current"]
    assert set(r["epoch_curve"][0]["success"]) == {"4", "6"}
