"""Contiguous blocks of time: cutting one long recording, and a scikit-learn splitter over them.

The model-selection tools of :mod:`forcefit.selection` hold out whole herding instances. A
species filmed in one long recording (fish in a tank) has a single instance; frames next to each
other are nearly the same state, so holding out random frames would let a model be judged on
almost the frames it was fitted to. Hold out contiguous blocks of time instead:

:func:`contiguous_blocks`
    Cut a recording into ``n_blocks`` blocks of nearly equal length (:func:`block_edges`), one
    :class:`~forcefit.data.Trajectories` each, to be preprocessed on their own (so that nothing
    of a held-out block reaches the others through the low-pass filter).
:class:`ContiguousBlocks`
    A scikit-learn splitter (:class:`~sklearn.model_selection.BaseCrossValidator`): every block
    in turn is the test set. Its ``groups`` are the samples' times (frame numbers or seconds),
    cut into ``n_blocks`` blocks of equal span, or, with ``n_blocks=None``, the samples' block
    labels. It works with :class:`~sklearn.model_selection.GridSearchCV` and
    :func:`~sklearn.model_selection.cross_validate` on design rows (``groups=design.frame``) as
    on lists of trajectories (``groups`` = each block's label)::

        blocks = contiguous_blocks(recording, 5)          # instances block0 .. block4
        search = GridSearchCV(ForceModel(...), grid, cv=ContiguousBlocks(n_blocks=None))
        search.fit(list(blocks), groups=instance_labels(blocks))
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd
from sklearn.model_selection import BaseCrossValidator

from forcefit._typing import IntArray
from forcefit.data import Trajectories, TrajectorySet
from forcefit.validation import integer

__all__ = ["ContiguousBlocks", "block_edges", "contiguous_blocks"]


def _n_blocks(n_blocks: Any, what: str = "n_blocks") -> int:
    return integer(2)(n_blocks, what)


def block_edges(n_frames: int, n_blocks: int) -> IntArray:
    """Frame boundaries of ``n_blocks`` contiguous blocks of nearly equal length.

    Parameters
    ----------
    n_frames : int
        Frames to cut (at least ``n_blocks``).
    n_blocks : int
        Number of blocks (at least 2).

    Returns
    -------
    ndarray of int, shape (n_blocks + 1,)
        Block k holds frames ``edges[k]`` to ``edges[k + 1] - 1``.

    Examples
    --------
    >>> from forcefit.splitters import block_edges
    >>> block_edges(508, 5)
    array([  0, 102, 203, 305, 406, 508])
    """
    n_blocks = _n_blocks(n_blocks)
    n_frames = integer(n_blocks)(n_frames, "n_frames")
    return np.linspace(0, n_frames, n_blocks + 1).round().astype(int)


def contiguous_blocks(traj: Trajectories, n_blocks: int, prefix: str = "block") -> TrajectorySet:
    """Cut one recording into ``n_blocks`` contiguous blocks of frames (:func:`block_edges`).

    Parameters
    ----------
    traj : Trajectories
        The recording.
    n_blocks : int
        Number of blocks (at least 2).
    prefix : str, default "block"
        Block k is the instance ``f"{prefix}{k}"``.

    Returns
    -------
    TrajectorySet
        The blocks in time order, each a :class:`~forcefit.data.Trajectories` with the
        recording's agents, frame rate and units.
    """
    if not isinstance(traj, Trajectories):
        raise TypeError(f"traj must be a forcefit.data.Trajectories, got {type(traj).__name__}")
    edges = block_edges(traj.n_frames, n_blocks)
    return TrajectorySet(
        traj.select(frames=slice(int(edges[k]), int(edges[k + 1]))).replace(
            instance=f"{prefix}{k}"
        )
        for k in range(len(edges) - 1)
    )


class ContiguousBlocks(BaseCrossValidator):
    """Leave one contiguous block of time out, the blocks in time order.

    Parameters
    ----------
    n_blocks : int or None, default 5
        An integer: ``groups`` are the samples' times (frame numbers or seconds), and the span
        from the first to the last time is cut into ``n_blocks`` blocks of equal length (the
        last one closed); every block must hold a sample. None: ``groups`` are block labels
        already (the instances made by :func:`contiguous_blocks`, say), held out in the order of
        their first appearance.

    Examples
    --------
    Twelve samples at frames 0 to 11, in three blocks of four frames:

    >>> import numpy as np
    >>> from forcefit.splitters import ContiguousBlocks
    >>> frames = np.arange(12)
    >>> [test.tolist() for _, test in ContiguousBlocks(3).split(frames, groups=frames)]
    [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    """

    def __init__(self, n_blocks: int | None = 5) -> None:
        self.n_blocks = n_blocks

    def _blocks(self, X: Any, groups: Any) -> tuple[IntArray, int]:
        """Block of every sample (0 .. n - 1 in time order) and the number of blocks."""
        if groups is None:
            raise ValueError(
                "ContiguousBlocks needs groups: the time of every sample (n_blocks an integer) "
                "or its block label (n_blocks=None)"
            )
        groups = np.asarray(groups)
        if groups.ndim != 1:
            raise ValueError(f"groups must have shape (n_samples,), got {groups.shape}")
        if X is not None and len(X) != len(groups):
            raise ValueError(
                f"groups must have one entry per sample ({len(X)},), got {groups.shape}"
            )
        if self.n_blocks is None:
            codes, labels = pd.factorize(pd.Series(groups, dtype=object), sort=False)
            if len(labels) < 2:
                raise ValueError(f"groups must hold at least 2 blocks, got {len(labels)}")
            return codes.astype(np.intp), len(labels)
        n = _n_blocks(self.n_blocks)
        try:
            times = groups.astype(float)
        except (TypeError, ValueError):
            raise ValueError(
                "groups must be numbers (the samples' times) with n_blocks an integer; for block "
                "labels use ContiguousBlocks(n_blocks=None)"
            ) from None
        if not np.isfinite(times).all():
            raise ValueError("groups (the samples' times) must be finite")
        low, high = float(times.min()), float(times.max())
        if not high > low:
            raise ValueError(f"groups (the samples' times) span no time: all equal {low:g}")
        edges = np.linspace(low, high, n + 1)
        block = np.clip(np.searchsorted(edges, times, side="right") - 1, 0, n - 1)
        empty = np.setdiff1d(np.arange(n), block)
        if empty.size:
            k = int(empty[0])
            raise ValueError(
                f"block {k} (times {edges[k]:g} to {edges[k + 1]:g}) holds no sample; use fewer "
                "blocks"
            )
        return block.astype(np.intp), n

    def _iter_test_masks(
        self, X: Any = None, y: Any = None, groups: Any = None
    ) -> Iterator[np.ndarray]:
        block, n = self._blocks(X, groups)
        for k in range(n):
            yield block == k

    def get_n_splits(self, X: Any = None, y: Any = None, groups: Any = None) -> int:
        """Number of blocks: ``n_blocks``, or the number of distinct labels in ``groups``."""
        if self.n_blocks is not None:
            return _n_blocks(self.n_blocks)
        return self._blocks(X, groups)[1]
