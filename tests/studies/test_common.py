"""The study contract of studies._common: settings, quick mode, checks, records, the generated command line."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import pytest

from studies._common import (
    Mode,
    Result,
    StudyConfig,
    StudyDefinition,
    at_most,
    finish,
    first,
    non_negative_ints,
    optional,
    positive_int,
    positive_number,
    setting,
    settings,
    start,
)


@dataclass(frozen=True)
class DemoConfig(StudyConfig):
    study: ClassVar[str] = "demo"

    episodes: int = setting(125, quick=at_most(25), check=positive_int, help="episodes per size")
    sizes: tuple[int, ...] = setting((5, 25), option="--sheep", metavar="N", quick=(3,), check=non_negative_ints,
                                     help="flock sizes")
    seeds: tuple[int, ...] = setting((0, 1, 2, 3), quick=first(2), metavar="SEED", help="seeds")
    kind: str = setting("a", choices=("a", "b"), help="a kind, 100 % of it")
    rate: float | None = setting(None, check=optional(positive_number), omit_default=True,
                                 help="a rate, if any (default: none)")
    harem: bool = setting(True, help="skip the harem")
    fresh: bool = setting(False, help="start afresh")

    def check(self) -> None:
        if self.kind == "b" and self.episodes > 100:
            raise ValueError(f"kind 'b' takes at most 100 episodes, got {self.episodes}")


@dataclass(frozen=True)
class KeepsQuick(DemoConfig):
    quick: bool = setting(False, quick=True, help="small data")


def run_demo(config: DemoConfig | None = None) -> Result:
    config, out, clock = start(DemoConfig, config)
    summary = {"config": config.record(), "total": config.episodes * len(config.sizes)}
    return finish(Result(config, out, seconds=clock()), summary, f"# Demo\n\n{summary['total']} episodes\n")


def rows(summary):
    return [("episodes run", "none", str(summary["total"]))]


@dataclass(frozen=True)
class Knobs:
    runs: int = setting(3, help="runs")
    as_json: bool = setting(False, option="--json", help="print JSON")


ran: list = []
DEMO = StudyDefinition(
    DemoConfig, run_demo, rows, description="A demonstration.",
    modes=(Mode("bench", "time it instead", Knobs, lambda knobs, config: ran.append((knobs, config.verbose))),),
    quick_reproduction={"episodes": 7},
)


def test_the_common_fields_and_the_out_of_the_study():
    config = DemoConfig()
    assert (config.out, config.quick, config.n_jobs, config.verbose) == ("results/demo", False, 1, True)
    assert [f.name for f, _ in settings(DemoConfig)][:2] == ["out", "quick"]
    assert [f.name for f, _ in settings(DemoConfig)][-2:] == ["n_jobs", "verbose"]


def test_quick_values_replace_defaults_callables_map_and_given_values_stay():
    quick = DemoConfig(quick=True).effective()
    assert (quick.episodes, quick.sizes, quick.seeds, quick.quick) == (25, (3,), (0, 1), False)
    given = DemoConfig(quick=True, episodes=10, sizes=(8,), seeds=(4, 5, 6)).effective()
    assert (given.episodes, given.sizes, given.seeds) == (10, (8,), (4, 5))
    assert quick.effective() == quick
    kept = KeepsQuick(quick=True).effective()
    assert kept.quick and kept.episodes == 25 and kept.effective() == kept
    assert DemoConfig().effective() == DemoConfig()


def test_every_setting_is_checked_with_a_message_that_names_it():
    with pytest.raises(ValueError, match="episodes must be a positive integer, got 0"):
        DemoConfig(episodes=0).validate()
    with pytest.raises(ValueError, match=r"sizes must be a non-empty sequence of non-negative integers, got \(\)"):
        DemoConfig(sizes=()).validate()
    with pytest.raises(ValueError, match=r"kind must be one of \['a', 'b'\], got 'c'"):
        DemoConfig(kind="c").validate()
    with pytest.raises(ValueError, match="rate must be None or a positive finite number, got -1"):
        DemoConfig(rate=-1).validate()
    with pytest.raises(ValueError, match="kind 'b' takes at most 100 episodes, got 125"):
        DemoConfig(kind="b").effective()
    with pytest.raises(ValueError, match="n_jobs must be a non-zero integer, got 0"):
        DemoConfig(n_jobs=0).validate()
    with pytest.raises(TypeError, match="config must be a DemoConfig, got KnobsLike"):
        DemoConfig.resolve(type("KnobsLike", (), {})())


def test_the_record_leaves_out_what_omit_default_marks_while_at_its_default():
    record = DemoConfig(out=Path("x")).record()
    assert "rate" not in record and record["out"] == "x" and record["sizes"] == [5, 25]
    assert DemoConfig(rate=2.0).record()["rate"] == 2.0


def test_a_setting_needs_an_immutable_default_and_every_field_must_be_one():
    with pytest.raises(TypeError, match="must be immutable"):
        setting([1, 2], help="a list")

    @dataclass(frozen=True)
    class Plain(StudyConfig):
        study: ClassVar[str] = "plain"
        value: int = 3

    with pytest.raises(TypeError, match="field 'value' of Plain must be a studies._common.setting"):
        settings(Plain)


def test_the_parser_is_made_from_the_fields():
    parser = DEMO.parser()
    text = " ".join(parser.format_help().split())
    assert parser.prog == "python -m studies.demo"
    for shown in ("--sheep N [N ...]", "--seeds SEED [SEED ...]", "--kind {a,b}", "--no-harem", "--fresh",
                  "--quiet", "--n-jobs N_JOBS", "--out DIR", "--episodes EPISODES", "--rate RATE"):
        assert shown in text, shown
    assert "(default results/demo)" in text and "(default 125)" in text and "(default 5 25)" in text
    assert "100 % of it" in text and "(default: none)" in text and "(default None)" not in text
    assert "--episodes at most 25" in text and "--sheep 3" in text and "--seeds the first 2" in text
    arguments = parser.parse_args("--sheep 1 2 --no-harem --fresh --quiet --rate 0.5 --kind b".split())
    assert (arguments.sizes, arguments.harem, arguments.fresh, arguments.verbose) == ([1, 2], False, True, False)
    assert (arguments.rate, arguments.kind) == (0.5, "b")


def test_the_command_line_runs_refuses_and_dispatches_modes(tmp_path, capsys):
    assert DEMO.main(["--out", str(tmp_path / "a"), "--episodes", "3"]) == 0
    assert (tmp_path / "a").is_dir()
    assert DEMO.main(["--out", str(tmp_path / "b"), "--episodes", "0"]) == 2
    assert "studies.demo: error: episodes must be a positive integer, got 0" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
    assert DEMO.main(["--bench", "--runs", "5", "--json", "--quiet"]) == 0
    assert ran[-1] == (Knobs(runs=5, as_json=True), False)
    with pytest.raises(SystemExit):
        DEMO.main(["--kind", "c"])


def test_reproduce_runs_into_the_study_directory(tmp_path):
    result = DEMO.reproduce(tmp_path, quick=False, n_jobs=2, verbose=False)
    assert result.out == tmp_path / "demo" and result.config.n_jobs == 2 and result.summary["total"] == 250
    reduced = DEMO.reproduce(tmp_path, quick=True, n_jobs=1, verbose=False)
    assert reduced.config.episodes == 7 and not reduced.config.quick
    quick = StudyDefinition(DemoConfig, run_demo, rows, description="").reproduce(tmp_path, True, 1, False)
    assert quick.config.episodes == 25


def test_finish_writes_the_summary_the_run_facts_and_the_report_and_says_where(tmp_path, capsys):
    config, out, _ = start(DemoConfig, DemoConfig(out=tmp_path / "demo", quick=True))
    result = Result(config, out, seconds=1.5)
    summary = {"config": config.record(), "total": 50, "seconds": 1.5}
    assert finish(result, summary, "# Demo\n", shown=["a table"]) is result and result.summary is summary
    assert json.loads((out / "summary.json").read_text())["total"] == 50
    assert "seconds" not in json.loads((out / "summary.json").read_text())
    assert json.loads((out / "run.json").read_text())["seconds"] == 1.5
    assert (out / "report.md").read_text() == "# Demo\n"
    printed = capsys.readouterr()
    assert printed.out == "a table\n" and f"[demo] done in 1.5 s; files in {out}" in printed.err
    finish(Result(replace(config, verbose=False), out), summary, "", shown=["a table"])
    assert capsys.readouterr().out == ""


def test_repeated_names_between_the_config_and_a_mode_are_refused():
    @dataclass(frozen=True)
    class Clash:
        episodes: int = setting(1, option="--other", help="clash")

    with pytest.raises(TypeError, match=r"repeat the names \['episodes'\]"):
        StudyDefinition(DemoConfig, run_demo, rows, "", modes=(Mode("x", "", Clash, print),)).parser()


def test_integer_at_least_names_its_bound():
    from studies._common import integer_at_least, sequence_of

    assert integer_at_least(2)(2, "replicates") == 2
    for bad in (1, 2.0, True):
        with pytest.raises(ValueError, match=rf"^replicates must be an integer >= 2, got {bad!r}$"):
            integer_at_least(2)(bad, "replicates")
    with pytest.raises(ValueError, match=r"^sizes must be a non-empty sequence of integers >= 2, got \(1,\)$"):
        sequence_of(integer_at_least(2))((1,), "sizes")


@dataclass(frozen=True)
class Checked:
    runs: int = setting(3, check=positive_int, help="runs")


def test_a_command_line_of_subcommands_runs_the_study_or_a_mode(tmp_path, capsys):
    from studies._common import Commands

    seen: list = []
    definition = StudyDefinition(
        DemoConfig, run_demo, rows, description="Subcommands.",
        modes=(Mode("bench", "time it", Knobs, lambda knobs, config: seen.append((knobs, config))),
               Mode("check", "checked", Checked, lambda knobs, config: seen.append(knobs))),
        commands=Commands("report", "the study", metavar="WHAT"),
    )
    parser = definition.parser()
    assert "{bench,check,report}" not in parser.format_usage() and "WHAT" in parser.format_usage()
    assert definition.main(["bench", "--runs", "5", "--json"]) == 0
    assert seen[-1] == (Knobs(runs=5, as_json=True), DemoConfig())  # the Config's defaults
    assert definition.main(["report", "--out", str(tmp_path / "a"), "--episodes", "3", "--quiet"]) == 0
    assert (tmp_path / "a").is_dir()
    assert definition.main(["check", "--runs", "0"]) == 2  # a mode's settings are checked
    assert "studies.demo: error: runs must be a positive integer, got 0" in capsys.readouterr().err
    for argv in ([], ["bench", "--episodes", "3"], ["report", "--runs", "2"]):
        with pytest.raises(SystemExit):
            definition.main(argv)


def test_the_data_setting_is_recorded_at_its_default_when_asked_and_its_file_read_in_the_options_terms(tmp_path):
    from studies._common import data_setting, fps_setting, read_data_csv

    @dataclass(frozen=True)
    class DataConfig(StudyConfig):
        study: ClassVar[str] = "data_demo"
        data: str | None = data_setting("of anything", "the built-in data", omit_default=False)
        fps: float | None = fps_setting(omit_default=False)

    @dataclass(frozen=True)
    class OmittedConfig(StudyConfig):
        study: ClassVar[str] = "omitted_demo"
        data: str | None = data_setting("of anything", "the built-in data")
        fps: float | None = fps_setting()

    assert DataConfig().record()["data"] is None and DataConfig().record()["fps"] is None
    assert "data" not in OmittedConfig().record() and "fps" not in OmittedConfig().record()
    with pytest.raises(FileNotFoundError, match="data file '.*missing.csv' does not exist"):
        read_data_csv(tmp_path / "missing.csv")
    path = tmp_path / "nofps.csv"
    path.write_text("instance,frame,id,role,x,y\n1,0,S,herder,0,0\n1,0,m,follower,1,2\n")
    with pytest.raises(ValueError, match="nofps.csv' has no 'fps' column; give the frame rate with --fps"):
        read_data_csv(path)
    assert read_data_csv(path, fps=30.0)["1"].fps == 30.0
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")  # not a long CSV: forcefit's reader says so
    with pytest.raises(ValueError, match="is not a long CSV"):
        read_data_csv(tmp_path / "other.csv")
