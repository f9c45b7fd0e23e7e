"""The large-flocks study on tiny settings: its files, its summary's keys, the dogs needed."""

import json

import matplotlib

matplotlib.use("Agg")

import pandas as pd
import pytest

from studies import large_flocks
from studies.large_flocks import STRATEGIES, LargeFlocksConfig, dogs_needed


def tiny(out, **changes):
    settings = dict(
        out=out, flock_sizes=(8, 20), n_episodes=2, short_limit=40, long_limit=60, long_from=20, dog_counts=(1, 2),
        vision_radii=(20.0,), vision_sizes=(8,), animate_size=0, verbose=False, n_jobs=1,
    )
    settings.update(changes)
    return LargeFlocksConfig(**settings)


def test_the_study_writes_every_number_the_issue_asks_for(tmp_path):
    result = large_flocks.run(tiny(tmp_path))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["success"]) == set(STRATEGIES) == set(summary["median_steps"])
    assert all(set(rates) == {"8", "20"} for rates in summary["success"].values())
    assert summary["time_limit"] == {"8": 40, "20": 60}
    assert set(summary["dogs_needed"]) == {"8", "20"}
    assert summary["vision"].keys() == {"20.0", "unlimited"} and summary["vision"]["20.0"].keys() == {"8"}
    for name in ("strategies", "dogs_needed", "vision"):
        assert (tmp_path / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
        assert len(pd.read_csv(tmp_path / f"{name}.csv"))
    assert "## Dogs needed" in (tmp_path / "report.md").read_text()
    assert len(large_flocks.headline_rows(summary)) == 3
    # the one-dog cooperative cell is the heuristic's: the same episodes
    assert result.tables["dogs_needed"].query("n_dogs == 1")["success_rate"].tolist() == (
        result.tables["strategies"].query("strategy == 'heuristic'")["success_rate"].tolist()
    )


def test_dogs_needed_is_the_smallest_count_at_90_percent():
    table = pd.DataFrame({
        "n_sheep": [10, 10, 10, 50, 50], "n_dogs": [1, 2, 4, 1, 2], "success_rate": [0.5, 0.95, 1.0, 0.2, 0.8],
    })
    assert dogs_needed(table) == {"10": 2, "50": None}


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="start_density must be a positive finite number, got 0"):
        LargeFlocksConfig(start_density=0.0).validate()


def test_the_vision_radii_take_several_values_on_the_command_line():
    import argparse

    from studies._common.cli import add_arguments, from_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser, LargeFlocksConfig)
    config = from_arguments(LargeFlocksConfig, parser.parse_args(["--radii", "10", "20"]))
    assert config.vision_radii == (10.0, 20.0)
