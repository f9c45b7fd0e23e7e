"""A species nobody here recorded: zebrafish tracked with idtracker.ai (issue 6, part 5).

::

    python -m studies.fish [--data FILE.npy] [--out DIR] [--cutoff HZ] [--arena SHAPE] ...

Without ``--data`` the study reads the eight zebrafish that ship with ``trajectorytools``
(``trajectorytools/data/test_trajectories_idtrackerai.npy``: 508 frames at 28 fps, pixels, body
length 58 px in the file; ``pip install 'herding[fish]'``). With ``--data`` it runs the same
analysis on any idtracker.ai trajectories file (``trajectories.npy``, ``without_gaps.npy``).

What it does, in order:

1. **Read** the file with :func:`forcefit.data.read_idtracker` (pixels, the file's body length).
2. **Cut-off** of the low-pass filter, unless given: Winter's residual analysis
   (:func:`residual_cutoff`) of the gap-filled recording. The RMS difference between raw and
   filtered positions falls linearly at high cut-offs, where the filter removes only tracking
   noise; that line's intercept estimates the noise, and the cut-off is where the residual comes
   down to it. Zebrafish: noise 0.75 px (0.013 BL) RMS, cut-off 4.96 Hz. The velocity spectrum
   agrees: 95 % of the velocity variance lies below 2.8 Hz, 98 % below 4.6 Hz, and above about
   8 Hz the spectrum is a flat floor (the centroid's tail-beat wiggle and tracking jitter).
3. **Blocks**: the recording is cut into ``n_blocks`` contiguous blocks of frames (5: 3.6 s each
   for the zebrafish), and each block is preprocessed on its own, as a separate recording would
   be, so that nothing of a held-out block reaches the others through the filter. Gaps of at
   most ``max_gap`` (0.4 s, 11 frames) are filled linearly (:func:`forcefit.preprocess.fill_gaps`;
   the zebrafish have two of 9 frames); at a longer one the block is split, never bridged (one
   fish is lost for 23 frames); frames at a piece's ends in which some fish is missing are
   trimmed; positions are low-pass filtered (:func:`forcefit.preprocess.lowpass`, Butterworth
   order 2 forwards and backwards) and divided by the body length.
4. **Arena** (:func:`estimate_arena`): the smaller of the minimum enclosing circle and the
   bounding rectangle of the positions. The zebrafish arena is *not* circular: the fish follow
   two straight walls (x = 16.25 BL over 8 BL of y, y = 0.42 BL over 9 BL of x) that no circle
   fits, and the rectangle (135 BL²) encloses the positions more tightly than the circle
   (183 BL²). The wall becomes the parameters of a *custom* term written with
   :func:`forcefit.terms.force_term` as a user would (:func:`rectangular_wall`,
   :func:`circular_wall`; the same code is the tutorial ``docs/tutorials/new_species.md``). Its
   push is weighted by how directly the fish swims at the wall (``approach``): zebrafish follow
   walls, and a push on every fish near the wall, whatever its heading, predicts worse than
   inertia alone (``variants``).
5. **Library**: inertia, repulsion within r_rep, attraction in [r_rep, r_att), synchronisation
   with the nearest moving neighbour within r_sync, attraction to the group's centre, and the
   wall within d_wall of it. No herder.
6. **Held-out evaluation**, nested cross-validation over the blocks: every block in turn is held
   out; on the other four, the radii (a grid of 256 combinations) and the grouping (coefficients
   per fish shared across blocks, or one vector for all) are chosen by leave-one-block-out
   cross-validation; the model is fitted to those four blocks with
   :class:`forcefit.model.ForceModel` and predicts the held-out block one step ahead
   (:meth:`~forcefit.model.ForceModel.predict_velocity`). The baseline, inertia alone, is
   fitted the same way. The error is thesis eq. 4.9 (``1 - cos``,
   :func:`forcefit.metrics.directional_error`) over the moving frames of the moving fish, on
   the rows where both predict; ``directional_error_model`` and ``directional_error_baseline``
   are means over the held-out blocks, with their standard errors.
7. **Final model**: radii and grouping chosen by leave-one-block-out cross-validation on all
   blocks, fitted to all of them: ``radii``, ``coefficients`` and the figures.

On the zebrafish (``summary.json``): held-out directional error 0.0114 ± 0.0021 for the fish
model against 0.0119 ± 0.0021 for inertia alone (mean ± SE over 5 blocks); the model is better
in 4 of 5 blocks and for 6 of 8 fish, by 0.00051 ± 0.00028 (4.3 %). Final radii: repulsion
1.5 BL, attraction 1.5-8 BL, synchronisation 8 BL, wall zone 0.25 BL (the last two at the edges
of their grids); one coefficient vector for all fish (inertia 1, repulsion 0.021, attraction
0.064, synchronisation 0.003, centre attraction 0, wall 0.39). The gain is small because
zebrafish turn in bursts: most frames continue straight (median error of inertia alone 0.0006),
and the 5 % of frames with the sharpest turns carry two thirds of the error.

Variants, each changed alone (``variants``): the velocity target predicts directions worse than
inertia alone (0.0144: burst-and-coast speed changes, which no term describes, drive that fit);
the inward wall push without the approach weighting is worse too (0.0128); with the arena
estimated from the training blocks only, 0.0116 ± 0.0022 (better in 3 of 5 blocks, by
0.00028 ± 0.00028: the fish explore the tank's left part only in the last block, so its
training blocks place a wall where there is none). The default estimates the arena once from the whole recording, as one measures a
tank in the video.

Files written to ``--out`` (default ``results/fish``): ``summary.json``, ``folds.csv`` (one row
per held-out block), ``per_fish.csv``, ``coefficients.csv`` (final model, tidy), ``selection.csv``
(cross-validated error of every combination, final selection), ``cutoff.csv``; figures
``arena.png`` (trajectories, arena, wall zone), ``coefficients.png``, ``errors.png`` (per block
and per fish, model against baseline) and ``cutoff.png`` (the residual analysis).

Run time (``summary.json``'s ``seconds``, one BLAS thread): 11 s for the zebrafish with the three
comparison variants and 5-8 s without them (``--no-compare``), plus about 2 s of imports.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.figure import Figure
from scipy.spatial import ConvexHull, QhullError

from forcefit._typing import FloatArray
from forcefit.data import Trajectories, TrajectorySet, read_idtracker
from forcefit.library import ForceLibrary
from forcefit.metrics import directional_error
from forcefit.model import ForceModel
from forcefit.preprocess import fill_gaps, lowpass, moving_mask, to_body_lengths
from forcefit.terms import (
    CentreAttraction,
    ForceTerm,
    Inertia,
    NeighbourAttraction,
    NeighbourRepulsion,
    Scene,
    Synchronisation,
    force_term,
    unit_vectors,
    zone_gate,
)
from studies._common import Progress, json_ready, write_summary

#: the zebrafish recording inside trajectorytools
ZEBRAFISH_FILE = "test_trajectories_idtrackerai.npy"
MISSING_TRAJECTORYTOOLS = (
    "the zebrafish example ships with trajectorytools: pip install 'herding[fish]' "
    "(or pass --data FILE.npy)"
)

Shape = Literal["auto", "circle", "rectangle"]

#: zone-radius grids searched by default (body lengths). Zebrafish shoal at nearest-neighbour
#: distances of about 1-2 BL; the zebrafish arena is about 13 BL across.
REPULSION_GRID = (0.5, 1.0, 1.5, 2.0)
ATTRACTION_GRID = (3.0, 5.0, 8.0, 12.0)
SYNCHRONISATION_GRID = (1.0, 2.0, 4.0, 8.0)
WALL_GRID = (0.25, 0.5, 1.0, 2.0)
#: coefficient groupings searched: one vector per fish, or one for the whole group
GROUPINGS = ("shared", "pooled")


# -- the custom wall terms (docs/tutorials/new_species.md shows this code verbatim) ---------------
# tutorial: begin wall terms
@force_term(name="wall", radius_params=("distance",))
def circular_wall(
    scene, centre_x=0.0, centre_y=0.0, arena_radius=10.0, distance=1.0, width=0.0, approach=True
):
    """Away from the wall of a circular arena, for a fish within ``distance`` of it.

    The wall's inward normal (the unit vector towards the centre), weighted by ``zone_gate`` of
    the fish's distance to the wall (1 closer than ``distance``, 0 beyond; a soft edge of
    ``width``) and, with ``approach``, by how directly the fish swims at the wall:
    ``max(0, -cos)`` of the angle between its previous heading and the normal (1 head-on,
    0 along the wall or away from it).
    """
    offset = scene.positions - np.array([centre_x, centre_y])  # (n_batch, n_fish, 2)
    inward = unit_vectors(-offset)
    weight = zone_gate(arena_radius - np.linalg.norm(offset, axis=-1), distance, width)
    if approach:
        heading = unit_vectors(scene.require("previous_velocity", "wall"))
        weight = weight * np.maximum(0.0, -np.sum(heading * inward, axis=-1))
    feature = weight[..., None] * inward
    return np.where(scene.present[..., None], feature, np.nan)  # absent fish: NaN


@force_term(name="wall", radius_params=("distance",))
def rectangular_wall(
    scene, x_min=0.0, x_max=20.0, y_min=0.0, y_max=20.0, distance=1.0, width=0.0, approach=True
):
    """Away from the walls of a rectangular tank that are within ``distance`` of the fish.

    The sum of the inward normals of the four walls, each weighted as in ``circular_wall``,
    scaled to length at most 1 (in a corner two walls push).
    """
    x, y = scene.positions[..., 0], scene.positions[..., 1]
    to_walls = np.stack([x - x_min, x_max - x, y - y_min, y_max - y], axis=-1)  # (..., 4)
    normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])  # inward
    weight = zone_gate(to_walls, distance, width)
    if approach:
        heading = unit_vectors(scene.require("previous_velocity", "wall"))
        weight = weight * np.maximum(0.0, -heading @ normals.T)
    push = weight @ normals  # (n_batch, n_fish, 2)
    feature = push / np.maximum(1.0, np.linalg.norm(push, axis=-1, keepdims=True))
    return np.where(scene.present[..., None], feature, np.nan)  # absent fish: NaN
# tutorial: end wall terms


# -- data -----------------------------------------------------------------------------------------
def zebrafish_path() -> Path:
    """Path of the zebrafish recording inside the installed ``trajectorytools``.

    The package is located without being imported (its modules pull in heavy dependencies).

    Raises
    ------
    ModuleNotFoundError
        When trajectorytools is not installed, saying what to install.
    """
    spec = importlib.util.find_spec("trajectorytools")
    if spec is None or spec.origin is None:
        raise ModuleNotFoundError(MISSING_TRAJECTORYTOOLS)
    path = Path(spec.origin).parent / "data" / ZEBRAFISH_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"trajectorytools is installed but has no {ZEBRAFISH_FILE} at {path}; reinstall it "
            "(pip install 'herding[fish]') or pass --data FILE.npy"
        )
    return path


def load_recording(
    path: str | Path, *, body_length: float | None = None, fps: float | None = None
) -> Trajectories:
    """Read an idtracker.ai trajectories file and check that the study can use it.

    Parameters
    ----------
    path : str or Path
        idtracker.ai's ``trajectories.npy`` (a pickled dictionary; read only trusted files).
    body_length : float, optional
        One body length in pixels; default the file's ``body_length``.
    fps : float, optional
        Frame rate; default the file's ``frames_per_second``.

    Returns
    -------
    Trajectories
        In pixels, with ``body_length`` set, no herder.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"data file {str(path)!r} does not exist")
    traj = read_idtracker(path, fps=fps)  # raises ValueError naming a file it cannot read
    if body_length is not None:
        traj = traj.replace(body_length=body_length)
    if traj.body_length is None:
        raise ValueError(
            f"{path.name} has no usable body_length (idtracker.ai could not estimate it); pass "
            "the body length in pixels (--body-length PX)"
        )
    if traj.n_agents < 2:
        raise ValueError(
            f"{path.name} has {traj.n_agents} animal; the neighbour terms need at least 2"
        )
    return traj


def _trim(traj: Trajectories, min_frames: int) -> Trajectories | None:
    """Cut the frames at both ends in which some animal is missing; None if too little is left."""
    complete = np.isfinite(traj.positions).all(axis=(1, 2))
    if not complete.any():
        return None
    first = int(np.argmax(complete))
    last = traj.n_frames - int(np.argmax(complete[::-1]))
    if last - first < min_frames:
        return None
    return traj.select(frames=slice(first, last)) if (first, last) != (0, traj.n_frames) else traj


def _fill(
    traj: Trajectories, max_gap: int, on_long_gap: str, min_frames: int
) -> list[Trajectories]:
    """Fill short gaps, split or keep long ones, trim the ends: the usable pieces."""
    filled = fill_gaps(
        traj, max_gap, on_long_gap=on_long_gap, min_frames=min_frames  # type: ignore[call-overload]
    )
    pieces = list(filled) if isinstance(filled, TrajectorySet) else [filled]
    trimmed = [_trim(p, min_frames) for p in pieces]
    return [p for p in trimmed if p is not None]


def block_edges(n_frames: int, n_blocks: int) -> np.ndarray:
    """Frame boundaries of ``n_blocks`` contiguous blocks of nearly equal length.

    Returns
    -------
    ndarray of int, shape (n_blocks + 1,)
        Block k holds frames ``edges[k]`` to ``edges[k + 1] - 1``.
    """
    return np.linspace(0, n_frames, n_blocks + 1).round().astype(int)


def prepare_blocks(
    traj: Trajectories,
    *,
    n_blocks: int,
    cutoff: float,
    max_gap: int,
    on_long_gap: str = "split",
    min_frames: int = 12,
) -> list[TrajectorySet]:
    """Cut a recording into contiguous blocks and preprocess each on its own.

    Parameters
    ----------
    traj : Trajectories
        In pixels, with a body length.
    n_blocks : int
        Number of blocks.
    cutoff : float
        Low-pass cut-off in Hz.
    max_gap : int
        Longest tracking gap (frames) bridged by linear interpolation.
    on_long_gap : {"split", "keep"}
        Split a block at a longer gap, or keep the gap as missing data.
    min_frames : int
        Pieces shorter than this are dropped (the filter needs more than 9 frames).

    Returns
    -------
    list of TrajectorySet
        One per block, instances labelled ``"block<k>"`` (``"block<k>/<j>"`` when split), in body
        lengths.
    """
    edges = block_edges(traj.n_frames, n_blocks)
    blocks = []
    for k in range(n_blocks):
        piece = traj.select(frames=slice(int(edges[k]), int(edges[k + 1])))
        pieces = _fill(piece.replace(instance=f"block{k}"), max_gap, on_long_gap, min_frames)
        if not pieces:
            raise ValueError(
                f"block {k} (frames {edges[k]}-{edges[k + 1] - 1}) has no stretch of at least "
                f"{min_frames} frames in which every animal is tracked; use fewer blocks "
                "(--blocks) or a longer recording"
            )
        blocks.append(to_body_lengths(lowpass(TrajectorySet(pieces), cutoff=cutoff)))
    return blocks


# -- the filter's cut-off -------------------------------------------------------------------------
@dataclass(frozen=True)
class CutoffChoice:
    """Winter's residual analysis of a low-pass filter's cut-off (see :func:`residual_cutoff`).

    Attributes
    ----------
    cutoff : float
        Chosen cut-off, Hz.
    noise_rms : float
        Estimated RMS of the tracking noise, in the positions' units.
    cutoffs, residuals : ndarray of shape (n_cutoffs,)
        The cut-offs tried (Hz) and the RMS residual between raw and filtered positions at each.
    slope : float
        Slope of the noise line ``noise_rms + slope * f`` fitted to the residuals of the upper
        half of the cut-offs.
    """

    cutoff: float
    noise_rms: float
    cutoffs: FloatArray
    residuals: FloatArray
    slope: float


def residual_cutoff(
    data: Trajectories | TrajectorySet, order: int = 2, n_cutoffs: int = 45
) -> CutoffChoice:
    """Choose a Butterworth cut-off by residual analysis (Winter, *Biomechanics and Motor Control
    of Human Movement*, section 2.4.4.3).

    For cut-offs ``f`` from 2 % to 90 % of the Nyquist frequency, the RMS residual
    ``R(f) = rms(x - lowpass(x, f))`` over all finite coordinates is computed. Above the signal's
    bandwidth the filter removes only noise, and ``R`` falls linearly to zero at the Nyquist
    frequency; a straight line fitted to the upper half of the cut-offs therefore has the noise
    RMS as its intercept. The chosen cut-off is where ``R`` falls to that level (linear
    interpolation between the grid points): below it the filter removes signal as well as noise,
    above it noise is kept.

    Parameters
    ----------
    data : Trajectories or TrajectorySet
        Unfiltered positions (gaps filled or split, not bridged), all at one frame rate.
    order : int, default 2
        Order of the Butterworth filter.
    n_cutoffs : int, default 45
        Number of cut-offs tried.

    Returns
    -------
    CutoffChoice
    """
    data = TrajectorySet([data]) if isinstance(data, Trajectories) else data
    rates = {t.fps for t in data}
    if len(rates) != 1:
        raise ValueError(f"residual_cutoff needs one frame rate, got {sorted(rates)}")
    nyquist = rates.pop() / 2
    cutoffs = np.linspace(0.02, 0.9, n_cutoffs) * nyquist
    raw = [t.positions for t in data]
    residuals = np.empty(n_cutoffs)
    for k, f in enumerate(cutoffs):
        filtered = lowpass(data, cutoff=float(f), order=order)
        diff = np.concatenate(
            [(s.positions - r).ravel() for s, r in zip(filtered, raw, strict=True)]
        )
        diff = diff[np.isfinite(diff)]
        residuals[k] = math.sqrt(float(np.mean(diff**2)))
    upper = cutoffs >= 0.5 * nyquist
    slope, intercept = (float(v) for v in np.polyfit(cutoffs[upper], residuals[upper], 1))
    below = np.flatnonzero(residuals <= intercept)
    if intercept <= 0 or below.size == 0 or below[0] == 0:
        raise ValueError(
            "the residual analysis found no tracking-noise level to choose a cut-off from "
            f"(intercept {intercept:.3g}); give the cut-off explicitly (--cutoff HZ)"
        )
    k = int(below[0])
    f0, f1, r0, r1 = cutoffs[k - 1], cutoffs[k], residuals[k - 1], residuals[k]
    cutoff = float(f0 + (r0 - intercept) / (r0 - r1) * (f1 - f0))
    return CutoffChoice(cutoff, intercept, cutoffs, residuals, slope)


# -- the arena ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Arena:
    """The arena's wall as estimated from the positions (see :func:`estimate_arena`).

    Attributes
    ----------
    shape : {"circle", "rectangle"}
    params : dict
        ``centre_x``, ``centre_y``, ``arena_radius`` for a circle; ``x_min``, ``x_max``,
        ``y_min``, ``y_max`` for a rectangle (body lengths).
    areas : dict
        Area (BL²) of both candidate shapes; the smaller was chosen under ``"auto"``.
    """

    shape: str
    params: dict[str, float]
    areas: dict[str, float]

    @property
    def area(self) -> float:
        """Area of the chosen shape (BL²)."""
        return self.areas[self.shape]

    @property
    def key(self) -> tuple[Any, ...]:
        """A hashable identity: the shape and its parameters."""
        return (self.shape, *sorted(self.params.items()))

    def term(
        self, distance: float, width: float = 0.0, approach: bool = True, name: str | None = None
    ) -> ForceTerm:
        """The wall term of this arena (:func:`circular_wall`, :func:`rectangular_wall`)."""
        cls = circular_wall if self.shape == "circle" else rectangular_wall
        return cls(**self.params, distance=distance, width=width, approach=approach, name=name)

    def wall_distance(self, points: FloatArray) -> FloatArray:
        """Distance of ``points`` (shape (..., 2)) to the nearest wall, negative outside."""
        points = np.asarray(points, dtype=float)
        p = self.params
        if self.shape == "circle":
            offset = points - np.array([p["centre_x"], p["centre_y"]])
            return p["arena_radius"] - np.linalg.norm(offset, axis=-1)
        x, y = points[..., 0], points[..., 1]
        sides = np.stack([x - p["x_min"], p["x_max"] - x, y - p["y_min"], p["y_max"] - y])
        return sides.min(axis=0)


def _circle_through(points: FloatArray) -> tuple[FloatArray, float]:
    """The smallest circle through 1, 2 or 3 points (the circumcircle of a triangle)."""
    if len(points) == 1:
        return points[0], 0.0
    if len(points) == 2:
        centre = points.mean(axis=0)
        return centre, float(np.linalg.norm(points[0] - centre))
    a, b, c = points
    ab, ac = b - a, c - a
    det = 2.0 * (ab[0] * ac[1] - ab[1] * ac[0])
    if det == 0.0:  # collinear: the two farthest apart span it
        pairs = [(a, b), (a, c), (b, c)]
        far = max(pairs, key=lambda p: float(np.linalg.norm(p[0] - p[1])))
        return _circle_through(np.array(far))
    ux = (ac[1] * (ab @ ab) - ab[1] * (ac @ ac)) / det
    uy = (ab[0] * (ac @ ac) - ac[0] * (ab @ ab)) / det
    centre = a + np.array([ux, uy])
    return centre, float(np.hypot(ux, uy))


def minimum_enclosing_circle(points: FloatArray) -> tuple[float, float, float]:
    """Smallest circle containing every point: ``(centre_x, centre_y, radius)``.

    Welzl's algorithm in its iterative form, on the vertices of the points' convex hull taken in
    a fixed pseudo-random order (seed 0, so the answer is reproducible): expected linear time,
    exact up to rounding.

    Parameters
    ----------
    points : ndarray of shape (n_points, 2)
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 3:
        raise ValueError(f"points must have shape (n_points >= 3, 2), got {points.shape}")
    try:
        hull = points[ConvexHull(points).vertices]
    except QhullError as error:
        raise ValueError(f"the positions span no area (they lie on a line): {error}") from None
    hull = hull[np.random.default_rng(0).permutation(len(hull))]
    slack = 1e-12 * float(np.abs(hull).max())

    def outside(p: FloatArray, centre: FloatArray, radius: float) -> bool:
        return float(np.linalg.norm(p - centre)) > radius + slack

    centre, radius = _circle_through(hull[:1])
    for i in range(1, len(hull)):
        if not outside(hull[i], centre, radius):
            continue
        centre, radius = _circle_through(hull[i : i + 1])
        for j in range(i):
            if not outside(hull[j], centre, radius):
                continue
            centre, radius = _circle_through(hull[[i, j]])
            for k in range(j):
                if outside(hull[k], centre, radius):
                    centre, radius = _circle_through(hull[[i, j, k]])
    return float(centre[0]), float(centre[1]), radius


def estimate_arena(
    data: Trajectories | TrajectorySet | Sequence[TrajectorySet], shape: Shape = "auto"
) -> Arena:
    """Estimate the arena's wall from where the animals went.

    Two candidate walls, both through the outermost positions (the centroids of animals that
    touch the wall): the minimum enclosing circle (:func:`minimum_enclosing_circle`), and the
    axis-aligned bounding rectangle. ``"auto"`` takes the one of smaller area: of points that
    fill a circular dish, the rectangle has 4/pi times the circle's area; of points in a
    rectangular tank, the circle is larger.

    Parameters
    ----------
    data : Trajectories, TrajectorySet or list of TrajectorySet
        Positions in body lengths.
    shape : {"auto", "circle", "rectangle"}

    Returns
    -------
    Arena
    """
    if shape not in ("auto", "circle", "rectangle"):
        raise ValueError(f"shape must be 'auto', 'circle' or 'rectangle', got {shape!r}")
    if isinstance(data, Trajectories):
        sets: list[Any] = [[data]]
    elif isinstance(data, TrajectorySet):
        sets = [data]
    else:
        sets = list(data)
    points = np.concatenate([t.positions.reshape(-1, 2) for s in sets for t in s])
    points = points[np.isfinite(points).all(axis=1)]
    cx, cy, r = minimum_enclosing_circle(points)
    low, high = points.min(axis=0), points.max(axis=0)
    areas = {"circle": math.pi * r**2, "rectangle": float(np.prod(high - low))}
    chosen = min(areas, key=areas.__getitem__) if shape == "auto" else shape
    if chosen == "circle":
        params = {"centre_x": cx, "centre_y": cy, "arena_radius": r}
    else:
        params = {
            "x_min": float(low[0]),
            "x_max": float(high[0]),
            "y_min": float(low[1]),
            "y_max": float(high[1]),
        }
    return Arena(chosen, params, areas)


# -- the fish library -----------------------------------------------------------------------------
@dataclass(frozen=True, order=True)
class Radii:
    """Zone radii of the fish library (body lengths)."""

    repulsion: float
    attraction: float
    synchronisation: float
    wall: float

    def as_dict(self) -> dict[str, float]:
        """``repulsion``, ``attraction_inner`` (= repulsion), ``attraction_outer``,
        ``synchronisation``, ``wall_distance``."""
        return {
            "repulsion": self.repulsion,
            "attraction_inner": self.repulsion,
            "attraction_outer": self.attraction,
            "synchronisation": self.synchronisation,
            "wall_distance": self.wall,
        }


def fish_library(
    radii: Radii,
    arena: Arena,
    *,
    centre_attraction: bool = True,
    wall_width: float = 0.0,
    wall_approach: bool = True,
) -> ForceLibrary:
    """Inertia, repulsion, attraction, synchronisation, (centre attraction,) and the wall.

    Parameters
    ----------
    radii : Radii
    arena : Arena
        Its wall term (:meth:`Arena.term`) ends the library.
    centre_attraction : bool, default True
    wall_width : float, default 0.0
        Soft edge of the wall zone (BL).
    wall_approach : bool, default True
        Weight the wall's push by how directly the fish swims at it (see :func:`circular_wall`).
    """
    terms: list[ForceTerm] = [
        Inertia(),
        NeighbourRepulsion(radii.repulsion),
        NeighbourAttraction(radii.repulsion, radii.attraction),
        Synchronisation(radii.synchronisation),
    ]
    if centre_attraction:
        terms.append(CentreAttraction())
    terms.append(arena.term(radii.wall, wall_width, wall_approach))
    return ForceLibrary(terms)


def baseline_library() -> ForceLibrary:
    """Inertia alone: the fish keeps its previous heading."""
    return ForceLibrary([Inertia()])


# -- fast radius search on cached features --------------------------------------------------------
def nnls_normal_equations(gram: FloatArray, moment: FloatArray) -> FloatArray:
    """Many small non-negative least-squares problems from their normal equations, exactly.

    Solves ``argmin c'Q c - 2 b'c`` subject to ``c >= 0`` for every problem of a batch: the
    minimiser of ``||X c - y||²``, ``c >= 0``, with ``Q = X'X`` and ``b = X'y``. For the few
    terms of a force model every support (set of positive coefficients) can be tried: on a
    support S the stationary point solves ``Q_SS c_S = b_S``, and the optimum is the feasible
    stationary point (``c_S >= 0``) of least objective (``-b_S'c_S`` there), because the
    optimum's own support is among them and every other feasible point is no better. The empty
    support (c = 0) is always feasible. A column that is identically zero (``Q_jj = 0``) gets
    coefficient 0, as ForceModel's fits do (``zero_columns="drop"``).

    Parameters
    ----------
    gram : ndarray of shape (n_problems, k, k)
        ``Q`` of every problem, symmetric positive semi-definite.
    moment : ndarray of shape (n_problems, k)
        ``b`` of every problem.

    Returns
    -------
    ndarray of shape (n_problems, k)
    """
    gram = np.array(gram, dtype=float)
    moment = np.array(moment, dtype=float)
    if gram.ndim != 3 or gram.shape[1] != gram.shape[2] or moment.shape != gram.shape[:2]:
        raise ValueError(
            f"gram must have shape (n_problems, k, k) and moment (n_problems, k), got "
            f"{gram.shape} and {moment.shape}"
        )
    n, k = moment.shape
    # a zero column: make its unconstrained coefficient -1, so that no feasible support has it
    p, j = np.nonzero(np.diagonal(gram, axis1=1, axis2=2) <= 0.0)
    gram[p, j, :] = 0.0
    gram[p, :, j] = 0.0
    gram[p, j, j] = 1.0
    moment[p, j] = -1.0
    best = np.zeros((n, k))
    best_value = np.zeros(n)
    for size in range(1, k + 1):
        for support in itertools.combinations(range(k), size):
            s = list(support)
            q = gram[:, s][:, :, s]
            try:
                c = np.linalg.solve(q, moment[:, s, None])[..., 0]
            except np.linalg.LinAlgError:  # an exactly singular Q_SS somewhere in the batch
                c = (np.linalg.pinv(q) @ moment[:, s, None])[..., 0]
            value = -np.einsum("ps,ps->p", moment[:, s], c)
            better = (c >= 0.0).all(axis=1) & (value < best_value)
            if better.any():
                best[better] = 0.0
                best[np.ix_(better, s)] = c[better]
                best_value[better] = value[better]
    return best


@dataclass(frozen=True)
class Variant:
    """What a nested cross-validation fits: the target, the wall term, where the arena comes from.

    Attributes
    ----------
    target : {"heading", "velocity"}
    approach : bool
        The wall's push is weighted by how directly the fish swims at it.
    arena_from : {"training", "recording"}
        The arena of every fit is estimated from its training blocks, or once from the whole
        recording (as one measures a tank in the video; the held-out block's outermost
        positions then help define the wall it is scored against).
    """

    target: str = "heading"
    approach: bool = True
    arena_from: str = "recording"

    @property
    def label(self) -> str:
        wall = "approach" if self.approach else "inward"
        return f"{self.target} target, {wall} wall, arena from {self.arena_from}"


@dataclass
class _Block:
    """One block's fitted rows with every neighbour term evaluated once (velocity design)."""

    data: TrajectorySet  # the block's pieces, for estimating the arena
    features: FloatArray  # (m, 2, n_base): inertia and the neighbour candidates
    velocity: FloatArray  # (m, 2): the target v(t)
    previous: FloatArray  # (m, 2): v(t - 1)
    position: FloatArray  # (m, 2): x(t)
    fish: np.ndarray  # (m,) index of the row's fish in _Candidates.fish


@dataclass
class _Design:
    """A block's rows with the wall candidates of one arena appended, and its Gram matrices."""

    features: FloatArray  # (m, 2, n_columns)
    gram_heading: FloatArray  # (n_fish, n_columns, n_columns), per fish, of the heading design
    gram_velocity: FloatArray  # (n_fish, n_columns, n_columns), of the velocity design
    moment_velocity: FloatArray  # (n_fish, n_columns): X'y of the velocity design
    rows_heading: np.ndarray  # (n_fish,) rows per fish in the heading design
    rows_velocity: np.ndarray  # (n_fish,) (frame, fish) rows per fish in the velocity design


class _Candidates:
    """Every radius combination of a grid as a choice of columns of one big library.

    The neighbour terms are evaluated once per block (their features at a frame depend only on
    that block's positions) with :meth:`forcefit.library.ForceLibrary.design`; a combination's
    design is then a choice of columns. The arena is estimated from the training blocks of every
    fit (never from the block it is scored on: the outermost positions define the wall, so an
    arena estimated with the held-out block would tell the model where that block's fish turn
    back), and the wall candidates are evaluated for it. Per block and fish the Gram matrices of
    the heading and velocity designs (built as :mod:`forcefit.library` builds them: features
    across the observed heading, inertia's as the target) are summed over the training blocks,
    so every fit of the search is a small non-negative least-squares problem
    (:func:`nnls_normal_equations`). The tests check that this path gives ForceModel's
    coefficients and errors.
    """

    def __init__(self, config: FishConfig, blocks: list[TrajectorySet]) -> None:
        terms: list[ForceTerm] = [Inertia()]
        column: dict[tuple[str, Any], int] = {}

        def add(key: tuple[str, Any], term: ForceTerm) -> None:
            column[key] = len(terms)
            terms.append(term)

        for i, r in enumerate(config.repulsion):
            add(("repulsion", r), NeighbourRepulsion(r, name=f"repulsion_{i}"))
        pairs = itertools.product(enumerate(config.repulsion), enumerate(config.attraction))
        for (i, r), (j, a) in pairs:
            if a > r:
                add(("attraction", (r, a)), NeighbourAttraction(r, a, name=f"attraction_{i}_{j}"))
        for i, s in enumerate(config.synchronisation):
            add(("synchronisation", s), Synchronisation(s, name=f"synchronisation_{i}"))
        if config.centre_attraction:
            add(("centre", None), CentreAttraction())
        n_base = len(terms)
        for i, d in enumerate(config.wall):
            column[("wall", d)] = n_base + i
        library = ForceLibrary(terms)
        self.config = config
        self.radii = [
            Radii(r, a, s, d)
            for r, a, s, d in itertools.product(
                config.repulsion, config.attraction, config.synchronisation, config.wall
            )
            if a > r
        ]
        if not self.radii:
            raise ValueError(
                "the radius grids leave no combination with attraction > repulsion: "
                f"repulsion {config.repulsion}, attraction {config.attraction}"
            )
        centre = [("centre", None)] if config.centre_attraction else []
        self.columns = np.array(
            [
                [0]
                + [
                    column[key]
                    for key in [
                        ("repulsion", r.repulsion),
                        ("attraction", (r.repulsion, r.attraction)),
                        ("synchronisation", r.synchronisation),
                        *centre,
                        ("wall", r.wall),
                    ]
                ]
                for r in self.radii
            ]
        )  # (n_radii, n_terms), in the order of fish_library: inertia first
        self.fish = tuple(sorted({i for block in blocks for t in block for i in t.ids}))
        code = {f: k for k, f in enumerate(self.fish)}
        self.blocks: list[_Block] = []
        for k, block in enumerate(blocks):
            try:
                design = library.design(
                    block,
                    "velocity",
                    min_speed=config.min_speed,
                    min_displacement=config.min_displacement,
                )
            except ValueError as error:
                raise ValueError(f"block {k}: {error}") from None
            frame, agent = design.frame[::2], design.agent[::2]  # rows: (frame, fish) x axis
            instance = design.instance[::2]
            position = np.empty((len(frame), 2))
            previous = np.empty((len(frame), 2))
            for traj in block:
                rows = np.flatnonzero(instance == traj.instance)
                index = np.array([traj.ids.index(a) for a in agent[rows]], dtype=np.intp)
                position[rows] = traj.positions[frame[rows], index]
                previous[rows] = traj.velocities()[frame[rows] - 1, index]
            self.blocks.append(
                _Block(
                    data=block,
                    features=design.X.reshape(-1, 2, design.X.shape[1]),
                    velocity=design.y.reshape(-1, 2),
                    previous=previous,
                    position=position,
                    fish=np.array([code[a] for a in agent], dtype=np.intp),
                )
            )
        self._arenas: dict[tuple[int, ...], Arena] = {}
        self._designs: dict[tuple[int, tuple[int, ...]], _Design] = {}

    def arena(self, train: Sequence[int], variant: Variant) -> Arena:
        """The arena of fits on the blocks ``train``: estimated from them
        (``variant.arena_from == "training"``) or from every block (``"recording"``); cached."""
        every = tuple(range(len(self.blocks)))
        key = tuple(sorted(train)) if variant.arena_from == "training" else every
        if key not in self._arenas:
            self._arenas[key] = estimate_arena(
                [self.blocks[k].data for k in key], self.config.arena  # type: ignore[arg-type]
            )
        return self._arenas[key]

    def design(self, block: int, train: Sequence[int], variant: Variant) -> _Design:
        """Block ``block`` with the wall candidates of the arena of ``train`` (cached)."""
        arena = self.arena(train, variant)
        key = (block, arena.key, variant.approach)
        if key not in self._designs:
            part = self.blocks[block]
            scene = Scene(part.position[:, None, :], part.previous[:, None, :])
            walls = [
                arena.term(d, self.config.wall_width, variant.approach)(scene)[:, 0, :]
                for d in self.config.wall
            ]
            features = np.concatenate([part.features, np.stack(walls, axis=-1)], axis=2)
            heading = part.velocity / np.linalg.norm(part.velocity, axis=1, keepdims=True)
            across = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
            projected = np.einsum("mk,mkj->mj", across, features)  # the heading design
            onehot = np.zeros((len(part.fish), len(self.fish)))
            onehot[np.arange(len(part.fish)), part.fish] = 1.0
            # the heading design also needs the fish to have moved over the step before
            moved = np.linalg.norm(part.previous, axis=1) >= self.config.min_speed
            by_fish = projected[:, None, :] * (onehot * moved[:, None])[:, :, None]
            by_fish_2d = features[:, :, None, :] * onehot[:, None, :, None]  # (m, 2, n_fish, n)
            self._designs[key] = _Design(
                features=features,
                gram_heading=np.tensordot(by_fish, projected, axes=(0, 0)),
                gram_velocity=np.tensordot(by_fish_2d, features, axes=([0, 1], [0, 1])),
                moment_velocity=np.tensordot(by_fish_2d, part.velocity, axes=([0, 1], [0, 1])),
                rows_heading=(onehot * moved[:, None]).sum(axis=0).astype(int),
                rows_velocity=onehot.sum(axis=0).astype(int),
            )
        return self._designs[key]

    def fit(self, train: Sequence[int], variant: Variant, grouping: str) -> FloatArray:
        """Coefficients of every combination fitted on the blocks ``train`` (and their arena).

        Returns
        -------
        ndarray of shape (n_radii, n_fish, n_terms)
            Per fish (``"shared"``) or one vector for every fish (``"pooled"``); NaN for fish
            without rows in ``train`` (shared), and for combinations with a term that never acts
            in ``train`` (ForceModel refuses such a "singular design").
        """
        parts = [self.design(k, train, variant) for k in train]
        target = variant.target
        if target == "heading":
            rows = sum(p.rows_heading for p in parts)
        else:
            rows = sum(p.rows_velocity for p in parts)
        present = np.flatnonzero(rows > 0)
        if target == "heading":
            gram = sum(p.gram_heading for p in parts)[present]  # (n_present, n_cols, n_cols)
            fitted = self.columns[:, 1:]  # inertia is the reference, coefficient 1
            moment = -gram[:, :, 0]  # X'y with y = -(inertia across the heading)
        else:
            gram = sum(p.gram_velocity for p in parts)[present]
            fitted = self.columns
            moment = sum(p.moment_velocity for p in parts)[present]
        acts = np.diagonal(gram.sum(axis=0))[fitted] > 0.0  # (n_radii, k): not identically 0
        n_rows = rows[present] * (1 if target == "heading" else 2)
        if grouping == "pooled":
            gram, moment = gram.sum(axis=0, keepdims=True), moment.sum(axis=0, keepdims=True)
            n_rows = n_rows.sum(keepdims=True)
        # ForceModel leaves out of a fit the terms that barely act in its rows (RMS of the
        # column below min_activity); their zero rows and columns make them dead here
        weak = np.diagonal(gram, axis1=1, axis2=2) < self.config.min_activity**2 * n_rows[:, None]
        if target == "heading":
            weak[:, 0] = False  # inertia is the target there, not a column
        gram = np.where(weak[:, :, None] | weak[:, None, :], 0.0, gram)
        moment = np.where(weak, 0.0, moment)
        q = gram[:, fitted[:, :, None], fitted[:, None, :]]  # (n_groups, n_radii, k, k)
        b = moment[:, fitted]  # (n_groups, n_radii, k)
        solved = nnls_normal_equations(q.reshape(-1, *q.shape[2:]), b.reshape(-1, b.shape[-1]))
        solved = solved.reshape(b.shape)
        if target == "heading":
            solved = np.concatenate([np.ones(solved.shape[:2] + (1,)), solved], axis=2)
        coef = np.full((len(self.radii), len(self.fish), self.columns.shape[1]), np.nan)
        if grouping == "pooled":
            coef[:] = solved[0][:, None, :]  # one vector for every fish, as ForceModel's
        else:
            coef[:, present] = solved.transpose(1, 0, 2)
        coef[~acts.all(axis=1)] = np.nan
        return coef

    def errors(
        self, block: int, train: Sequence[int], variant: Variant, coef: FloatArray
    ) -> FloatArray:
        """Directional error of every combination fitted on ``train`` on every row of a block.

        Returns
        -------
        ndarray of shape (n_radii, m)
        """
        features = self.design(block, train, variant).features
        fish = self.blocks[block].fish
        n_radii, n_fish, _ = coef.shape
        # the coefficients as weights of all the block's columns: (n_columns, n_radii * n_fish)
        weights = np.zeros((features.shape[2], n_radii, n_fish))
        r = np.arange(n_radii)[:, None, None]
        f = np.arange(n_fish)[None, :, None]
        weights[self.columns[:, None, :], r, f] = coef
        every = features.reshape(-1, weights.shape[0]) @ weights.reshape(weights.shape[0], -1)
        every = every.reshape(len(fish), 2, n_radii, n_fish)
        predicted = every[np.arange(len(fish)), :, :, fish].transpose(2, 0, 1)  # (R, m, 2)
        velocity = self.blocks[block].velocity
        return directional_error(predicted, np.broadcast_to(velocity, predicted.shape))

    def cross_validate(
        self, blocks: Sequence[int], variant: Variant, groupings: Sequence[str]
    ) -> pd.DataFrame:
        """Leave-one-block-out directional error of every combination and grouping on ``blocks``.

        Each held-out block is scored by the fits (and the arena) of the others. The error of a
        combination is the mean over all its held-out rows (pooled over blocks); NaN when it
        cannot be fitted in some training set.

        Returns
        -------
        DataFrame
            Columns repulsion, attraction, synchronisation, wall, grouping, directional_error.
        """
        tables = []
        for grouping in groupings:
            total = np.zeros(len(self.radii))
            count = np.zeros(len(self.radii))
            for held in blocks:
                train = [b for b in blocks if b != held]
                coef = self.fit(train, variant, grouping)
                err = self.errors(held, train, variant, coef)
                dead = np.isnan(coef).all(axis=(1, 2))
                ok = np.isfinite(err)
                total += np.where(ok, err, 0.0).sum(axis=1) + np.where(dead, np.nan, 0.0)
                count += ok.sum(axis=1)
            table = pd.DataFrame([asdict(r) for r in self.radii])
            table["grouping"] = grouping
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
            table["directional_error"] = mean
            tables.append(table)
        return pd.concat(tables, ignore_index=True)


def best_candidate(table: pd.DataFrame) -> tuple[Radii, str]:
    """The radii and grouping of least cross-validated error (the first in grid order on ties)."""
    valid = table.dropna(subset=["directional_error"])
    if valid.empty:
        raise ValueError(
            "no radius combination can be fitted: some zone is empty in every training set; "
            "widen the radius grids"
        )
    row = valid.loc[valid["directional_error"].idxmin()]
    radii = Radii(
        float(row["repulsion"]),
        float(row["attraction"]),
        float(row["synchronisation"]),
        float(row["wall"]),
    )
    return radii, str(row["grouping"])


# -- evaluation with the public API ---------------------------------------------------------------
def _fit(
    library: ForceLibrary,
    data: TrajectorySet,
    target: str,
    grouping: str,
    config: FishConfig,
    heading_loss: str | None = None,
) -> ForceModel:
    """Fit ForceModel with the study's settings (``heading_loss`` default the config's)."""
    return ForceModel(
        library,
        grouping=grouping,
        target=target,
        min_speed=config.min_speed,
        min_displacement=config.min_displacement,
        min_activity=config.min_activity,
        heading_loss=config.heading_loss if heading_loss is None else heading_loss,
    ).fit(data)


def held_out_errors(
    model: ForceModel, baseline: ForceModel, test: TrajectorySet, config: FishConfig
) -> pd.DataFrame:
    """One-step directional errors of a model and the baseline on a held-out block.

    Returns one row per (piece, frame, fish) where both predict on a moving frame of a moving
    fish: columns instance, frame, fish, model, baseline.
    """
    frames = []
    predicted = zip(model.predict_velocity(test), baseline.predict_velocity(test), strict=True)
    for traj, (pm, pb) in zip(test, predicted, strict=True):
        observed = traj.velocities()
        mask = moving_mask(
            traj, min_displacement=config.min_displacement, min_speed=config.min_speed
        ).frames
        em = directional_error(pm, observed, mask)
        eb = directional_error(pb, observed, mask)
        t, a = np.nonzero(np.isfinite(em) & np.isfinite(eb))
        frames.append(
            pd.DataFrame(
                {
                    "instance": traj.instance,
                    "frame": t,
                    "fish": np.asarray(traj.ids, dtype=object)[a],
                    "model": em[t, a],
                    "baseline": eb[t, a],
                }
            )
        )
    return pd.concat(frames, ignore_index=True)


def _mean_se(values: np.ndarray) -> tuple[float, float]:
    values = np.asarray(values, dtype=float)
    se = float(values.std(ddof=1) / math.sqrt(len(values))) if len(values) > 1 else math.nan
    return float(values.mean()), se


# -- configuration and result ---------------------------------------------------------------------
@dataclass(frozen=True)
class FishConfig:
    """Settings of the fish study.

    Parameters
    ----------
    data : str or Path, optional
        An idtracker.ai trajectories file; the zebrafish of trajectorytools when not given.
    out : str or Path, default "results/fish"
        Directory for the figures and tables (created).
    body_length : float, optional
        Pixels per body length; default the file's.
    fps : float, optional
        Frame rate; default the file's.
    cutoff : float, optional
        Low-pass cut-off (Hz); chosen by :func:`residual_cutoff` when not given.
    max_gap : float, default 0.4
        Longest tracking gap (seconds) bridged by linear interpolation: at 2 BL/s a fish moves
        under 1 BL in that time, short of a turn (11 frames at 28 fps: the zebrafish's gaps of
        9 frames are filled, its one gap of 23 frames is not).
    on_long_gap : {"split", "keep"}, default "split"
        At a longer gap, split the block there (no feature is ever computed with a fish
        missing), or keep the gap as missing data.
    min_speed : float, default 0.5
        Frames slower than this (BL/s) are not fitted or scored: the filtered tracking noise of a
        still fish moves its centroid at about 0.2 BL/s (noise 0.02 BL RMS at a 4 Hz cut-off),
        so slower headings are noise; the zebrafish's 10th speed percentile is 1 BL/s.
    min_displacement : float, default 2.0
        A fish that stays within this distance (BL) of its start in a block is not fitted there.
    min_activity : float, default 0.01
        A term whose design column has an RMS below this over a fit's rows is left out of that
        fit (:class:`forcefit.model.ForceModel`'s ``min_activity``).
    heading_loss : {"cosine", "perpendicular"}, default "cosine"
        Loss of the reported heading-target fits (:class:`forcefit.model.ForceModel`): the mean
        cosine between observed heading and predicted force (what the directional error
        scores), or the linear least squares across the heading. The radius search always
        uses the linear fit (exact and fast); the cosine fit refines it.
    n_blocks : int, default 5
        Contiguous blocks of frames, held out in turn.
    arena : {"auto", "circle", "rectangle"}, default "auto"
        Shape of the wall (:func:`estimate_arena`).
    wall_width : float, default 0.0
        Soft edge (BL) of the wall zone; 0 is a hard edge, like the neighbour zones.
    centre_attraction : bool, default True
        Include attraction to the group's centre.
    target : {"heading", "velocity"}, default "heading"
        Target of the reported model (see the module docstring).
    wall_approach : bool, default True
        Weight the wall's push by how directly the fish swims at it (:func:`circular_wall`);
        False pushes every fish near the wall inwards, whatever its heading.
    arena_from : {"recording", "training"}, default "recording"
        Estimate the arena once from the whole recording, as one measures a tank in the video
        (and as trajectorytools does), or for every fit from its training blocks only (nothing
        of the held-out block is used, but walls the training fish never reached are missed);
        see :class:`Variant`.
    compare : bool, default True
        Also run the nested cross-validation with the other target, the other wall variant and
        the other arena source, each changed alone (``variants`` in ``summary.json``).
    groupings : tuple of {"shared", "pooled"}, default ("shared", "pooled")
        Coefficient groupings the cross-validation chooses from, with the radii: one vector per
        fish (shared across blocks) or one for all fish.
    repulsion, attraction, synchronisation, wall : tuple of float
        Grids of the zone radii (BL): repulsion radius (= inner edge of attraction), outer edge
        of attraction, synchronisation radius, distance from the wall.
    verbose : bool, default True
        Print each step with its duration.
    """

    data: str | Path | None = None
    out: str | Path = "results/fish"
    body_length: float | None = None
    fps: float | None = None
    cutoff: float | None = None
    max_gap: float = 0.4
    on_long_gap: str = "split"
    min_speed: float = 0.5
    min_displacement: float = 2.0
    min_activity: float = 0.01
    heading_loss: str = "cosine"
    n_blocks: int = 5
    arena: str = "auto"
    wall_width: float = 0.0
    centre_attraction: bool = True
    target: str = "heading"
    wall_approach: bool = True
    arena_from: str = "recording"
    compare: bool = True
    groupings: tuple[str, ...] = GROUPINGS
    repulsion: tuple[float, ...] = REPULSION_GRID
    attraction: tuple[float, ...] = ATTRACTION_GRID
    synchronisation: tuple[float, ...] = SYNCHRONISATION_GRID
    wall: tuple[float, ...] = WALL_GRID
    verbose: bool = True

    def validate(self) -> None:
        """Raise ValueError naming the setting that is out of range."""

        def positive(
            name: str, value: Any, allow_none: bool = False, allow_zero: bool = False
        ) -> None:
            if value is None and allow_none:
                return
            number = isinstance(value, int | float) and not isinstance(value, bool)
            ok = number and math.isfinite(value)
            if not ok or value < 0 or (value == 0 and not allow_zero):
                kind = "non-negative" if allow_zero else "positive"
                raise ValueError(f"{name} must be a {kind} number, got {value!r}")

        positive("body_length", self.body_length, allow_none=True)
        positive("fps", self.fps, allow_none=True)
        positive("cutoff", self.cutoff, allow_none=True)
        positive("max_gap", self.max_gap, allow_zero=True)
        positive("min_speed", self.min_speed, allow_zero=True)
        positive("min_displacement", self.min_displacement, allow_zero=True)
        positive("min_activity", self.min_activity, allow_zero=True)
        positive("wall_width", self.wall_width, allow_zero=True)
        n_blocks = self.n_blocks
        if isinstance(n_blocks, bool) or not isinstance(n_blocks, int) or n_blocks < 3:
            raise ValueError(
                f"n_blocks must be an integer of at least 3 (the radii are chosen by "
                f"cross-validation within the training blocks), got {self.n_blocks!r}"
            )
        if self.on_long_gap not in ("split", "keep"):
            raise ValueError(f"on_long_gap must be 'split' or 'keep', got {self.on_long_gap!r}")
        if self.arena not in ("auto", "circle", "rectangle"):
            raise ValueError(f"arena must be 'auto', 'circle' or 'rectangle', got {self.arena!r}")
        if (
            not isinstance(self.groupings, tuple)
            or not self.groupings
            or any(g not in ("shared", "pooled") for g in self.groupings)
        ):
            raise ValueError(
                f"groupings must be a non-empty tuple of 'shared' and/or 'pooled', got "
                f"{self.groupings!r}"
            )
        if self.heading_loss not in ("cosine", "perpendicular"):
            raise ValueError(
                f"heading_loss must be 'cosine' or 'perpendicular', got {self.heading_loss!r}"
            )
        if self.arena_from not in ("training", "recording"):
            raise ValueError(
                f"arena_from must be 'training' or 'recording', got {self.arena_from!r}"
            )
        if self.target not in ("heading", "velocity"):
            raise ValueError(f"target must be 'heading' or 'velocity', got {self.target!r}")
        for name in ("repulsion", "attraction", "synchronisation", "wall"):
            grid = getattr(self, name)
            if not isinstance(grid, tuple) or not grid:
                raise ValueError(f"{name} must be a non-empty tuple of radii (BL), got {grid!r}")
            for value in grid:
                positive(f"every {name} radius", value)


@dataclass
class FishResult:
    """What :func:`run` produced.

    Attributes
    ----------
    config : FishConfig
    out : Path
        Directory holding every file.
    tables : dict of str to DataFrame
        ``folds``, ``per_fish``, ``coefficients``, ``selection``, ``cutoff``.
    figures : dict of str to Path
        ``arena``, ``coefficients``, ``errors``, ``cutoff``.
    summary : dict
        The content of ``summary.json``.
    model : ForceModel
        The final model (radii chosen on all blocks, fitted to all of them).
    arena : Arena
    seconds : float
        Wall time of the run.
    """

    config: FishConfig
    out: Path
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Path] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    model: ForceModel | None = None
    arena: Arena | None = None
    seconds: float = 0.0


# -- figures --------------------------------------------------------------------------------------
def _colours(ids: Sequence[str]) -> dict[str, Any]:
    cmap = colormaps["tab10"]
    return {fish: cmap(k % 10) for k, fish in enumerate(ids)}


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def arena_figure(blocks: list[TrajectorySet], arena: Arena, wall_distance: float) -> Figure:
    """Trajectories of every fish in the arena, the wall and the wall zone shaded."""
    fig = Figure(figsize=(7, 6), layout="constrained")
    ax = fig.subplots()
    ids = list(dict.fromkeys(i for block in blocks for t in block for i in t.ids))
    colours = _colours(ids)
    points = np.concatenate([t.positions.reshape(-1, 2) for b in blocks for t in b])
    points = points[np.isfinite(points).all(axis=1)]
    low, high = points.min(axis=0), points.max(axis=0)
    pad = 0.15 * (high - low).max()
    if arena.shape == "circle":
        p = arena.params
        centre, radius = np.array([p["centre_x"], p["centre_y"]]), p["arena_radius"]
        low, high = np.minimum(low, centre - radius), np.maximum(high, centre + radius)
    gx, gy = np.meshgrid(
        np.linspace(low[0] - pad, high[0] + pad, 400), np.linspace(low[1] - pad, high[1] + pad, 400)
    )
    distance = arena.wall_distance(np.stack([gx, gy], axis=-1))
    ax.contourf(gx, gy, distance, levels=[0.0, wall_distance], colors=["0.85"])
    ax.contour(gx, gy, distance, levels=[0.0], colors="k", linewidths=1.2)
    labelled: set[str] = set()
    for block in blocks:
        for traj in block:
            for k, fish in enumerate(traj.ids):
                ax.plot(
                    traj.positions[:, k, 0],
                    traj.positions[:, k, 1],
                    lw=0.8,
                    color=colours[fish],
                    label=None if fish in labelled else f"fish {fish}",
                )
                labelled.add(fish)
    ax.set_aspect("equal")
    ax.set_xlabel("x (BL)")
    ax.set_ylabel("y (BL)")
    ax.set_title(
        f"Fish and the {arena.shape} wall (black) through the outermost positions;\n"
        f"grey: the wall zone, within {wall_distance:g} BL of it",
        fontsize=10,
    )
    ax.legend(fontsize=7, loc="best", ncols=2)
    return fig


def coefficients_figure(model: ForceModel, target: str) -> Figure:
    """The final model's coefficients per fish (bars) per term."""
    table = model.coefficients_.pivot_table(index="individual", columns="term", values="value")
    terms = [t for t in model.terms_ if not (target == "heading" and t == "inertia")]
    fig = Figure(figsize=(8, 4), layout="constrained")
    ax = fig.subplots()
    n = len(table.index)
    width = 0.8 / max(n, 1)
    colours = _colours(list(table.index))
    for k, fish in enumerate(table.index):
        ax.bar(np.arange(len(terms)) + (k - (n - 1) / 2) * width, table.loc[fish, terms], width,
               color=colours[fish], label="all fish" if fish == "*" else f"fish {fish}")
    ax.set_xticks(np.arange(len(terms)), terms)
    relative = target == "heading"
    ax.set_ylabel("coefficient relative to inertia" if relative else "coefficient (BL/s)")
    kind = "one vector for all fish" if model.grouping == "pooled" else "per fish"
    ax.set_title(f"Final model: coefficients ({model.grouping}, {kind})")
    ax.legend(fontsize=7, ncols=4)
    return fig


def errors_figure(folds: pd.DataFrame, per_fish: pd.DataFrame) -> Figure:
    """Held-out directional error of model and baseline per block and per fish."""
    fig = Figure(figsize=(10, 4), layout="constrained")
    left, right = fig.subplots(1, 2)
    panels = ((left, folds, "block", "held-out block"), (right, per_fish, "fish", "fish"))
    for ax, table, key, label in panels:
        x = np.arange(len(table))
        ax.bar(x - 0.2, table["baseline"], 0.4, label="inertia only", color="0.6")
        ax.bar(x + 0.2, table["model"], 0.4, label="fish model", color="tab:blue")
        ax.set_xticks(x, table[key].astype(str))
        ax.set_xlabel(label)
        ax.set_ylabel("directional error 1 - cos (eq. 4.9)")
    left.set_title("One-step held-out error per block")
    right.set_title("Pooled over blocks, per fish")
    left.legend(fontsize=8)
    return fig


def cutoff_figure(choice: CutoffChoice, units: str) -> Figure:
    """Winter's residual analysis: residual against cut-off, the noise line, the choice."""
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    ax.semilogy(choice.cutoffs, choice.residuals, "k.-", label="RMS residual")
    line = choice.noise_rms + choice.slope * choice.cutoffs
    ax.plot(choice.cutoffs, line, "--", color="tab:red", label="noise line")
    ax.axhline(choice.noise_rms, color="tab:red", lw=0.8)
    ax.axvline(choice.cutoff, color="tab:blue", label=f"cut-off {choice.cutoff:.2f} Hz")
    ax.set_ylim(0.3 * choice.residuals.min(), 1.5 * choice.residuals.max())
    ax.set_xlabel("cut-off (Hz)")
    ax.set_ylabel(f"RMS residual ({units})")
    ax.set_title("Residual analysis of the low-pass cut-off")
    ax.legend(fontsize=8)
    return fig


# -- the study ------------------------------------------------------------------------------------
def nested_cross_validation(
    candidates: _Candidates,
    blocks: list[TrajectorySet],
    config: FishConfig,
    variant: Variant,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Hold out every block in turn; choose the radii on the others; score on the held-out one.

    For every held-out block, the radii and the grouping are chosen by leave-one-block-out
    cross-validation within the other blocks (:meth:`_Candidates.cross_validate`); the fish
    model and the inertia-only baseline are then fitted to those blocks with
    :class:`forcefit.model.ForceModel` and scored on the held-out block
    (:func:`held_out_errors`).

    Returns
    -------
    folds : DataFrame
        One row per held-out block: its radii, grouping, arena, row count, mean model and
        baseline errors.
    rows : DataFrame
        Every scored row (block, instance, frame, fish, model, baseline).
    """
    records, all_rows = [], []
    n = len(blocks)
    for held in range(n):
        train = [k for k in range(n) if k != held]
        table = candidates.cross_validate(train, variant, config.groupings)
        radii, grouping = best_candidate(table)
        train_set = TrajectorySet([t for k in train for t in blocks[k]])
        arena = candidates.arena(train, variant)
        library = fish_library(
            radii,
            arena,
            centre_attraction=config.centre_attraction,
            wall_width=config.wall_width,
            wall_approach=variant.approach,
        )
        model = _fit(library, train_set, variant.target, grouping, config)
        baseline = _fit(baseline_library(), train_set, "velocity", grouping, config)
        rows = held_out_errors(model, baseline, blocks[held], config)
        rows.insert(0, "block", held)
        all_rows.append(rows)
        records.append(
            {
                "block": held,
                **radii.as_dict(),
                "grouping": grouping,
                "arena": arena.shape,
                **{f"arena_{k}": v for k, v in arena.params.items()},
                "n_rows": len(rows),
                "model": float(rows["model"].mean()),
                "baseline": float(rows["baseline"].mean()),
            }
        )
    return pd.DataFrame(records), pd.concat(all_rows, ignore_index=True)


def run(config: FishConfig | None = None) -> FishResult:
    """Run the fish study and write every figure and table to ``config.out``.

    Parameters
    ----------
    config : FishConfig, optional
        Defaults: the trajectorytools zebrafish into ``results/fish``.

    Returns
    -------
    FishResult
    """
    config = FishConfig() if config is None else config
    config.validate()
    start = time.perf_counter()
    progress = Progress("fish", config.verbose)
    out = Path(config.out)
    result = FishResult(config=config, out=out)
    tables, figures = result.tables, result.figures

    with progress.step("read the trajectories"):
        path = Path(config.data) if config.data is not None else zebrafish_path()
        raw = load_recording(path, body_length=config.body_length, fps=config.fps)
        max_gap = int(round(config.max_gap * raw.fps))
        min_frames = 12
        if raw.n_frames < config.n_blocks * 3 * min_frames:
            raise ValueError(
                f"{path.name} has {raw.n_frames} frames, too few for {config.n_blocks} blocks of "
                f"at least {3 * min_frames} frames each; use fewer blocks (--blocks)"
            )
        missing = float(np.mean(~np.isfinite(raw.positions).all(axis=2)))

    with progress.step("choose the low-pass cut-off"):
        whole = to_body_lengths(TrajectorySet(_fill(raw, max_gap, config.on_long_gap, min_frames)))
        choice = residual_cutoff(whole)
        cutoff = choice.cutoff if config.cutoff is None else float(config.cutoff)
        if not 0 < cutoff < raw.fps / 2:
            raise ValueError(
                f"cutoff must be below the Nyquist frequency {raw.fps / 2:g} Hz, got {cutoff:g}"
            )
        tables["cutoff"] = pd.DataFrame(
            {"cutoff_hz": choice.cutoffs, "residual_bl": choice.residuals}
        )

    with progress.step(f"cut into {config.n_blocks} blocks and preprocess each"):
        blocks = prepare_blocks(
            raw,
            n_blocks=config.n_blocks,
            cutoff=cutoff,
            max_gap=max_gap,
            on_long_gap=config.on_long_gap,
            min_frames=min_frames,
        )

    main = Variant(config.target, config.wall_approach, config.arena_from)
    variants = [main]
    if config.compare:
        other_target = "velocity" if config.target == "heading" else "heading"
        other_arena = "recording" if config.arena_from == "training" else "training"
        variants += [
            Variant(other_target, main.approach, main.arena_from),
            Variant(main.target, not main.approach, main.arena_from),
            Variant(main.target, main.approach, other_arena),
        ]
    with progress.step("evaluate every neighbour term on every block"):
        candidates = _Candidates(config, blocks)
    nested: dict[Variant, tuple[pd.DataFrame, pd.DataFrame]] = {}
    for variant in variants:
        with progress.step(f"nested cross-validation: {variant.label}"):
            nested[variant] = nested_cross_validation(candidates, blocks, config, variant)
    with progress.step("choose the final radii on all blocks and fit"):
        arena = candidates.arena(range(len(blocks)), main)
        result.arena = arena
        selection = candidates.cross_validate(list(range(len(blocks))), main, config.groupings)
        radii, grouping = best_candidate(selection)
        everything = TrajectorySet([t for b in blocks for t in b])
        library = fish_library(
            radii,
            arena,
            centre_attraction=config.centre_attraction,
            wall_width=config.wall_width,
            wall_approach=config.wall_approach,
        )
        model = _fit(library, everything, config.target, grouping, config)
        result.model = model

    folds, rows = nested[main]
    model_mean, model_se = _mean_se(folds["model"].to_numpy())
    base_mean, base_se = _mean_se(folds["baseline"].to_numpy())
    diff_mean, diff_se = _mean_se((folds["baseline"] - folds["model"]).to_numpy())
    per_fish = (
        rows.groupby("fish")[["model", "baseline"]].mean().reset_index()
        .assign(n_rows=rows.groupby("fish").size().to_numpy())
    )
    per_fish["model_better"] = per_fish["model"] < per_fish["baseline"]
    folds = folds.assign(model_better=folds["model"] < folds["baseline"])
    tables["folds"] = folds
    tables["per_fish"] = per_fish
    tables["coefficients"] = model.coefficients_
    tables["selection"] = selection.sort_values("directional_error", ignore_index=True)

    grids = {
        "repulsion": config.repulsion,
        "attraction": config.attraction,
        "synchronisation": config.synchronisation,
        "wall": config.wall,
    }
    at_edge = [
        name for name, grid in grids.items()
        if getattr(radii, name) in (min(grid), max(grid)) and len(grid) > 1
    ]
    coef_wide = model.coefficients_.pivot_table(index="individual", columns="term", values="value")
    coef_wide = coef_wide[list(model.terms_)]
    # the zone of a term whose coefficient is 0 for every fish is not identified by the data
    zoned = ("repulsion", "attraction", "synchronisation", "wall")  # term names = radius names
    unidentified = [term for term in zoned if not (coef_wide[term] > 0).any()]
    summary: dict[str, Any] = {
        # the bundled recording by name (its path is the installation's); a user's file by its path
        "data": f"trajectorytools: {path.name}" if config.data is None else str(path),
        "n_frames": raw.n_frames,
        "n_fish": raw.n_agents,
        "fps": raw.fps,
        "duration_s": raw.duration,
        "body_length_px": raw.body_length,
        "missing_fraction": missing,
        "max_gap_frames": max_gap,
        "on_long_gap": config.on_long_gap,
        "cutoff_hz": cutoff,
        "cutoff_method": "given" if config.cutoff is not None else "residual analysis (Winter)",
        "cutoff_residual_analysis_hz": choice.cutoff,
        "noise_rms_bl": choice.noise_rms,
        "noise_rms_px": choice.noise_rms * raw.body_length,
        "min_speed_bl_per_s": config.min_speed,
        "wall": "approach" if main.approach else "inward",
        "arena_from": main.arena_from,
        "arena": {
            "shape": arena.shape,
            **arena.params,
            "area_bl2": arena.area,
            "candidate_areas_bl2": arena.areas,
        },
        "target": config.target,
        "heading_loss": config.heading_loss if config.target == "heading" else None,
        "library": list(model.terms_),
        "baseline": "inertia only (velocity target: predicts the previous heading)",
        "n_blocks": config.n_blocks,
        "directional_error_model": model_mean,
        "directional_error_model_se": model_se,
        "directional_error_baseline": base_mean,
        "directional_error_baseline_se": base_se,
        "improvement": diff_mean,
        "improvement_se": diff_se,
        "relative_improvement": diff_mean / base_mean,
        "blocks_model_better": int(folds["model_better"].sum()),
        "fish_model_better": int(per_fish["model_better"].sum()),
        "n_scored_rows": len(rows),
        "baseline_error_median": float(rows["baseline"].median()),
        "model_error_median": float(rows["model"].median()),
        "baseline_error_share_of_worst_5_percent": float(
            np.sort(rows["baseline"].to_numpy())[::-1][: max(1, len(rows) // 20)].sum()
            / rows["baseline"].sum()
        ),
        "radii": radii.as_dict(),
        "radii_at_grid_edge": at_edge,
        "radii_of_zero_terms": unidentified,
        "radius_grids": grids,
        "grouping": grouping,
        "radii_per_block": folds[["block", *radii.as_dict(), "grouping"]].to_dict(orient="records"),
        "coefficients": {fish: coef_wide.loc[fish].to_dict() for fish in coef_wide.index},
        "folds": folds.to_dict(orient="records"),
        "variants": [
            {
                **asdict(variant),
                "directional_error_model": _mean_se(f["model"].to_numpy())[0],
                "directional_error_model_se": _mean_se(f["model"].to_numpy())[1],
                "directional_error_baseline": _mean_se(f["baseline"].to_numpy())[0],
                "improvement": _mean_se((f["baseline"] - f["model"]).to_numpy())[0],
                "improvement_se": _mean_se((f["baseline"] - f["model"]).to_numpy())[1],
                "blocks_model_better": int((f["model"] < f["baseline"]).sum()),
                "radii_per_block": f[["block", *Radii(0, 1, 1, 1).as_dict(), "grouping"]].to_dict(
                    orient="records"
                ),
            }
            for variant, (f, _) in nested.items()
        ],
        "definitions": {
            "directional_error": (
                "1 - cos between the one-step predicted and the observed velocity (thesis eq. "
                "4.9), averaged over the moving frames of the moving fish of a held-out block "
                "(rows where model and baseline both predict); mean and standard error over blocks"
            ),
            "held_out": (
                "nested cross-validation over contiguous blocks: radii and grouping chosen by "
                "leave-one-block-out error within the training blocks, coefficients fitted on "
                "the training blocks (per fish across blocks, 'shared', or one vector, "
                "'pooled'); the baseline fitted on the same blocks with the same grouping"
            ),
            "radii": (
                "radii and grouping chosen by leave-one-block-out error on all blocks: the "
                "final model's zones (BL)"
            ),
        },
    }

    with progress.step("figures and tables"):
        out.mkdir(parents=True, exist_ok=True)
        for name, fig in (
            ("arena", arena_figure(blocks, arena, radii.wall)),
            ("coefficients", coefficients_figure(model, config.target)),
            ("errors", errors_figure(folds, per_fish)),
            ("cutoff", cutoff_figure(choice, "BL")),
        ):
            figures[name] = _save(fig, out / f"{name}.png")
        for name, table in tables.items():
            table.to_csv(out / f"{name}.csv", index=False)

    result.seconds = time.perf_counter() - start
    summary["seconds"] = round(result.seconds, 2)
    summary["timings_s"] = progress.timings
    result.summary = json_ready(summary)
    write_summary(out, result.summary)
    (out / "report.md").write_text(report(result.summary, figures))
    if config.verbose:
        print(
            f"[fish] held-out directional error: model {model_mean:.4f} ± {model_se:.4f}, "
            f"inertia only {base_mean:.4f} ± {base_se:.4f} (mean ± SE over {config.n_blocks} "
            f"blocks; model better in {summary['blocks_model_better']} of them)\n"
            f"[fish] radii (BL): {radii.as_dict()}; arena: {arena.shape} {arena.params}\n"
            f"[fish] wrote {out}/summary.json in {result.seconds:.1f} s",
            flush=True,
        )
    return result


def report(summary: dict[str, Any], figures: dict[str, Path]) -> str:
    """``report.md``: the held-out comparison, the variants, the final model, the figures."""

    def pm(mean: float, se: float | None) -> str:
        return f"{mean:.4f} ± {se:.4f}" if se is not None else f"{mean:.4f}"

    arena = summary["arena"]
    skip = ("shape", "candidate_areas_bl2", "area_bl2")
    walls = ", ".join(f"{k} {v:.2f}" for k, v in arena.items() if k not in skip)
    lines = [
        "# Zebrafish: a fish force model against inertia alone",
        "",
        f"Data: `{Path(summary['data']).name}`: {summary['n_fish']} fish, {summary['n_frames']} "
        f"frames at {summary['fps']:g} fps, body length {summary['body_length_px']:g} px; "
        f"low-pass cut-off {summary['cutoff_hz']:.2f} Hz ({summary['cutoff_method']}); arena: "
        f"{arena['shape']} ({walls} BL).",
        "",
        f"Held-out one-step directional error (eq. 4.9), mean ± SE over {summary['n_blocks']} "
        "blocks (nested cross-validation: radii and grouping chosen without the held-out block):",
        "",
        "| model | target | wall | arena from | directional error | baseline | better in |",
        "|---|---|---|---|---|---|---|",
    ]
    for v in summary["variants"]:
        lines.append(
            f"| {'fish model' if v is summary['variants'][0] else 'variant'} | {v['target']} | "
            f"{'approach' if v['approach'] else 'inward'} | {v['arena_from']} | "
            f"{pm(v['directional_error_model'], v['directional_error_model_se'])} | "
            f"{v['directional_error_baseline']:.4f} | {v['blocks_model_better']} of "
            f"{summary['n_blocks']} blocks |"
        )
    radii = summary["radii"]
    edge, zero = summary["radii_at_grid_edge"], summary["radii_of_zero_terms"]
    coef = next(iter(summary["coefficients"].values())) if summary["grouping"] == "pooled" else None
    lines += [
        "",
        "Baseline (inertia only): "
        f"{pm(summary['directional_error_baseline'], summary['directional_error_baseline_se'])}; "
        f"improvement {pm(summary['improvement'], summary['improvement_se'])} "
        f"({100 * summary['relative_improvement']:.1f} %), better for "
        f"{summary['fish_model_better']} of {summary['n_fish']} fish.",
        "",
        f"Final model ({summary['grouping']} coefficients): repulsion within "
        f"{radii['repulsion']:g} BL, attraction in [{radii['attraction_inner']:g}, "
        f"{radii['attraction_outer']:g}) BL, synchronisation within "
        f"{radii['synchronisation']:g} BL, wall zone {radii['wall_distance']:g} BL"
        + (f"; at the edge of their grid: {edge}" if edge else "")
        + (f"; terms with zero coefficients (radius not identified): {zero}" if zero else "")
        + ".",
    ]
    if coef is not None:
        lines += ["", "Coefficients: " + ", ".join(f"{k} {v:.3f}" for k, v in coef.items()) + "."]
    lines += ["", *(f"![{name}]({path.name})" for name, path in figures.items()), ""]
    return "\n".join(lines)


def reproduce(out: Path, quick: bool = False, n_jobs: int = 1, verbose: bool = True) -> FishResult:
    """The study as ``python -m studies reproduce`` runs it, into ``out / "fish"``.

    ``quick`` skips the comparison variants (``compare=False``). The folds are a few fits each,
    cheaper than a worker process, so ``n_jobs`` is not used.
    """
    return run(FishConfig(out=Path(out) / "fish", compare=not quick, verbose=verbose))


# -- command line ---------------------------------------------------------------------------------
def _grid(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None
    return values


def _groupings(text: str) -> tuple[str, ...]:
    values = tuple(v.strip() for v in text.split(","))
    bad = [v for v in values if v not in ("shared", "pooled")]
    if bad:
        raise argparse.ArgumentTypeError(f"groupings must be 'shared' and/or 'pooled', got {bad}")
    return values


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m studies.fish",
        description="Fit a fish force model (neighbour terms and a custom wall term) to "
        "idtracker.ai trajectories and compare it with inertia alone on held-out blocks.",
    )
    parser.add_argument("--data", default=None, metavar="FILE.npy",
                        help="idtracker.ai trajectories file (default: the zebrafish of "
                             "trajectorytools)")
    parser.add_argument("--out", default="results/fish", metavar="DIR",
                        help="directory for figures and tables (default: results/fish)")
    parser.add_argument("--body-length", type=float, default=None, metavar="PX",
                        help="pixels per body length (default: the file's)")
    parser.add_argument("--fps", type=float, default=None, help="frame rate (default: the file's)")
    parser.add_argument("--cutoff", type=float, default=None, metavar="HZ",
                        help="low-pass cut-off (default: by residual analysis)")
    parser.add_argument("--max-gap", type=float, default=0.4, metavar="S",
                        help="longest tracking gap bridged, seconds (default 0.4)")
    parser.add_argument("--long-gaps", choices=("split", "keep"), default="split",
                        help="split the data at longer gaps or keep them missing (default split)")
    parser.add_argument("--min-speed", type=float, default=0.5, metavar="BL/S",
                        help="slower frames are not fitted or scored (default 0.5)")
    parser.add_argument("--blocks", type=int, default=5, help="held-out blocks (default 5)")
    parser.add_argument("--arena", choices=("auto", "circle", "rectangle"), default="auto",
                        help="shape of the arena's wall (default: the smaller enclosing shape)")
    parser.add_argument("--wall-width", type=float, default=0.0, metavar="BL",
                        help="soft edge of the wall zone (default 0: hard)")
    parser.add_argument("--target", choices=("heading", "velocity"), default="heading",
                        help="target of the reported model (default heading)")
    parser.add_argument("--wall-inward", action="store_true",
                        help="push every fish near the wall inwards, whatever its heading "
                             "(default: weighted by how directly it swims at the wall)")
    parser.add_argument("--arena-from", choices=("recording", "training"), default="recording",
                        help="estimate the arena once from the whole recording, or for every "
                             "fit from its training blocks (default recording)")
    parser.add_argument("--groupings", type=_groupings, default=GROUPINGS, metavar="G1,G2",
                        help="coefficient groupings chosen from: shared (per fish), pooled "
                             "(one for all) (default shared,pooled)")
    parser.add_argument("--heading-loss", choices=("cosine", "perpendicular"), default="cosine",
                        help="loss of the reported heading fits (default cosine)")
    parser.add_argument("--no-centre", action="store_true", help="leave out centre attraction")
    parser.add_argument("--no-compare", action="store_true",
                        help="do not also evaluate the other target, wall and arena source")
    for name, grid in (("repulsion", REPULSION_GRID), ("attraction", ATTRACTION_GRID),
                       ("synchronisation", SYNCHRONISATION_GRID), ("wall", WALL_GRID)):
        parser.add_argument(f"--{name}", type=_grid, default=grid, metavar="R1,R2,...",
                            help=f"{name} radii searched, BL (default {','.join(map(str, grid))})")
    parser.add_argument("--quiet", action="store_true", help="do not print progress")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 on refused input)."""
    args = build_parser().parse_args(argv)
    config = FishConfig(
        data=args.data,
        out=args.out,
        body_length=args.body_length,
        fps=args.fps,
        cutoff=args.cutoff,
        max_gap=args.max_gap,
        on_long_gap=args.long_gaps,
        min_speed=args.min_speed,
        n_blocks=args.blocks,
        arena=args.arena,
        wall_width=args.wall_width,
        wall_approach=not args.wall_inward,
        arena_from=args.arena_from,
        groupings=args.groupings,
        heading_loss=args.heading_loss,
        target=args.target,
        centre_attraction=not args.no_centre,
        compare=not args.no_compare,
        repulsion=args.repulsion,
        attraction=args.attraction,
        synchronisation=args.synchronisation,
        wall=args.wall,
        verbose=not args.quiet,
    )
    try:
        run(config)
    except (ValueError, FileNotFoundError, ModuleNotFoundError) as exc:
        print(f"\nstudies.fish: error: {exc}", file=sys.stderr)
        return 2
    return 0


__all__ = [
    "Arena",
    "CutoffChoice",
    "FishConfig",
    "FishResult",
    "Radii",
    "Variant",
    "baseline_library",
    "best_candidate",
    "block_edges",
    "build_parser",
    "circular_wall",
    "estimate_arena",
    "fish_library",
    "held_out_errors",
    "load_recording",
    "main",
    "minimum_enclosing_circle",
    "nested_cross_validation",
    "nnls_normal_equations",
    "prepare_blocks",
    "rectangular_wall",
    "report",
    "reproduce",
    "residual_cutoff",
    "run",
    "zebrafish_path",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
