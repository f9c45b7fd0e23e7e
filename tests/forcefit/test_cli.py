import json

import numpy as np
import pandas as pd
import pytest

from forcefit.cli import main
from forcefit.synthetic import harem


@pytest.fixture(scope="module")
def harem_csv(tmp_path_factory):
    data, truth = harem(n_instances=3, seed=2, durations=[6.0, 7.0, 8.0], resting_probability=0.0)
    path = tmp_path_factory.mktemp("cli") / "harem.csv"
    data.to_csv(path)
    return path, truth


def test_fit_writes_the_tidy_table_and_json(harem_csv, tmp_path, capsys):
    path, truth = harem_csv
    out = tmp_path / "coefficients.csv"
    code = main(["fit", str(path), "--library", "harem", "--width", "1", "--grouping", "shared",
                 "-o", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["grouping"] == "shared" and summary["n_fits"] == 6
    table = pd.read_csv(out, dtype={"instance": str, "individual": str})
    assert list(table.columns) == ["instance", "individual", "term", "value"]
    assert set(table["individual"]) == {f"mare{k}" for k in range(1, 7)}
    assert (table["instance"] == "*").all() and (table["value"] >= 0).all()


def test_fit_reads_a_hand_written_csv(tmp_path, capsys):
    """Three followers walking east, a herder behind them: the format of the README."""
    rows = ["instance,frame,id,role,x,y"]
    for frame in range(40):
        x = frame * 0.1
        rows.append(f"walk,{frame},H,herder,{x - 5:.3f},1.5")
        rows.append(f"walk,{frame},a,follower,{x:.3f},{0.05 * np.sin(frame):.4f}")
        rows.append(f"walk,{frame},b,follower,{x:.3f},{3 + 0.05 * np.cos(frame):.4f}")
        rows.append(f"walk,{frame},c,follower,{x + 0.2 * np.sin(frame / 5):.3f},8.0")
    path = tmp_path / "walk.csv"
    path.write_text("\n".join(rows) + "\n")
    code = main(["fit", str(path), "--fps", "10", "--grouping", "pooled", "--min-displacement", "1",
                 "--library", "harem", "-o", str(tmp_path / "c.csv")])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "pooled coefficients" in out.out
    # two followers 3 BL apart: the attraction zone [4, 7) is never occupied
    two = "\n".join(r for r in rows if ",c," not in r) + "\n"
    path.write_text(two)
    assert main(["fit", str(path), "--fps", "10", "--grouping", "pooled", "--min-displacement", "1"]) == 2
    assert "singular design: the term(s) ['attraction']" in capsys.readouterr().err


def test_evaluate_with_saved_coefficients(harem_csv, tmp_path, capsys):
    path, _ = harem_csv
    out = tmp_path / "coefficients.csv"
    assert main(["fit", str(path), "--width", "1", "--grouping", "shared", "-o", str(out)]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(path), "--width", "1", "--coefficients", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_rollouts"] == 18
    assert 0 <= summary["directional_error_mean"] < 0.5
    assert summary["rmse_mean"] >= 0


def test_terms_lists_every_builtin(capsys):
    assert main(["terms", "--json"]) == 0
    names = {t["class"] for t in json.loads(capsys.readouterr().out)}
    assert {"Inertia", "HerderRepulsion", "NeighbourRepulsion", "NeighbourAttraction",
            "Synchronisation", "CentreAttraction", "StrombomRepulsion", "DogRepulsion"} <= names


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["fit", "missing.csv"], "does not exist"),
        (["fit", "{csv}", "--regressor", "nnls", "--alpha", "2"], "--alpha applies to ridge"),
        (["fit", "{csv}", "--library", "sheep", "--width", "1"], "--width applies to the harem"),
        (["fit", "{csv}", "--width", "-1"], "--width must be a non-negative"),
    ],
)
def test_errors_are_reported_not_raised(harem_csv, argv, message, capsys):
    path, _ = harem_csv
    argv = [a.replace("{csv}", str(path)) for a in argv]
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_ridge_regressor_and_lowpass(harem_csv, capsys):
    path, _ = harem_csv
    assert main(["fit", str(path), "--regressor", "ridge", "--alpha", "5", "--lowpass", "3",
                 "--grouping", "pooled", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_fits"] == 1


def test_evaluate_uses_the_recorded_library_and_refuses_a_contradiction(harem_csv, tmp_path, capsys):
    path, _ = harem_csv
    out = tmp_path / "coefficients.csv"
    assert main(["fit", str(path), "--width", "1", "--grouping", "shared", "-o", str(out)]) == 0
    spec = json.loads((tmp_path / "coefficients.model.json").read_text())
    assert spec["library"] == "harem" and spec["width"] == 1.0 and spec["target"] == "velocity"
    capsys.readouterr()
    assert main(["evaluate", str(path), "--coefficients", str(out), "--json"]) == 0
    recorded = json.loads(capsys.readouterr().out)
    assert main(["evaluate", str(path), "--coefficients", str(out), "--width", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rmse_mean"] == recorded["rmse_mean"]
    assert main(["evaluate", str(path), "--coefficients", str(out), "--width", "0"]) == 2
    assert "fitted with --width 1.0, not 0.0" in capsys.readouterr().err


def _with_empty_x(path, out, n=396):
    """The CSV at ``path`` with ``n`` consecutive empty x cells of the first mare of instance 0."""
    table = pd.read_csv(path, dtype=str, keep_default_na=False)
    rows = table.index[(table["instance"] == "0") & (table["id"] == "mare1")][20 : 20 + n]
    table.loc[rows, "x"] = ""
    table.to_csv(out, index=False)
    return out


def test_fit_prints_what_reading_left_out(harem_csv, tmp_path, capsys):
    path, _ = harem_csv
    gappy = _with_empty_x(path, tmp_path / "gappy.csv", n=100)
    assert main(["fit", str(gappy), "--grouping", "shared"]) == 0
    out = capsys.readouterr().out
    assert (
        f"reading: {gappy}: 100 rows have no x or y value (an empty cell or NaN), read as missing "
        "(NaN): instance '0', id 'mare1', 100 rows at frames 20-119 (one run)." in out
    )
    assert main(["fit", str(gappy), "--grouping", "shared", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert [(r["id"], r["issue"], r["rows"], r["frames"]) for r in summary["reading"]] == [
        ("mare1", "no position", 100, 100)
    ]
    assert main(["fit", str(path), "--grouping", "shared", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["reading"] == []


def test_a_binary_file_is_refused_with_its_name(tmp_path, capsys):
    image = tmp_path / "tracks.png"
    image.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    assert main(["fit", str(image)]) == 2
    assert (
        f"forcefit fit: error: {str(image)!r} is not a long CSV (instance,frame,id,role,x,y): it "
        "is not UTF-8 text" in capsys.readouterr().err
    )
