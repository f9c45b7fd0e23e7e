"""Command-line options made from settings dataclasses, and back.

:func:`add_arguments` turns the :func:`~studies._common.setting` fields of a dataclass into
options (a bool into a switch that sets the opposite of its default, a tuple into ``nargs="+"``,
the element type from the annotation); :func:`from_arguments` turns the parsed options back into
the dataclass. A study's whole command line (:func:`studies._common.study.build_parser`) is its
Config's options and those of its :class:`Mode` s.
"""

from __future__ import annotations

import argparse
import types
from collections.abc import Callable
from dataclasses import Field, dataclass
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

from studies._common.config import NOT_QUICK, Setting, settings


@dataclass(frozen=True)
class Mode:
    """Something a study's command line does instead of running the study.

    ``--<name>`` selects it; the options of ``settings`` (a frozen dataclass of
    :func:`~studies._common.setting` fields) are listed in a group titled ``name``, and
    ``run(settings, config)`` is called with them, checked, and the study's Config of the same
    command line (its ``verbose``, say). A ValueError it raises is refused as the study's own.
    In a command line of :class:`Commands` the mode is the subcommand ``name`` instead, with
    the options of ``settings`` only, and ``config`` is the Config's defaults.
    """

    name: str
    help: str
    settings: type
    run: Callable[[Any, Any], Any]


@dataclass(frozen=True)
class Commands:
    """A command line of subcommands: ``python -m studies.<name> <command> [options]``.

    The subcommand ``study`` runs the study with the Config's options; every :class:`Mode` is
    the subcommand of its name, with its settings' options (instead of a ``--<name>`` switch).

    Parameters
    ----------
    study : str
        The subcommand that runs the study.
    help : str
        Its line in ``--help``.
    metavar : str, default "COMMAND"
        How ``--help`` names the subcommand.
    """

    study: str
    help: str
    metavar: str = "COMMAND"


def value_type(hint: Any) -> tuple[type, bool]:
    """``(type of one command-line value, whether the field is a tuple)`` of an annotation."""
    origin = get_origin(hint)
    if origin in (Union, types.UnionType):
        members = [a for a in get_args(hint) if a is not type(None)]
        for member in members:
            if get_origin(member) is tuple:
                return value_type(member)
        for kind in (bool, int, float, str):
            if kind in members:
                return kind, False
        if Path in members:
            return str, False
    elif origin is tuple:
        return value_type(get_args(hint)[0])[0], True
    elif hint is Path:
        return str, False
    elif hint in (bool, int, float, str):
        return hint, False
    raise TypeError(f"a setting of type {hint!r} cannot be a command-line option")


def _shown(value: Any) -> str:
    if isinstance(value, tuple | list):
        return " ".join(_shown(v) for v in value) if value else "none"
    return format(value, "g") if isinstance(value, float) else str(value)


def option_of(f: Field[Any], meta: Setting, default: Any, hint: Any) -> str:
    """The option string of a field (``--no-<name>`` for a bool that defaults to True)."""
    if meta.option is not None:
        return meta.option
    dashed = f.name.replace("_", "-")
    kind, many = value_type(hint)
    return f"--no-{dashed}" if kind is bool and not many and default else f"--{dashed}"


def _help(meta: Setting, default: Any, switch: bool) -> str:
    text = meta.help
    if not switch and default is not None and "(default" not in text:
        text += f" (default {_shown(default)})"
    return text.replace("%", "%%")


def add_arguments(target: argparse.ArgumentParser | argparse._ArgumentGroup, cls: type) -> None:
    """Add an option for every setting of the dataclass ``cls`` to a parser or argument group.

    The options' defaults are those of ``cls()``; the destination of each is its field's name.
    """
    hints = get_type_hints(cls)
    defaults = cls()
    pairs = settings(cls)
    quick_values = []
    for f, meta in pairs:
        if f.name != "quick" and meta.quick is not NOT_QUICK:
            default = getattr(defaults, f.name)
            option = option_of(f, meta, default, hints[f.name])
            kind, many = value_type(hints[f.name])
            if kind is bool and not many and not callable(meta.quick):
                if meta.quick != default:
                    quick_values.append(option)  # the switch that quick mode throws
                continue
            shown = repr(meta.quick) if callable(meta.quick) else _shown(meta.quick)
            quick_values.append(f"{option} {shown}")
    for f, meta in pairs:
        default = getattr(defaults, f.name)
        kind, many = value_type(hints[f.name])
        option = option_of(f, meta, default, hints[f.name])
        if kind is bool and not many:
            text = meta.help + (f" ({', '.join(quick_values)})" if f.name == "quick" and quick_values else "")
            target.add_argument(option, dest=f.name, action="store_const", const=not default, default=default,
                                help=_help(Setting(help=text), None, switch=True))
            continue
        kwargs: dict[str, Any] = {"dest": f.name, "default": default, "type": meta.parse or kind,
                                  "help": _help(meta, default, switch=False)}
        nargs = meta.nargs if meta.nargs is not None else ("+" if many and meta.parse is None else None)
        if nargs is not None:
            kwargs["nargs"] = nargs
        if meta.choices is not None:
            kwargs["choices"] = meta.choices
        kwargs["metavar"] = meta.metavar or (None if meta.choices else option.lstrip("-").replace("-", "_").upper())
        target.add_argument(option, **kwargs)


def from_arguments(cls: type, arguments: argparse.Namespace) -> Any:
    """The dataclass ``cls`` made from parsed options (lists become tuples)."""
    values = {}
    for f, _ in settings(cls):
        value = getattr(arguments, f.name)
        values[f.name] = tuple(value) if isinstance(value, list) else value
    return cls(**values)


__all__ = ["Commands", "Mode", "add_arguments", "from_arguments", "option_of", "value_type"]
