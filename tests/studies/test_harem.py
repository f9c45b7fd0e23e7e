import json

import numpy as np
import pandas as pd
import pytest

from forcefit.datasets import load_harem
from forcefit.library import harem as harem_library
from forcefit.model import ForceModel
from forcefit.synthetic import harem as synthetic_harem
from studies import harem as study
from studies._common import split_run_facts
from studies.harem import HaremConfig, evaluate, headline_rows, main, recovery_table, run

FIGURES = [
    "fig4_4_rmse_specific",
    "fig4_5_trajectories_specific",
    "fig4_6_rmse_shared",
    "fig4_7_trajectories_shared",
    "fig4_8_directional_error",
    "fig4_9_pca",
    "fig4_10_dendrogram",
    "fig4_11_rmse_without_attraction",
    "ablation_rmse",
]
TABLES = [
    "data_summary",
    "coefficients_specific",
    "coefficients_shared",
    "table4_1_shared_coefficients",
    "errors",
    "pca",
    "clustering",
    "table4_2_shared_without_attraction",
    "ablation",
]
REQUIRED = [
    "rmse_specific_mean",
    "rmse_specific_sd",
    "rmse_shared_mean",
    "rmse_shared_sd",
    "directional_error_mean",
    "rmse_without_attraction_mean",
    "thesis",
]


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """The study on the quick harem, its coefficients varying between instances."""
    out = tmp_path_factory.mktemp("harem_quick")
    config = HaremConfig(quick=True, instance_variation=0.3, out=out, one_mode=False, verbose=False)
    return run(config)


@pytest.fixture(scope="module")
def small_data():
    """Two short instances of four mares."""
    return synthetic_harem(n_instances=2, n_mares=4, seed=1, durations=[5.0, 6.0])


def test_every_figure_and_table_is_written(quick):
    out = quick.out
    for name in [*FIGURES, "recovery"]:
        path = out / f"{name}.png"
        assert path.is_file() and path.stat().st_size > 10_000, name
        assert quick.figures[name] == path
    for name in [*TABLES, "recovery"]:
        table = pd.read_csv(out / f"{name}.csv")
        assert len(table) > 0, name
    assert (out / "report.md").is_file()
    report = (out / "report.md").read_text()
    for name in FIGURES:
        assert f"{name}.png" in report


def test_summary_has_our_numbers_beside_the_thesis(quick):
    summary = json.loads((quick.out / "summary.json").read_text())
    results, run = split_run_facts(quick.summary)
    assert summary == results  # the run's times and paths are in run.json
    assert json.loads((quick.out / "run.json").read_text()) == run and run["seconds"] > 0
    for key in REQUIRED:
        assert key in summary, key
    thesis = summary["thesis"]
    assert thesis["rmse_specific_mean"] == 0.90 and thesis["rmse_specific_sd"] == 0.81
    assert thesis["rmse_shared_mean"] == 1.68 and thesis["rmse_shared_sd"] == 1.04
    assert thesis["directional_error_mean"] == 0.031
    assert thesis["rmse_without_attraction_mean"] == 1.68
    assert thesis["rmse_without_attraction_sd"] == 1.03
    for key in ("recovery_max_relative_error", "recovery_max_abs_error_zero_terms",
                "recovery_within_tolerance"):
        assert key in summary
    assert "mean over time" in summary["notes"]["rmse"]
    assert summary["n_instances"] == 3
    assert 0 < summary["directional_error_one_step_shared_mean"] < summary["directional_error_mean"]


def test_numbers_agree_with_the_tables(quick):
    errors = quick.tables["errors"]
    for model in ("specific", "shared"):
        rmse = errors.loc[errors["model"] == model, "rmse"]
        assert quick.summary[f"rmse_{model}_mean"] == pytest.approx(rmse.mean())
        assert quick.summary[f"rmse_{model}_sd"] == pytest.approx(rmse.std(ddof=1))
    # both models are judged on the same (mare, instance) pairs: the moving mares
    pairs = {
        m: set(map(tuple, errors.loc[errors["model"] == m, ["instance", "individual"]].to_numpy()))
        for m in ("specific", "shared", "shared_without_attraction")
    }
    assert pairs["specific"] == pairs["shared"] == pairs["shared_without_attraction"]
    ablation = quick.tables["ablation"]
    assert set(ablation["removed"]) == {"none", *harem_library().names}
    row = ablation[(ablation["removed"] == "attraction") & (ablation["grouping"] == "shared")].iloc[0]
    assert quick.summary["rmse_without_attraction_mean"] == pytest.approx(row["rmse_mean"])
    table42 = quick.tables["table4_2_shared_without_attraction"]
    assert "attraction" not in table42.columns and "inertia" in table42.columns


def test_specific_beats_shared_when_coefficients_vary_between_instances(quick):
    # in-sample per-instance fits follow each instance's coefficients, one shared vector cannot
    assert quick.summary["rmse_specific_mean"] < quick.summary["rmse_shared_mean"]
    assert quick.summary["specific_below_shared"] is True


def test_default_harem_recovers_every_mare_within_tolerance():
    data, truth = load_harem(return_truth=True)
    model = ForceModel(library=harem_library(width=1.0, **study.RADII), grouping="shared")
    table = recovery_table(model.fit(data), truth)
    assert len(table) == 36
    assert table["within_tolerance"].all(), table[~table["within_tolerance"]]
    nonzero = table["true"] > 0
    assert table.loc[nonzero, "rel_error"].max() < 0.10
    assert table.loc[~nonzero, "abs_error"].max() < 0.02


def test_batched_evaluation_equals_one_model_at_a_time(small_data):
    data, truth = small_data
    specific = ForceModel(library=truth.library, grouping="specific").fit(data)
    shared = ForceModel(library=truth.library, grouping="shared").fit(data)
    both = evaluate({"specific": specific, "shared": shared}, data, one_mode=["shared"])
    alone = evaluate({"shared": shared}, data, one_mode=True)
    pd.testing.assert_frame_equal(both["shared"].errors, alone["shared"].errors)
    assert both["specific"].errors["rmse_one"].isna().all()
    assert both["shared"].directional_error_rollout == alone["shared"].directional_error_rollout
    # the batched rollout equals the shared model's own rollout (the moving mares only), and
    # both models are judged on the mares the specific model fitted
    assert set(map(tuple, both["shared"].errors[["instance", "individual"]].to_numpy())) == set(
        specific.groups_
    )
    for ours, theirs in zip(both["shared"].rollouts, shared.simulate(data), strict=True):
        np.testing.assert_array_equal(ours.simulated, theirs.simulated)
        assert ours.instance == theirs.instance


def test_an_ablated_model_rolls_in_the_full_library_with_a_zero_coefficient(small_data):
    data, truth = small_data
    reduced = ForceModel(library=truth.library.without("attraction"), grouping="shared").fit(data)
    full = ForceModel(library=truth.library, grouping="shared").fit(data)
    keys = ForceModel(library=truth.library, grouping="specific").fit(data).groups_
    together = evaluate({"full": full, "reduced": reduced}, data, one_mode=False)
    alone = evaluate({"reduced": reduced}, data, one_mode=False)
    # the same motion up to rounding (one more, zero, term in every sum)
    np.testing.assert_allclose(
        together["reduced"].errors["rmse"], alone["reduced"].errors["rmse"], rtol=1e-6, atol=1e-9
    )
    assert set(map(tuple, together["reduced"].errors[["instance", "individual"]].to_numpy())) <= set(keys)


def test_evaluate_refuses_models_of_different_libraries(small_data):
    data, truth = small_data
    soft = ForceModel(library=truth.library, grouping="shared").fit(data)
    hard = ForceModel(library=harem_library(width=0.0), grouping="shared").fit(data)
    with pytest.raises(ValueError, match="which the library of model 'soft' lacks"):
        evaluate({"soft": soft, "hard": hard}, data)
    with pytest.raises(ValueError, match="one_mode names unknown models"):
        evaluate({"soft": soft}, data, one_mode=["hard"])


# -- the command line on a CSV ---------------------------------------------------------------------
def test_the_study_runs_on_a_csv(tmp_path, small_data, capsys):
    data, _ = small_data
    csv = tmp_path / "harem.csv"
    data.to_csv(csv)
    out = tmp_path / "out"
    assert main(["--data", str(csv), "--out", str(out), "--quiet", "--no-one-mode"]) == 0
    printed = capsys.readouterr().out  # the headline rows
    assert "rollout RMSE, specific coefficients (BL): " in printed and "(thesis 0.90 ± 0.81)" in printed
    summary = json.loads((out / "summary.json").read_text())
    for key in REQUIRED:
        assert key in summary
    assert "recovery_within_tolerance" not in summary and not (out / "recovery.csv").exists()
    assert str(csv) in summary["data"]
    for name in FIGURES:
        assert (out / f"{name}.png").is_file()
    errors = pd.read_csv(out / "errors.csv", dtype={"instance": str})
    assert set(errors["instance"]) == {"0", "1"}
    assert set(errors["individual"]) <= {"mare1", "mare2", "mare3", "mare4"}


def _write(tmp_path, rows, name="bad.csv"):
    path = tmp_path / name
    pd.DataFrame(rows, columns=["instance", "frame", "id", "role", "x", "y", "fps"]).to_csv(path, index=False)
    return path


def _frames(instance, agents, n=20):
    rows = []
    for frame in range(n):
        for k, (ident, role) in enumerate(agents):
            rows.append((instance, frame, ident, role, 0.3 * frame + k, 2.0 * k, 30))
    return rows


def test_refuses_a_csv_without_a_herder(tmp_path, capsys):
    rows = _frames("a", [("S", "herder"), ("m1", "follower"), ("m2", "follower")])
    rows += _frames("b", [("m1", "follower"), ("m2", "follower"), ("m3", "follower")])
    path = _write(tmp_path, rows)
    assert main(["--data", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "studies.harem: error: instance 'b' has no herder" in err
    assert not (tmp_path / "out" / "summary.json").exists()


def test_refuses_a_csv_with_one_follower(tmp_path, capsys):
    rows = _frames("a", [("S", "herder"), ("m1", "follower"), ("m2", "follower")])
    rows += _frames("b", [("S", "herder"), ("m1", "follower")])
    path = _write(tmp_path, rows)
    assert main(["--data", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "studies.harem: error: instance 'b' has 1 follower(s) ['m1']" in err
    assert "at least two followers" in err


def test_refusals_of_other_bad_input(tmp_path, capsys):
    missing = tmp_path / "missing.csv"
    assert main(["--data", str(missing), "--quiet"]) == 2
    assert "does not exist" in capsys.readouterr().err
    # no fps column and no --fps
    path = tmp_path / "nofps.csv"
    table = pd.read_csv(_write(tmp_path, _frames("a", [("S", "herder"), ("m1", "follower")])))
    table.drop(columns="fps").to_csv(path, index=False)
    assert main(["--data", str(path), "--quiet"]) == 2
    assert "has no 'fps' column; give the frame rate with --fps" in capsys.readouterr().err
    # an error of forcefit's reader (two herders) comes out the same way
    rows = _frames("a", [("S", "herder"), ("T", "herder"), ("m1", "follower")])
    assert main(["--data", str(_write(tmp_path, rows, "two.csv")), "--quiet"]) == 2
    err = capsys.readouterr().err  # the reader's message names the file
    assert err.startswith("studies.harem: error: ") and "two.csv': instance 'a' has more than one herder" in err
    assert main(["--data", str(path), "--quick", "--quiet"]) == 2
    assert "quick selects the small synthetic harem" in capsys.readouterr().err
    assert main(["--width", "-1", "--quiet"]) == 2  # the shared checker's words
    assert "width must be a non-negative finite number, got -1.0" in capsys.readouterr().err


def test_the_record_and_the_headline_rows(quick):
    # data and fps are recorded at their defaults too, as before the study contract
    record = HaremConfig().record()
    assert record["data"] is None and record["fps"] is None
    assert quick.summary["config"]["quick"] is True and quick.summary["config"]["instance_variation"] == 0.3
    rows = headline_rows(quick.summary)
    assert [row[0] for row in rows] == [
        "rollout RMSE, specific coefficients (BL)", "rollout RMSE, shared coefficients (BL)",
        "shared, without attraction (BL)", "directional error, shared rollout",
    ]
    assert rows[0][1] == "0.90 ± 0.81"
    assert rows[0][2] == f"{quick.summary['rmse_specific_mean']:.2f} ± {quick.summary['rmse_specific_sd']:.2f}"
    assert study.STUDY.headline_rows is headline_rows and study.reproduce == study.STUDY.reproduce
