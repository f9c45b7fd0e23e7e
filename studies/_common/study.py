"""One result type for every study, the start and finish of its ``run``, and its definition.

The definition is what a study's entry points (``main``, ``reproduce``) are generated from.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import pandas as pd

from studies._common.cli import Commands, Mode, add_arguments, from_arguments
from studies._common.config import StudyConfig, check_settings, settings
from studies._common.output import write_summary

#: a headline row of the combined report: (quantity, the thesis's number, ours)
HeadlineRow = tuple[str, str, str]


@dataclass
class Result:
    """What a study's ``run`` produced.

    Attributes
    ----------
    config : StudyConfig
        The settings run (:meth:`StudyConfig.effective`).
    out : Path
        The study's directory, holding every file.
    tables : dict of str to DataFrame
        The study's tables, by name (most also written as ``<name>.csv``).
    figures : dict of str to Path
        The saved figures, by name.
    summary : dict
        What went into ``summary.json`` and ``run.json`` together.
    seconds : float
        Wall time of the run.
    """

    config: StudyConfig
    out: Path
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Path] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0


class Clock:
    """The wall time since the clock was made: ``Clock()`` at the start of ``run``, ``clock()`` at its end."""

    def __init__(self) -> None:
        self.started = time.perf_counter()

    def __call__(self) -> float:
        return time.perf_counter() - self.started


def start(config_class: type[StudyConfig], config: StudyConfig | None) -> tuple[Any, Path, Clock]:
    """The beginning of every ``run``: the effective config, its directory (created) and a clock."""
    clock = Clock()
    config = config_class.resolve(config)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    return config, out, clock


#: a study's result type (:class:`Result` or a subclass of it)
ResultT = TypeVar("ResultT", bound=Result)


def finish(result: ResultT, summary: dict[str, Any], report: str, shown: Sequence[str] = ()) -> ResultT:
    """The end of every ``run``: ``summary.json``, ``run.json`` and ``report.md``, and the last line.

    Parameters
    ----------
    result : Result
        What the run produced; its ``summary`` becomes ``summary``, its ``seconds`` (the run's
        wall time, set before) go into the last line.
    summary : dict
        The run's summary, written with :func:`write_summary` into ``result.out``.
    report : str
        The text of ``report.md``.
    shown : sequence of str, default ()
        Texts (tables, say) printed on stdout when ``result.config.verbose``.

    Returns
    -------
    Result
        ``result``, after its last line ``[<study>] done in <seconds> s; files in <out>``
        (:meth:`StudyConfig.log`).
    """
    write_summary(result.out, summary)
    (Path(result.out) / "report.md").write_text(report)
    result.summary = summary
    if result.config.verbose:
        for text in shown:
            print(text)
    result.config.log(f"done in {result.seconds:.1f} s; files in {result.out}")
    return result


@dataclass(frozen=True)
class StudyDefinition:
    """A study as the command line and ``python -m studies reproduce`` see it.

    Parameters
    ----------
    config : type of StudyConfig
        The study's Config; its ``study`` names the study.
    run : callable
        ``run(config) -> Result``.
    headline_rows : callable
        ``headline_rows(summary) -> [(quantity, thesis, ours), ...]``: the rows of the combined
        report's table of the thesis's numbers beside ours (none when the summary lacks them).
    description : str
        One line for ``--help``.
    modes : tuple of Mode, default ()
        What else the command line does instead of ``run`` (``--benchmark``, say).
    quick_reproduction : mapping, optional
        Settings that ``reproduce(quick=True)`` runs instead of ``quick=True`` (the reduced
        thesis sizes of a study whose ``--quick`` is a smaller test version).
    refused : tuple of exception types, default (ValueError, FileNotFoundError)
        Errors of ``run`` that the command line reports as refused input (exit status 2).
    finish : callable, optional
        ``finish(result)``, called by the command line after a successful run (to print a
        headline, say).
    commands : Commands, optional
        A command line of subcommands (the study's and one per mode) instead of options and
        switches.
    """

    config: type[StudyConfig]
    run: Callable[[Any], Result]
    headline_rows: Callable[[dict[str, Any]], list[HeadlineRow]]
    description: str
    modes: tuple[Mode, ...] = ()
    quick_reproduction: Mapping[str, Any] | None = None
    refused: tuple[type[BaseException], ...] = (ValueError, FileNotFoundError)
    finish: Callable[[Any], None] | None = None
    commands: Commands | None = None

    @property
    def name(self) -> str:
        return self.config.study

    def reproduce(self, out: Path, quick: bool = False, n_jobs: int = 1, verbose: bool = True) -> Result:
        """The study as ``python -m studies reproduce`` runs it, into ``out / <name>``."""
        changes = dict(self.quick_reproduction) if quick and self.quick_reproduction is not None else {"quick": quick}
        return self.run(self.config(out=Path(out) / self.name, n_jobs=n_jobs, verbose=verbose, **changes))

    def parser(self) -> argparse.ArgumentParser:
        """The study's command line (:func:`build_parser`)."""
        return build_parser(self)

    def main(self, argv: Sequence[str] | None = None) -> int:
        """Command-line entry point; returns the exit status (2 on refused input)."""
        return run_command_line(self, argv)


#: where the parsed arguments of a command line of :class:`Commands` name the subcommand given
COMMAND = "_command"


def build_parser(definition: StudyDefinition) -> argparse.ArgumentParser:
    """The command line of ``python -m studies.<name>``: its Config's options, then its modes'.

    With ``definition.commands``, one subcommand per mode (first) and the study's, each with
    its own options.
    """
    parser = argparse.ArgumentParser(prog=f"python -m studies.{definition.name}",
                                     description=definition.description)
    commands = definition.commands
    if commands is not None:
        choices = parser.add_subparsers(dest=COMMAND, metavar=commands.metavar, required=True)
        for name, help, cls in [*((m.name, m.help, m.settings) for m in definition.modes),
                                (commands.study, commands.help, definition.config)]:
            add_arguments(choices.add_parser(name, help=help, description=help), cls)
        return parser
    add_arguments(parser, definition.config)
    names = [f.name for f, _ in settings(definition.config)]
    for mode in definition.modes:
        group = parser.add_argument_group(mode.name)
        group.add_argument(f"--{mode.name}", dest=mode.name, action="store_true", help=mode.help)
        add_arguments(group, mode.settings)
        names += [mode.name] + [f.name for f, _ in settings(mode.settings)]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise TypeError(f"the settings of study {definition.name!r} repeat the names {repeated}")
    return parser


def _message(error: BaseException) -> str:
    if isinstance(error, KeyError) and error.args:
        return str(error.args[0])
    return str(error)


def run_command_line(definition: StudyDefinition, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv``, make the Config and run the study (or the mode its switch or subcommand selects).

    Returns
    -------
    int
        0, or 2 when a setting is refused (an error of ``definition.refused``, printed as
        ``studies.<name>: error: <message>`` on stderr); argparse exits with 2 itself on
        options it cannot parse.
    """
    arguments = build_parser(definition).parse_args(argv)
    if definition.commands is not None:
        chosen = [m for m in definition.modes if m.name == getattr(arguments, COMMAND)]
    else:
        chosen = [m for m in definition.modes if getattr(arguments, m.name)]
    # a mode's subcommand has none of the Config's options: its config is the defaults
    commanded = bool(chosen) and definition.commands is not None
    config = definition.config() if commanded else from_arguments(definition.config, arguments)
    try:
        if chosen:
            mode_settings = from_arguments(chosen[0].settings, arguments)
            check_settings(mode_settings)
            chosen[0].run(mode_settings, config)
            return 0
        result = definition.run(config)
    except definition.refused as error:
        print(f"studies.{definition.name}: error: {_message(error)}", file=sys.stderr)
        return 2
    if definition.finish is not None:
        definition.finish(result)
    return 0


__all__ = ["Clock", "HeadlineRow", "Result", "StudyDefinition", "build_parser", "finish", "run_command_line", "start"]
