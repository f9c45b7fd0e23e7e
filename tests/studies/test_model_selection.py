import json
import sys
import types

import numpy as np
import pytest

from forcefit.data import Trajectories, TrajectorySet
from forcefit.library import sheep
from forcefit.neighbours import unit_vectors
from forcefit.terms import Scene
from studies import model_selection
from studies.model_selection import Config, main, run

CANDIDATES = ("six terms", "without synchronisation", "without herder_repulsion", "inertia only")


def fake_herding_trajectories(n_sheep=25, n_episodes=4, max_steps=150, seed=0):
    """Strömbom-like sheep pushed by a dog that walks at the flock from behind.

    Every sheep steps 1 m along unit(h H + c C + rho_a R_a + rho_s R_s + e eps) with the
    weights of dogsim's defaults (0.5, 1.05, 2, 1, 0.3); the dog keeps 8 m behind the centre of
    the flock on the side away from the origin. A stand-in for dogsim.datasets.
    """
    rng = np.random.default_rng(seed)
    weights = np.array([0.5, 1.05, 2.0, 1.0])
    library = sheep()
    n_sheep = min(n_sheep, 12)
    steps = min(max_steps, 60)
    pos = rng.uniform(40.0, 60.0, size=(n_episodes, n_sheep, 2))
    heading = unit_vectors(rng.normal(size=pos.shape))
    dog = pos.mean(axis=1) + 25.0
    track = [np.concatenate([dog[:, None], pos], axis=1)]
    for _ in range(steps):
        forces = library.compute(Scene(pos, heading, herder=dog))
        eps = unit_vectors(rng.normal(size=pos.shape))
        heading = unit_vectors(np.einsum("bnak,k->bna", forces, weights) + 0.3 * eps)
        pos = pos + heading
        centre = pos.mean(axis=1)
        target = centre + 8.0 * unit_vectors(centre)
        dog = dog + 1.5 * unit_vectors(target - dog)
        track.append(np.concatenate([dog[:, None], pos], axis=1))
    track = np.stack(track, axis=1)
    ids = ["dog", *[f"sheep{i}" for i in range(n_sheep)]]
    return TrajectorySet(
        Trajectories(track[e], fps=1.0, ids=ids, herder="dog", instance=str(e), units="m")
        for e in range(n_episodes)
    )


@pytest.fixture
def fake_dogsim(monkeypatch):
    module = types.ModuleType("dogsim.datasets")
    module.herding_trajectories = fake_herding_trajectories
    monkeypatch.setitem(sys.modules, "dogsim.datasets", module)


@pytest.fixture
def no_dogsim(monkeypatch):
    monkeypatch.setitem(sys.modules, "dogsim.datasets", None)  # import raises ImportError


def test_the_study_ranks_the_true_libraries_first_and_resumes(tmp_path, fake_dogsim, capsys):
    config = Config(
        out=tmp_path, quick=True, candidates=CANDIDATES, alphas=(0.0,), radii=(3.0, 4.0, 5.0),
        sheep_radii=(1.0, 2.0), sheep_dog_radii=(65.0,),
    )
    result = run(config)
    summary = json.loads((tmp_path / "summary.json").read_text())
    harem = summary["harem"]
    assert harem["true_library_rank"] == 1 and harem["ranking"][0] == "six terms"
    assert len(harem["ranking"]) == len(CANDIDATES)
    assert harem["grid_search"]["best_params"]["library__repulsion__radius"] == 4.0
    assert harem["grid_search"]["best_params"]["library__attraction__inner"] == 4.0
    assert set(harem["radius_sweep"]["rmse"]) == {"3", "4", "5"}
    sheep_part = summary["sheep"]
    ranking = sheep_part["ranking"]
    # Strömbom's four terms beat each of their ablations (the decoy superset may tie with them)
    for name in ranking:
        if name.startswith("without"):
            assert ranking.index("Strömbom (four terms)") < ranking.index(name)
    assert sheep_part["true_library_rank"] <= 2
    assert sheep_part["grid_search"]["best_params"]["library__repulsion__radius"] == 2.0
    for name in ("harem_comparison", "harem_folds", "harem_grid_search", "harem_radius_sweep",
                 "sheep_comparison", "sheep_grid_search"):
        assert (tmp_path / f"{name}.csv").exists()
    for name in ("harem_comparison", "harem_grid_search", "sheep_comparison"):
        assert (tmp_path / f"{name}.png").stat().st_size > 0
    report = (tmp_path / "report.md").read_text()
    assert "| 1 | six terms |" in report and "GridSearchCV" in report
    assert "harem: compare libraries" in capsys.readouterr().out
    # a second run reads every finished step from the cache and gives the same tables
    again = run(config)
    for name, table in result.tables.items():
        assert table.equals(again.tables[name]), name
    assert again.summary["seconds"] < result.summary["seconds"]


def test_the_sheep_part_is_skipped_when_dogsim_datasets_is_missing(tmp_path, no_dogsim):
    result = run(Config(out=tmp_path, quick=True, harem=False, cache=False, verbose=False))
    assert result.summary["sheep"]["skipped"].startswith("skipped: dogsim.datasets.herding_trajectories")
    assert json.loads((tmp_path / "summary.json").read_text())["sheep"] == result.summary["sheep"]


def test_command_line(tmp_path, no_dogsim, capsys):
    assert main(["--out", str(tmp_path), "--quick", "--no-harem", "--quiet"]) == 0
    assert (tmp_path / "summary.json").exists()
    assert capsys.readouterr().out == ""
    assert main(["--out", str(tmp_path), "--no-harem", "--n-jobs", "0"]) == 2
    assert "n_jobs must be a non-zero integer, got 0" in capsys.readouterr().err


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match=r"unknown candidates \['seven terms'\]"):
        Config(candidates=("seven terms",)).validate()
    with pytest.raises(ValueError, match=r"radii must lie in \(0, 7.0\) BL"):
        Config(radii=(3.0, 8.0)).validate()
    assert model_selection.harem_candidates()["six terms"] == model_selection.harem_model().library


def test_a_users_csv_replaces_the_built_in_data(tmp_path, capsys):
    from forcefit.data import write_csv
    from forcefit.synthetic import harem

    data, _ = harem(n_instances=4, durations=[8.0] * 4, seed=0)  # the quick harem, as a user's file
    csv = tmp_path / "herd.csv"
    write_csv(data, csv)
    argv = ["--quick", "--no-sheep", "--candidates", "six terms", "inertia only", "--alphas", "0", "--radii", "4",
            "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "built_in")]) == 0
    assert main([*argv, "--data", str(csv), "--out", str(tmp_path / "csv")]) == 0
    built_in, own = (json.loads((tmp_path / d / "summary.json").read_text())["harem"] for d in ("built_in", "csv"))
    assert own["comparison"] == built_in["comparison"] and own["ranking"] == ["six terms", "inertia only"]
    assert own["data"] == "herd.csv: 4 instances" and own["true_library"] is None and own["true_library_rank"] is None
    assert json.loads((tmp_path / "csv" / "summary.json").read_text())["config"]["data"] == str(csv)
    assert "Best by AIC: six terms" in (tmp_path / "csv" / "report.md").read_text()
    assert "data" not in json.loads((tmp_path / "built_in" / "summary.json").read_text())["config"]
    assert main(["--data", str(tmp_path / "missing.csv"), "--no-sheep", "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "studies.model_selection: error:" in capsys.readouterr().err
    assert model_selection.headline_rows({"harem": own})[0][2] == "six terms (RMSE 1.28 BL)"
