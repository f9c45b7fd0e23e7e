"""The heuristic study: its files, its table, and that finished cells are reused."""

import json

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest

from studies import heuristic
from studies.heuristic import HeuristicConfig, success_table


def small(out, **changes):
    settings = dict(out=out, flock_sizes=(3, 6), n_episodes=4, seed=0, time_limits=(40, 80), verbose=False)
    settings.update(changes)
    return HeuristicConfig(**settings)


def test_run_writes_the_table_figure_and_summary(tmp_path, capsys):
    result = heuristic.run(small(tmp_path))
    table = pd.read_csv(tmp_path / "success.csv")
    assert list(table["n_sheep"]) == [3, 3, 6, 6] and list(table["time_limit"]) == [40, 80, 40, 80]
    assert ((table["ci95_low"] <= table["success_rate"]) & (table["success_rate"] <= table["ci95_high"])).all()
    # success within the shorter limit never exceeds success within the longer one
    for _, rows in table.groupby("n_sheep"):
        assert rows["successes"].is_monotonic_increasing
    assert (tmp_path / "success.png").read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interval"] == "95% Wilson score" and len(summary["rows"]) == 4
    assert "| N | limit |" in (tmp_path / "report.md").read_text()
    assert result.tables["success"].equals(result.tables["success"])
    assert "success_rate" not in capsys.readouterr().out  # quiet: nothing printed
    assert json.loads((tmp_path / "run.json").read_text())["episode_seconds"].keys() == {"3", "6"}


def test_the_cells_match_the_runner_and_are_reused(tmp_path):
    from dogsim.env import HerdingConfig
    from dogsim.runner import run

    heuristic.run(small(tmp_path))
    cell = json.loads((tmp_path / "cells" / "n6_e4_s0_t80.json").read_text())
    direct = run("heuristic", 6, 4, seed=0, config=HerdingConfig(max_steps=80))
    assert cell["steps"] == direct.steps.tolist() and cell["success"] == direct.success.tolist()
    # a cached cell is read back, not recomputed: doctor it and see it come back
    cell["steps"] = [1, 2, 3, 4]
    cell["success"] = [True] * 4
    (tmp_path / "cells" / "n6_e4_s0_t80.json").write_text(json.dumps(cell))
    again = heuristic.run(small(tmp_path))
    rows = again.tables["success"].query("n_sheep == 6")
    assert rows["successes"].tolist() == [4, 4]


def test_success_table_counts_within_each_limit():
    cells = {5: {"success": [True, True, False, True], "steps": [10, 30, 50, 50]}}
    table = success_table(cells, (20, 50))
    assert table["successes"].tolist() == [1, 3]
    assert table["median_steps"].tolist() == [10.0, 30.0]
    assert np.isclose(table.loc[1, "success_rate"], 0.75)


def test_bad_settings_are_refused(tmp_path):
    with pytest.raises(ValueError, match="flock_sizes must be a non-empty sequence of positive integers"):
        heuristic.run(small(tmp_path, flock_sizes=(0,)))
    with pytest.raises(ValueError, match="n_episodes must be a positive integer, got -1"):
        heuristic.run(small(tmp_path, n_episodes=-1))
    assert heuristic.main(["--out", str(tmp_path), "--episodes", "0", "--quiet"]) == 2
