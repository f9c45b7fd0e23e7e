"""The sheep-coefficient recovery study: a known answer, worker-independence, the cache, refusals."""

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest

from studies import sheep_recovery
from studies.sheep_recovery import SheepRecoveryConfig, truth

TRUTH = {"c/h": 2.1, "rho_a/h": 4.0, "rho_s/h": 2.0}


def tiny(out, **changes):
    settings = dict(
        out=out, flock_sizes=(15,), noise_levels=(), n_replicates=2, n_episodes=3, max_steps=200,
        seed=0, verbose=False,
    )
    settings.update(changes)
    return SheepRecoveryConfig(**settings)


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    out = tmp_path_factory.mktemp("sheep_recovery") / "one"
    return sheep_recovery.run(tiny(out))


def test_truth_is_strombom_ratios():
    assert truth() == pytest.approx({"centre_attraction": 2.1, "repulsion": 4.0, "dog_repulsion": 2.0})


def test_the_tiny_config_recovers_the_ratios(first):
    head = first.summary["headline"]
    assert first.summary["truth"] == pytest.approx(TRUTH)
    for symbol, true in TRUTH.items():
        # the default heading fit (cosine refinement) comes back close to the truth ...
        assert head["heading"]["at_reference"][symbol]["mean"] == pytest.approx(true, rel=0.1)
        assert head["heading_dog_of_step"]["at_reference"][symbol]["mean"] == pytest.approx(true, rel=0.1)
        # ... the perpendicular component alone is biased towards zero (errors in variables)
        assert head["perpendicular"]["at_reference"][symbol]["mean"] < 0.75 * true
    estimates = first.tables["estimates"]
    assert set(estimates["fit"]) == set(sheep_recovery.FITS)
    assert (estimates["n_replicates"] == 2).all()
    assert (estimates["ci95_low"] <= estimates["mean"]).all() and (estimates["mean"] <= estimates["ci95_high"]).all()
    # the dog acts in most fitted rows: the heuristic dog stays within r_s of the moving sheep
    dog = estimates[(estimates["fit"] == "heading") & (estimates["term"] == "dog_repulsion")]
    assert dog["active_fraction"].iloc[0] > 0.9


def test_files_summary_and_report(first):
    out = first.out
    for name in ("cells.csv", "estimates.csv", "activity.csv", "convergence.csv", "report.md", "run.json"):
        assert (out / name).is_file(), name
    assert (out / "recovery.png").read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((out / "summary.json").read_text())
    run = json.loads((out / "run.json").read_text())
    # times and the directory go to run.json, not summary.json
    assert "seconds" not in summary and "timings" not in summary and "out" not in summary
    assert run["out"] == str(out) and run["seconds"] >= 0 and run["timings"]["cells_computed"] == 2
    assert summary["thesis"]["values"] is None and "heuristically chosen" in summary["thesis"]["statement"]
    report = (out / "report.md").read_text()
    assert "![recovered ratios](recovery.png)" in report
    assert "python -m studies.sheep_recovery --out" in report and "heuristically chosen" in report
    cells = pd.read_csv(out / "cells.csv")
    assert len(cells) == 2 * len(sheep_recovery.FITS) * len(sheep_recovery.TERMS)
    assert first.seconds > 0 and first.summary["n_cells"] == 2


def test_same_numbers_with_two_workers(first, tmp_path):
    second = sheep_recovery.run(tiny(tmp_path / "two", n_jobs=2))
    assert (second.out / "summary.json").read_text() == (first.out / "summary.json").read_text()
    assert (second.out / "cells.csv").read_text() == (first.out / "cells.csv").read_text()


def test_a_second_run_reuses_the_cache(first):
    before = (first.out / "summary.json").read_text()
    again = sheep_recovery.run(tiny(first.out))
    run = json.loads((first.out / "run.json").read_text())
    assert run["timings"]["cells_computed"] == 0 and run["timings"]["cells_from_cache"] == 2
    assert (first.out / "summary.json").read_text() == before
    assert again.tables["cells"].equals(first.tables["cells"])


def test_a_changed_setting_recomputes_only_its_cells(first, tmp_path):
    import shutil

    out = tmp_path / "grown"
    shutil.copytree(first.out / "cache", out / "cache")
    result = sheep_recovery.run(tiny(out, noise_levels=(0.3, 0.6), noise_sheep=15))
    run = json.loads((out / "run.json").read_text())
    # N=15 at e=0.3 is cached and shared by both sweeps; only e=0.6 is new
    assert run["timings"]["cells_from_cache"] == 2 and run["timings"]["cells_computed"] == 2
    assert set(result.tables["estimates"]["sweep"]) == {"flock_size", "noise"}


def test_a_doctored_cache_file_is_read_back(first, tmp_path):
    import shutil

    out = tmp_path / "doctored"
    shutil.copytree(first.out / "cache", out / "cache")
    path = sorted((out / "cache").glob("cell_*_r0_*.json"))[0]
    record = json.loads(path.read_text())
    for term in record["fits"]["heading"]["ratios"]:
        record["fits"]["heading"]["ratios"][term] = 7.0
    path.write_text(json.dumps(record))
    cells = sheep_recovery.run(tiny(out)).tables["cells"]
    doctored = cells[(cells["fit"] == "heading") & (cells["replicate"] == 0)]
    assert (doctored["ratio"] == 7.0).all()


def test_the_from_truth_refinement_is_the_models_own():
    from dogsim.datasets import herding_trajectories
    from dogsim.flock import FlockParams
    from forcefit.model import refine_heading

    episodes = herding_trajectories(n_sheep=10, n_episodes=2, max_steps=80, seed=3)
    params = FlockParams()
    design = sheep_recovery.model(params).design(episodes)
    linear = sheep_recovery.model(params, "perpendicular").fit_design(design)
    cosine, result = sheep_recovery._fit(design, "cosine", params)
    # refine_heading over the identified terms, from the linear solution, retraces the model's fit
    again, _ = refine_heading(design.features, design.headings, linear.coef_[0], 0, cosine.identified_[0])
    assert np.allclose(again, cosine.coef_[0], rtol=1e-6, atol=1e-9)
    # the objective: the cosine fit's is above the linear fit's, and no lower than at the truth by much
    _, perpendicular = sheep_recovery._fit(design, "perpendicular", params)
    assert 0 < perpendicular["mean_cosine"] <= result["mean_cosine"] <= 1 and result["min_force"] >= 0
    assert set(result["from_truth"]) == set(sheep_recovery.TERMS) and "from_truth" not in perpendicular
    assert result["mean_cosine_from_truth"] >= result["mean_cosine_at_truth"]


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"flock_sizes": (1,)}, "flock_sizes"),
        ({"flock_sizes": ()}, "flock_sizes"),
        ({"noise_levels": (-0.1,)}, "noise_levels"),
        ({"noise_levels": (float("nan"),)}, "noise_levels"),
        ({"noise_sheep": 1}, "noise_sheep"),
        ({"n_replicates": 1}, "n_replicates"),
        ({"n_episodes": 0}, "n_episodes"),
        ({"max_steps": 2}, "max_steps"),
        ({"seed": -1}, "seed"),
        ({"n_jobs": 0}, "n_jobs"),
    ],
)
def test_bad_settings_name_the_argument(tmp_path, changes, name):
    with pytest.raises(ValueError, match=rf"^{name} must"):
        sheep_recovery.run(tiny(tmp_path, **changes))
    assert not (tmp_path / "summary.json").exists()


def test_main_refuses_bad_settings(tmp_path, capsys):
    assert sheep_recovery.main(["--out", str(tmp_path), "--replicates", "1", "--quiet"]) == 2
    assert "n_replicates must be an integer >= 2" in capsys.readouterr().err


def test_reproduce_runs_into_its_own_directory(tmp_path):
    from dataclasses import replace

    seen = {}
    study = replace(sheep_recovery.STUDY, run=lambda config: seen.setdefault("config", config))
    study.reproduce(tmp_path, quick=True, n_jobs=2, verbose=False)
    config = seen["config"]
    assert Path(config.out) == tmp_path / "sheep_recovery" and config.quick and config.n_jobs == 2
    assert not config.verbose and sheep_recovery.reproduce == sheep_recovery.STUDY.reproduce
    quick = config.effective()
    assert quick.n_replicates == 3 and quick.flock_sizes == (10, 25, 50) and not quick.quick
    assert (quick.noise_levels, quick.n_episodes, quick.max_steps) == ((0.1, 0.3, 1.0), 2, 150)
    # a setting given beside --quick is kept
    assert SheepRecoveryConfig(quick=True, flock_sizes=(5,)).effective().flock_sizes == (5,)


def test_the_command_line_takes_an_empty_noise_sweep():
    parser = sheep_recovery.STUDY.parser()
    assert parser.parse_args(["--noise"]).noise_levels == []
    assert sheep_recovery.command(SheepRecoveryConfig(noise_levels=()), with_out=False).endswith(
        "--sizes 5 25 50 100 --noise --noise-sheep 25 --replicates 5 --episodes 4 --max-steps 250 --seed 0")
