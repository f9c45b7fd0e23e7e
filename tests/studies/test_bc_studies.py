"""The behavioural-cloning studies end to end in quick mode, their caches, and their pure parts."""

import json

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest

from studies import bc_generalisation, bc_learning_curve
from studies.bc_generalisation import GeneralisationConfig, evaluation_table
from studies.bc_learning_curve import LearningCurveConfig, curve_table, loglog_slope


@pytest.fixture(scope="module")
def learning_curve(tmp_path_factory):
    out = tmp_path_factory.mktemp("bc_learning_curve")
    return bc_learning_curve.run(LearningCurveConfig(out=out, quick=True, n_jobs=1, verbose=False))


@pytest.fixture(scope="module")
def generalisation(tmp_path_factory):
    out = tmp_path_factory.mktemp("bc_generalisation")
    return bc_generalisation.run(GeneralisationConfig(out=out, quick=True, n_jobs=1, verbose=False))


def test_the_learning_curve_study_writes_its_files(learning_curve):
    out = learning_curve.out
    for name in ("cells.csv", "learning_curve.csv", "stopped.csv", "summary.json", "report.md"):
        assert (out / name).is_file()
    for name in ("learning_curve.png", "phases_thesis.png", "phases_relative.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["thesis"]["learning_curve_slope"] == -2.0
    assert {"bc_fit", "heuristic_success", "curve", "stopped_states", "phases"} <= set(summary["measured"])
    cells = pd.read_csv(out / "cells.csv")
    # per encoding and seed: t = 2 under each schedule, t = 4 shared by both (a row per schedule);
    # t = 4 without the stopped states (seed 0, both schedules); 3 DAgger runs with 1 round each
    assert set(cells["encoding"]) == {"thesis", "relative"}
    assert set(cells["schedule"]) == {"fixed", "equal_updates", "dagger"}
    assert (cells["kind"] == "bc").sum() == 2 * (2 * 4 + 2) and (cells["kind"] == "dagger").sum() == 2 * 3
    shared = cells[(cells["kind"] == "bc") & (cells["t"] == 4) & (cells["stopped"] == "keep")]
    assert shared.groupby(["encoding", "seed"])["success_rate"].nunique().eq(1).all()
    fixed, equal = (cells[(cells["t"] == 2) & (cells["schedule"] == k)]["epochs"] for k in ("fixed", "equal_updates"))
    assert set(fixed) == {2} and set(equal) == {4}
    assert set(cells.loc[cells["kind"] == "dagger", "labelled_episodes"]) == {4 + 3}
    assert ((cells["error_rate"] - (1 - cells["success_rate"])).abs() < 1e-12).all()
    assert "Log-log slope" in (out / "report.md").read_text()


def test_the_learning_curve_resumes_from_its_cache(learning_curve):
    again = bc_learning_curve.run(LearningCurveConfig(out=learning_curve.out, quick=True, n_jobs=1, verbose=False))
    pd.testing.assert_frame_equal(again.tables["cells"].drop(columns="seconds"), learning_curve.tables["cells"].drop(columns="seconds"))
    assert again.seconds < learning_curve.seconds


def test_the_generalisation_study_writes_its_files(generalisation):
    out = generalisation.out
    for name in ("evaluations.csv", "comparison.csv", "summary.json", "report.md"):
        assert (out / name).is_file()
    for name in ("fig3_4.png", "fig3_5.png", "fig3_6.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    table = pd.read_csv(out / "evaluations.csv")
    # every kind and training size on every test size
    config = GeneralisationConfig(quick=True).effective()
    for kind in bc_generalisation.KINDS:
        for n in config.train_sizes:
            method, encoding = kind.split("-")
            name = f"{method}-{encoding} d{n}" + (f" e{n}" if method == "dagger" else "")
            assert set(table.loc[table["policy"] == name, "test_sheep"]) >= set(config.test_sizes)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["thesis"]["success_at_70_trained_on_25"] == 0.5
    assert set(summary["measured"]["targets_trained_on_reference"]) == set(bc_generalisation.KINDS)
    assert "DAgger-style" in summary["reading_of_3_4_2"]
    comparison = pd.read_csv(out / "comparison.csv", index_col=0)
    assert list(comparison.index) == [*bc_generalisation.KINDS, "heuristic"]


def test_the_learning_curve_slope_recovers_a_power_law():
    t = np.array([5, 10, 20, 40, 80, 160])
    fit = loglog_slope(t, 3.0 * t**-2.0)
    assert fit["slope"] == pytest.approx(-2.0) and fit["slope_se"] == pytest.approx(0.0, abs=1e-9)
    # zero errors cannot be logged: they are left out of the fit
    assert loglog_slope(np.array([5, 10, 20]), np.array([0.5, 0.0, 0.125]))["n_points"] == 2


def test_the_curve_averages_over_seeds():
    cells = pd.DataFrame(
        {"encoding": "thesis", "kind": "bc", "schedule": "fixed", "stopped": "keep", "labelled_episodes": [5, 5, 10, 10],
         "error_rate": [0.8, 0.6, 0.5, 0.5]}
    )
    curve = curve_table(cells)
    assert curve["error_mean"].tolist() == pytest.approx([0.7, 0.5])
    assert curve["error_var"].tolist() == pytest.approx([0.02, 0.0])


def test_the_paired_difference_uses_the_same_episodes():
    learner = {"success": [True, True, False, True]}
    expert = {"success": [True, False, False, True]}
    table = evaluation_table({("dog", 7): {**learner, "steps": [10, 20, 500, 30]}}, {7: expert})
    row = table.iloc[0]
    assert row["success_rate"] == 0.75 and row["heuristic_success_rate"] == 0.5
    assert row["difference"] == pytest.approx(0.25) and row["within_2_points"]
    assert row["median_steps"] == 20


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ValueError, match=r"eval_seed must differ from the training seeds \[0, 1\], got 1"):
        LearningCurveConfig(seeds=(0, 1), eval_seed=1).effective()
    with pytest.raises(ValueError, match=r"encodings must be a non-empty sequence of values among \['thesis', 'relative'\]"):
        LearningCurveConfig(encodings=("polar",)).effective()
    with pytest.raises(ValueError, match="phase_demos must be among demos"):
        LearningCurveConfig(demos=(5, 10, 125), phase_demos=(20,)).effective()
    with pytest.raises(ValueError, match="kinds must be a non-empty sequence of values among"):
        GeneralisationConfig(kinds=("bc-polar",)).effective()
    with pytest.raises(ValueError, match="eval_seed must differ from the training seed 3, got 3"):
        GeneralisationConfig(seed=3, eval_seed=3).effective()
    default = LearningCurveConfig()
    assert default.epochs_for(5, "relative") == 160 and default.epochs_for(125, "relative") == 20
    assert default.epochs_for(125, "thesis") == 80 and LearningCurveConfig(epochs=10).epochs_for(20, "thesis") == 20
    assert default.epochs_for(5, "thesis", "fixed") == 80
    with pytest.raises(ValueError, match="schedule must be one of"):
        default.epochs_for(5, "thesis", "adaptive")


def test_the_benchmark_reports_its_stages_threads_and_load():
    from studies.performance import bench_bc

    result = bench_bc(n_sheep=5, n_demos=2, eval_episodes=2, epochs=1)
    assert set(result["stages"]) == {"demonstrations", "fit", "evaluate"}
    assert result["total"]["wall_s"] == pytest.approx(sum(s["wall_s"] for s in result["stages"].values()))
    assert len(result["load_average_before"]) == 3 and result["epochs"] == 1
    assert result["target_s"] == 60.0 and isinstance(result["within_target"], bool)
    assert 0.0 <= result["heuristic_success_rate"] <= 1.0


def test_the_headline_rows_stand_beside_the_studies(learning_curve, generalisation):
    ((quantity, thesis, ours),) = bc_learning_curve.headline_rows(learning_curve.summary)
    assert "log-log slope" in quantity and thesis == "-2.0" and ours.startswith("thesis ") and "; relative " in ours
    assert bc_generalisation.headline_rows(generalisation.summary) == []  # quick mode tests neither 70 nor 100 sheep
    summary = {"thesis": bc_generalisation.THESIS, "settings": {"train_sizes": [25]},
               "measured": {"targets_trained_on_reference": {"bc-thesis": {"success_at_70": 0.144, "success_at_100": None}}}}
    assert bc_generalisation.headline_rows(summary) == [("success at 70 sheep, trained on 25", "0.50", "bc-thesis 0.14")]


def test_the_studies_train_their_policies_from_dogsim_recipes(generalisation):
    from dogsim.bc import CloningRecipe

    config = GeneralisationConfig(quick=True).effective()
    roles = bc_generalisation.policies(config)
    dagger = roles["fig3_5"][3]  # demonstrations with the reference size, DAgger with 3 sheep
    assert isinstance(dagger, CloningRecipe) and dagger.n_sheep == config.train_sizes[0] and dagger.dagger_sheep == 3
    assert bc_generalisation.policy_name(dagger) == "dagger-thesis d6 e3"
    assert bc_generalisation.policy_name(dagger.plain) == "bc-thesis d6"
    plain, daggers = bc_learning_curve.recipes(LearningCurveConfig(quick=True).effective())
    # t = 2 under each schedule and t = 4 once, per encoding and seed; t = 4 without the stopped states (seed 0)
    assert len(plain) == 2 * (2 * 3 + 1) and len(daggers) == 2 * 3
    assert all(d.plain in plain for d in daggers)
