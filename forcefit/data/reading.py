"""What reading a file did to its rows: the record kept on the data, and the warning.

A reader that meets rows without a position (an empty ``x`` or ``y`` cell) or frames without a
row reads them as missing observations (NaN), which every fit then leaves out. It says so, once
per file, with a :class:`MissingDataWarning` that names the file, and keeps a :class:`ReadNote`
per instance, agent and kind of gap on the :class:`~forcefit.data.Trajectories` it returns.
``Trajectories.reading`` and ``TrajectorySet.reading`` give the notes as a tidy table (columns
:data:`READING_COLUMNS`), :attr:`forcefit.model.ForceModel.reading_` keeps the table of the data
a model was fitted to, and ``forcefit fit`` prints it. Data that were complete carry an empty
table.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import astuple, dataclass
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "READING_COLUMNS",
    "MissingDataWarning",
    "ReadNote",
    "describe_reading",
    "missing_notes",
    "reading_table",
    "warn_about_reading",
]

#: the columns of the reading table, the fields of :class:`ReadNote`
READING_COLUMNS: tuple[str, ...] = (
    "source",
    "instance",
    "id",
    "issue",
    "action",
    "rows",
    "frames",
    "first_frame",
    "last_frame",
    "longest_run",
)

#: the kinds of gap a reader records: issue -> (what it counts, what they have, in the singular
#: and the plural), and what the reader makes of them
_ISSUES = {
    "no position": ("row", "has no x or y value", "have no x or y value"),
    "no row": ("frame", "has no row in the file", "have no row in the file"),
}
_ACTIONS = {"no position": "read as missing (NaN)", "no row": "filled with NaN"}


def _count(n: int, unit: str) -> str:
    return f"{n} {unit}" if n == 1 else f"{n} {unit}s"


class MissingDataWarning(UserWarning):
    """A reader met rows without a position or frames without a row (read as NaN)."""


@dataclass(frozen=True)
class ReadNote:
    """One kind of gap of one agent in one instance of a file, as a reader met it.

    Attributes
    ----------
    source : str
        The file (as the reader was given it), or ``"the CSV"`` & co. for a buffer.
    instance, id : str
        The instance and the agent, as labelled in the file.
    issue : {"no position", "no row"}
        ``"no position"``: rows of the file whose ``x`` or ``y`` cell is empty (or NaN);
        ``"no row"``: frames of the instance for which the file has no row of the agent.
    action : str
        What the reader made of them (``"read as missing (NaN)"``, ``"filled with NaN"``).
    rows : int
        Rows of the file concerned (0 for ``"no row"``).
    frames : int
        Frames of the instance concerned.
    first_frame, last_frame : int
        The first and last of them, numbered as in the file.
    longest_run : int
        The longest run of consecutive frames among them.
    """

    source: str
    instance: str
    id: str
    issue: str
    action: str
    rows: int
    frames: int
    first_frame: int
    last_frame: int
    longest_run: int


def reading_table(notes: Iterable[ReadNote]) -> pd.DataFrame:
    """The notes as a tidy table, one row per note (columns :data:`READING_COLUMNS`)."""
    rows = [astuple(note) for note in dict.fromkeys(notes)]
    if not rows:  # complete data, the common case: a copy of one empty table
        return _empty_table().copy()
    return _table(rows)


def _table(rows: list[tuple[Any, ...]]) -> pd.DataFrame:
    table = pd.DataFrame(rows, columns=list(READING_COLUMNS))
    counts = ["rows", "frames", "first_frame", "last_frame", "longest_run"]
    return table.astype({c: np.int64 for c in counts})


@functools.cache
def _empty_table() -> pd.DataFrame:
    return _table([])


def _longest_run(frames: np.ndarray) -> int:
    breaks = np.flatnonzero(np.diff(frames) != 1)
    bounds = np.concatenate([[-1], breaks, [frames.size - 1]])
    return int(np.diff(bounds).max())


def missing_notes(
    source: str,
    instance: str,
    ids: Sequence[str],
    first_frame: int,
    no_position: np.ndarray,
    no_row: np.ndarray,
) -> tuple[ReadNote, ...]:
    """The notes of one instance read from a file.

    Parameters
    ----------
    source, instance : str
    ids : sequence of str, length n_agents
    first_frame : int
        The file's number of the instance's first frame.
    no_position : ndarray of bool, shape (n_frames, n_agents)
        Frames whose row in the file has no ``x`` or ``y`` value.
    no_row : ndarray of bool, shape (n_frames, n_agents)
        Frames for which the file has no row of the agent.

    Returns
    -------
    tuple of ReadNote
        Agent by agent, ``"no position"`` before ``"no row"``; empty when nothing is missing.
    """
    notes = []
    for agent in np.flatnonzero(no_position.any(axis=0) | no_row.any(axis=0)):
        for issue, mask in (("no position", no_position), ("no row", no_row)):
            frames = np.flatnonzero(mask[:, agent])
            if frames.size == 0:
                continue
            notes.append(
                ReadNote(
                    source=source,
                    instance=instance,
                    id=ids[agent],
                    issue=issue,
                    action=_ACTIONS[issue],
                    rows=int(frames.size) if issue == "no position" else 0,
                    frames=int(frames.size),
                    first_frame=first_frame + int(frames[0]),
                    last_frame=first_frame + int(frames[-1]),
                    longest_run=_longest_run(frames),
                )
            )
    return tuple(notes)


def describe_reading(table: pd.DataFrame, most: int = 3) -> str:
    """What a reading table says, in a few sentences (``""`` for an empty table).

    Parameters
    ----------
    table : DataFrame
        A reading table (``TrajectorySet.reading``, ``ForceModel.reading_``).
    most : int, default 3
        How many (instance, id) pairs to name per file and kind of gap.

    Examples
    --------
    >>> note = ReadNote("tracks.csv", "1", "03", "no position", "read as missing (NaN)",
    ...                 rows=396, frames=396, first_frame=100, last_frame=495, longest_run=396)
    >>> print(describe_reading(reading_table([note])))  # doctest: +NORMALIZE_WHITESPACE
    tracks.csv: 396 rows have no x or y value (an empty cell or NaN), read as missing (NaN):
    instance '1', id '03', 396 rows at frames 100-495 (one run). A fit leaves out every frame
    that needs a missing position (forcefit.preprocess.fill_gaps interpolates short gaps); the
    data's reading table lists what reading did.
    """
    parts = []
    for source, of_source in table.groupby("source", sort=False):
        sentences = []
        for issue, group in of_source.groupby("issue", sort=False):
            unit, one, many = _ISSUES[str(issue)]
            total = int(group[f"{unit}s"].sum())
            where = []
            for r in group.head(most).itertuples():
                n = int(getattr(r, f"{unit}s"))
                span = (
                    f"frame {r.first_frame}"
                    if r.first_frame == r.last_frame
                    else f"frames {r.first_frame}-{r.last_frame}"
                )
                run = ""
                if n > 1:
                    run = " (one run)" if r.longest_run == n else f" (longest run {r.longest_run})"
                where.append(
                    f"instance {r.instance!r}, id {r.id!r}, {_count(n, unit)} at {span}{run}"
                )
            if len(group) > most:
                where.append(f"{len(group) - most} more")
            blank = " (an empty cell or NaN)" if issue == "no position" else ""
            sentences.append(
                f"{_count(total, unit)} {one if total == 1 else many}{blank}, "
                f"{group['action'].iloc[0]}: " + "; ".join(where)
            )
        parts.append(f"{source}: " + ". ".join(sentences) + ".")
    if not parts:
        return ""
    return (
        " ".join(parts)
        + " A fit leaves out every frame that needs a missing position "
        "(forcefit.preprocess.fill_gaps interpolates short gaps); the data's reading table lists "
        "what reading did."
    )


def warn_about_reading(table: pd.DataFrame, stacklevel: int = 3) -> None:
    """Warn (:class:`MissingDataWarning`) with :func:`describe_reading`, unless ``table`` is
    empty; ``stacklevel`` 3 points at the caller of the reader that calls this."""
    if len(table):
        warnings.warn(describe_reading(table), MissingDataWarning, stacklevel=stacklevel)
