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


def test_the_chapter3_ablation_changes_one_point_and_sits_beside_the_setup_as_it_is(study):
    out = study.out
    assert (out / "ablation.csv").is_file() and (out / "ablation.png").read_bytes()[:4] == b"\x89PNG"
    table = study.tables["ablation"]
    assert list(table["ablation"]) == ["as it is", "grazing"]  # the quick settings: one ablation at N = 6
    heuristic = study.tables["heuristic"]
    base = heuristic[(heuristic["setup"] == "chapter3") & (heuristic["n_sheep"] == 6)]
    assert table["successes"].iloc[0] == base["successes"].iloc[0]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["setup_ablation"]) == {"as it is", "grazing"}
    assert summary["setup_ablation"]["grazing"]["6"]["n_episodes"] == study.config.eval_episodes
    report = (out / "report.md").read_text()
    assert "one point changed at a time" in report and bc_curriculum.ABLATIONS["grazing"][0] in report
    # the ablated cells stay out of the heuristic's own rows
    assert heuristic["ablation"].isna().all()


def test_each_ablation_changes_only_its_point_of_the_chapter3_setup():
    from dataclasses import fields

    from dogsim.env import HerdingConfig

    chapter2, chapter3 = HerdingConfig(), HerdingConfig.thesis_chapter3()
    changed = {"goal_radius": {"goal_radius"}, "time_limit": {"max_steps"}, "r_s": {"flock.r_s"},
               "grazing": {"flock.p"}, "chapter2_sheep": {"flock.p", "flock.r_s"}}
    assert set(bc_curriculum.ABLATIONS) == set(changed)
    for name, (_, change) in bc_curriculum.ABLATIONS.items():
        ablated = change(chapter3)
        differs = {f.name for f in fields(chapter3) if f.name != "flock" and getattr(ablated, f.name) != getattr(chapter3, f.name)}
        differs |= {f"flock.{f.name}" for f in fields(chapter3.flock)
                    if getattr(ablated.flock, f.name) != getattr(chapter3.flock, f.name)}
        assert differs == changed[name], name
        for point in differs - {"max_steps"}:
            owner = (lambda c: c.flock) if point.startswith("flock.") else (lambda c: c)
            attribute = point.removeprefix("flock.")
            assert getattr(owner(ablated), attribute) == getattr(owner(chapter2), attribute), (name, point)
    assert bc_curriculum.ABLATIONS["time_limit"][1](chapter3).max_steps == 2 * chapter3.max_steps


def test_a_rerun_reuses_every_cell(study):
    again = bc_curriculum.run(study.config)
    assert again.tables["grid"].equals(study.tables["grid"])


def test_bad_schedules_and_seeds_are_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="n_sheep must be a positive integer, got 0"):
        CurriculumConfig(out=tmp_path, schedules=("0,10",)).validate()
    with pytest.raises(ValueError, match="eval_seed must differ from the training seed 0, got 0"):
        CurriculumConfig(out=tmp_path, eval_seed=0).validate()
    with pytest.raises(ValueError, match="ablations must be .*'grazing'.*, got \\('fence',\\)"):
        CurriculumConfig(out=tmp_path, ablations=("fence",)).validate()


def test_the_setup_as_it_is_is_run_at_every_ablation_size(tmp_path):
    config = CurriculumConfig(out=tmp_path, quick=True, n_jobs=1, verbose=False, setups=("chapter3",),
                              encodings=("relative",), curve_demos=(2,), test_sizes=(6,), heuristic_sizes=(6,),
                              dagger_rounds=0, max_steps=25, vision_radii=(), ablation_sizes=(6, 7))
    study = bc_curriculum.run(config)
    table = study.tables["ablation"]
    assert list(zip(table["ablation"], table["n_sheep"], strict=True)) == [
        ("as it is", 6), ("as it is", 7), ("grazing", 6), ("grazing", 7)]
    # the extra size is the ablation's: the heuristic's own rows keep the study's sizes
    assert set(study.tables["heuristic"]["n_sheep"]) == {6}
