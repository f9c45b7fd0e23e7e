"""The toolkit's own file format: the long CSV, one row per agent per frame.

::

    instance,frame,id,role,x,y,fps
    1,0,S,herder,0.0,0.0,30.0
    1,0,03,follower,4.5,-1.25,30.0
    1,1,S,herder,0.02,0.0,30.0

Ids and instance labels are strings (``"03"`` stays ``"03"``); a frame missing for an agent, or
a row without ``x`` or ``y``, is a missing observation (NaN), which :func:`read_csv` reports
(:mod:`forcefit.data.reading`). :func:`write_csv` writes what :func:`read_csv` reads, exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from forcefit._typing import IntArray
from forcefit.data._checks import PathOrBuffer, parse_numbers, source_name
from forcefit.data.reading import missing_notes, warn_about_reading
from forcefit.data.trajectories import (
    LONG_COLUMNS,
    Trajectories,
    TrajectorySet,
    register_format_functions,
)
from forcefit.validation import positive_number

__all__ = ["CSV_COLUMNS", "read_csv", "write_csv"]

#: the required columns of the long CSV format, in the order :func:`write_csv` writes them (the
#: file is the containers' long table, :meth:`TrajectorySet.to_dataframe`)
CSV_COLUMNS: tuple[str, ...] = LONG_COLUMNS[:6]
_OPTIONAL_COLUMNS = LONG_COLUMNS[6:]
_ROLES = ("herder", "follower")
_LABEL_COLUMNS = ("instance", "id", "role", "units")


def write_csv(trajectory_set: TrajectorySet | Trajectories, path_or_buffer: PathOrBuffer) -> None:
    """Write instances to the long CSV format that :func:`read_csv` reads.

    Columns ``instance, frame, id, role, x, y, fps``, plus ``units`` when some instance is not in
    body lengths and ``body_length`` when some instance has one. Rows are written agent by
    agent; frames are numbered from 0 in every instance. Rows whose position is NaN are left out
    (they come back as NaN), except the few rows with empty x and y that keep an agent that is
    never observed, and an instance's first and last frame, in the file. Floats are written with
    the shortest representation that reads back to the same number, so that
    ``read_csv(write_csv(ts))`` equals ``ts`` exactly.

    Parameters
    ----------
    trajectory_set : TrajectorySet or Trajectories
    path_or_buffer : str, path or text buffer
    """
    if isinstance(trajectory_set, Trajectories):
        trajectory_set = TrajectorySet([trajectory_set])
    if not isinstance(trajectory_set, TrajectorySet):
        raise TypeError(
            f"trajectory_set must be a TrajectorySet or Trajectories, got "
            f"{type(trajectory_set).__name__}"
        )
    columns = list(CSV_COLUMNS) + ["fps"]
    if any(t.units != "BL" for t in trajectory_set):
        columns.append("units")
    if any(t.body_length is not None for t in trajectory_set):
        columns.append("body_length")
    if len(trajectory_set):
        kept = np.concatenate([_written_rows(t) for t in trajectory_set])
        out = trajectory_set.to_dataframe().loc[kept, columns]
    else:
        out = pd.DataFrame({c: [] for c in columns})
    # pandas writes floats with repr(), the shortest string that parses back to the same double
    out.to_csv(path_or_buffer, index=False, na_rep="", lineterminator="\n")


def _written_rows(t: Trajectories) -> np.ndarray:
    """Which rows of the instance's long table (agent by agent) :func:`write_csv` writes."""
    observed = np.isfinite(t.positions).any(axis=2)  # (n_frames, n_agents)
    keep = observed.copy()
    never = ~observed.any(axis=0)
    keep[0, never] = True  # an agent that is never observed keeps one empty row
    for frame in (0, t.n_frames - 1):  # the instance keeps its first and last frame
        if not keep[frame].any():
            keep[frame, 0] = True
    return keep.T.reshape(-1)


def _constant_per_instance(
    values: np.ndarray, codes: IntArray, labels: Sequence[str], column: str
) -> list[Any]:
    series = pd.Series(values)
    counts = series.groupby(codes).nunique(dropna=False)
    bad = counts.index[counts.to_numpy() > 1]
    if len(bad):
        k = int(bad[0])
        found = sorted({str(v) for v in values[codes == k]})
        raise ValueError(
            f"column {column!r} must be constant within an instance; instance {labels[k]!r} "
            f"has {found}"
        )
    first = series.groupby(codes).first()
    return [first[k] for k in range(len(labels))]


def _read_table(path_or_buffer: PathOrBuffer, cited: str) -> pd.DataFrame:
    """The file as a table of stripped-header text columns; errors say it is not a long CSV."""
    expected = f"{cited} is not a long CSV ({','.join(CSV_COLUMNS)})"
    try:
        table = pd.read_csv(
            path_or_buffer, dtype=str, keep_default_na=False, skipinitialspace=True
        )
    except UnicodeDecodeError as error:
        raise ValueError(f"{expected}: it is not UTF-8 text ({error})") from None
    except pd.errors.EmptyDataError:
        raise ValueError(f"{expected}: it is empty") from None
    except pd.errors.ParserError as error:
        raise ValueError(f"{expected}: its rows do not split into the columns ({error})") from None
    table.columns = [str(c).strip() for c in table.columns]
    missing = [c for c in CSV_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(
            f"{expected}: missing the columns {missing} (optional: "
            f"{', '.join(_OPTIONAL_COLUMNS)}); got the columns {list(table.columns)}"
        )
    if len(table) == 0:
        raise ValueError(f"{cited} has a header but no rows")
    return table


def read_csv(
    path_or_buffer: PathOrBuffer, fps: float | None = None, units: str | None = None
) -> TrajectorySet:
    """Read the long CSV format: one row per agent per frame.

    Columns (any order, extra columns ignored):

    ``instance``
        Label of the herding instance (read as a string).
    ``frame``
        Integer frame number; frames are counted from the smallest one of each instance, and a
        frame missing for an agent is a missing observation (NaN).
    ``id``
        The agent's label, read as a string, so that ``03`` stays ``"03"``. Agents keep the order
        in which they first appear in their instance.
    ``role``
        ``herder`` or ``follower`` (any case); at most one herder per instance, and an id keeps
        its role within an instance. (An id may be a herder in one instance and a follower in
        another.)
    ``x``, ``y``
        Position; an empty cell is a missing observation, inf is an error.
    ``fps`` (optional)
        Frame rate, constant within an instance. Without this column, the ``fps`` argument is
        required.
    ``units``, ``body_length`` (optional)
        As written by :func:`write_csv` for instances not in body lengths.

    Rows without ``x`` or ``y`` and frames without a row become missing observations (NaN),
    which every fit leaves out. When there are any, a
    :class:`~forcefit.data.reading.MissingDataWarning` names the file and says how many rows
    and frames, of which agents, and each instance keeps the record in its ``reading`` table
    (``TrajectorySet.reading``; empty for a complete file).

    Parameters
    ----------
    path_or_buffer : str, path or text buffer
    fps : float, optional
        Frame rate of every instance when the file has no ``fps`` column. When the file has one,
        a different value here is an error.
    units : str, optional
        Length unit of every instance when the file has no ``units`` column; default ``"BL"``.

    Returns
    -------
    TrajectorySet
        Instances in order of first appearance.

    Raises
    ------
    ValueError
        When the file is not a long CSV (binary, not UTF-8, without the columns) or a value in
        it is wrong; the message names the file (``"the CSV"`` for a buffer without a name) and,
        for a value, its line.

    Examples
    --------
    >>> import io
    >>> text = "instance,frame,id,role,x,y\\n1,0,S,herder,0,0\\n1,0,03,follower,1,2\\n"
    >>> ts = read_csv(io.StringIO(text), fps=30)
    >>> ts["1"].ids, ts["1"].herder_id
    (('S', '03'), 'S')
    >>> ts.reading.empty  # nothing was missing
    True
    """
    source = source_name(path_or_buffer, "the CSV")
    cited = source_name(path_or_buffer, "the CSV", quoted=True)
    table = _read_table(path_or_buffer, cited)
    try:
        data = TrajectorySet(_instances(table, source, fps, units))
    except ValueError as error:
        raise ValueError(f"{cited}: {error}") from None
    warn_about_reading(data.reading)
    return data


def _instances(
    table: pd.DataFrame, source: str, fps: float | None, units: str | None
) -> list[Trajectories]:
    lines = np.arange(len(table)) + 2  # the header is line 1
    # labels lose surrounding whitespace; numbers are parsed by float(), which ignores it
    text: dict[str, np.ndarray] = {}
    for c in table.columns:
        if c in _LABEL_COLUMNS:
            text[c] = np.char.strip(table[c].to_numpy(dtype=str)).astype(object)
        else:
            text[c] = table[c].to_numpy(dtype=object)

    roles = np.char.lower(text["role"].astype(str))
    unknown = ~np.isin(roles, _ROLES)
    if unknown.any():
        row = int(np.flatnonzero(unknown)[0])
        values = sorted(set(text["role"][unknown]))
        raise ValueError(
            f"column 'role' must be 'herder' or 'follower', got {values} (first at line "
            f"{lines[row]})"
        )
    frames = parse_numbers(text["frame"], "'frame'", lines, blank_ok=False)
    not_integer = ~np.isfinite(frames) | (frames != np.round(frames))
    if not_integer.any():
        row = int(np.flatnonzero(not_integer)[0])
        raise ValueError(
            f"column 'frame' must hold integers; line {lines[row]} has {text['frame'][row]!r}"
        )
    frame_numbers = frames.astype(np.int64)
    x = parse_numbers(text["x"], "'x'", lines)
    y = parse_numbers(text["y"], "'y'", lines)

    key = pd.DataFrame({"instance": text["instance"], "frame": frame_numbers, "id": text["id"]})
    duplicated = key.duplicated(keep="first").to_numpy()
    if duplicated.any():
        row = int(np.flatnonzero(duplicated)[0])
        raise ValueError(
            f"duplicate rows for instance {text['instance'][row]!r}, frame "
            f"{frame_numbers[row]}, id {text['id'][row]!r} (line {lines[row]} repeats an "
            f"earlier line)"
        )

    codes, labels_index = pd.factorize(text["instance"], sort=False)
    labels = [str(v) for v in labels_index]

    role_table = pd.DataFrame({"code": codes, "id": text["id"], "role": roles})
    n_roles = role_table.groupby(["code", "id"], sort=False)["role"].nunique()
    changed = n_roles[n_roles > 1]
    if len(changed):
        code, agent = changed.index[0]
        raise ValueError(
            f"id {agent!r} changes role within instance {labels[int(code)]!r}: it is both "
            f"herder and follower"
        )
    herder_rows = role_table[role_table["role"] == "herder"]
    n_herders = herder_rows.groupby("code")["id"].nunique()
    several = n_herders[n_herders > 1]
    if len(several):
        code = int(several.index[0])
        names = list(dict.fromkeys(herder_rows.loc[herder_rows["code"] == code, "id"]))
        raise ValueError(
            f"instance {labels[code]!r} has more than one herder: {names}; an instance has at "
            f"most one"
        )

    if "fps" in text:
        fps_values = parse_numbers(text["fps"], "'fps'", lines, blank_ok=False)
        per_fps = _constant_per_instance(fps_values, codes, labels, "fps")
        for label, value in zip(labels, per_fps, strict=True):
            positive_number(value, f"fps of instance {label!r}")
            if fps is not None and positive_number(fps, "fps") != value:
                raise ValueError(
                    f"fps={fps!r} disagrees with the file's fps column ({value!r} for instance "
                    f"{label!r}); leave fps out to use the column"
                )
    else:
        if fps is None:
            raise ValueError(
                "fps is required: the CSV has no 'fps' column, so pass the frame rate, e.g. "
                "read_csv(path, fps=30)"
            )
        per_fps = [positive_number(fps, "fps")] * len(labels)
    if "units" in text:
        per_units = _constant_per_instance(text["units"], codes, labels, "units")
        if units is not None:
            bad = [lab for lab, u in zip(labels, per_units, strict=True) if u != units]
            if bad:
                raise ValueError(
                    f"units={units!r} disagrees with the file's units column for instances {bad}"
                )
    else:
        per_units = [units if units is not None else "BL"] * len(labels)
    if "body_length" in text:
        bl_values = parse_numbers(text["body_length"], "'body_length'", lines)
        per_bl = _constant_per_instance(bl_values, codes, labels, "body_length")
        per_bl = [None if not np.isfinite(v) else float(v) for v in per_bl]
    else:
        per_bl = [None] * len(labels)

    order = np.argsort(codes, kind="stable")
    bounds = np.searchsorted(codes[order], np.arange(len(labels) + 1))
    instances = []
    for k, label in enumerate(labels):
        rows = order[bounds[k] : bounds[k + 1]]
        agent_codes, agent_ids = pd.factorize(text["id"][rows], sort=False)
        ids = [str(a) for a in agent_ids]
        first = int(frame_numbers[rows].min())
        local = frame_numbers[rows] - first
        shape = (int(local.max()) + 1, len(ids))
        positions = np.full((*shape, 2), np.nan)
        positions[local, agent_codes, 0] = x[rows]
        positions[local, agent_codes, 1] = y[rows]
        has_row = np.zeros(shape, dtype=bool)
        has_row[local, agent_codes] = True
        notes = missing_notes(
            source,
            label,
            ids,
            first,
            no_position=has_row & ~np.isfinite(positions).all(axis=2),
            no_row=~has_row,
        )
        herders = rows[roles[rows] == "herder"]
        herder = str(text["id"][herders[0]]) if len(herders) else None
        instances.append(
            Trajectories(
                positions,
                per_fps[k],
                ids=ids,
                herder=herder,
                instance=label,
                units=str(per_units[k]),
                body_length=per_bl[k],
                reading=notes,
            )
        )
    return instances


register_format_functions(read_csv, write_csv)
