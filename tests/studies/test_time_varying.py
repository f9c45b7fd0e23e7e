import json
import math

import pandas as pd
import pytest

from studies.time_varying import (
    TimeVaryingConfig,
    benchmark_problem,
    benchmark_time_varying,
    main,
    run,
)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The change-point demonstration on one seed (quick mode keeps the seeds given)."""
    out = tmp_path_factory.mktemp("time_varying")
    return run(TimeVaryingConfig(out=out, seeds=(0,), quick=True, verbose=False))


def test_the_demonstration_writes_its_figure_tables_and_summary(demo):
    out = demo.out
    figure = out / "paths.png"
    assert figure.is_file() and figure.stat().st_size > 10_000
    assert demo.figures == {"paths": figure}
    assert (out / "report.md").read_text().count("paths.png") == 1
    detections = pd.read_csv(out / "detections.csv")
    assert list(detections["seed"]) == [0]
    paths = pd.read_csv(out / "paths.csv")
    assert set(paths["term"]) == {
        "inertia", "herder_repulsion", "repulsion", "attraction", "synchronisation",
        "centre_attraction",
    }
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["seeds"] == [0]
    assert summary["true_change_s"] == pytest.approx(10.0)
    # the detected change and its error, consistent with each other and with the table
    assert math.isfinite(summary["detected_change_s"])
    assert summary["change_error_s"] == pytest.approx(
        summary["detected_change_s"] - summary["true_change_s"]
    )
    assert summary["change_error_s"] == pytest.approx(detections["error_s"].iloc[0])
    assert summary["max_abs_change_error_s"] == pytest.approx(abs(summary["change_error_s"]))


def test_the_halved_inertia_is_found_near_the_true_change(demo):
    row = demo.tables["detections"].iloc[0]
    assert row["term"] == "inertia"
    assert abs(row["error_s"]) <= 0.5  # the study's own criterion ("seeds within 0.5 s")
    assert row["true_after"] == pytest.approx(0.5 * row["true_before"])
    assert row["fitted_after"] < row["fitted_before"]
    assert demo.summary["seeds_within_0.5_s"] == 1


def test_a_rerun_reuses_the_finished_cells(demo):
    cell = demo.out / "cells" / "seed0.json"
    stamp = cell.stat().st_mtime_ns
    again = run(TimeVaryingConfig(out=demo.out, seeds=(0,), verbose=False))
    assert cell.stat().st_mtime_ns == stamp
    pd.testing.assert_frame_equal(again.tables["detections"], demo.tables["detections"])


def test_benchmark_returns_its_timings_and_accuracy():
    result = benchmark_time_varying(T=500, runs=1)
    assert result["T"] == 500 and result["rows"] == 1000 and result["headline"] == "tv/clarabel"
    assert set(result["fits"]) == {"tv/clarabel", "l2/clarabel"}
    assert result["seconds"] == result["fits"]["tv/clarabel"]["seconds"] > 0
    tv, l2 = result["fits"]["tv/clarabel"], result["fits"]["l2/clarabel"]
    assert len(tv["times"]) == 1
    n_changes = len(benchmark_problem(500)["changes"])
    assert len(tv["change_point_errors"]) == n_changes
    # a piecewise-constant truth: total variation tracks it better than the smooth penalty
    assert tv["coef_mae"] < l2["coef_mae"]


def test_bad_settings_are_refused(tmp_path, capsys):
    outside = r"change_at must lie inside the instance \(0, 20.0\), got 25"
    with pytest.raises(ValueError, match=outside):
        TimeVaryingConfig(change_at=25.0).validate()
    with pytest.raises(ValueError, match="runs must be a positive integer, got 0"):
        benchmark_time_varying(T=500, runs=0)
    with pytest.raises(ValueError, match="T >= 20 frames and K >= 1 terms, got T=10, K=6"):
        benchmark_problem(T=10)
    assert main(["--seeds", "-1", "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "studies.time_varying: error: seeds must be a non-empty sequence of non-negative integers, got (-1,)" in err
