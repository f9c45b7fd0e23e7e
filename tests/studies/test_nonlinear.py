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
