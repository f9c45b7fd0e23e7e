"""Neighbour search over a batch of scenes: the one place where agents find each other.

Every interaction term of :mod:`forcefit.terms` and every step of the :mod:`dogsim` flock asks
the same question: which pairs of agents are closer than a radius, in each of many independent
scenes (frames of a recording, or episodes of a simulation)? This module answers it once, for all
scenes together, and returns the answer as flat arrays of directed pairs that the terms reduce
with :func:`numpy.bincount`.

The strategies give identical pairs:

``"dense"``
    all n_agents x n_agents distances per scene; the fastest for small groups (a harem, a shoal).
``"tree"``
    one :class:`scipy.spatial.cKDTree` over every scene at once, the scenes shifted apart so that
    no pair crosses between them; cost grows as n log n, for flocks of hundreds or thousands.
``"cells"``
    a cell list compiled with numba (:data:`HAVE_NUMBA`): cells of side ``radius``, each agent
    compared with the agents of its 3 x 3 block of cells, scene by scene, the pairs written
    already sorted and with their unit offsets, with no Python-level work per pair; cost grows as
    n log n plus the number of pairs. A scene spread over more than a million cells along an axis
    falls back to the tree.

``"auto"`` is ``"cells"`` when numba is installed, else dense up to :data:`DENSE_MAX_AGENTS`
agents and the tree above. (:func:`nearest_neighbours` has no cell list: there ``"cells"`` means
the tree, and ``"auto"`` dense or tree as above.)

Every strategy keeps a pair when ``sqrt(dx * dx + dy * dy) < radius`` for the same coordinates
(through the equivalent test of ``dx * dx + dy * dy`` against :func:`squared_threshold`), and
that is the ``distance`` it returns: the strategies give the same pairs bit for bit, and every
pair's reported distance is below the radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal, get_args

import numpy as np
from scipy.spatial import cKDTree

from forcefit._typing import AgentVectors, FloatArray, IntArray
from forcefit.validation import integer, one_of, positive_number

try:  # the compiled cell list is optional: without numba the tree and dense searches remain
    import numba
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None

#: whether the compiled ``"cells"`` search is available
HAVE_NUMBA = numba is not None

#: up to this many agents per scene, ``method="auto"`` uses the dense search
DENSE_MAX_AGENTS = 40
#: the dense search works through the batch in chunks of at most this many agent pairs
_DENSE_CHUNK_PAIRS = 2_000_000

Method = Literal["auto", "dense", "tree", "cells"]


@dataclass(frozen=True)
class Pairs:
    """Directed pairs of agents closer than ``radius``, in every scene of a batch.

    Each unordered pair appears twice, as (i, j) and (j, i). Agents whose position is not finite
    take part in no pair. Coincident agents (distance 0) are pairs with a zero ``offset``; the
    terms give them a zero unit vector, never NaN.

    Attributes
    ----------
    batch, i, j : ndarray of shape (n_pairs,)
        Scene index and the two agents' indices; the pair is "i sees j".
    offset : ndarray of shape (n_pairs, 2)
        ``x_i - x_j``.
    distance : ndarray of shape (n_pairs,)
        ``|x_i - x_j|``.
    shape : tuple (n_batch, n_agents)
        Shape of the scenes the pairs came from.
    radius : float
        All pairs have ``distance < radius``.
    """

    batch: IntArray
    i: IntArray
    j: IntArray
    offset: FloatArray
    distance: FloatArray
    shape: tuple[int, int]
    radius: float
    #: ``unit_offsets()`` when the search computed it already (the cell list does)
    unit: FloatArray | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.batch.shape[0])

    @cached_property
    def flat_i(self) -> IntArray:
        """Index of the focal agent in the flattened (n_batch * n_agents) layout."""
        return self.batch * self.shape[1] + self.i

    @property
    def flat_j(self) -> IntArray:
        """Index of the neighbour in the flattened (n_batch * n_agents) layout."""
        return self.batch * self.shape[1] + self.j

    def select(self, keep: np.ndarray) -> Pairs:
        """The pairs where the boolean array ``keep`` of shape (n_pairs,) is true."""
        return Pairs(
            self.batch[keep],
            self.i[keep],
            self.j[keep],
            self.offset[keep],
            self.distance[keep],
            self.shape,
            self.radius,
            None if self.unit is None else self.unit[keep],
        )

    def within(self, outer: float, inner: float = 0.0) -> Pairs:
        """The pairs with ``inner <= distance < outer`` (the zone is half-open).

        ``outer`` may not exceed the radius the pairs were searched with.
        """
        if outer > self.radius:
            raise ValueError(
                f"outer={outer} exceeds the search radius {self.radius} of these pairs; "
                "search again with a larger radius"
            )
        if outer == self.radius and inner <= 0.0:
            return self
        keep = self.distance < outer
        if inner > 0.0:
            keep &= self.distance >= inner
        return self.select(keep)

    def unit_offsets(self) -> FloatArray:
        """``(x_i - x_j) / |x_i - x_j|`` per pair, shape (n_pairs, 2); zero for coincident agents."""
        if self.unit is not None:
            return self.unit
        return unit_vectors(self.offset, self.distance)

    def sum_per_agent(self, values: np.ndarray) -> FloatArray:
        """Sum ``values`` (shape (n_pairs,) or (n_pairs, d)) over neighbours j for each agent i.

        Returns an array of shape (n_batch, n_agents) or (n_batch, n_agents, d).
        """
        n_batch, n_agents = self.shape
        size = n_batch * n_agents
        flat = self.flat_i
        values = np.asarray(values, dtype=float)
        if values.ndim == 1:
            return np.bincount(flat, weights=values, minlength=size).reshape(n_batch, n_agents)
        if HAVE_NUMBA and values.ndim == 2 and len(self):
            # the same sums in the same order as bincount, all columns in one pass
            out = _segment_sums(flat, np.ascontiguousarray(values), size)
            return out.reshape(n_batch, n_agents, values.shape[1])
        out = np.empty((size, values.shape[1]))
        for axis in range(values.shape[1]):
            out[:, axis] = np.bincount(flat, weights=values[:, axis], minlength=size)
        return out.reshape(n_batch, n_agents, values.shape[1])

    def count_per_agent(self) -> IntArray:
        """Number of neighbours of every agent, shape (n_batch, n_agents)."""
        n_batch, n_agents = self.shape
        return np.bincount(self.flat_i, minlength=n_batch * n_agents).reshape(n_batch, n_agents)

    def nearest(self, eligible: np.ndarray | None = None) -> IntArray:
        """Index of each agent's nearest neighbour among the pairs, or -1 when it has none.

        Parameters
        ----------
        eligible : ndarray of bool, shape (n_pairs,), optional
            Only these pairs are considered (for instance: the neighbour is moving).

        Returns
        -------
        ndarray of int, shape (n_batch, n_agents)
            Ties in distance go to the lower neighbour index.
        """
        pairs = self if eligible is None else self.select(np.asarray(eligible, dtype=bool))
        n_batch, n_agents = self.shape
        out = np.full(n_batch * n_agents, -1, dtype=np.intp)
        if len(pairs):
            flat = pairs.flat_i
            order = np.lexsort((pairs.j, pairs.distance, flat))
            flat_sorted = flat[order]
            first = np.ones(flat_sorted.shape[0], dtype=bool)
            first[1:] = flat_sorted[1:] != flat_sorted[:-1]
            out[flat_sorted[first]] = pairs.j[order][first]
        return out.reshape(n_batch, n_agents)


def unit_vectors(vectors: np.ndarray, norms: np.ndarray | None = None, eps: float = 1e-12) -> FloatArray:
    """Normalise the last axis of ``vectors``; vectors shorter than ``eps`` become zero, never NaN.

    Non-finite vectors stay non-finite (NaN in, NaN out), so missing data is never mistaken for
    "no force".
    """
    vectors = np.asarray(vectors, dtype=float)
    if norms is None:
        norms = np.sqrt(np.einsum("...k,...k->...", vectors, vectors))
    norms = np.asarray(norms, dtype=float)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = vectors / norms
    long_enough = norms > eps  # False for NaN norms
    finite = np.isfinite(norms)
    if not (long_enough.all() and finite.all()):
        out = np.where(long_enough, out, 0.0)
        out = np.where(finite, out, np.nan)
    return out


def squared_threshold(radius: float) -> float:
    """The smallest float ``m`` with ``sqrt(m) >= radius``.

    ``sqrt`` is correctly rounded and monotone, so ``sqrt(d2) < radius`` exactly when
    ``d2 < m``: the neighbour tests compare squared distances with ``m`` and never disagree
    with the distances they report. (``radius * radius`` itself can be one float too high.)
    """
    m = float(radius) * float(radius)
    while m > 0.0 and math.sqrt(math.nextafter(m, 0.0)) >= radius:
        m = math.nextafter(m, 0.0)
    while math.sqrt(m) < radius:
        m = math.nextafter(m, math.inf)
    return m


def _check_positions(positions: np.ndarray) -> np.ndarray:
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[-1] != 2:
        raise ValueError(
            f"positions must have shape (n_batch, n_agents, 2), got {positions.shape}"
        )
    return positions


def _check_method(method: object) -> None:
    one_of(get_args(Method))(method, "method")
    if method == "cells" and not HAVE_NUMBA:
        raise ValueError("method='cells' needs numba, which is not installed (pip install numba)")


def _choose(method: Method, n_agents: int, *, cells: bool = False) -> str:
    """The strategy to use; ``cells=True`` lets "auto" pick the compiled cell list."""
    _check_method(method)
    if method == "auto":
        if cells and HAVE_NUMBA:
            return "cells"
        return "dense" if n_agents <= DENSE_MAX_AGENTS else "tree"
    return method


def find_pairs(positions: AgentVectors, radius: float, *, method: Method = "auto") -> Pairs:
    """All directed pairs of agents closer than ``radius`` in every scene of a batch.

    Parameters
    ----------
    positions : ndarray of shape (n_batch, n_agents, 2)
        Agents with a non-finite coordinate are left out.
    radius : float
        Pairs with ``distance < radius`` are returned.
    method : {"auto", "dense", "tree", "cells"}
        Search strategy (see the module docstring); all give the same pairs.

    Returns
    -------
    Pairs
        Sorted by scene, then i, then j.
    """
    positions = _check_positions(positions)
    radius = positive_number(radius, "radius")
    n_batch, n_agents, _ = positions.shape
    chosen = _choose(method, n_agents, cells=True)
    if n_agents < 2 or n_batch == 0:
        return _empty_pairs((n_batch, n_agents), radius)
    if chosen == "cells":
        found = _cell_pairs(positions, radius)
        if found is not None:
            return found
        chosen = "tree"  # coordinates too spread out for a cell grid
    if chosen == "dense":
        batch, i, j = _dense_pairs(positions, radius)
    else:
        batch, i, j = _tree_pairs(positions, radius)
    offset = positions[batch, i] - positions[batch, j]
    distance = np.sqrt(offset[:, 0] * offset[:, 0] + offset[:, 1] * offset[:, 1])
    return Pairs(batch, i, j, offset, distance, (n_batch, n_agents), radius)


def find_pairs_between(
    focal: AgentVectors, others: AgentVectors, radius: float, *, method: Method = "auto"
) -> Pairs:
    """Directed pairs (focal agent i, other agent j != i) closer than ``radius``, per scene.

    The two sets are the same agents in two states (a delayed term's focal agents now, and the
    others as they were some frames earlier, :meth:`forcefit.geometry.Scene.delayed`): agent i
    never pairs with its own other state. ``offset`` is ``focal_i - others_j``.

    Parameters
    ----------
    focal, others : ndarray of shape (n_batch, n_agents, 2)
    radius : float
    method : {"auto", "dense", "tree", "cells"}

    Returns
    -------
    Pairs
        Of shape (n_batch, n_agents), ``i`` indexing ``focal`` and ``j`` indexing ``others``.
    """
    focal = _check_positions(focal)
    others = _check_positions(others)
    if focal.shape != others.shape:
        raise ValueError(f"others must have the shape of focal {focal.shape}, got {others.shape}")
    n_batch, n_agents, _ = focal.shape
    # one search over both states side by side, keeping the pairs from a focal agent to another
    # agent's other state: the same pairs and distances as the one-set search gives
    both = find_pairs(np.concatenate([focal, others], axis=1), radius, method=method)
    keep = (both.i < n_agents) & (both.j >= n_agents) & (both.j - n_agents != both.i)
    return Pairs(
        both.batch[keep],
        both.i[keep],
        both.j[keep] - n_agents,
        both.offset[keep],
        both.distance[keep],
        (n_batch, n_agents),
        both.radius,
        None if both.unit is None else both.unit[keep],
    )


def _empty_pairs(shape: tuple[int, int], radius: float) -> Pairs:
    empty = np.zeros(0, dtype=np.intp)
    return Pairs(empty, empty, empty, np.zeros((0, 2)), np.zeros(0), shape, radius)


def _dense_pairs(positions: np.ndarray, radius: float) -> tuple[IntArray, IntArray, IntArray]:
    n_batch, n_agents, _ = positions.shape
    chunk = max(1, _DENSE_CHUNK_PAIRS // (n_agents * n_agents))
    off_diagonal = ~np.eye(n_agents, dtype=bool)
    r2 = squared_threshold(radius)
    parts = []
    for start in range(0, n_batch, chunk):
        block = positions[start : start + chunk]
        dx = block[:, :, None, 0] - block[:, None, :, 0]
        dy = block[:, :, None, 1] - block[:, None, :, 1]
        d2 = dx * dx + dy * dy
        with np.errstate(invalid="ignore"):
            mask = (d2 < r2) & off_diagonal
        b, i, j = np.nonzero(mask)
        parts.append((b + start, i, j))
    batch = np.concatenate([p[0] for p in parts]).astype(np.intp, copy=False)
    i = np.concatenate([p[1] for p in parts]).astype(np.intp, copy=False)
    j = np.concatenate([p[2] for p in parts]).astype(np.intp, copy=False)
    return batch, i, j


def _stacked(positions: np.ndarray, margin: float | None) -> tuple[np.ndarray, IntArray]:
    """Shift scene b by b * stride along x so that no two scenes come within ``margin``.

    ``margin=None`` puts the scenes further apart than any two agents of one scene are.
    Returns the shifted finite points, shape (n_points, 2), and their flat indices.
    """
    n_batch, n_agents, _ = positions.shape
    flat = positions.reshape(-1, 2)
    finite = np.isfinite(flat).all(axis=1)
    index = np.flatnonzero(finite)
    points = flat[index]
    if points.shape[0] == 0:
        return points, index
    lo = points.min(axis=0)
    span = float((points.max(axis=0) - lo).max())
    if margin is None:  # a scene's diameter is at most span * sqrt(2)
        margin = span * np.sqrt(2.0) / 2.0
    stride = span + 2.0 * margin + 1.0
    shifted = points - lo
    shifted[:, 0] += (index // n_agents) * stride
    return shifted, index


def _tree_pairs(positions: np.ndarray, radius: float) -> tuple[IntArray, IntArray, IntArray]:
    n_agents = positions.shape[1]
    points, index = _stacked(positions, radius)
    if points.shape[0] < 2:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, empty
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    # The shifted coordinates are rounded, so a pair just inside the radius may look just outside
    # it to the tree: search a little wider, then keep exactly the pairs that the dense search
    # keeps (the same test on the original coordinates).
    slack = radius * 1e-9 + 1e-12 * float(np.abs(points).max())
    found = tree.query_pairs(radius + slack, output_type="ndarray")
    a = index[found[:, 0]]
    b = index[found[:, 1]]
    d = positions.reshape(-1, 2)
    dx = d[a, 0] - d[b, 0]
    dy = d[a, 1] - d[b, 1]
    keep = dx * dx + dy * dy < squared_threshold(radius)
    a, b = a[keep], b[keep]
    src = np.concatenate([a, b])
    dst = np.concatenate([b, a])
    order = np.lexsort((dst, src))
    src, dst = src[order], dst[order]
    return (src // n_agents).astype(np.intp), (src % n_agents).astype(np.intp), (dst % n_agents).astype(np.intp)


#: the cell list is used while a scene spans at most this many cells along an axis (beyond it,
#: float rounding could move a pair closer than the radius two cells apart)
_MAX_CELLS_PER_AXIS = 1_000_000
#: cells are this much larger than the radius, so that rounding never splits a pair over 2 cells
_CELL_MARGIN = 1e-8


def _cell_pairs(positions: np.ndarray, radius: float) -> Pairs | None:
    """``find_pairs`` with the compiled cell list; None if a scene is too spread out for it."""
    n_batch, n_agents, _ = positions.shape
    found = _cell_pairs_kernel(
        np.ascontiguousarray(positions), squared_threshold(radius), radius * (1.0 + _CELL_MARGIN), _MAX_CELLS_PER_AXIS
    )
    ok, batch, i, j, offset, distance, unit = found
    if not ok:
        return None
    return Pairs(batch, i, j, offset, distance, (n_batch, n_agents), radius, unit)


if HAVE_NUMBA:
    _jit = numba.njit(cache=True, nogil=True)

    @_jit
    def _lower_bound(sorted_key, value, low, high):  # pragma: no cover - compiled
        while low < high:
            mid = (low + high) >> 1
            if sorted_key[mid] < value:
                low = mid + 1
            else:
                high = mid
        return low

    @_jit
    def _scene_search(positions, b, r2, cell, max_cells, index, key, xs, ys, sorted_index,
                      sorted_key, cell_start, bounds, other, first_of):  # pragma: no cover - compiled
        """Neighbours of every finite agent of scene ``b``, written into ``other``.

        Returns (m, t): the number of finite agents (listed in ``index``) and of pairs found, agent
        ``index[k]``'s partners being ``other[first_of[k]:first_of[k + 1]]``. Returns (-1, 0) when
        the scene spans more than ``max_cells`` cells, and (-2, size) when ``other`` must be larger.
        """
        n_agents = positions.shape[1]
        m = 0
        lo_x = np.inf
        lo_y = np.inf
        hi_x = -np.inf
        hi_y = -np.inf
        for a in range(n_agents):
            x = positions[b, a, 0]
            y = positions[b, a, 1]
            if np.isfinite(x) and np.isfinite(y):
                index[m] = a
                m += 1
                lo_x = min(lo_x, x)
                lo_y = min(lo_y, y)
                hi_x = max(hi_x, x)
                hi_y = max(hi_y, y)
        if m < 2:
            for k in range(m + 1):
                first_of[k] = 0
            return m, 0
        span_x = (hi_x - lo_x) / cell
        span_y = (hi_y - lo_y) / cell
        if not (span_x <= max_cells and span_y <= max_cells):
            return -1, 0
        # cells (cx, cy) with a one-cell margin on every side; key = cx * ny + cy, so the three cells
        # (cx, cy - 1 .. cy + 1) of a column are the consecutive keys key - 1 .. key + 1
        ny = np.int64(span_y) + 3
        n_cells = (np.int64(span_x) + 3) * ny
        for k in range(m):
            a = index[k]
            cx = np.int64((positions[b, a, 0] - lo_x) / cell) + 1
            cy = np.int64((positions[b, a, 1] - lo_y) / cell) + 1
            key[k] = cx * ny + cy
        grid = n_cells < cell_start.shape[0]
        if grid:  # counting sort by cell: cell_start[c] .. cell_start[c + 1] are cell c's agents
            for c in range(n_cells + 1):
                cell_start[c] = 0
            for k in range(m):
                cell_start[key[k] + 1] += 1
            for c in range(n_cells):
                cell_start[c + 1] += cell_start[c]
            for k in range(m):
                s = cell_start[key[k]]
                cell_start[key[k]] = s + 1
                sorted_index[s] = index[k]
            for c in range(n_cells, 0, -1):
                cell_start[c] = cell_start[c - 1]
            cell_start[0] = 0
        else:  # sparse scene: sort the keys and find the cells by bisection
            order = np.argsort(key[:m])
            for s in range(m):
                sorted_key[s] = key[order[s]]
                sorted_index[s] = index[order[s]]
        for s in range(m):
            xs[s] = positions[b, sorted_index[s], 0]
            ys[s] = positions[b, sorted_index[s], 1]
        # the runs of the three columns around each agent, and room for every candidate
        need = 0
        for k in range(m):
            own = key[k]
            for column in range(3):
                first = own + (column - 1) * ny - 1
                if grid:
                    start = cell_start[first]
                    stop = cell_start[first + 3]
                else:
                    start = _lower_bound(sorted_key, first, 0, m)
                    stop = _lower_bound(sorted_key, first + 3, start, m)
                bounds[k, 2 * column] = start
                bounds[k, 2 * column + 1] = stop
                need += stop - start
        if need > other.shape[0]:
            return -2, need
        t = 0
        for k in range(m):
            a = index[k]
            xa = positions[b, a, 0]
            ya = positions[b, a, 1]
            first_of[k] = t
            for column in range(3):
                for s in range(bounds[k, 2 * column], bounds[k, 2 * column + 1]):
                    dx = xs[s] - xa
                    dy = ys[s] - ya
                    c = sorted_index[s]
                    other[t] = c
                    t += (dx * dx + dy * dy < r2) & (c != a)
        first_of[m] = t
        return m, t

    @_jit
    def _scene_scatter(positions, b, m, t, index, other, first_of, count, out_b, out_i, out_j,
                       out_offset, out_distance, out_unit, start):  # pragma: no cover - compiled
        """Write scene ``b``'s pairs from ``start`` on, sorted by (i, j).

        The focal agents come in increasing index and each pair goes to the bucket of its
        neighbour, so every bucket receives its partners in increasing index.
        """
        n_agents = positions.shape[1]
        for a in range(n_agents):
            count[a] = 0
        for u in range(t):
            count[other[u]] += 1
        for a in range(n_agents):
            size = count[a]
            count[a] = start
            start += size
        for k in range(m):
            a = index[k]
            for u in range(first_of[k], first_of[k + 1]):
                c = other[u]
                p = count[c]
                count[c] = p + 1
                out_b[p] = b
                out_i[p] = c
                out_j[p] = a
                dx = positions[b, c, 0] - positions[b, a, 0]
                dy = positions[b, c, 1] - positions[b, a, 1]
                out_offset[p, 0] = dx
                out_offset[p, 1] = dy
                d = np.sqrt(dx * dx + dy * dy)
                out_distance[p] = d
                if d > 1e-12:
                    out_unit[p, 0] = dx / d
                    out_unit[p, 1] = dy / d
                else:
                    out_unit[p, 0] = 0.0
                    out_unit[p, 1] = 0.0

    @_jit
    def _cell_pairs_kernel(positions, r2, cell, max_cells):  # pragma: no cover - compiled
        """Directed pairs with ``dx * dx + dy * dy < r2``, sorted by (scene, i, j), from a cell list.

        Returns ``(ok, batch, i, j, offset, distance, unit)``; ``ok`` is False (and the arrays
        empty) when a scene spans more than ``max_cells`` cells of side ``cell`` along an axis.
        """
        n_batch = positions.shape[0]
        n_agents = positions.shape[1]
        index = np.empty(n_agents, dtype=np.intp)
        key = np.empty(n_agents, dtype=np.int64)
        xs = np.empty(n_agents)
        ys = np.empty(n_agents)
        sorted_index = np.empty(n_agents, dtype=np.intp)
        sorted_key = np.empty(n_agents, dtype=np.int64)
        cell_start = np.empty(max(4096, 32 * n_agents) + 1, dtype=np.intp)
        bounds = np.empty((n_agents, 6), dtype=np.intp)
        first_of = np.empty(n_agents + 1, dtype=np.intp)
        count = np.empty(n_agents, dtype=np.intp)
        other = np.empty(max(64, 16 * n_agents), dtype=np.intp)
        capacity = max(64, 16 * n_batch * n_agents)
        out_b = np.empty(capacity, dtype=np.intp)
        out_i = np.empty(capacity, dtype=np.intp)
        out_j = np.empty(capacity, dtype=np.intp)
        out_offset = np.empty((capacity, 2))
        out_distance = np.empty(capacity)
        out_unit = np.empty((capacity, 2))
        n_out = 0
        for b in range(n_batch):
            m, t = _scene_search(positions, b, r2, cell, max_cells, index, key, xs, ys,
                                 sorted_index, sorted_key, cell_start, bounds, other, first_of)
            if m == -2:
                other = np.empty(2 * t, dtype=np.intp)
                m, t = _scene_search(positions, b, r2, cell, max_cells, index, key, xs, ys,
                                     sorted_index, sorted_key, cell_start, bounds, other, first_of)
            if m == -1:
                return False, out_b[:0], out_i[:0], out_j[:0], out_offset[:0], out_distance[:0], out_unit[:0]
            if n_out + t > out_b.shape[0]:
                size = max(2 * out_b.shape[0], n_out + t)
                grown_b = np.empty(size, dtype=np.intp)
                grown_i = np.empty(size, dtype=np.intp)
                grown_j = np.empty(size, dtype=np.intp)
                grown_offset = np.empty((size, 2))
                grown_distance = np.empty(size)
                grown_unit = np.empty((size, 2))
                grown_distance[:n_out] = out_distance[:n_out]
                grown_unit[:n_out] = out_unit[:n_out]
                grown_b[:n_out] = out_b[:n_out]
                grown_i[:n_out] = out_i[:n_out]
                grown_j[:n_out] = out_j[:n_out]
                grown_offset[:n_out] = out_offset[:n_out]
                out_b, out_i, out_j = grown_b, grown_i, grown_j
                out_offset, out_distance, out_unit = grown_offset, grown_distance, grown_unit
            _scene_scatter(positions, b, m, t, index, other, first_of, count, out_b, out_i, out_j,
                           out_offset, out_distance, out_unit, n_out)
            n_out += t
        return True, out_b[:n_out], out_i[:n_out], out_j[:n_out], out_offset[:n_out], out_distance[:n_out], out_unit[:n_out]

    @_jit
    def _segment_sums(flat, values, size):  # pragma: no cover - compiled
        """``bincount(flat, weights=values[:, k], minlength=size)`` for every column k at once."""
        out = np.zeros((size, values.shape[1]))
        for p in range(flat.shape[0]):
            row = flat[p]
            for k in range(values.shape[1]):
                out[row, k] += values[p, k]
        return out


def nearest_neighbours(positions: AgentVectors, k: int, *, method: Method = "auto") -> IntArray:
    """Indices of each agent's ``k`` nearest other agents in its own scene.

    Parameters
    ----------
    positions : ndarray of shape (n_batch, n_agents, 2)
        Must be finite.
    k : int
        Number of neighbours, ``1 <= k <= n_agents - 1``.

    Returns
    -------
    ndarray of int, shape (n_batch, n_agents, k)
        Nearest first, ties to the lower index, whatever the method (the tree's candidates
        are ranked again on the exact squared distances), and independent of the other scenes
        of the batch.
    """
    positions = _check_positions(positions)
    n_batch, n_agents, _ = positions.shape
    integer(1, n_agents - 1, kind=f"an integer in [1, n_agents - 1 = {n_agents - 1}]")(k, "k")
    if not np.isfinite(positions).all():
        raise ValueError("positions must be finite for a nearest-neighbour search")
    if _choose(method, n_agents) == "dense":
        diff = positions[:, :, None, :] - positions[:, None, :, :]
        d2 = np.einsum("bijk,bijk->bij", diff, diff)
        d2[:, np.arange(n_agents), np.arange(n_agents)] = np.inf
        idx = np.argsort(d2, axis=2, kind="stable")[:, :, :k]
        return idx.astype(np.intp)
    # Scenes sit further apart than any within-scene distance, so a point's nearest points all lie
    # in its own scene. The tree ranks them on shifted (rounded) coordinates: take a few spare
    # candidates and rank them again exactly as the dense search does (squared distance on the
    # original coordinates, ties to the lower index), so that the result never depends on the
    # other scenes of the batch.
    candidates = min(n_agents, k + 1 + _KNN_SPARE)
    points, index = _stacked(positions, margin=None)
    _, found = cKDTree(points).query(points, k=candidates)
    found = (index[found] % n_agents).reshape(n_batch, n_agents, candidates)
    scene = np.arange(n_batch)[:, None, None]
    diff = positions[:, :, None, :] - positions[scene, found]
    d2 = np.einsum("bijk,bijk->bij", diff, diff)
    d2[found == np.arange(n_agents)[None, :, None]] = np.inf  # the agent itself goes last
    order = np.lexsort((found, d2), axis=-1)
    return np.take_along_axis(found, order, axis=-1)[:, :, :k].astype(np.intp)


#: spare candidates of the tree's nearest-neighbour query, re-ranked exactly
_KNN_SPARE = 8


__all__ = [
    "DENSE_MAX_AGENTS",
    "HAVE_NUMBA",
    "Pairs",
    "find_pairs",
    "find_pairs_between",
    "nearest_neighbours",
    "squared_threshold",
    "unit_vectors",
]
