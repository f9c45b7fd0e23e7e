"""A tiny run of python -m studies.herder: the files, the summary's keys, the headline rows."""

import json

from studies import herder as herder_study
from studies.herder import HerderConfig
from studies.herder import delays as delays_section
from tests.studies.test_herder_delays import TINY as TINY_DELAYS


def test_tiny_herder_study(tmp_path, monkeypatch):
    # the delays section at the tiny sizes of its own test (its full sizes take many minutes)
    monkeypatch.setattr(delays_section, "FULL", TINY_DELAYS)
    config = HerderConfig(
        out=tmp_path, flock_sizes=(10, 25), fit_episodes=2, eval_episodes=2, stallion_seeds=1,
        stallion_instances=2, bc_demos=1, bc_epochs=1, starts=1, max_steps=150, verbose=False,
    )
    result = herder_study.run(config)
    summary = json.loads((tmp_path / "summary.json").read_text())
    for n in ("10", "25"):
        assert {"threshold", "threshold_expected", "phase_agreement", "fitted_dog_success",
                "heuristic_success"} <= set(summary[n])
        assert 0.0 <= summary[n]["phase_agreement"] <= 1.0
    assert summary["threshold_exponent"] > 0
    assert {"chase_distance", "chase_distance_true", "behind", "behind_true"} <= set(summary["stallion"])
    assert "delays" in summary
    for name in ("dog.csv", "stallion.csv", "success.csv", "threshold.png", "phase.png", "success.png", "report.md"):
        assert (tmp_path / name).is_file(), name
    assert "threshold against N" in (tmp_path / "report.md").read_text()
    rows = herder_study.headline_rows(summary)
    assert any("exponent" in quantity for quantity, _, _ in rows)
    assert result.tables["dog"].shape[0] == 4  # two sizes, two libraries
