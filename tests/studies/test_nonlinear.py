"""Smoke test of the nonlinear study (fitted radii and trajectory matching), quick mode."""

import json

import pytest

from studies.nonlinear import NonlinearConfig, run


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("nonlinear")
    return run(NonlinearConfig(out=out, quick=True, verbose=False))


def test_files_and_summary(result):
    out = result.out
    for name in ("summary.json", "report.md", "radii.csv", "radii_starts.csv"):
        assert (out / name).is_file(), name
    for path in result.figures.values():
        assert path.is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= {"radii", "matching"} and "seconds" not in summary
    assert json.loads((out / "run.json").read_text())["seconds"] > 0
    assert summary["matching"]["heldout_rollout_rmse_velocity_fit"] > 0


def test_radii_recovered_within_a_quarter_body_length(result):
    radii = result.summary["radii"]
    assert radii["within_0.25_bl"], radii["errors"]
    assert radii["max_abs_error"] < 0.25


def test_a_users_csv_is_read_and_its_settings_checked(tmp_path, capsys):
    from forcefit.data import write_csv
    from forcefit.synthetic import harem
    from studies.nonlinear import main

    data, _ = harem(n_instances=2, durations=[3.0, 3.0], seed=1)
    csv = tmp_path / "herd.csv"
    write_csv(data, csv)
    with pytest.raises(ValueError, match="quick selects the small synthetic harem; it cannot be used with data"):
        run(NonlinearConfig(data=csv, quick=True, verbose=False))
    # the file's instances are 0 and 1: the default held-out instances are not all among them
    assert main(["--data", str(csv), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "test names unknown instances ['3', '6', '9']; the data have ['0', '1']" in capsys.readouterr().err
    assert NonlinearConfig().record() == NonlinearConfig(data=None, fps=None).record()
    assert "data" not in NonlinearConfig().record() and NonlinearConfig(data="x.csv").record()["data"] == "x.csv"
