"""The fused step: the Strömbom sheep and the heuristic dog compiled as one numba kernel.

The reference step (:class:`dogsim.flock.StrombomFlock`) evaluates the sheep's forces as
:mod:`forcefit.terms` features on a :class:`~forcefit.terms.Scene`, one numpy operation per
force for the whole batch; the heuristic dog (:class:`dogsim.shepherd.HeuristicDog`) is numpy too,
and :func:`dogsim.runner.run` calls both once per step from Python. This module computes the
same numbers in compiled loops (numba, without the GIL), parallel over episodes: the episodes
of a batch are dealt out to one thread per core (:func:`set_threads`, :func:`get_threads`):

* :func:`sheep_step` is :meth:`StrombomFlock.step` after :func:`dogsim.flock.noise_from_uniforms`
  (the sheep's response to the dog's new position, from a step's uniform draws), for every
  episode of a batch;
* :func:`run_heuristic` runs whole blocks of steps of a :class:`dogsim.env.HerdingSimulation`
  under a :class:`~dogsim.shepherd.HeuristicDog` (with several dogs, each running it on its own:
  the naive strategy) without returning to Python: the dogs' rule, their moves, the sheep's step,
  the goal test, for as many steps as the random draws of the block last.

The kernel is a second *implementation* of the reference rules, not a second model: it performs
the same floating-point operations in the same order (the centre of mass as a running sum, each
sheep's repulsion summed over its neighbours in increasing index as
:meth:`forcefit.neighbours.Pairs.sum_per_agent` does, the same ``1e-12`` threshold of
:func:`forcefit.neighbours.unit_vectors`, the same squared radius
:func:`forcefit.neighbours.squared_threshold`), so that its trajectories equal the reference's,
bit for bit on the machines we measured; the tests require agreement within 1e-12. The neighbours
within r_a are found with a cell list per episode (cells of side r_a; the sheep sorted by cell, by
counting while the grid over the flock has few cells for its sheep, else by a radix sort of the
cells' keys, so that sorting costs O(N)); only the sheep that move in a step (the
dog within r_s, or a grazing draw) have their forces computed, the others stand as in the
reference.

Where it applies (:func:`fused_applies`): numba is installed, any number of dogs (the dog
repulsion summed over the dogs in order, as the reference sums it), the Strömbom terms with
or without the fence and obstacles of :class:`~dogsim.flock.FlockParams` (added after
``rho_a R_a``, in the reference's order), no extra sheep terms, attraction to the global
centre of mass (``FlockParams(n_neighbours=None)``, the thesis's). :func:`run_heuristic` also needs the thesis's
chapter 2 episode (:func:`heuristic_applies`: full vision, one goal, success or time alone, one
step per decision). Elsewhere the reference step runs. :class:`~dogsim.env.HerdingSimulation` and
:func:`~dogsim.runner.run` take ``engine="auto" | "fused" | "reference"`` (:data:`ENGINES`);
``"auto"`` picks the fused step where it applies.
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from dogsim._typing import EpisodeVectors, FlockArray
from dogsim.flock import FlockParams
from forcefit.neighbours import HAVE_NUMBA, squared_threshold
from forcefit.validation import one_of, positive_int

#: the simulation engines: ``"auto"`` (fused where it applies), ``"fused"``, ``"reference"``
ENGINES: tuple[str, ...] = ("auto", "fused", "reference")

#: a vector no longer than this has no direction (:func:`forcefit.neighbours.unit_vectors`)
_ZERO = 1e-12
#: the sheep are sorted into cells by counting while the grid over the flock has fewer than
#: this many cells per sheep (plus 256, and at least 2**_RADIX_BITS), else by a radix sort of the
#: cells' keys
_CELLS_PER_SHEEP = 8
#: the sheep are sorted by cell in digits of this many bits when the grid has too many cells for
#: a counting sort (a flock with far stragglers)
_RADIX_BITS = 11
#: a sheep's neighbours are sorted by insertion up to this many, else by numba's quicksort
_INSERTION_MAX = 24
#: how a step found the sheep's neighbours (:func:`_sort_by_cell`): every pair tested, cells
#: sorted by counting (cell_start then holds where each cell ends), cells sorted by radix
_ALL_PAIRS, _COUNTED, _RADIX = 0, 1, 2
#: beyond this many cells along an axis the episode falls back to the all-pairs loop
_MAX_CELLS_PER_AXIS = 1_000_000
#: cells are this much larger than r_a, so that rounding never splits a pair over two cells
_CELL_MARGIN = 1e-8

# indices of the sheep parameters in the array the kernels take; the obstacles follow as
# (x, y, radius) triples from _OBSTACLES on
_R2, _CELL, _RS, _H, _C, _RHO_A, _RHO_S, _E, _DELTA, _P, _RHO_W, _WALL, _FENCE, _OBSTACLES = range(14)


def fused_applies(config: Any) -> str | None:
    """Why the fused sheep step cannot run the task ``config``, or None when it can.

    Parameters
    ----------
    config : HerdingConfig
        The fused step holds the Strömbom terms with any number of dogs, the fence and the
        obstacles of ``config.flock`` (no extra sheep terms), attraction to the global centre
        of mass.

    Returns
    -------
    str or None
        The reason, or None when the fused step applies.
    """
    flock = config.flock
    if not HAVE_NUMBA:
        return "the fused step needs numba (pip install numba)"
    if flock.n_neighbours is not None:
        return "the fused step has no local centre of mass (FlockParams(n_neighbours=...))"
    if getattr(config, "sheep_terms", ()):
        return "the fused step has the Strömbom terms alone (no sheep_terms)"
    return None


def heuristic_applies(config: Any) -> str | None:
    """Why :func:`run_heuristic` cannot run the task ``config``, or None when it can.

    Beyond :func:`fused_applies`: the dog sees every sheep, the goal is the same in every
    episode, an episode ends by success or time alone, one step per decision (the thesis's
    chapter 2 task).
    """
    reason = fused_applies(config)
    if reason is not None:
        return reason
    if getattr(config, "vision_radius", None) is not None or getattr(config, "view_angle", None) is not None:
        return "the fused heuristic dog sees every sheep"
    if getattr(config, "goal_spread", 0.0):
        return "the fused heuristic dog has one goal for every episode"
    if getattr(config, "max_goal_distance", None) is not None or getattr(config, "max_spread", None) is not None:
        return "the fused run ends an episode by success or time alone"
    if getattr(config, "action_repeat", 1) != 1:
        return "the fused run takes one step per decision"
    return None


def resolve_engine(engine: str, config: Any) -> str:
    """``"fused"`` or ``"reference"``: the engine that ``engine`` names for the task ``config``.

    ``"auto"`` is ``"fused"`` where :func:`fused_applies`; ``"fused"`` where it does not raises
    ``ValueError`` with the reason.
    """
    one_of(ENGINES)(engine, "engine")
    reason = fused_applies(config)
    if engine == "auto":
        return "reference" if reason is not None else "fused"
    if engine == "fused" and reason is not None:
        raise ValueError(f"engine='fused' cannot run this task: {reason}")
    return engine


def sheep_parameters(params: FlockParams) -> np.ndarray:
    """The sheep's parameters as the kernels read them (one float64 array).

    The fence's side is -1 without a fence; the obstacles' (x, y, radius) follow in order.
    """
    r_a = float(params.r_a)
    values = [0.0] * _OBSTACLES
    values[_R2] = squared_threshold(r_a)
    values[_CELL] = r_a * (1.0 + _CELL_MARGIN)
    values[_RS] = float(params.r_s)
    values[_H] = float(params.h)
    values[_C] = float(params.c)
    values[_RHO_A] = float(params.rho_a)
    values[_RHO_S] = float(params.rho_s)
    values[_E] = float(params.e)
    values[_DELTA] = float(params.delta)
    values[_P] = float(params.p)
    values[_RHO_W] = float(params.rho_w)
    values[_WALL] = float(params.wall_distance)
    values[_FENCE] = -1.0 if params.fence is None else float(params.fence)
    for x, y, radius in params.obstacles:
        values += [float(x), float(y), float(radius)]
    return np.array(values)


def sheep_step(
    positions: FlockArray,
    headings: FlockArray,
    dog: EpisodeVectors,
    uniforms: FlockArray,
    params: FlockParams,
) -> tuple[FlockArray, FlockArray]:
    """One step of every episode's sheep, compiled: the reference step's numbers.

    The same as ``StrombomFlock(params).step(positions, headings, dog, *noise_from_uniforms(
    uniforms, params.p))`` (:meth:`dogsim.flock.StrombomFlock.step`).

    Parameters
    ----------
    positions, headings : ndarray of shape (n_episodes, n_sheep, 2)
    dog : ndarray of shape (n_episodes, 2) or (n_episodes, n_dogs, 2)
        The dogs' positions the sheep respond to.
    uniforms : ndarray of shape (n_episodes, n_sheep, 2)
        The step's uniform draws in [0, 1): column 0 the noise angle over 2 pi, column 1 the
        grazing draw (:func:`dogsim.flock.noise_from_uniforms`).
    params : FlockParams
        With ``n_neighbours=None`` (:func:`fused_applies`); its fence and obstacles are applied.

    Returns
    -------
    positions, headings : ndarray of shape (n_episodes, n_sheep, 2)
        New arrays.
    """
    if not HAVE_NUMBA:
        raise ValueError("the fused step needs numba (pip install numba)")
    if params.n_neighbours is not None:
        raise ValueError("the fused step has no local centre of mass (FlockParams(n_neighbours=...))")
    positions = np.ascontiguousarray(positions, dtype=float)
    headings = np.ascontiguousarray(headings, dtype=float)
    dog = np.ascontiguousarray(dog, dtype=float)
    uniforms = np.ascontiguousarray(uniforms, dtype=float)
    if positions.ndim != 3 or positions.shape[-1] != 2:
        raise ValueError(f"positions must have shape (n_episodes, n_sheep, 2), got {positions.shape}")
    for name, array in (("headings", headings), ("uniforms", uniforms)):
        if array.shape != positions.shape:
            raise ValueError(f"{name} must have the shape of positions {positions.shape}, got {array.shape}")
    n = positions.shape[0]
    if dog.shape == (n, 2):
        dog = dog[:, None, :]
    if dog.ndim != 3 or dog.shape[0] != n or dog.shape[2] != 2:
        raise ValueError(f"dog must have shape ({n}, 2) or ({n}, n_dogs, 2), got {dog.shape}")
    new_positions = positions.copy()
    new_headings = headings.copy()
    state = (new_positions, new_headings, np.ascontiguousarray(dog), np.zeros(dog.shape), np.zeros(n, np.intp),
             np.zeros(n, bool), np.zeros(n, bool))
    # no goal (radius -1) and no time limit: the sheep's step alone
    _launch(*state, uniforms[:, None], 0, 1, sheep_parameters(params), np.zeros(6), np.array([0.0, 0.0, -1.0]),
            np.iinfo(np.intp).max, False)
    return new_positions, new_headings


_threads: int | None = None
_pool: ThreadPoolExecutor | None = None
#: below this many sheep-steps in a call the kernel runs on the calling thread alone
_MIN_THREADED_WORK = 20_000


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system reports it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def get_threads() -> int:
    """The threads the fused kernel runs on: :func:`set_threads`, else every available core."""
    return available_cores() if _threads is None else _threads


def set_threads(n: int | None) -> None:
    """Run the fused kernel on ``n`` threads (None: one per available core).

    The threads take the episodes of a batch in parts (:func:`for_parts`); the episodes are
    independent, so the numbers do not depend on ``n``.
    """
    global _threads, _pool
    _threads = None if n is None else positive_int(n, "n")
    if _pool is not None:
        _pool.shutdown()
        _pool = None


def _guided_chunks(n_rows: int, threads: int) -> list[tuple[int, int]]:
    """``(start, stop)`` of the chunks that the threads take in turn: each a share of what is
    left (``ceil(left / (2 threads))`` rows, at least one), so the chunks shrink towards the end
    and the last ones even out the threads' finishing times."""
    chunks, start = [], 0
    while start < n_rows:
        size = max(1, -(-(n_rows - start) // (2 * threads)))
        chunks.append((start, start + size))
        start += size
    return chunks


def for_parts(function: Any, rows: np.ndarray, work: int) -> None:
    """Call ``function(part)`` on consecutive parts of ``rows``, shared out over :func:`get_threads` threads.

    The parts shrink from about ``len(rows) / (2 threads)`` rows to one
    (:func:`_guided_chunks`), and each thread, the calling one included, takes the next part
    as soon as it is free, so a thread that runs slower (its episodes took more work, its core
    is shared) does less of the work. For functions that release the GIL and treat each row on
    its own (the compiled kernels, numpy's random draws), so the result does not depend on who
    ran which part. With one thread, or ``work`` (sheep-steps) below ``_MIN_THREADED_WORK``,
    ``function(rows)`` runs on the calling thread alone.
    """
    global _pool
    rows = np.asarray(rows, dtype=np.intp)
    threads = min(get_threads(), rows.size)
    if threads <= 1 or work < _MIN_THREADED_WORK:
        function(rows)
        return
    if _pool is None:  # the calling thread is one of the threads
        _pool = ThreadPoolExecutor(max_workers=get_threads() - 1, thread_name_prefix="dogsim-fused")
    chunks = iter(_guided_chunks(rows.size, threads))
    lock = threading.Lock()

    def work_through() -> None:
        while True:
            with lock:
                chunk = next(chunks, None)
            if chunk is None:
                return
            function(rows[chunk[0]:chunk[1]])

    futures = [_pool.submit(work_through) for _ in range(threads - 1)]
    try:
        work_through()
    finally:
        for future in futures:
            future.result()


def _launch(sheep, headings, dogs, dog_headings, steps, success, done, draws, first, n_block, prm, dog_prm, goal,
            max_steps, heuristic, before=None):  # type: ignore[no-untyped-def]
    """Run :func:`_advance` on the running episodes, dealt out by :func:`for_parts`.

    ``before(part)``, when given, runs on each thread before its part's steps (the random
    draws of those episodes). Returns ``took``, shape (n_episodes, n_block): 1 where an episode
    took that step.
    """
    n_episodes = sheep.shape[0]
    took = np.zeros((n_episodes, n_block), dtype=np.intp)
    args = (sheep, headings, dogs, dog_headings, steps, success, done, draws, int(first), int(n_block), prm, dog_prm, goal,
            int(max_steps), bool(heuristic))

    def advance(part: np.ndarray) -> None:
        if before is not None:
            before(part)
        _advance(*args, part, took)

    for_parts(advance, np.flatnonzero(~done), n_episodes * sheep.shape[1] * n_block)
    return took


def dog_parameters(dog: Any, n_sheep: int, r_a: float, dog_speed: float) -> np.ndarray:
    """The heuristic dog's numbers as the block kernel reads them.

    ``[f_N, r_a, r_a sqrt(N), collecting speed, driving speed, stop distance]``, computed as
    :meth:`dogsim.shepherd.HeuristicDog.move` computes them.
    """
    from dogsim.shepherd import collecting_threshold

    speed = float(dog_speed) if dog.speed is None else float(dog.speed)
    driving = speed if dog.driving_speed is None else float(dog.driving_speed)
    stop = 3.0 * r_a if dog.stop_distance is None else float(dog.stop_distance)
    return np.array(
        [collecting_threshold(n_sheep, r_a), float(r_a), float(r_a) * math.sqrt(n_sheep), speed, driving, stop]
    )


def run_heuristic(simulation: Any, dog: Any, progress: Any = None) -> Any:
    """Run every episode of ``simulation`` to its end under the heuristic ``dog``, compiled.

    The same trajectories as stepping ``simulation`` with ``dog.command(state).displacement``
    (what :func:`dogsim.runner.run` does with the reference engine), a block of random draws at
    a time (:class:`dogsim.env.HerdingSimulation` draws each episode's numbers in blocks of
    steps; the kernel runs until the block is used up or every episode is done).

    Parameters
    ----------
    simulation : HerdingSimulation
        Advanced in place (its state and its clock), as its own steps would.
    dog : HeuristicDog
    progress : callable, optional
        Called after every step as ``progress(steps_done, n_running)`` (after each block).

    Returns
    -------
    HerdingState
        The final state.
    """
    import dataclasses

    config = simulation.config
    flock = config.flock
    prm = sheep_parameters(flock)
    dog_prm = dog_parameters(dog, simulation.n_sheep, flock.r_a, config.dog_speed)
    goal = np.array([float(config.goal[0]), float(config.goal[1]), float(config.goal_radius)])
    state = simulation.state
    t = simulation.clock
    while not state.done.all():
        draws, first = simulation.block_draws(np.flatnonzero(~state.done), fill=False)
        n_block = draws.shape[1] - first
        sheep = state.sheep.copy()
        headings = state.headings.copy()
        dogs = state.dogs.copy()
        dog_headings = state.dog_headings.copy()
        steps = state.steps.copy()
        success = state.success.copy()
        done = state.done.copy()
        took = _launch(sheep, headings, dogs, dog_headings, steps, success, done, draws, first, n_block, prm,
                       dog_prm, goal, int(config.max_steps), True,
                       before=simulation.fill_block if first == 0 else None)
        running = took.sum(axis=0)
        taken = max(1, int(np.count_nonzero(running))) if done.all() else n_block
        simulation.advance_clock(taken)
        state = dataclasses.replace(
            state, sheep=sheep, headings=headings, dogs=dogs, dog_headings=dog_headings,
            steps=steps, success=success, done=done,
        )
        simulation.state = state
        if progress is not None:
            for k in range(taken):
                t += 1
                progress(t, int(running[k + 1]) if k + 1 < n_block else int((~done).sum()))
    return state


if HAVE_NUMBA:
    import numba

    _jit = numba.njit(cache=True, nogil=True)
    #: the helpers are inlined into the kernel: a call between compiled functions passes every
    #: array with a reference count (atomic operations), which cost more than the helper's work
    _inline = numba.njit(cache=True, nogil=True, inline="always")

    @_inline
    def _unit(x, y):  # pragma: no cover - compiled
        """``unit_vectors`` of one vector: (x, y) / |(x, y)|, zero when shorter than 1e-12."""
        norm = np.sqrt(x * x + y * y)
        if norm > 1e-12:
            return x / norm, y / norm
        return 0.0, 0.0

    @_inline
    def _radix_sort(key, idx, spare, count, n, n_cells):  # pragma: no cover - compiled
        """``idx``: the sheep 0..n-1 in increasing ``key`` (ties in increasing index), O(N).

        A least-significant-digit radix sort of the cell keys (each below ``n_cells``), in
        digits of ``_RADIX_BITS`` bits counted in ``count``: stable, so the order is the
        counting sort's. ``spare`` is scratch of n entries, ``count`` of ``2**_RADIX_BITS + 1``.
        """
        for i in range(n):
            idx[i] = i
        mask = (1 << _RADIX_BITS) - 1
        shift = 0
        while shift == 0 or (n_cells - 1) >> shift > 0:
            for c in range(mask + 2):
                count[c] = 0
            for t in range(n):
                count[((key[idx[t]] >> shift) & mask) + 1] += 1
            for c in range(mask + 1):
                count[c + 1] += count[c]
            for t in range(n):
                i = idx[t]
                d = (key[i] >> shift) & mask
                spare[count[d]] = i
                count[d] += 1
            for t in range(n):
                idx[t] = spare[t]
            shift += _RADIX_BITS

    @_jit
    def _sort_by_cell(pos, cell, key, idx, sorted_key, xs, ys, cell_start):  # pragma: no cover - compiled
        """Sort one episode's sheep by their cell of side ``cell``; returns (mode, ny).

        Cell (cx, cy) of a grid over the flock's bounding box (with a margin of one cell) has the
        key ``cx * ny + cy``, so the three cells (cx, cy - 1 .. cy + 1) of a column are the
        consecutive keys. ``idx[s]`` is the s-th sheep in key order, ``sorted_key``, ``xs`` and
        ``ys`` its key and coordinates: a counting sort while the grid has few cells for its
        sheep (``mode`` ``_COUNTED``; ``cell_start[c]`` is then where cell c + 1 starts), else a
        radix sort (``_RADIX``, a flock with far stragglers), O(N) either way. ``mode`` is
        ``_ALL_PAIRS`` when the flock spans more than ``_MAX_CELLS_PER_AXIS`` cells (every pair is
        then tested).
        """
        n = pos.shape[0]
        lo_x = np.inf
        lo_y = np.inf
        hi_x = -np.inf
        hi_y = -np.inf
        for i in range(n):
            lo_x = min(lo_x, pos[i, 0])
            lo_y = min(lo_y, pos[i, 1])
            hi_x = max(hi_x, pos[i, 0])
            hi_y = max(hi_y, pos[i, 1])
        span_x = (hi_x - lo_x) / cell
        span_y = (hi_y - lo_y) / cell
        if not (span_x <= _MAX_CELLS_PER_AXIS and span_y <= _MAX_CELLS_PER_AXIS):
            return _ALL_PAIRS, np.int64(0)
        ny = np.int64(span_y) + 3
        n_cells = (np.int64(span_x) + 3) * ny
        for i in range(n):
            cx = np.int64((pos[i, 0] - lo_x) / cell) + 1
            cy = np.int64((pos[i, 1] - lo_y) / cell) + 1
            key[i] = cx * ny + cy
        mode = _COUNTED if n_cells < cell_start.shape[0] else _RADIX
        if mode == _COUNTED:
            for c in range(n_cells + 1):
                cell_start[c] = 0
            for i in range(n):
                cell_start[key[i] + 1] += 1
            for c in range(n_cells):
                cell_start[c + 1] += cell_start[c]
            for i in range(n):
                t = cell_start[key[i]]
                cell_start[key[i]] = t + 1
                idx[t] = i
        else:
            _radix_sort(key, idx, sorted_key, cell_start, n, n_cells)
        for t in range(n):
            i = idx[t]
            sorted_key[t] = key[i]
            xs[t] = pos[i, 0]
            ys[t] = pos[i, 1]
        return mode, ny

    @_jit
    def _scratch(n, n_dogs):  # pragma: no cover - compiled
        key = np.empty(n, dtype=np.int64)
        idx = np.empty(n, dtype=np.intp)
        sorted_key = np.empty(n, dtype=np.int64)
        xs = np.empty(n)
        ys = np.empty(n)
        cell_start = np.empty(max(_CELLS_PER_SHEEP * n + 257, (1 << _RADIX_BITS) + 2), dtype=np.intp)
        threatened = np.empty(n, dtype=np.bool_)
        dog_d = np.empty((n, max(n_dogs, 1)))
        nb_j = np.empty(n, dtype=np.intp)
        nb_ux = np.empty(n)
        nb_uy = np.empty(n)
        perm = np.empty(n, dtype=np.intp)
        bounds = np.zeros(6, dtype=np.intp)
        return key, idx, sorted_key, xs, ys, cell_start, threatened, dog_d, nb_j, nb_ux, nb_uy, perm, bounds

    @_inline
    def _centre(pos):  # pragma: no cover - compiled
        """The centre of mass, summed in index order (as numpy's ``mean(axis=1)``)."""
        n = pos.shape[0]
        sx = 0.0
        sy = 0.0
        for i in range(n):
            sx += pos[i, 0]
            sy += pos[i, 1]
        return sx / n, sy / n

    @_jit
    def _sheep_step(pos, head, cx, cy, dogs, u, prm, out_pos, out_head, key, idx, sorted_key, xs, ys,
                    cell_start, threatened, dog_d, nb_j, nb_ux, nb_uy, perm, bounds):  # pragma: no cover - compiled
        """One episode's sheep step (``StrombomFlock._step``): reads pos/head, writes out_pos/out_head.

        (cx, cy) is the centre of mass of ``pos``, ``dogs`` the dogs' positions, shape (n_dogs, 2)
        (the dog repulsion is summed over the dogs in order). ``out_pos`` may not be ``pos``; ``out_head`` may
        be ``head``. A sheep that does not move this step (no dog within r_s, no grazing draw)
        keeps its position and heading and its forces are not computed. The others are visited
        in cell order, so that consecutive sheep read neighbouring memory, and each one's
        neighbours are found among the sheep of the three key runs of its column and the two
        beside it (read off the counting sort's cell starts, or, after a radix sort, by pointers
        that only move forward).
        """
        n = pos.shape[0]
        r_s = prm[_RS]
        h = prm[_H]
        c = prm[_C]
        rho_a = prm[_RHO_A]
        rho_s = prm[_RHO_S]
        e = prm[_E]
        delta = prm[_DELTA]
        p = prm[_P]
        r2 = prm[_R2]
        rho_w = prm[_RHO_W]
        wall = prm[_WALL]
        fence = prm[_FENCE]
        n_obstacles = (prm.shape[0] - _OBSTACLES) // 3
        two_pi = 2.0 * np.pi
        n_dogs = dogs.shape[0]
        movers = 0
        for i in range(n):
            near = False
            for j in range(n_dogs):
                ox = pos[i, 0] - dogs[j, 0]
                oy = pos[i, 1] - dogs[j, 1]
                d = np.sqrt(ox * ox + oy * oy)
                dog_d[i, j] = d  # read again below if the sheep moves
                if d < r_s:
                    near = True
            threatened[i] = near
            out_pos[i, 0] = pos[i, 0]
            out_pos[i, 1] = pos[i, 1]
            if near or u[i, 1] < p:
                movers += 1
        if movers == 0:
            for i in range(n):
                out_head[i, 0] = head[i, 0]
                out_head[i, 1] = head[i, 1]
            return
        mode = _ALL_PAIRS
        ny = np.int64(0)
        if n >= 2:
            mode, ny = _sort_by_cell(pos, prm[_CELL], key, idx, sorted_key, xs, ys, cell_start)
        if mode == _ALL_PAIRS:  # the sheep in index order, as the cells' scan reads them
            for i in range(n):
                idx[i] = i
                xs[i] = pos[i, 0]
                ys[i] = pos[i, 1]
        for a in range(6):
            bounds[a] = 0
        for t in range(n):
            i = idx[t]
            near = threatened[i]
            if not (near or u[i, 1] < p):
                out_head[i, 0] = head[i, 0]
                out_head[i, 1] = head[i, 1]
                continue
            x = pos[i, 0]
            y = pos[i, 1]
            # R_a: the neighbours closer than r_a, summed in increasing index
            m = 0
            if n >= 2:
                # the candidates closer than r_a, gathered without a branch: their positions in the
                # sorted order first (in cells: the sheep of the 3 x 3 cells round the own one) ...
                if mode == _ALL_PAIRS:
                    for q in range(n):
                        dx = x - xs[q]
                        dy = y - ys[q]
                        nb_j[m] = q
                        m += np.intp((dx * dx + dy * dy < r2) & (q != t))
                else:
                    own = sorted_key[t]
                    for column in range(3):
                        low = own + (column - 1) * ny - 1  # the column's three keys low .. low + 2
                        if mode == _COUNTED:  # cell_start[c]: where cell c + 1 starts
                            start = cell_start[low - 1] if low > 0 else 0
                            stop = cell_start[low + 2]
                        else:  # pointers that only move forward
                            start = bounds[2 * column]
                            while start < n and sorted_key[start] < low:
                                start += 1
                            stop = max(start, bounds[2 * column + 1])
                            while stop < n and sorted_key[stop] < low + 3:
                                stop += 1
                            bounds[2 * column] = start
                            bounds[2 * column + 1] = stop
                        for q in range(start, stop):
                            dx = x - xs[q]
                            dy = y - ys[q]
                            nb_j[m] = q
                            m += np.intp((dx * dx + dy * dy < r2) & (idx[q] != i))
                # ... then their unit vectors
                for a in range(m):
                    q = nb_j[a]
                    dx = x - xs[q]
                    dy = y - ys[q]
                    dd = np.sqrt(dx * dx + dy * dy)
                    perm[a] = (idx[q] << 32) | a  # sorted below by the neighbour's index
                    if dd > 1e-12:
                        nb_ux[a] = dx / dd
                        nb_uy[a] = dy / dd
                    else:
                        nb_ux[a] = 0.0
                        nb_uy[a] = 0.0
            rx = 0.0
            ry = 0.0
            if m > 0:
                # the unit vectors summed in increasing neighbour index, as the reference sums them
                # (written out here: an inlined call on arrays costs reference counts per sheep)
                sx = 0.0
                sy = 0.0
                # (the neighbour's index and its place in nb_ux, nb_uy packed into one integer)
                if m <= _INSERTION_MAX:
                    for a in range(1, m):
                        packed = perm[a]
                        b = a - 1
                        while b >= 0 and perm[b] > packed:
                            perm[b + 1] = perm[b]
                            b -= 1
                        perm[b + 1] = packed
                else:
                    perm[:m].sort()
                for a in range(m):
                    place = perm[a] & 0xFFFFFFFF
                    sx += nb_ux[place]
                    sy += nb_uy[place]
                rx, ry = _unit(sx, sy)
            ix, iy = _unit(head[i, 0], head[i, 1])
            angle = two_pi * u[i, 0]
            tx = ix * h
            ty = iy * h
            tx += rx * rho_a
            ty += ry * rho_a
            if fence >= 0.0:  # RectangularWall(0, fence, 0, fence, wall_distance, approach=False)
                px = (1.0 if x - 0.0 < wall else 0.0) - (1.0 if fence - x < wall else 0.0)
                py = (1.0 if y - 0.0 < wall else 0.0) - (1.0 if fence - y < wall else 0.0)
                scale = max(1.0, np.sqrt(px * px + py * py))
                tx += (px / scale) * rho_w
                ty += (py / scale) * rho_w
            for o in range(n_obstacles):  # CircularObstacle(x, y, radius, wall_distance)
                base = _OBSTACLES + 3 * o
                ox = x - prm[base]
                oy = y - prm[base + 1]
                ux, uy = _unit(ox, oy)
                gate = 1.0 if np.sqrt(ox * ox + oy * oy) - prm[base + 2] < wall else 0.0
                tx += (gate * ux) * rho_w
                ty += (gate * uy) * rho_w
            tx += np.cos(angle) * e
            ty += np.sin(angle) * e
            if near:
                ax, ay = _unit(cx - x, cy - y)
                # R_s: sum over the dogs, in order, of [|x - d_j| < r_s] unit(x - d_j)
                dx = 0.0
                dy = 0.0
                for j in range(n_dogs):
                    ox = x - dogs[j, 0]
                    oy = y - dogs[j, 1]
                    d = dog_d[i, j]
                    gate = 1.0 if d < r_s else 0.0
                    if d > 1e-12:
                        ux = ox / d
                        uy = oy / d
                    else:
                        ux = 0.0
                        uy = 0.0
                    if j == 0:
                        dx = gate * ux
                        dy = gate * uy
                    else:
                        dx += gate * ux
                        dy += gate * uy
                tx += ax * c + dx * rho_s
                ty += ay * c + dy * rho_s
            norm = np.sqrt(tx * tx + ty * ty)
            if norm > 1e-12:
                ux = tx / norm
                uy = ty / norm
                out_pos[i, 0] = x + ux * delta
                out_pos[i, 1] = y + uy * delta
                out_head[i, 0] = ux
                out_head[i, 1] = uy
            else:
                out_head[i, 0] = head[i, 0]
                out_head[i, 1] = head[i, 1]

    @_inline
    def _heuristic_move(pos, cx, cy, dog_x, dog_y, goal_x, goal_y, dog_prm):  # pragma: no cover - compiled
        """``HeuristicDog.move`` for one episode (centre of mass (cx, cy)): the dog's displacement."""
        n = pos.shape[0]
        f_n = dog_prm[0]
        r_a = dog_prm[1]
        drive_offset = dog_prm[2]
        speed = dog_prm[3]
        driving = dog_prm[4]
        stop = dog_prm[5]
        far = 0
        far_d = -1.0
        near_d2 = np.inf
        for i in range(n):
            ox = pos[i, 0] - cx
            oy = pos[i, 1] - cy
            d = np.sqrt(ox * ox + oy * oy)
            if d > far_d:
                far_d = d
                far = i
            qx = pos[i, 0] - dog_x
            qy = pos[i, 1] - dog_y
            near_d2 = min(near_d2, qx * qx + qy * qy)
        fx = pos[far, 0]
        fy = pos[far, 1]
        collecting = far_d > f_n
        if collecting:
            ux, uy = _unit(fx - cx, fy - cy)
            tx = fx + r_a * ux
            ty = fy + r_a * uy
        else:
            ux, uy = _unit(cx - goal_x, cy - goal_y)
            tx = cx + drive_offset * ux
            ty = cy + drive_offset * uy
        ox = tx - dog_x
        oy = ty - dog_y
        distance = np.sqrt(ox * ox + oy * oy)
        wx, wy = _unit(ox, oy)
        step = min(speed if collecting else driving, distance)
        if np.sqrt(near_d2) < stop:
            step = 0.0
        return wx * step, wy * step

    @_jit
    def _advance(sheep, headings, dogs, dog_headings, steps, success, done, draws, first, n_block, prm, dog_prm,
                 goal, max_steps, heuristic, rows, took):  # pragma: no cover - compiled
        """Up to ``n_block`` steps of the running episodes among ``rows``, in place.

        Each step: the heuristic dog moves (when ``heuristic``; else the dogs stand where the
        caller put them, and ``n_block`` is 1), the sheep respond with the draws
        ``draws[b, first + k]``, the step counts, and the goal and time limit are tested.
        ``took[b, k]`` is set to 1 for the steps episode b took.
        """
        n = sheep.shape[1]
        goal_x = goal[0]
        goal_y = goal[1]
        radius = goal[2]
        scratch = _scratch(n, dogs.shape[1])
        key, idx, sorted_key, xs, ys, cell_start, threatened, dog_d, nb_j, nb_ux, nb_uy, perm, bounds = scratch
        other = np.empty((n, 2))
        for r in range(rows.shape[0]):
            b = rows[r]
            if done[b]:
                continue
            pos = sheep[b]
            buffer = other
            head = headings[b]
            cx, cy = _centre(pos)
            swapped = False
            for k in range(n_block):
                if heuristic:  # every dog runs the heuristic on its own (from the same sheep)
                    for j in range(dogs.shape[1]):
                        mx, my = _heuristic_move(pos, cx, cy, dogs[b, j, 0], dogs[b, j, 1], goal_x, goal_y, dog_prm)
                        length = mx * mx + my * my
                        if length > 0.0:  # the dog's heading: the direction of its last move
                            dog_headings[b, j, 0], dog_headings[b, j, 1] = _unit(mx, my)
                        dogs[b, j, 0] = dogs[b, j, 0] + mx
                        dogs[b, j, 1] = dogs[b, j, 1] + my
                _sheep_step(pos, head, cx, cy, dogs[b], draws[b, first + k], prm, buffer, head,
                            key, idx, sorted_key, xs, ys, cell_start, threatened, dog_d, nb_j, nb_ux, nb_uy, perm,
                            bounds)
                pos, buffer = buffer, pos
                swapped = not swapped
                took[b, k] = 1
                steps[b] += 1
                cx, cy = _centre(pos)
                gx = cx - goal_x
                gy = cy - goal_y
                if np.sqrt(gx * gx + gy * gy) < radius:
                    success[b] = True
                if success[b] or steps[b] >= max_steps:
                    done[b] = True
                    break
            if swapped:
                sheep[b, :, :] = pos


__all__ = [
    "ENGINES",
    "available_cores",
    "dog_parameters",
    "get_threads",
    "set_threads",
    "for_parts",
    "fused_applies",
    "heuristic_applies",
    "resolve_engine",
    "run_heuristic",
    "sheep_parameters",
    "sheep_step",
]
