"""The Config convention: a frozen dataclass whose fields carry their help, quick value and check.

Every field of a study's Config is a :func:`setting`: its default, the help of its command-line
option, its value in quick mode, its checker and, where the defaults do not fit, its option's
name, metavar, choices and ``nargs``. :class:`StudyConfig` holds the fields every study has
(``out``, ``quick``, ``n_jobs``, ``verbose``) and the generic methods: :meth:`~StudyConfig.effective`
applies the quick values, :meth:`~StudyConfig.validate` runs the checkers (then the study's own
:meth:`~StudyConfig.check` of rules between settings), :meth:`~StudyConfig.record` is the
configuration as ``summary.json`` records it.

>>> from dataclasses import dataclass
>>> from typing import ClassVar
>>> from studies._common import StudyConfig, at_most, positive_int, setting
>>> @dataclass(frozen=True)
... class DemoConfig(StudyConfig):
...     study: ClassVar[str] = "demo"
...     episodes: int = setting(125, help="episodes per flock size", quick=at_most(25),
...                             check=positive_int)
>>> DemoConfig().out
'results/demo'
>>> DemoConfig(quick=True).effective().episodes
25
>>> DemoConfig(episodes=0).validate()
Traceback (most recent call last):
...
ValueError: episodes must be a positive integer, got 0
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Self

from studies._common.checks import items_of, nonzero_int, one_of, optional, positive_number
from studies._common.output import json_ready
from studies._common.progress import log

if TYPE_CHECKING:
    from forcefit.data import TrajectorySet

#: the key of a field's :class:`Setting` in its ``dataclasses.field`` metadata
METADATA_KEY = "studies.setting"


class _NotQuick:
    def __repr__(self) -> str:
        return "no quick value"


#: the ``quick`` of a setting that quick mode leaves alone
NOT_QUICK: Any = _NotQuick()


@dataclass(frozen=True)
class Setting:
    """What a Config field says about itself (see :func:`setting`)."""

    help: str
    quick: Any = NOT_QUICK
    check: Callable[[Any, str], Any] | None = None
    choices: tuple[Any, ...] | None = None
    option: str | None = None
    metavar: str | None = None
    nargs: str | None = None
    parse: Callable[[str], Any] | None = None
    omit_default: bool = False


def setting(
    default: Any,
    *,
    help: str,
    quick: Any = NOT_QUICK,
    check: Callable[[Any, str], Any] | None = None,
    choices: Sequence[Any] | None = None,
    option: str | None = None,
    metavar: str | None = None,
    nargs: str | None = None,
    parse: Callable[[str], Any] | None = None,
    omit_default: bool = False,
) -> Any:
    """A Config field that carries its help text, quick value and checker.

    Parameters
    ----------
    default : immutable value
        The default (a tuple, not a list, for sequences).
    help : str
        The help of its command-line option; "(default ...)" is added unless it says "default".
    quick : value or callable, optional
        Its value in quick mode. A value replaces the default (a setting given another value
        keeps it); a callable, such as :func:`at_most`, maps whatever value the field holds. The
        ``quick`` field's own ``quick`` says whether ``quick`` stays True in the effective
        configuration (set it when ``run`` reads ``config.quick``, to choose smaller data say);
        by default the quick values say everything and ``quick`` becomes False.
    check : callable, optional
        ``check(value, name)`` raising ValueError (:mod:`studies._common.checks`, the checkers
        of :mod:`forcefit.validation`).
    choices : sequence, optional
        The allowed values (of every item, for a tuple); checked too.
    option : str, optional
        The option's name, default ``--<field-name>`` with dashes; for a bool, the switch that
        sets the opposite of the default (default ``--<name>`` or ``--no-<name>``).
    metavar : str, optional
        Default: the option's name in capitals, as argparse names it.
    nargs : str, optional
        ``"+"`` for tuples by default; ``"*"`` where an empty tuple is allowed.
    parse : callable, optional
        Converts the option's one string to the value (comma-separated lists, say).
    omit_default : bool, default False
        Leave the field out of :meth:`StudyConfig.record` (``summary.json``, cache keys) while it
        holds its default: for settings such as ``data`` whose default changes no number.
    """
    if isinstance(default, list | dict | set):
        raise TypeError(f"the default of a setting must be immutable (a tuple for a sequence), got {default!r}")
    meta = Setting(
        help=help, quick=quick, check=check, choices=None if choices is None else tuple(choices),
        option=option, metavar=metavar, nargs=nargs, parse=parse, omit_default=omit_default,
    )
    return field(default=default, metadata={METADATA_KEY: meta})


def data_setting(what: str, instead: str, omit_default: bool = True) -> Any:
    """The ``data`` setting of a study that fits data: a long CSV (:func:`forcefit.data.read_csv`).

    ``what`` says what the file must hold, ``instead`` what the study fits without it; the
    setting is left out of the record at its default (None) unless ``omit_default`` is False
    (a study that recorded ``data: null`` before it took the setting from here). Read the file
    with :func:`read_data_csv`.
    """
    return setting(None, metavar="FILE.csv", omit_default=omit_default,
                   help=f"long CSV instance,frame,id,role,x,y[,fps] {what} (default: {instead})")


def fps_setting(omit_default: bool = True) -> Any:
    """The ``fps`` setting beside :func:`data_setting`: the frame rate of a CSV without an fps column."""
    return setting(None, check=optional(positive_number), omit_default=omit_default,
                   help="frame rate of a --data CSV without an fps column")


def read_data_csv(path: str | Path, fps: float | None = None) -> TrajectorySet:
    """The ``data`` file of a study (:func:`forcefit.data.read_csv`), refused in the options' terms.

    Raises
    ------
    FileNotFoundError
        When there is no file at ``path``.
    ValueError
        When the file's header has the long CSV's columns but no ``fps`` and ``fps`` is None
        ("give the frame rate with --fps"), and every error of :func:`~forcefit.data.read_csv`.
    """
    from forcefit.data import CSV_COLUMNS, read_csv

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"data file {str(path)!r} does not exist")
    if fps is None:
        with path.open(encoding="utf-8", errors="replace") as file:
            header = [column.strip() for column in file.readline().split(",")]
        if set(CSV_COLUMNS) <= set(header) and "fps" not in header:
            raise ValueError(f"{str(path)!r} has no 'fps' column; give the frame rate with --fps")
    return read_csv(path, fps=fps)


class at_most:
    """A quick value: the field's value, but at most ``limit``."""

    def __init__(self, limit: Any) -> None:
        self.limit = limit

    def __call__(self, value: Any) -> Any:
        return min(value, self.limit)

    def __repr__(self) -> str:
        return f"at most {self.limit}"


class first:
    """A quick value: the first ``n`` items of the field's sequence."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __call__(self, value: Sequence[Any]) -> Any:
        return value[: self.n]

    def __repr__(self) -> str:
        return f"the first {self.n}"


#: the common fields that lead and close a study's settings (command line and records)
_HEAD = ("out", "quick")
_TAIL = ("n_jobs", "verbose")


def settings(cls: type) -> list[tuple[dataclasses.Field[Any], Setting]]:
    """The fields of a settings dataclass with their :class:`Setting`, in presentation order.

    For a :class:`StudyConfig`: ``out`` and ``quick``, the study's own fields as declared, then
    ``n_jobs`` and ``verbose``; for any other dataclass of settings, as declared.

    Raises
    ------
    TypeError
        A field that is not a :func:`setting`.
    """
    found = []
    for f in fields(cls):
        meta = f.metadata.get(METADATA_KEY)
        if not isinstance(meta, Setting):
            raise TypeError(f"field {f.name!r} of {cls.__name__} must be a studies._common.setting(...)")
        found.append((f, meta))
    if issubclass(cls, StudyConfig):
        rank = {name: k for k, name in enumerate(_HEAD)} | {name: 10**6 + k for k, name in enumerate(_TAIL)}
        found.sort(key=lambda pair: rank.get(pair[0].name, len(_HEAD)))
    return found


def default_of(f: dataclasses.Field[Any]) -> Any:
    """A field's default value."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise TypeError(f"field {f.name!r} has no default")


def _checks(meta: Setting, value: Any) -> list[Callable[[Any, str], Any]]:
    found: list[Callable[[Any, str], Any]] = []
    if meta.check is not None:
        found.append(meta.check)
    if meta.choices is not None:
        sequence = isinstance(value, tuple | list)
        found.append(items_of(meta.choices, empty=meta.nargs == "*") if sequence else one_of(meta.choices))
    return found


def check_settings(values: Any) -> None:
    """Run the checker and the choices of every setting of a settings dataclass instance.

    :meth:`StudyConfig.validate` runs them for a study's Config; the command line runs them for
    a :class:`~studies._common.Mode`'s settings.

    Raises
    ------
    ValueError
        Naming the setting that is out of range, what it must be and what it is.
    """
    for f, meta in settings(type(values)):
        value = getattr(values, f.name)
        for check in _checks(meta, value):
            check(value, f.name)


@dataclass(frozen=True)
class StudyConfig:
    """The settings every study has; a study's Config subclasses it (frozen) and adds its own.

    Parameters
    ----------
    out : str or Path, default "results/<study>"
        Directory of the study's files (created).
    quick : bool, default False
        Quick mode: the fields' quick values (:meth:`effective`).
    n_jobs : int, default 1
        joblib workers of the study's sweeps (the numbers do not depend on it).
    verbose : bool, default True
        Print progress.
    """

    #: the study's name: ``python -m studies.<study>``, ``results/<study>``, ``[<study>]`` in messages
    study: ClassVar[str] = "study"

    out: str | Path | None = setting(None, metavar="DIR", help="directory of the study's files, created")
    quick: bool = setting(False, help="quick mode, for tests and demonstrations")
    n_jobs: int = setting(1, check=nonzero_int, help="joblib workers; the numbers do not depend on them")
    verbose: bool = setting(True, option="--quiet", help="do not print progress")

    def __post_init__(self) -> None:
        if self.out is None:
            object.__setattr__(self, "out", f"results/{self.study}")

    @classmethod
    def resolve(cls, config: Self | None = None) -> Self:
        """The effective configuration of ``config`` (default: ``cls()``), checked."""
        if config is None:
            config = cls()
        if not isinstance(config, cls):
            raise TypeError(f"config must be a {cls.__name__}, got {type(config).__name__}")
        return config.effective()

    def effective(self) -> Self:
        """The settings actually run: checked, and in quick mode with the fields' quick values.

        The result no longer depends on ``quick`` unless the ``quick`` setting says it stays
        (see :func:`setting`); applying it twice gives the same settings.

        Raises
        ------
        ValueError
            Naming the setting that is out of range.
        """
        self.validate()
        if not self.quick:
            return self
        changes: dict[str, Any] = {}
        for f, meta in settings(type(self)):
            if f.name == "quick" or meta.quick is NOT_QUICK:
                continue
            value = getattr(self, f.name)
            if callable(meta.quick):
                changes[f.name] = meta.quick(value)
            elif value == default_of(f):
                changes[f.name] = meta.quick
        keep = next(meta for f, meta in settings(type(self)) if f.name == "quick").quick is True
        config = replace(self, quick=keep, **changes)
        config.validate()
        return config

    def validate(self) -> None:
        """Run every field's checker and choices, then :meth:`check`.

        Raises
        ------
        ValueError
            Naming the setting that is out of range, what it must be and what it is.
        """
        check_settings(self)
        self.check()

    def check(self) -> None:
        """The study's rules between settings (none here); raise ValueError naming the setting."""

    def log(self, message: str) -> None:
        """Report ``[<study>] message`` when ``verbose`` (:func:`studies._common.log`)."""
        log(self.study, self.verbose, message)

    def record(self) -> dict[str, Any]:
        """The configuration as ``summary.json`` records it: JSON-ready, in presentation order.

        ``out``, ``n_jobs`` and ``verbose`` are in it; :func:`write_summary` moves them to
        ``run.json``. Settings made with ``omit_default=True`` are left out at their defaults.
        """
        out = {}
        for f, meta in settings(type(self)):
            value = getattr(self, f.name)
            if meta.omit_default and value == default_of(f):
                continue
            out[f.name] = json_ready(value)
        return out


__all__ = [
    "NOT_QUICK",
    "Setting",
    "StudyConfig",
    "at_most",
    "check_settings",
    "data_setting",
    "default_of",
    "first",
    "fps_setting",
    "read_data_csv",
    "setting",
    "settings",
]
