"""Example data sets that ship with forcefit (generated on demand, deterministic).

:func:`load_harem` is the toolkit's stand-in for the thesis's 12 drone-filmed herding instances
of a Garrano harem, which are not public: a synthetic harem with a known truth, the same every
time. Write it to the long CSV to try the command line on it::

    from forcefit.datasets import load_harem
    load_harem().to_csv("harem.csv")

:func:`zebrafish_path` locates a real recording: eight zebrafish tracked with idtracker.ai, which
ships with ``trajectorytools`` (``pip install 'herding[fish]'``); read it with
:func:`forcefit.data.read_idtracker`.
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path
from typing import Literal, overload

from forcefit.data import TrajectorySet
from forcefit.synthetic import HaremTruth, harem

#: the seed of the example harem
HAREM_SEED = 0
#: the zebrafish recording inside trajectorytools
ZEBRAFISH_FILE = "test_trajectories_idtrackerai.npy"
#: the zebrafish recordings inside trajectorytools, by the number of fish
ZEBRAFISH_FILES = {8: ZEBRAFISH_FILE, 15: "trajectories_with_points.npy"}


@lru_cache(maxsize=2)
def _harem(seed: int) -> tuple[TrajectorySet, HaremTruth]:
    return harem(seed=seed)


@overload
def load_harem(return_truth: Literal[False] = ...) -> TrajectorySet: ...
@overload
def load_harem(return_truth: Literal[True]) -> tuple[TrajectorySet, HaremTruth]: ...


def load_harem(return_truth: bool = False) -> TrajectorySet | tuple[TrajectorySet, HaremTruth]:
    """The example harem: :func:`forcefit.synthetic.harem` with its defaults and seed 0.

    12 instances of a stallion herding six mares, 30 fps, body lengths, Butterworth-smoothed.

    Parameters
    ----------
    return_truth : bool
        Also return the :class:`~forcefit.synthetic.HaremTruth` (coefficients, radii, resting
        mares).
    """
    data, truth = _harem(HAREM_SEED)
    return (data, truth) if return_truth else data


def zebrafish_path(n_fish: int = 8) -> Path:
    """Path of a zebrafish recording inside the installed ``trajectorytools``.

    ``n_fish=8``: eight zebrafish, 508 frames at 28 fps (``test_trajectories_idtrackerai.npy``);
    ``n_fish=15``: fifteen, 1000 frames at 32 fps (``trajectories_with_points.npy``). Both are
    in pixels with idtracker.ai's body length: idtracker.ai trajectories files for
    :func:`forcefit.data.read_idtracker`. The package is located without being imported (its
    modules pull in heavy dependencies).

    Parameters
    ----------
    n_fish : {8, 15}, default 8

    Returns
    -------
    Path

    Raises
    ------
    ModuleNotFoundError
        When trajectorytools is not installed, saying what to install.
    FileNotFoundError
        When the installed trajectorytools lacks the file.
    """
    if n_fish not in ZEBRAFISH_FILES:
        raise ValueError(f"n_fish must be one of {sorted(ZEBRAFISH_FILES)}, got {n_fish!r}")
    name = ZEBRAFISH_FILES[n_fish]
    spec = importlib.util.find_spec("trajectorytools")
    if spec is None or spec.origin is None:
        raise ModuleNotFoundError(
            "the zebrafish example ships with trajectorytools: pip install 'herding[fish]'"
        )
    path = Path(spec.origin).parent / "data" / name
    if not path.is_file():
        raise FileNotFoundError(
            f"trajectorytools is installed but has no {name} at {path}; reinstall it "
            "(pip install 'herding[fish]')"
        )
    return path


__all__ = ["HAREM_SEED", "ZEBRAFISH_FILE", "ZEBRAFISH_FILES", "load_harem", "zebrafish_path"]
