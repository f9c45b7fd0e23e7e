"""The curriculum and chapter 3 setup study end to end on tiny settings."""

import json

import matplotlib

matplotlib.use("Agg")

import pytest

from studies import bc_curriculum
from studies.bc_curriculum import CurriculumConfig


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("bc_curriculum")
    config = CurriculumConfig(out=out, quick=True, n_jobs=1, verbose=False, encodings=("relative",),
                              curve_demos=(2, 4), test_sizes=(6,), heuristic_sizes=(25,), dagger_rounds=0,
                              max_steps=25)
    return bc_curriculum.run(config)


def test_the_study_writes_both_setups_side_by_side(study):
    out = study.out
    for name in ("heuristic.csv", "curve.csv", "grid.csv", "summary.json", "report.md"):
        assert (out / name).is_file()
    for name in ("curve.png", "grid.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((out / "summary.json").read_text())
    assert {r["setup"] for r in summary["heuristic_check"]} == {"chapter2", "chapter3"}
    assert summary["reference"]["shepherd_gym_heuristic"]["25"] == [40, 40]
    assert set(summary["slopes"]) == {"chapter2", "chapter3"}
    keys = set(summary["grid"])
    assert "chapter3|relative|curriculum 3,6" in keys and "chapter2|relative|bc 3" in keys
    report = (out / "report.md").read_text()
    assert "shepherd_gym" in report and "curriculum 3,6" in report
    # the curve's largest t is also tested at the heuristic's sizes
    assert set(summary["largest_curve_point"]["chapter3|relative|bc 4"]) == {"25"}
    assert "curve's largest t" in report


def test_the_limited_vision_clones_sit_beside_their_heuristic(study):
    out = study.out
    assert (out / "vision.csv").is_file() and (out / "vision.png").read_bytes()[:4] == b"\x89PNG"
    vision = study.tables["vision"]
    assert set(vision["dog"]) == {"heuristic", "BC (relative)"}
    assert sorted(vision["vision_radius"].unique()) == [20.0, float("inf")]
    summary = json.loads((out / "summary.json").read_text())
    assert {"20|6|heuristic", "20|6|BC (relative)", "all|6|heuristic", "all|6|BC (relative)"} <= set(summary["vision"])
    assert "Limited vision" in (out / "report.md").read_text()
    # the vision cells stay out of the curve and the equal-budget grid
    assert study.tables["grid"]["vision_radius"].isna().all()


def test_a_rerun_reuses_every_cell(study):
    again = bc_curriculum.run(study.config)
    assert again.tables["grid"].equals(study.tables["grid"])


def test_bad_schedules_and_seeds_are_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="n_sheep must be a positive integer, got 0"):
        CurriculumConfig(out=tmp_path, schedules=("0,10",)).validate()
    with pytest.raises(ValueError, match="eval_seed must differ from the training seed 0, got 0"):
        CurriculumConfig(out=tmp_path, eval_seed=0).validate()
