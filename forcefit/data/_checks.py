"""Checks shared by the containers and the readers of :mod:`forcefit.data`.

Argument checks of the containers' fields (each error names the argument, what was expected and
what came; numbers through :mod:`forcefit.validation`), the name under which a reader's messages
cite its source, and the parser of a column of text cells into floats.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable, Sequence
from typing import IO, Any

import numpy as np

from forcefit._typing import FloatArray
from forcefit.validation import optional, positive_number

#: what the readers and writers take: a path or an open text buffer
PathOrBuffer = str | os.PathLike[str] | IO[str]


def check_body_length(body_length: Any, units: str) -> float | None:
    """One body length in ``units``: None, or a positive finite number unless ``units == "BL"``."""
    value = optional(positive_number)(body_length, "body_length")
    if value is not None and units == "BL":
        raise ValueError(
            f"body_length must be None when units is 'BL' (positions are already in body "
            f"lengths), got {body_length!r}"
        )
    return value


def check_ids(ids: Any, n_agents: int) -> tuple[str, ...]:
    """Unique agent labels as strings, one per agent; ``"0"``, ``"1"``, ... for None."""
    if ids is None:
        return tuple(str(i) for i in range(n_agents))
    if isinstance(ids, str) or not isinstance(ids, Iterable):
        raise ValueError(f"ids must be a sequence of {n_agents} labels, got {ids!r}")
    labels = tuple(str(i) for i in ids)
    if len(labels) != n_agents:
        raise ValueError(
            f"ids must have one label per agent: positions has {n_agents} agents, "
            f"got {len(labels)} ids {list(labels)}"
        )
    if len(set(labels)) != len(labels):
        duplicates = sorted(i for i, n in Counter(labels).items() if n > 1)
        raise ValueError(f"ids must be unique, got duplicates {duplicates}")
    return labels


def check_herder(herder: Any, ids: tuple[str, ...]) -> int | None:
    """The herder's index among ``ids`` from an id, an index or None."""
    if herder is None:
        return None
    if isinstance(herder, bool):
        raise TypeError(f"herder must be None, an id (str) or an index (int), got {herder!r}")
    if isinstance(herder, (int, np.integer)):
        index = int(herder)
        if not 0 <= index < len(ids):
            raise ValueError(
                f"herder index must be in [0, {len(ids)}) for {len(ids)} agents, got {index}"
            )
        return index
    if isinstance(herder, str):
        if herder not in ids:
            raise ValueError(f"herder {herder!r} is not among the ids {list(ids)}")
        return ids.index(herder)
    raise TypeError(f"herder must be None, an id (str) or an index (int), got {herder!r}")


def check_positions(positions: Any) -> FloatArray:
    """A float64 copy of ``positions``, of shape (n_frames, n_agents, 2) with both at least 1."""
    try:
        array = np.array(positions, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"positions must be a numeric array: {error}") from None
    if array.ndim != 3 or array.shape[-1] != 2:
        raise ValueError(f"positions must have shape (n_frames, n_agents, 2), got {array.shape}")
    if array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(
            f"positions must have at least one frame and one agent, got shape {array.shape}"
        )
    return array


def is_path(source: Any) -> bool:
    """Whether a reader's argument is a path (else a buffer or an object)."""
    return isinstance(source, (str, os.PathLike))


def source_name(source: Any, default: str, *, quoted: bool = False) -> str:
    """How a reader cites what it reads: the path as given, or an open file's ``name``, quoted
    with ``quoted`` (as error messages cite it); ``default`` (``"the CSV"``, ...) for a buffer
    without a name."""
    name = os.fspath(source) if is_path(source) else getattr(source, "name", None)
    if not isinstance(name, str) or not name:
        return default
    return repr(name) if quoted else name


def parse_numbers(
    cells: Sequence[str] | np.ndarray,
    column: str,
    lines: Sequence[int] | np.ndarray,
    *,
    blank_ok: bool = True,
) -> FloatArray:
    """Text cells to floats, exactly (Python's correctly rounded parser); an empty cell is NaN.

    Parameters
    ----------
    cells : sequence of str, shape (n_rows,)
        Stripped cells; ``""`` is a missing value.
    column : str
        The column as the messages name it (``"'x'"``, ``"x of 'mare 1'"``).
    lines : sequence of int, shape (n_rows,)
        The line of the file that holds each cell, for the messages.
    blank_ok : bool, default True
        Whether a cell may be empty.

    Returns
    -------
    ndarray of shape (n_rows,)

    Raises
    ------
    ValueError
        For a cell that is not a number, is infinite, or is empty when ``blank_ok`` is False,
        naming its line.
    """
    text = np.asarray(cells, dtype=object)
    blank = text == ""
    if not blank_ok and blank.any():
        row = int(np.flatnonzero(blank)[0])
        raise ValueError(f"column {column} must not be empty; line {lines[row]} has no value")
    filled = np.where(blank, "nan", text)
    try:
        numbers = filled.astype(np.float64)
    except (TypeError, ValueError):
        for row, cell in enumerate(filled):
            try:
                float(cell)
            except (TypeError, ValueError):
                raise ValueError(
                    f"column {column} must be numeric; line {lines[row]} has {cell!r}"
                ) from None
        raise
    infinite = np.isinf(numbers)
    if infinite.any():
        row = int(np.flatnonzero(infinite)[0])
        raise ValueError(
            f"column {column} must not contain inf (leave the cell empty for a missing "
            f"observation); line {lines[row]} has {text[row]!r}"
        )
    return numbers
