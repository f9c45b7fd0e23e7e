"""idtracker.ai's trajectories files (``trajectories.npy``, ``without_gaps.npy``): a pickled
dictionary of positions in pixels and the video's frame rate, read by :func:`read_idtracker`.

Only pickled files from trusted sources should be read: unpickling can run code.
"""

from __future__ import annotations

import math
import os
import pickle
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from forcefit.data._checks import is_path, source_name
from forcefit.data.trajectories import Trajectories, register_format_functions
from forcefit.validation import positive_number

__all__ = ["read_idtracker"]

_IDTRACKER_REQUIRED = ("trajectories", "frames_per_second")


def read_idtracker(
    path_or_dict: str | os.PathLike[str] | Mapping[str, Any],
    herder: str | int | None = None,
    instance: Any = None,
    ids: Sequence[Any] | None = None,
    fps: float | None = None,
) -> Trajectories:
    """Read idtracker.ai's trajectories file (``trajectories.npy``, ``without_gaps.npy``, ...).

    The file is a pickled dictionary (``np.load(path, allow_pickle=True).item()``) with, among
    others, the keys

    ``trajectories``
        array of shape (n_frames, n_animals, 2), pixel coordinates, NaN where an animal was lost;
    ``frames_per_second``
        the video's frame rate;
    ``body_length``
        the mean body length in pixels (idtracker.ai's own estimate, from the diagonals of the
        blobs' bounding boxes; it warns that this is not a reliable measure of the animal);
    ``identities_labels``
        optional user labels of the identities.

    Only pickled files from trusted sources should be read: unpickling can run code.

    Parameters
    ----------
    path_or_dict : str, path, or the already loaded dictionary
    herder : str or int, optional
        The herder's id or index.
    instance : str, optional
        Label of the instance; default the file's name without extension (``"0"`` for a dict).
    ids : sequence of labels, optional
        Agent ids; default the file's ``identities_labels`` when they are usable, else
        idtracker.ai's identity numbers ``"1"``, ``"2"``, ...
    fps : float, optional
        Overrides ``frames_per_second`` (required when the file has none).

    Returns
    -------
    Trajectories
        In pixels (``units="px"``), with the file's ``body_length``; convert with
        :func:`forcefit.preprocess.to_body_lengths`. The reader fills nothing in: NaN positions
        are the file's own (idtracker.ai's lost animals), and its ``reading`` table is empty.

    Raises
    ------
    ValueError
        When the file is not an idtracker.ai trajectories file or its content is wrong; the
        message names the file.
    """
    cited = source_name(path_or_dict, "the idtracker.ai dictionary", quoted=True)
    if isinstance(path_or_dict, Mapping):
        data: Any = path_or_dict
        default_instance = "0"
    elif is_path(path_or_dict):
        try:
            loaded = np.load(path_or_dict, allow_pickle=True, encoding="latin1")
        except FileNotFoundError:
            raise
        except (OSError, ValueError, EOFError, pickle.UnpicklingError) as error:
            raise ValueError(
                f"{cited} is not an idtracker.ai trajectories file (a .npy holding a pickled "
                f"dictionary): {error}"
            ) from error
        if isinstance(loaded, np.ndarray) and loaded.dtype == object and loaded.shape == ():
            data = loaded.item()
        else:
            data = loaded
        default_instance = Path(path_or_dict).stem
    else:
        raise TypeError(
            f"path_or_dict must be a path to idtracker.ai's .npy file or its dictionary, got "
            f"{type(path_or_dict).__name__}"
        )
    try:
        return _from_dictionary(data, default_instance, herder, instance, ids, fps)
    except ValueError as error:
        raise ValueError(f"{cited}: {error}") from None


def _from_dictionary(
    data: Any,
    default_instance: str,
    herder: str | int | None,
    instance: Any,
    ids: Sequence[Any] | None,
    fps: float | None,
) -> Trajectories:
    if not isinstance(data, Mapping):
        shape = getattr(data, "shape", None)
        raise ValueError(
            "expected idtracker.ai's trajectories dictionary (a pickled dict with keys "
            f"{list(_IDTRACKER_REQUIRED)}), got {type(data).__name__}"
            + (f" of shape {shape}; read a bare positions array with from_arrays" if shape else "")
        )
    required = [
        k for k in _IDTRACKER_REQUIRED if not (k == "frames_per_second" and fps is not None)
    ]
    missing = [k for k in required if k not in data]
    if missing:
        raise ValueError(
            f"no key {missing}"
            + (" (pass fps=... to give the frame rate)" if "frames_per_second" in missing else "")
            + f"; its keys are {sorted(map(str, data))}"
        )
    positions = np.asarray(data["trajectories"], dtype=np.float64)
    if positions.ndim != 3 or positions.shape[-1] != 2:
        raise ValueError(
            f"the idtracker.ai key 'trajectories' must have shape (n_frames, n_animals, 2), got "
            f"{positions.shape}"
        )
    frame_rate = positive_number(
        fps if fps is not None else data["frames_per_second"],
        "fps" if fps is not None else "the idtracker.ai key 'frames_per_second'",
    )
    raw_bl = data.get("body_length")
    body_length = None
    if raw_bl is not None:
        try:
            body_length = float(raw_bl)
        except (TypeError, ValueError):
            raise ValueError(
                f"the idtracker.ai key 'body_length' must be a number, got {raw_bl!r}"
            ) from None
        if not (math.isfinite(body_length) and body_length > 0):
            body_length = None  # idtracker.ai could not estimate it
    if ids is None:
        labels = data.get("identities_labels")
        n = positions.shape[1]
        if labels is not None:
            labels = [str(v) for v in labels]
        if labels is not None and len(labels) == n and len(set(labels)) == n:
            ids = labels
        else:
            ids = [str(k + 1) for k in range(n)]
    return Trajectories(
        positions,
        frame_rate,
        ids=ids,
        herder=herder,
        instance=default_instance if instance is None else instance,
        units="px",
        body_length=body_length,
    )


register_format_functions(read_idtracker)
