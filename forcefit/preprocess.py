"""Preprocessing of tracked trajectories before features are computed (thesis section 4.2.2).

The thesis's pipeline, in the order these functions are usually applied:

1. :func:`correct_drift` -- remove what is left of the drone's rotation and drift after video
   stabilisation, from stationary objects tracked as agents (the thesis tracked two rocks);
2. :func:`to_body_lengths` -- express positions in body lengths (the thesis used the stallion's);
3. :func:`fill_gaps` -- bridge short tracking gaps by linear interpolation, never long ones;
4. :func:`lowpass` -- a second-order Butterworth low-pass filter, forwards and backwards, at a
   cut-off chosen for the species and the tracking (:func:`residual_cutoff` chooses it from the
   data by Winter's residual analysis);
5. :func:`moving_mask` -- which individuals and frames enter a fit: individuals that move less
   than 2 BL during an instance are left out, and so are frames in which an individual stands.

Every function takes a :class:`~forcefit.data.Trajectories` and returns a new one (the input is
never changed), and takes a :class:`~forcefit.data.TrajectorySet` too, applying itself to every
instance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, overload

import numpy as np
from scipy.signal import butter, filtfilt

from forcefit._typing import BoolArray, FloatArray
from forcefit.data import Trajectories, TrajectorySet
from forcefit.validation import (
    finite_number,
    integer,
    non_negative_int,
    non_negative_number,
    one_of,
    positive_int,
    positive_number,
)

__all__ = [
    "DEFAULT_CUTOFF_HZ",
    "MIN_DISPLACEMENT_BL",
    "MIN_SPEED_BL_PER_S",
    "CutoffChoice",
    "MovingMask",
    "complete_pieces",
    "correct_drift",
    "fill_gaps",
    "lowpass",
    "moving_mask",
    "residual_cutoff",
    "to_body_lengths",
]

#: default cut-off frequency of :func:`lowpass`, in Hz (see its docstring for the choice)
DEFAULT_CUTOFF_HZ = 2.0
#: thesis 4.2.1: "Individuals that did not move more than 2 body length ... were not considered"
MIN_DISPLACEMENT_BL = 2.0
#: default speed below which a frame counts as standing, in body lengths per second
MIN_SPEED_BL_PER_S = 0.2

LongGap = Literal["raise", "split", "keep"]


def _check_trajectories(traj: Any, what: str = "traj") -> Trajectories:
    if not isinstance(traj, Trajectories):
        raise TypeError(
            f"{what} must be Trajectories or a TrajectorySet, got {type(traj).__name__}"
        )
    return traj


# --------------------------------------------------------------------------------------------
# low-pass filter


def _runs(finite: BoolArray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contiguous runs of True in every column: (column, start, length) arrays."""
    n, m = finite.shape
    padded = np.zeros((m, n + 2), dtype=np.int8)
    padded[:, 1:-1] = finite.T
    edges = np.diff(padded, axis=1)
    start_col, start = np.nonzero(edges == 1)
    _, stop = np.nonzero(edges == -1)
    return start_col, start, stop - start


def _filtfilt_runs(columns: FloatArray, b: FloatArray, a: FloatArray) -> FloatArray:
    """filtfilt every finite run of every column; runs of equal length are filtered together."""
    out = columns.copy()
    padlen = 3 * max(len(a), len(b))
    col, start, length = _runs(np.isfinite(columns))
    for n in np.unique(length[length > padlen]):
        chosen = length == n
        rows = start[chosen, None] + np.arange(n)  # (k, n)
        cols = np.broadcast_to(col[chosen, None], rows.shape)
        block = columns[rows, cols].T  # (n, k): filtfilt along axis 0, all runs at once
        out[rows, cols] = filtfilt(b, a, block, axis=0, padlen=padlen).T
    return out


@overload
def lowpass(traj: Trajectories, cutoff: float = ..., order: int = ...) -> Trajectories: ...
@overload
def lowpass(traj: TrajectorySet, cutoff: float = ..., order: int = ...) -> TrajectorySet: ...


def lowpass(
    traj: Trajectories | TrajectorySet, cutoff: float = DEFAULT_CUTOFF_HZ, order: int = 2
) -> Trajectories | TrajectorySet:
    """Butterworth low-pass filter of the positions, run forwards and backwards (zero phase).

    ``scipy.signal.butter(order, cutoff / (fps / 2))`` applied with ``scipy.signal.filtfilt``
    along the frames of every agent and axis at once. Running the filter twice squares its
    magnitude response: the gain at ``cutoff`` is 1/2 (-6 dB), and there is no phase lag.

    The thesis filtered with "a Butterworth filter with order 2 and a sampling frequency of
    30 Hz" without giving the cut-off. The default of 2 Hz is chosen for horses filmed at 30 fps:
    the walk's stride frequency is about 1 Hz and headings change on the scale of a second, which
    the filter keeps (gain 0.996 at 0.5 Hz, 0.94 at 1 Hz), while frame-to-frame jitter of manual
    or automatic tracking sits at 5-15 Hz, which it removes (gain 0.001 at 8 Hz; gains of the
    forward-backward digital filter at 30 fps). For faster animals, or to keep trotting and
    galloping strides, raise it.

    Missing observations (NaN) are never spread: every contiguous finite run of an agent's
    coordinate is filtered on its own. Runs of at most ``3 * (order + 1)`` frames (9 for order 2),
    too short for filtfilt's edge padding, are left unfiltered.

    Parameters
    ----------
    traj : Trajectories or TrajectorySet
    cutoff : float, default 2.0
        Cut-off frequency in Hz; must be below the Nyquist frequency ``fps / 2``.
    order : int, default 2
        Order of the Butterworth filter (the thesis's 2).

    Returns
    -------
    Trajectories or TrajectorySet
        The same type as ``traj``, with filtered positions.
    """
    if isinstance(traj, TrajectorySet):
        return traj.map(lambda t: lowpass(t, cutoff=cutoff, order=order))
    traj = _check_trajectories(traj)
    cutoff = finite_number(cutoff, "cutoff")
    order = positive_int(order, "order")
    nyquist = traj.fps / 2
    if not 0 < cutoff < nyquist:
        raise ValueError(
            f"cutoff must be in (0, fps / 2): the Nyquist frequency of instance "
            f"{traj.instance!r} at {traj.fps:g} fps is {nyquist:g} Hz, got cutoff={cutoff:g} Hz"
        )
    b, a = butter(int(order), cutoff / nyquist, btype="low")
    shape = traj.positions.shape
    filtered = _filtfilt_runs(traj.positions.reshape(shape[0], -1), b, a)
    return traj.replace(positions=filtered.reshape(shape))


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
    """Choose the cut-off of :func:`lowpass` by residual analysis (Winter, *Biomechanics and Motor
    Control of Human Movement*, section 2.4.4.3).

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
        Number of cut-offs tried (at least 4).

    Returns
    -------
    CutoffChoice

    Raises
    ------
    ValueError
        When the instances have different frame rates, or the residuals show no noise level
        (then give the cut-off by hand).
    """
    if not isinstance(data, TrajectorySet):
        data = TrajectorySet([_check_trajectories(data, "data")])
    n_cutoffs = integer(4)(n_cutoffs, "n_cutoffs")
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
            f"(intercept {intercept:.3g}); give the cut-off explicitly"
        )
    k = int(below[0])
    f0, f1, r0, r1 = cutoffs[k - 1], cutoffs[k], residuals[k - 1], residuals[k]
    cutoff = float(f0 + (r0 - intercept) / (r0 - r1) * (f1 - f0))
    return CutoffChoice(cutoff, intercept, cutoffs, residuals, slope)


# --------------------------------------------------------------------------------------------
# gaps


def _gaps(missing: BoolArray) -> tuple[np.ndarray, np.ndarray]:
    """For every frame and agent, the last observed frame before and the next one after.

    Returns ``previous`` (-1 where none) and ``following`` (n_frames where none), both of shape
    (n_frames, n_agents).
    """
    n = missing.shape[0]
    index = np.arange(n)[:, None]
    previous = np.maximum.accumulate(np.where(missing, -1, index), axis=0)
    following = np.minimum.accumulate(np.where(missing, n, index)[::-1], axis=0)[::-1]
    return previous, following


@overload
def fill_gaps(
    traj: Trajectories,
    max_gap: int,
    on_long_gap: Literal["raise", "keep"] = ...,
    min_frames: int = ...,
) -> Trajectories: ...
@overload
def fill_gaps(
    traj: Trajectories, max_gap: int, on_long_gap: Literal["split"], min_frames: int = ...
) -> TrajectorySet: ...
@overload
def fill_gaps(
    traj: TrajectorySet, max_gap: int, on_long_gap: LongGap = ..., min_frames: int = ...
) -> TrajectorySet: ...


def fill_gaps(
    traj: Trajectories | TrajectorySet,
    max_gap: int,
    on_long_gap: LongGap = "raise",
    min_frames: int = 2,
) -> Trajectories | TrajectorySet:
    """Interpolate short tracking gaps linearly; never bridge long ones silently.

    A gap is a run of frames in which an agent is missing (either coordinate NaN) between two
    frames in which it is observed. Gaps of at most ``max_gap`` frames are filled by linear
    interpolation between those two observations. Longer gaps are handled by ``on_long_gap``.

    Missing frames before an agent's first observation or after its last are not gaps: they are
    never extrapolated and never raise, in every mode (an animal may enter or leave the video);
    they stay NaN, and later stages leave those rows out.

    Parameters
    ----------
    traj : Trajectories or TrajectorySet
    max_gap : int
        Longest gap to fill, in frames (0 fills nothing).
    on_long_gap : {"raise", "split", "keep"}, default "raise"
        ``"raise"``: a ValueError that names the instance, the agent, the first missing frame and
        the length of the first long gap. ``"keep"``: leave long gaps NaN. ``"split"``: cut the
        instance at every frame in which some agent is in a long gap, and return the pieces in
        between as a TrajectorySet labelled ``"<instance>/0"``, ``"<instance>/1"``, ... (an
        instance without a long gap keeps its label). Times of each piece restart from 0.
    min_frames : int, default 2
        With ``"split"``, pieces shorter than this are dropped (a piece needs 2 frames for one
        velocity).

    Returns
    -------
    Trajectories, or TrajectorySet with ``"split"`` or when ``traj`` is a TrajectorySet
    """
    one_of(("raise", "split", "keep"))(on_long_gap, "on_long_gap")
    max_gap = non_negative_int(max_gap, "max_gap")
    min_frames = positive_int(min_frames, "min_frames")
    if isinstance(traj, TrajectorySet):
        return traj.map(lambda t: fill_gaps(t, max_gap, on_long_gap, min_frames))
    traj = _check_trajectories(traj)

    positions = traj.positions
    n_frames = traj.n_frames
    missing = ~np.isfinite(positions).all(axis=2)
    previous, following = _gaps(missing)
    interior = missing & (previous >= 0) & (following < n_frames)
    length = following - previous - 1
    short = interior & (length <= max_gap)
    long_gap = interior & (length > max_gap)

    if long_gap.any() and on_long_gap == "raise":
        frame, agent = (int(v) for v in np.argwhere(long_gap)[0])
        starts = long_gap & ~np.vstack([np.zeros((1, traj.n_agents), bool), long_gap[:-1]])
        raise ValueError(
            f"instance {traj.instance!r}: agent {traj.ids[agent]!r} is missing for "
            f"{int(length[frame, agent])} frames from frame {frame}, longer than "
            f"max_gap={max_gap} ({int(starts.sum())} such gaps in the instance); pass "
            f"on_long_gap='split' to cut the instance there or 'keep' to leave them NaN"
        )

    filled = np.array(positions)
    if short.any():
        frame, agent = np.nonzero(short)
        before, after = previous[frame, agent], following[frame, agent]
        weight = ((frame - before) / (after - before))[:, None]
        start, stop = positions[before, agent], positions[after, agent]
        filled[frame, agent] = start + weight * (stop - start)
    result = traj.replace(positions=filled)
    if on_long_gap != "split":
        return result

    cut = long_gap.any(axis=1)
    if not cut.any():
        return TrajectorySet([result])
    _, start, length_of = _runs((~cut)[:, None])
    pieces = [
        result.select(frames=slice(int(s), int(s + n))).replace(instance=f"{traj.instance}/{k}")
        for k, (s, n) in enumerate(
            (s, n) for s, n in zip(start, length_of, strict=True) if n >= min_frames
        )
    ]
    return TrajectorySet(pieces)


def complete_pieces(
    traj: Trajectories | TrajectorySet,
    max_gap: int,
    on_long_gap: Literal["split", "keep"] = "split",
    min_frames: int = 12,
) -> TrajectorySet:
    """The usable pieces of a recording: short gaps filled, long ones split, incomplete ends cut.

    :func:`fill_gaps` bridges gaps of at most ``max_gap`` frames and splits the recording at
    longer ones (or keeps them missing); then the frames at both ends of every piece in which
    some agent is missing (an animal not yet found, or lost for good) are cut, and pieces left
    shorter than ``min_frames`` are dropped (:func:`lowpass` filters runs of more than 9 frames
    at order 2).

    Parameters
    ----------
    traj : Trajectories or TrajectorySet
    max_gap : int
        Longest gap (frames) bridged by linear interpolation.
    on_long_gap : {"split", "keep"}, default "split"
    min_frames : int, default 12

    Returns
    -------
    TrajectorySet
        The pieces (instance labels as :func:`fill_gaps` gives them); empty when none is left.
    """
    one_of(("split", "keep"))(on_long_gap, "on_long_gap")
    filled = fill_gaps(traj, max_gap, on_long_gap=on_long_gap, min_frames=min_frames)  # type: ignore[call-overload]
    pieces = []
    for piece in filled if isinstance(filled, TrajectorySet) else [filled]:
        complete = np.isfinite(piece.positions).all(axis=(1, 2))
        if not complete.any():
            continue
        first = int(np.argmax(complete))
        last = piece.n_frames - int(np.argmax(complete[::-1]))
        if last - first < min_frames:
            continue
        whole = (first, last) == (0, piece.n_frames)
        pieces.append(piece if whole else piece.select(frames=slice(first, last)))
    return TrajectorySet(pieces)


# --------------------------------------------------------------------------------------------
# drift


@overload
def correct_drift(traj: Trajectories, reference_ids: Sequence[str]) -> Trajectories: ...
@overload
def correct_drift(traj: TrajectorySet, reference_ids: Sequence[str]) -> TrajectorySet: ...


def correct_drift(
    traj: Trajectories | TrajectorySet, reference_ids: Sequence[str]
) -> Trajectories | TrajectorySet:
    """Undo camera rotation and drift with stationary reference points tracked as agents.

    For every frame t, the rigid motion (a rotation and a translation, no scaling and no
    reflection) that best maps the reference points at t onto their positions at the first frame
    in the least-squares sense is applied to every agent; the reference agents are then dropped.
    This is the Kabsch / Procrustes solution; in two dimensions its rotation angle has the closed
    form ``atan2(sum(a x b), sum(a . b))`` over the centred reference points ``a`` (at t) and
    ``b`` (at frame 0), which is a proper rotation by construction (the determinant correction of
    the SVD form is never needed). All frames are solved at once.

    Parameters
    ----------
    traj : Trajectories or TrajectorySet
    reference_ids : sequence of str
        Ids of at least two stationary objects (rocks, posts), finite at every frame (fill their
        gaps first with :func:`fill_gaps`). The herder cannot be one.

    Returns
    -------
    Trajectories or TrajectorySet
        Positions in the frame of reference of the first frame, without the reference agents.
    """
    if isinstance(traj, TrajectorySet):
        return traj.map(lambda t: correct_drift(t, reference_ids))
    traj = _check_trajectories(traj)
    refs = [reference_ids] if isinstance(reference_ids, str) else [str(r) for r in reference_ids]
    if len(refs) < 2:
        raise ValueError(
            f"correct_drift needs at least 2 reference points to fix a rotation, got {refs}"
        )
    if len(set(refs)) != len(refs):
        raise ValueError(f"reference_ids must not repeat an id, got {refs}")
    unknown = [r for r in refs if r not in traj.ids]
    if unknown:
        raise ValueError(
            f"reference_ids {unknown} are not among the ids {list(traj.ids)} of instance "
            f"{traj.instance!r}"
        )
    if traj.herder_id in refs:
        raise ValueError(f"the herder {traj.herder_id!r} cannot be a stationary reference point")
    index = [traj.ids.index(r) for r in refs]
    kept = [i for i in traj.ids if i not in refs]
    if not kept:
        raise ValueError("correct_drift would drop every agent: all of them are references")

    positions = traj.positions
    points = positions[:, index]  # (n_frames, n_refs, 2)
    bad = ~np.isfinite(points).all(axis=2)
    if bad.any():
        frame, k = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(
            f"reference point {refs[k]!r} of instance {traj.instance!r} is not finite at frame "
            f"{frame} ({int(bad[:, k].sum())} frames); references must be tracked in every "
            f"frame (fill their gaps first)"
        )
    centre = points.mean(axis=1)  # (n_frames, 2)
    a = points - centre[:, None]
    b = a[0]
    spread = np.einsum("tkd,tkd->t", a, a)
    degenerate = spread <= 1e-24 * max(float(np.einsum("kd,kd->", b, b)), 1e-300)
    if degenerate.any():
        frame = int(np.flatnonzero(degenerate)[0])
        raise ValueError(
            f"the reference points of instance {traj.instance!r} coincide at frame {frame}, so "
            f"they fix no rotation"
        )
    dot = np.einsum("tkd,kd->t", a, b)
    cross = (a[..., 0] * b[None, :, 1] - a[..., 1] * b[None, :, 0]).sum(axis=1)
    angle = np.arctan2(cross, dot)
    cos, sin = np.cos(angle)[:, None], np.sin(angle)[:, None]
    shifted = positions - centre[:, None]
    corrected = np.empty_like(positions)
    corrected[..., 0] = cos * shifted[..., 0] - sin * shifted[..., 1] + centre[0, 0]
    corrected[..., 1] = sin * shifted[..., 0] + cos * shifted[..., 1] + centre[0, 1]
    return traj.replace(positions=corrected).select(agents=kept)


# --------------------------------------------------------------------------------------------
# units


@overload
def to_body_lengths(traj: Trajectories, body_length: float | None = ...) -> Trajectories: ...
@overload
def to_body_lengths(
    traj: TrajectorySet, body_length: float | Mapping[str, float] | None = ...
) -> TrajectorySet: ...


def to_body_lengths(
    traj: Trajectories | TrajectorySet, body_length: float | Mapping[str, float] | None = None
) -> Trajectories | TrajectorySet:
    """Express positions in body lengths: divide them by one body length.

    Parameters
    ----------
    traj : Trajectories or TrajectorySet
        Not already in body lengths (``units != "BL"``).
    body_length : float, or mapping from instance label to float, optional
        One body length in ``traj.units`` (the thesis used the stallion's, per video). Default
        the instance's own ``body_length``. A mapping gives one per instance of a set (instances
        it leaves out use their own).

    Returns
    -------
    Trajectories or TrajectorySet
        With ``units="BL"`` and ``body_length=None``.
    """
    if isinstance(traj, TrajectorySet):
        if isinstance(body_length, Mapping):
            unknown = [k for k in body_length if k not in traj.instances]
            if unknown:
                raise ValueError(f"body_length names instances {unknown} that are not in the set")
            lengths = dict(body_length)
            return traj.map(lambda t: to_body_lengths(t, lengths.get(t.instance)))
        return traj.map(lambda t: to_body_lengths(t, body_length))
    traj = _check_trajectories(traj)
    if isinstance(body_length, Mapping):
        raise TypeError("body_length must be a number for one instance; a mapping is for a set")
    if traj.units == "BL":
        raise ValueError(f"instance {traj.instance!r} is already in body lengths (units 'BL')")
    length = traj.body_length if body_length is None else body_length
    if length is None:
        raise ValueError(
            f"instance {traj.instance!r} (units {traj.units!r}) has no body_length; pass "
            f"body_length=... in {traj.units}"
        )
    length = positive_number(length, "body_length")
    return traj.replace(positions=traj.positions / length, units="BL", body_length=None)


# --------------------------------------------------------------------------------------------
# moving mask


@dataclass(frozen=True, eq=False)
class MovingMask:
    """Which individuals, and which of their frames, enter a fit (see :func:`moving_mask`).

    Attributes
    ----------
    individuals : ndarray of bool, shape (n_agents,)
        The agent moved at least ``min_displacement`` away from its first position.
    frames : ndarray of bool, shape (n_frames, n_agents)
        ``individuals`` and the agent's speed at the frame is at least ``min_speed``.
    ids : tuple of str
        The agents' ids, in the order of the columns.
    instance : str
        Label of the instance.
    min_displacement : float
        The displacement threshold that was used, in the instance's units.
    min_speed : float
        The speed threshold that was used, in the instance's units per second.
    """

    individuals: BoolArray
    frames: BoolArray
    ids: tuple[str, ...]
    instance: str
    min_displacement: float
    min_speed: float


@overload
def moving_mask(
    traj: Trajectories, min_displacement: float | None = ..., min_speed: float | None = ...
) -> MovingMask: ...
@overload
def moving_mask(
    traj: TrajectorySet, min_displacement: float | None = ..., min_speed: float | None = ...
) -> list[MovingMask]: ...


def moving_mask(
    traj: Trajectories | TrajectorySet,
    min_displacement: float | None = None,
    min_speed: float | None = None,
) -> MovingMask | list[MovingMask]:
    """The thesis's selection of moving individuals and moving frames.

    An individual enters the fit when it gets at least ``min_displacement`` away from its first
    observed position at some frame of the instance (thesis 4.2.1: "Individuals that did not move
    more than 2 body length during a herding instance were not considered"). Of those, only the
    frames in which it moves enter ("only moving horses were considered in the estimation of the
    coefficients", 4.3.1): its speed ``|v(t)|`` (forward differences,
    :meth:`~forcefit.data.Trajectories.velocities`) is at least ``min_speed``.

    The default ``min_speed`` of 0.2 BL/s lies between the jitter of a standing, smoothed track
    (about 0.05 BL/s) and a horse's walk (about 0.5-1 BL/s), so standing frames are left out and
    walking ones kept. Apply the mask to low-pass filtered data: raw tracking jitter alone can
    exceed it.

    The herder is never masked in: its entries are False in both arrays (it is not fitted). An
    agent's last frame (no forward velocity) and its missing frames are False.

    Parameters
    ----------
    traj : Trajectories or TrajectorySet
    min_displacement : float, optional
        In the units of ``traj``; default 2.0 body lengths.
    min_speed : float, optional
        In units of ``traj`` per second; default 0.2 body lengths per second.

    Returns
    -------
    MovingMask, or a list of them (one per instance) for a TrajectorySet

    Notes
    -----
    Both defaults are in body lengths, so they need ``units == "BL"``; for other units give both
    thresholds explicitly, or convert with :func:`to_body_lengths`.
    """
    if isinstance(traj, TrajectorySet):
        return [moving_mask(t, min_displacement, min_speed) for t in traj]
    traj = _check_trajectories(traj)
    if (min_displacement is None or min_speed is None) and traj.units != "BL":
        raise ValueError(
            f"moving_mask's default thresholds are in body lengths, but instance "
            f"{traj.instance!r} is in {traj.units!r}; convert it with to_body_lengths, or give "
            f"min_displacement and min_speed in {traj.units}"
        )
    displacement = non_negative_number(
        MIN_DISPLACEMENT_BL if min_displacement is None else min_displacement, "min_displacement"
    )
    speed_limit = non_negative_number(
        MIN_SPEED_BL_PER_S if min_speed is None else min_speed, "min_speed"
    )
    positions = traj.positions
    observed = np.isfinite(positions).all(axis=2)  # (n_frames, n_agents)
    first = positions[observed.argmax(axis=0), np.arange(traj.n_agents)]  # (n_agents, 2)
    offset = positions - first[None]
    distance = np.where(observed, np.hypot(offset[..., 0], offset[..., 1]), -np.inf)
    individuals = observed.any(axis=0) & (distance.max(axis=0) >= displacement)
    speeds = traj.speeds()
    moving = np.where(np.isfinite(speeds), speeds, -np.inf) >= speed_limit
    frames = moving & individuals[None, :]
    if traj.herder is not None:
        individuals[traj.herder] = False
        frames[:, traj.herder] = False
    individuals.setflags(write=False)
    frames.setflags(write=False)
    return MovingMask(
        individuals=individuals,
        frames=frames,
        ids=traj.ids,
        instance=traj.instance,
        min_displacement=displacement,
        min_speed=speed_limit,
    )
