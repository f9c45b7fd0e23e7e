"""studies.ablation: the study contract, and --data FILE.csv for the harem and the sheep part."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from forcefit.synthetic import harem as synthetic_harem
from studies import ablation as study
from studies.ablation import Config, headline_rows, main


def test_the_resamples_follow_the_mode_unless_given_and_the_record_keeps_them_unset():
    assert (Config().boot, Config().boot_coefficients) == (2000, 200)
    quick = Config(quick=True).effective()
    assert quick.quick is True and (quick.boot, quick.boot_coefficients) == (500, 100)
    assert Config(quick=True, n_boot=7, n_boot_coefficients=3).effective().boot == 7
    record = quick.record()
    assert record["n_boot"] is None and record["n_boot_coefficients"] is None and "data" not in record
    with pytest.raises(ValueError, match=r"confidence must be a number in \(0, 1\), got 1.5"):
        Config(confidence=1.5).validate()
    assert study.STUDY.headline_rows is headline_rows and study.STUDY.name == "ablation"


def run_on_csv(data, csv: Path, skipped: str) -> tuple[dict, Path]:
    """The study run from the command line on ``data`` written to ``csv``, without the part ``skipped``,
    with few resamples: its summary and its directory."""
    data.to_csv(csv)
    out = csv.parent / "out"
    argv = ["--data", str(csv), f"--no-{skipped}", "--n-boot", "20", "--n-boot-coefficients", "4", "--out", str(out),
            "--quiet"]
    assert main(argv) == 0
    return json.loads((out / "summary.json").read_text()), out


def test_the_harem_part_runs_on_a_users_csv(tmp_path):
    data, _ = synthetic_harem(n_instances=3, n_mares=3, seed=1, durations=[5.0, 5.0, 6.0])
    csv = tmp_path / "herd.csv"
    summary, out = run_on_csv(data, csv, "sheep")
    assert summary["config"]["data"] == str(csv) and "sheep" not in summary
    harem = summary["harem"]
    assert harem["data"].startswith("herd.csv (SHA-1 ") and harem["data"].endswith(": 3 instances")
    terms = set(study.harem_model().library.names)
    assert {r["term"] for r in harem["ablation"]} == terms
    assert "coverage_all" not in harem["coefficients"]  # no truth for a user's data
    coefficients = pd.read_csv(out / "harem_coefficients.csv")
    assert "true" not in coefficients and set(coefficients["term"]) == terms
    assert "no truth to cover" in (out / "report.md").read_text()
    assert headline_rows(summary)[0][0] == "harem terms needed (held-out RMSE)"


def test_the_sheep_part_runs_on_a_users_csv(tmp_path):
    datasets = pytest.importorskip("dogsim.datasets")
    data = datasets.herding_trajectories(n_sheep=6, n_episodes=3, max_steps=60, seed=2)
    sheep = run_on_csv(data, tmp_path / "sheep.csv", "harem")[0]["sheep"]
    assert {r["term"] for r in sheep["ablation"]} == {"centre_attraction", "repulsion", "dog_repulsion"}
    assert sheep["strombom_truth_relative_to_inertia"] is None  # Strömbom's weights belong to the built-in data
    assert all("true" not in r for r in sheep["coefficients"])


def test_a_bad_data_file_is_refused(tmp_path, capsys):
    assert main(["--data", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "studies.ablation: error: data file " in capsys.readouterr().err
    path = tmp_path / "nofps.csv"
    path.write_text("instance,frame,id,role,x,y\n1,0,S,herder,0,0\n1,0,m,follower,1,2\n")
    assert main(["--data", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "has no 'fps' column; give the frame rate with --fps" in capsys.readouterr().err
