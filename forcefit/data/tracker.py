"""Data exports of Tracker (physlets.org/tracker), the video-analysis program the thesis tracked
its horses with, read by :func:`read_tracker`: a time column and, per tracked object, its
``x`` and ``y`` columns, in one of three layouts (see :func:`read_tracker`).
"""

from __future__ import annotations

import csv
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from forcefit._typing import FloatArray, IntArray
from forcefit.data._checks import (
    PathOrBuffer,
    check_ids,
    is_path,
    parse_numbers,
    source_name,
)
from forcefit.data.reading import missing_notes, warn_about_reading
from forcefit.data.trajectories import Trajectories, register_format_functions
from forcefit.validation import positive_number

__all__ = ["read_tracker"]

_DELIMITERS = ("\t", ";", ",")
_TIME_NAMES = ("t", "time")
_NUMBER = re.compile(r"^[+-]?(\d*)(?:\.(\d*))?(?:[eE]([+-]?\d+))?$")
_DECIMAL_COMMA = re.compile(r"^[+-]?\d*,\d+(?:[eE][+-]?\d+)?$")
_PREFIXED = re.compile(r"^([xy])_(.+)$", re.IGNORECASE)
_SUFFIXED = re.compile(r"^(.+)_([xy])$", re.IGNORECASE)


def _read_text(path_or_buffer: PathOrBuffer, cited: str) -> tuple[str, str | None]:
    """The export's text without a byte-order mark, and the file's stem (None for a buffer)."""
    try:
        if is_path(path_or_buffer):
            path = Path(path_or_buffer)
            return path.read_text(encoding="utf-8-sig"), path.stem
        if hasattr(path_or_buffer, "read"):
            content = path_or_buffer.read()
            if isinstance(content, bytes):
                content = content.decode("utf-8-sig")
            return content.lstrip("\ufeff"), None
    except UnicodeDecodeError as error:
        raise ValueError(
            f"{cited} is not a Tracker data export (a text table with a time column 't'): it is "
            f"not UTF-8 text ({error})"
        ) from None
    raise TypeError(
        f"path_or_buffer must be a path or a text buffer, got {type(path_or_buffer).__name__}"
    )


def _quantum(cell: str) -> float:
    """The value of one unit in the last printed digit of a number (0.001 for '0.033')."""
    match = _NUMBER.match(cell)
    if match is None:
        return 0.0
    decimals = len(match.group(2) or "")
    exponent = int(match.group(3) or 0)
    return 10.0 ** (exponent - decimals)


def _tracker_frames(
    times: FloatArray, cells: list[str], lines: list[int]
) -> tuple[IntArray, float]:
    """Frame index of every row from the time column, and the frame rate it implies."""
    steps = np.diff(times)
    if (steps <= 0).any():
        k = int(np.flatnonzero(steps <= 0)[0])
        raise ValueError(
            f"times in column 't' must increase; line {lines[k + 1]} has t={cells[k + 1]} after "
            f"t={cells[k]}"
        )
    base = float(np.median(steps))
    # A time printed to a fixed number of digits ("0.033") is off by up to half its last digit;
    # one printed in the shortest form ("0.1") is exact. Either way, allow at most a tenth of a
    # step per row, and twice that bound for the least-squares line, which the errors also move.
    error = np.minimum(0.5 * np.array([_quantum(c) for c in cells]), 0.1 * base)
    error = error + 1e-9 * float(np.abs(times).max()) + 1e-15
    ratio = steps / base
    whole = np.maximum(np.rint(ratio), 1)
    off = np.abs(steps - whole * base) > 2.0 * (error[1:] + error[:-1])
    if off.any():
        k = int(np.flatnonzero(off)[0])
        raise ValueError(
            f"times in column 't' are not uniformly spaced: line {lines[k + 1]} has "
            f"t={cells[k + 1]}, {steps[k]:.6g} s after t={cells[k]}, which is not a whole number "
            f"of the typical step {base:.6g} s; resample the data to a constant frame rate first"
        )
    frames = np.concatenate([[0], np.cumsum(whole)]).astype(np.intp)
    if len(times) > 2:
        slope, intercept = np.polyfit(frames, times, 1, w=1.0 / error)
    else:
        slope = (times[-1] - times[0]) / (frames[-1] - frames[0])
        intercept = times[0]
    residual = np.abs(times - (intercept + slope * frames))
    tolerance = 2.0 * error
    bad = residual > tolerance
    if bad.any() or slope <= 0:
        k = int(np.argmax(residual - tolerance))
        raise ValueError(
            f"times in column 't' are not uniformly spaced: line {lines[k]} has t={cells[k]}, "
            f"but a uniform grid of step {slope:.6g} s ({1 / slope:.6g} fps) puts it at "
            f"{intercept + slope * frames[k]:.6g}; resample the data to a constant frame rate "
            f"first"
        )
    return frames, float(1.0 / slope)


def _tracker_columns(
    header: list[str], names: list[str] | None
) -> tuple[list[str], list[tuple[int, int]]]:
    """Object names and the (x, y) column indices of each, from the header (and name row)."""
    labels = [h.strip() for h in header]
    objects: dict[str, dict[str, int]] = {}
    if names is not None:
        owners: list[str | None] = [None] * len(labels)
        current: str | None = None
        for j in range(len(labels)):
            if j < len(names) and names[j].strip():
                current = names[j].strip()
            owners[j] = current if j > 0 else None
        for j, owner in enumerate(owners):
            axis = labels[j].lower()
            if owner is None or axis not in ("x", "y"):
                continue
            slot = objects.setdefault(owner, {})
            if axis in slot:
                raise ValueError(
                    f"object {owner!r} has two {axis!r} columns (columns {slot[axis] + 1} and "
                    f"{j + 1})"
                )
            slot[axis] = j
        named = list(dict.fromkeys(o for o in owners if o is not None))
        for owner in named:
            slot = objects.setdefault(owner, {})
            if set(slot) != {"x", "y"}:
                columns = [labels[j] for j, o in enumerate(owners) if o == owner]
                raise ValueError(
                    f"object {owner!r} must have an 'x' and a 'y' column under its name, got "
                    f"the columns {columns}"
                )
    else:
        lower = [h.lower() for h in labels]
        if "x" in lower and "y" in lower:
            objects[""] = {"x": lower.index("x"), "y": lower.index("y")}
        for j, label in enumerate(labels):
            match = _PREFIXED.match(label)
            if match:
                axis, owner = match.group(1).lower(), match.group(2)
            else:
                match = _SUFFIXED.match(label)
                if not match:
                    continue
                owner, axis = match.group(1), match.group(2).lower()
            slot = objects.setdefault(owner, {})
            if axis in slot:
                raise ValueError(f"object {owner!r} has two {axis!r} columns")
            slot[axis] = j
        for owner, slot in objects.items():
            if set(slot) != {"x", "y"}:
                raise ValueError(
                    f"object {owner!r} has a {'x' if 'x' in slot else 'y'!r} column but no "
                    f"{'y' if 'x' in slot else 'x'!r} column"
                )
    if not objects:
        raise ValueError(
            f"found no position columns in the header {labels}: expected 'x' and 'y' columns "
            f"under a row of object names, or columns named like 'x_A', 'y_A' or 'A_x', 'A_y'"
        )
    return list(objects), [(slot["x"], slot["y"]) for slot in objects.values()]


def read_tracker(
    path_or_buffer: PathOrBuffer,
    fps: float | None = None,
    herder: str | int | None = None,
    instance: Any = None,
    ids: Sequence[Any] | Mapping[str, Any] | None = None,
    units: str = "BL",
    body_length: float | None = None,
    decimal: str | None = None,
) -> Trajectories:
    """Read a data export of Tracker (physlets.org/tracker, File > Export > Data).

    Tracker writes one row per video frame (per step), a time column ``t`` and, per tracked
    object, its columns (``x``, ``y``, and whatever else was chosen: ``frame``, ``vx``, ...),
    delimited by tabs, commas or semicolons. Three layouts are read; only ``t`` and the
    positions are used, the other columns are ignored.

    Several objects (Tracker's "#multi:" export), names above the first column of each object::

        #multi:
        ,stallion,,mare 1,
        t,x,y,x,y
        0.000E0,1.25E0,-3.5E0,4.0E0,2.0E0
        3.333E-2,1.27E0,-3.5E0,,

    One object, its name on the first line (``stallion`` or ``,stallion,,``)::

        stallion
        t,x,y
        0.0,1.25,-3.5

    A single header row, the object in each column name (``x_A``/``y_A`` or ``A_x``/``A_y``;
    plain ``x``, ``y`` are one object named ``"0"``)::

        t,x_stallion,y_stallion,x_mare1,y_mare1
        0.0,1.25,-3.5,4.0,2.0

    An empty cell is a missing observation (NaN); lines starting with ``#`` are skipped; a UTF-8
    byte-order mark is ignored. The frame rate comes from the time column, which must be uniform
    up to the printed precision (Tracker writes "3.333E-2"); rows missing from a uniform grid
    become NaN frames. Times that are not uniform are an error that names the line.

    Parameters
    ----------
    path_or_buffer : str, path or text buffer
    fps : float, optional
        The frame rate; overrides the one implied by ``t`` (use it when Tracker's clip had the
        wrong frame rate). Rows are placed on the grid of ``t`` either way.
    herder : str or int, optional
        The herder's id (after renaming by ``ids``) or index.
    instance : str, optional
        Label of the instance; default the file's name without extension (``"0"`` for a buffer).
    ids : sequence of labels, or mapping from Tracker's names to labels, optional
        New ids for the objects, in the order of the file, or a renaming of some of them.
    units : str, default "BL"
        Unit of Tracker's world coordinates. The thesis set Tracker's calibration stick to the
        stallion's body length, so its coordinates are in body lengths; use ``"px"`` for an
        uncalibrated video, ``"m"`` for a calibration in metres (and give ``body_length``).
    body_length : float, optional
        One body length in ``units``.
    decimal : {".", ","}, optional
        Decimal separator; by default a comma when the delimiter is not a comma and the numbers
        are written like ``1,25``.

    Returns
    -------
    Trajectories
        Rows missing from the time grid and rows without an object's ``x`` or ``y`` are NaN
        frames of the object; when there are any, a
        :class:`~forcefit.data.reading.MissingDataWarning` names the file and says how many, and
        the instance keeps the record in its ``reading`` table (empty for a complete export).

    Raises
    ------
    ValueError
        When the file is not a Tracker export or a value in it is wrong; the message names the
        file (``"the Tracker export"`` for a buffer without a name) and, for a value, its line.
    """
    source = source_name(path_or_buffer, "the Tracker export")
    cited = source_name(path_or_buffer, "the Tracker export", quoted=True)
    text, stem = _read_text(path_or_buffer, cited)
    if instance is None:
        instance = stem if stem is not None else "0"
    try:
        traj = _parse_export(
            text, source, fps, herder, instance, ids, units, body_length, decimal
        )
    except ValueError as error:
        raise ValueError(f"{cited}: {error}") from None
    warn_about_reading(traj.reading)
    return traj


def _parse_export(
    text: str,
    source: str,
    fps: float | None,
    herder: str | int | None,
    instance: Any,
    ids: Sequence[Any] | Mapping[str, Any] | None,
    units: str,
    body_length: float | None,
    decimal: str | None,
) -> Trajectories:
    raw_lines = text.splitlines()
    content = [
        (k + 1, ln)
        for k, ln in enumerate(raw_lines)
        if ln.strip() and not ln.lstrip().startswith("#")
    ]
    header_at = delimiter = None
    for position, (_, line) in enumerate(content[:3]):
        for candidate in _DELIMITERS:
            first = next(csv.reader([line], delimiter=candidate))
            if len(first) >= 2 and first[0].strip().lower() in _TIME_NAMES:
                header_at, delimiter = position, candidate
                break
        if header_at is not None:
            break
    if header_at is None or delimiter is None:
        raise ValueError(
            "found no header row starting with the time column 't' in its first lines: it is not "
            "a Tracker data export (see read_tracker's docstring for the layouts it reads)"
        )
    if header_at > 1:
        raise ValueError(
            f"expected at most one row of object names above the header, found {header_at} rows "
            f"(lines {[n for n, _ in content[:header_at]]})"
        )
    rows = list(csv.reader([ln for _, ln in content], delimiter=delimiter))
    header = rows[header_at]
    name_row = rows[0] if header_at == 1 else None
    data_rows = rows[header_at + 1 :]
    data_lines = [n for n, _ in content[header_at + 1 :]]
    if not data_rows:
        raise ValueError("a header but no data rows")
    names, columns = _tracker_columns(header, name_row)

    width = len(header)
    for row, line in zip(data_rows, data_lines, strict=True):
        if len(row) > width and any(c.strip() for c in row[width:]):
            raise ValueError(f"line {line} has more cells ({len(row)}) than the header ({width})")
    cells = np.array([(row + [""] * width)[:width] for row in data_rows], dtype=object)
    cells = np.char.strip(cells.astype(str)).astype(object)
    if decimal is None:
        decimal = "."
        if delimiter != ",":
            used = [j for pair in columns for j in pair] + [0]
            sample = cells[:, used].ravel()
            if any(_DECIMAL_COMMA.match(c) for c in sample[:2000]):
                decimal = ","
    if decimal not in (".", ","):
        raise ValueError(f"decimal must be '.' or ',', got {decimal!r}")
    if decimal == ",":
        cells = np.char.replace(cells.astype(str), ",", ".").astype(object)

    time_cells = list(cells[:, 0])
    blank_time = [k for k, c in enumerate(time_cells) if c == ""]
    if blank_time:
        raise ValueError(
            f"column 't' must have a time on every row; line {data_lines[blank_time[0]]} has none"
        )
    times = parse_numbers(cells[:, 0], "t", data_lines)
    if len(times) == 1:
        frames = np.zeros(1, dtype=np.intp)
        if fps is None:
            raise ValueError("a Tracker export with one row cannot give the frame rate; pass fps")
        rate = positive_number(fps, "fps")
    else:
        frames, implied = _tracker_frames(times, time_cells, data_lines)
        rate = implied if fps is None else positive_number(fps, "fps")

    positions = np.full((int(frames[-1]) + 1, len(names), 2), np.nan)
    for a, (name, (jx, jy)) in enumerate(zip(names, columns, strict=True)):
        label = name or "0"
        positions[frames, a, 0] = parse_numbers(cells[:, jx], f"x of {label!r}", data_lines)
        positions[frames, a, 1] = parse_numbers(cells[:, jy], f"y of {label!r}", data_lines)

    labels = [n or "0" for n in names]
    if isinstance(ids, Mapping):
        unknown = [k for k in ids if k not in labels]
        if unknown:
            raise ValueError(f"ids renames {unknown}, which are not among the objects {labels}")
        labels = [str(ids.get(n, n)) for n in labels]
    elif ids is not None:
        labels = list(check_ids(ids, len(labels)))
    has_row = np.zeros(positions.shape[:2], dtype=bool)
    has_row[frames] = True
    notes = missing_notes(
        source,
        str(instance),
        labels,
        0,
        no_position=has_row & ~np.isfinite(positions).all(axis=2),
        no_row=~has_row,
    )
    return Trajectories(
        positions,
        rate,
        ids=labels,
        herder=herder,
        instance=instance,
        units=units,
        body_length=body_length,
        reading=notes,
    )


register_format_functions(read_tracker)
