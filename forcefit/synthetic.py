"""Synthetic data with a known truth: a stallion herding a harem of mares.

The thesis's Garrano recordings are not public. :func:`harem` generates data shaped like them
(thesis section 4.4.1): 12 herding instances of 4.7-23.3 s (mean about 14.5 s) filmed at 30 fps,
positions in body lengths (BL), initial spreads from compact (mean pairwise distance about
3.7 BL) to dispersed (about 32 BL), one stallion and six mares.

Mares
    Every mare moves by the thesis's six-term model (:func:`forcefit.library.harem`) with a
    coefficient vector of her own (a personality, as Table 4.1 suggests),
    ``v_i(t) = sum_k c_ik F_k(t) + process noise`` and ``x_i(t+1) = x_i(t) + v_i(t) / fps``; the
    speed varies with the forces she feels. In each instance a mare may rest (stand still for the
    whole instance, probability ``resting_probability``; at least two mares move). Optionally the
    coefficients vary between instances (``instance_variation``) or one mare's coefficients change
    in the middle of an instance (``change``), for time-varying fits.
Stallion
    It herds by three rules, evaluated every frame:

    1. *push direction*: each instance has a direction ``d`` (uniform at random) in which the
       stallion drives the harem;
    2. *approach from behind*: it starts ``approach_distance`` BL behind the harem's rear (against
       ``d``), offset sideways at random, and while it is further than ``chase_distance`` from the
       rearmost mare it heads for a point ``behind`` BL behind the harem's centre;
    3. *chase the laggard*: otherwise it heads for a point ``behind`` BL behind the laggard, the
       moving mare furthest back along ``d``.

    It moves towards its point at ``stallion_speed`` BL/s (never overshooting), with a little
    noise on its heading.
Reaction delays
    With ``delays`` (term name -> frames), a mare's term reads the others' (or the stallion's)
    state that many frames earlier (:mod:`forcefit.terms`, "Reaction delays"); before an
    instance's first frame she sees its first state. Data of known delays for
    :func:`forcefit.delays.estimate_delays`.
Measurement
    Positions get white measurement noise (``measurement_noise`` BL, per axis) and are then
    smoothed exactly as real data are, with :func:`forcefit.preprocess.lowpass`.

The truth (each mare's coefficient vector, the zone radii, who rests where) comes back with the
data as a :class:`HaremTruth`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from forcefit.data import Trajectories, TrajectorySet
from forcefit.geometry import History
from forcefit.library import ForceLibrary
from forcefit.library import harem as harem_library
from forcefit.preprocess import lowpass
from forcefit.terms import Scene
from forcefit.validation import (
    integer,
    non_negative_number,
    number,
    positive_int,
    positive_number,
    random_generator,
)

#: the thesis's zone radii in BL (section 4.3.1)
THESIS_RADII = {"repulsion": 4.0, "attraction": 7.0, "herder": 9.0, "synchronisation": 10.0}

#: default personalities (BL/s), columns in the order of :func:`forcefit.library.harem`:
#: inertia, herder_repulsion, repulsion, attraction, synchronisation, centre_attraction.
#: Neighbour attraction is zero for four mares and small for two, as the thesis found; mare1 and
#: mare4 are alike, the others differ (thesis Fig. 4.10).
DEFAULT_COEFFICIENTS = np.array(
    [
        [1.00, 0.80, 0.40, 0.00, 0.30, 0.15],
        [0.80, 1.20, 0.30, 0.00, 0.50, 0.10],
        [1.20, 0.60, 0.50, 0.15, 0.20, 0.25],
        [0.95, 0.85, 0.38, 0.00, 0.32, 0.14],
        [0.70, 0.90, 0.60, 0.10, 0.25, 0.20],
        [1.10, 0.70, 0.25, 0.00, 0.40, 0.30],
    ]
)

#: the thesis's range of instance durations (s) and their mean (section 4.4.1)
DURATION_RANGE = (4.67, 23.3)
DURATION_MEAN = 14.48
#: the thesis's most compact and most dispersed initial mean pairwise distances (BL)
SPREAD_RANGE = (3.671, 31.779)


@dataclass(frozen=True)
class CoefficientChange:
    """A change of one mare's coefficients in the middle of one instance.

    Parameters
    ----------
    instance : int
        Index of the instance.
    individual : str
        The mare's id (``"mare1"`` ...).
    at : float
        Time of the change, seconds from the start of the instance.
    coefficients : sequence of float
        Her coefficients from then on (one per term of the library).
    """

    instance: int
    individual: str
    at: float
    coefficients: Sequence[float]


@dataclass(frozen=True)
class HaremTruth:
    """What generated a synthetic harem.

    Attributes
    ----------
    library : ForceLibrary
        The terms (with the true radii) the mares moved by.
    shared : DataFrame
        Each mare's base coefficients, columns individual, term, value.
    specific : DataFrame
        Coefficients per instance and mare (differs from ``shared`` with ``instance_variation``;
        before the change for the changed mare), columns instance, individual, term, value.
    radii : dict
        Zone radii in BL.
    resting : dict
        Instance label -> ids of the mares that rest (do not move) in it.
    change : CoefficientChange or None
    change_frame : int or None
        First frame moved by the changed coefficients.
    push_direction : dict
        Instance label -> unit vector the stallion drives towards.
    """

    library: ForceLibrary
    shared: pd.DataFrame
    specific: pd.DataFrame
    radii: dict[str, float]
    resting: dict[str, tuple[str, ...]]
    change: CoefficientChange | None = None
    change_frame: int | None = None
    push_direction: dict[str, np.ndarray] = field(default_factory=dict)
    delays: dict[str, int] = field(default_factory=dict)

    def coefficients(self, individual: str) -> np.ndarray:
        """Base coefficient vector of a mare, in library order."""
        rows = self.shared[self.shared["individual"] == individual]
        if rows.empty:
            raise KeyError(f"unknown individual {individual!r}")
        return rows.set_index("term").loc[list(self.library.names), "value"].to_numpy()


def _duration_profile(n: int) -> np.ndarray:
    """n durations spanning the thesis's range with its mean (a fixed quantile profile)."""
    lo, hi = DURATION_RANGE
    if n == 1:
        return np.array([DURATION_MEAN])
    q = np.linspace(0.0, 1.0, n)
    # mean of lo + (hi - lo) q^a over uniform q is lo + (hi - lo) / (1 + a)
    a = (hi - lo) / (DURATION_MEAN - lo) - 1.0
    return lo + (hi - lo) * q**a


def _spread_profile(n: int) -> np.ndarray:
    lo, hi = SPREAD_RANGE
    if n == 1:
        return np.array([np.sqrt(lo * hi)])
    return np.geomspace(lo, hi, n)


def mean_pairwise_distance(points: np.ndarray) -> float:
    """Mean distance over all pairs of the points of shape (n, 2)."""
    points = np.asarray(points, dtype=float)
    diff = points[:, None, :] - points[None, :, :]
    d = np.sqrt((diff**2).sum(-1))
    iu = np.triu_indices(points.shape[0], k=1)
    return float(d[iu].mean())


def harem(
    n_instances: int = 12,
    n_mares: int = 6,
    fps: float = 30.0,
    seed: int | np.random.Generator | None = 0,
    *,
    coefficients: np.ndarray | None = None,
    radii: Mapping[str, float] | None = None,
    durations: Sequence[float] | None = None,
    spreads: Sequence[float] | None = None,
    process_noise: float = 0.05,
    measurement_noise: float = 0.02,
    smoothing_cutoff: float | None = None,
    resting_probability: float = 0.1,
    instance_variation: float = 0.0,
    change: CoefficientChange | None = None,
    stallion_speed: float = 2.5,
    approach_distance: float = 6.0,
    chase_distance: float = 12.0,
    behind: float = 2.0,
    min_speed: float = 0.2,
    zone_width: float = 1.0,
    delays: Mapping[str, int] | None = None,
) -> tuple[TrajectorySet, HaremTruth]:
    """Generate herding instances of a harem with known coefficients (see the module docstring).

    Parameters
    ----------
    n_instances, n_mares : int
        Herding instances, and mares in the harem (ids ``mare1`` ...; the stallion is
        ``stallion``, the herder).
    fps : float
        Frame rate.
    seed : int or Generator
        Everything random comes from it.
    coefficients : ndarray of shape (n_mares, 6), optional
        The mares' coefficients in the order of :func:`forcefit.library.harem`; by default
        :data:`DEFAULT_COEFFICIENTS` (cycled when there are more than six mares).
    radii : mapping, optional
        Zone radii ``repulsion``, ``attraction``, ``herder``, ``synchronisation`` (BL); the
        thesis's 4, 7, 9, 10 by default.
    durations, spreads : sequence of float, optional
        Duration (s) and initial mean pairwise distance (BL) of each instance; by default they
        span the thesis's ranges (4.67-23.3 s with mean 14.48 s; 3.7-31.8 BL), in random order.
    process_noise : float
        Standard deviation (BL/s, per axis and frame) of white noise on the mares' velocities.
    measurement_noise : float
        Standard deviation (BL, per axis and frame) of white noise on all recorded positions.
    smoothing_cutoff : float, optional
        Cutoff (Hz) of the Butterworth low-pass applied to the noisy positions; the default of
        :func:`forcefit.preprocess.lowpass` when not given. ``0`` disables smoothing.
    resting_probability : float
        Chance that a mare rests through an instance.
    instance_variation : float
        Standard deviation of a log-normal factor on each non-zero coefficient per instance
        (0: the same personality in every instance).
    change : CoefficientChange, optional
        A mid-instance change of one mare's coefficients.
    stallion_speed, approach_distance, chase_distance, behind : float
        The stallion's rules (module docstring), in BL/s and BL.
    min_speed : float
        Speed (BL/s) above which a mare counts as moving for synchronisation.
    zone_width : float
        Width (BL) of the smooth edge of every zone (:func:`forcefit.terms.zone_gate`). With
        hard edges (0) simulated mares chatter on a zone's edge at the frame rate (in and out of
        the stallion's 9 BL every few frames); the Butterworth smoothing then smears those
        jumps and biases the fit (the tutorial "Your own tracks", section "Soft zone edges",
        measures it). Real animals respond gradually, so the default is a 1 BL edge.
    delays : mapping of str to int, optional
        Reaction delays (frames, >= 0) of the mares' terms, by term name (``{"herder_repulsion":
        5}``); the others answer at once.

    Returns
    -------
    data : TrajectorySet
        One Trajectories per instance (labels ``"0"`` ...), units BL.
    truth : HaremTruth
    """
    positive_int(n_instances, "n_instances")
    integer(2)(n_mares, "n_mares")
    fps = positive_number(fps, "fps")
    rng = random_generator(seed)
    process_noise = non_negative_number(process_noise, "process_noise")
    measurement_noise = non_negative_number(measurement_noise, "measurement_noise")
    number(0, 1, high_open=True)(resting_probability, "resting_probability")
    instance_variation = non_negative_number(instance_variation, "instance_variation")
    for name, value in (
        ("stallion_speed", stallion_speed),
        ("approach_distance", approach_distance),
        ("chase_distance", chase_distance),
        ("behind", behind),
    ):
        positive_number(value, name)

    r = dict(THESIS_RADII)
    if radii is not None:
        unknown = set(radii) - set(r)
        if unknown:
            raise ValueError(f"unknown radii {sorted(unknown)}; expected keys {sorted(r)}")
        r.update({k: float(v) for k, v in radii.items()})
    library = harem_library(
        repulsion=r["repulsion"],
        attraction=r["attraction"],
        herder=r["herder"],
        synchronisation=r["synchronisation"],
        width=zone_width,
    )
    delays = {} if delays is None else {str(k): int(v) for k, v in delays.items()}
    for name, delay in delays.items():
        if name not in library:
            raise ValueError(f"delays names the term {name!r}; the terms are {list(library.names)}")
        integer(0)(delay, f"delays[{name!r}]")
        library[name].set_params(delay=delay)
    names = library.names
    k_terms = len(names)
    ids = tuple(f"mare{m + 1}" for m in range(n_mares))

    if coefficients is None:
        base = DEFAULT_COEFFICIENTS[np.arange(n_mares) % len(DEFAULT_COEFFICIENTS)]
    else:
        base = np.asarray(coefficients, dtype=float)
        if base.shape != (n_mares, k_terms):
            raise ValueError(
                f"coefficients must have shape (n_mares, {k_terms}) = ({n_mares}, {k_terms}), "
                f"got {base.shape}"
            )
        if not np.isfinite(base).all() or (base < 0).any():
            raise ValueError("coefficients must be finite and non-negative")

    if durations is None:
        durations_s = rng.permutation(_duration_profile(n_instances))
    else:
        durations_s = np.asarray(durations, dtype=float)
        if durations_s.shape != (n_instances,) or not (durations_s > 0).all():
            raise ValueError(f"durations must be {n_instances} positive numbers, got {durations!r}")
    if spreads is None:
        spreads_bl = rng.permutation(_spread_profile(n_instances))
    else:
        spreads_bl = np.asarray(spreads, dtype=float)
        if spreads_bl.shape != (n_instances,) or not (spreads_bl > 0).all():
            raise ValueError(f"spreads must be {n_instances} positive numbers, got {spreads!r}")
    n_frames = np.maximum(3, np.round(durations_s * fps).astype(int) + 1)

    # coefficients per instance and mare
    coef = np.repeat(base[None], n_instances, axis=0)
    if instance_variation > 0:
        coef = coef * rng.lognormal(0.0, instance_variation, size=coef.shape)
    # who rests
    resting = rng.random((n_instances, n_mares)) < resting_probability
    for b in range(n_instances):
        while (~resting[b]).sum() < 2:
            resting[b, rng.integers(n_mares)] = False

    change_frame = None
    changed_coef = None
    if change is not None:
        if not 0 <= change.instance < n_instances:
            raise ValueError(f"change.instance must be in [0, {n_instances}), got {change.instance}")
        if change.individual not in ids:
            raise ValueError(f"change.individual {change.individual!r} is not among {list(ids)}")
        changed_coef = np.asarray(change.coefficients, dtype=float)
        if changed_coef.shape != (k_terms,) or (changed_coef < 0).any():
            raise ValueError(f"change.coefficients must be {k_terms} non-negative numbers")
        change_frame = int(round(change.at * fps))
        if not 1 <= change_frame < n_frames[change.instance] - 1:
            raise ValueError(
                f"change.at={change.at} s is outside instance {change.instance} "
                f"(duration {durations_s[change.instance]:.2f} s)"
            )
        resting[change.instance, ids.index(change.individual)] = False

    # initial state
    t_max = int(n_frames.max())
    push = rng.normal(size=(n_instances, 2))
    push /= np.linalg.norm(push, axis=1, keepdims=True)
    mares = np.zeros((n_instances, t_max, n_mares, 2))
    stallion = np.zeros((n_instances, t_max, 2))
    for b in range(n_instances):
        start = rng.normal(size=(n_mares, 2))
        start -= start.mean(axis=0)
        start *= spreads_bl[b] / mean_pairwise_distance(start)
        mares[b, 0] = start
        rear = (start @ push[b]).min()
        side = np.array([-push[b, 1], push[b, 0]])
        stallion[b, 0] = (rear - approach_distance) * push[b] + rng.normal(0.0, 2.0) * side
    # initial headings: towards the push direction, widely scattered, at the inertia speed
    angle = np.arctan2(push[:, 1], push[:, 0])[:, None] + rng.normal(0.0, 1.0, (n_instances, n_mares))
    previous = np.stack([np.cos(angle), np.sin(angle)], axis=-1) * coef[..., 0:1]
    previous[resting] = 0.0
    active = ~resting
    if any(delays.values()):  # the states a delayed term reads, kept as they are made
        seen_previous = np.zeros_like(mares)
        seen_moving = np.zeros(mares.shape[:3], dtype=bool)
        track = np.arange(n_instances)

    for t in range(t_max - 1):
        x = mares[:, t]
        moving = np.linalg.norm(previous, axis=-1) >= min_speed
        history = None
        if any(delays.values()):
            seen_previous[:, t], seen_moving[:, t] = previous, moving
            history = History(
                mares, seen_previous, stallion, seen_moving, track=track,
                time=np.full(n_instances, t), clamp=True, last=t,
            )
        scene = Scene(x, previous, herder=stallion[:, t], moving=moving, history=history)
        features = library.compute(scene)  # (B, N, 2, K)
        c = coef
        if change is not None and t >= change_frame:
            c = coef.copy()
            c[change.instance, ids.index(change.individual)] = changed_coef
        v = np.einsum("bnak,bnk->bna", features, c)
        v = v + rng.normal(0.0, process_noise, size=v.shape)
        v[~active] = 0.0
        mares[:, t + 1] = x + v / fps
        previous = v
        stallion[:, t + 1] = _stallion_step(
            stallion[:, t], x, active, push, fps, rng, stallion_speed, chase_distance, behind
        )

    instances = []
    for b in range(n_instances):
        T = int(n_frames[b])
        positions = np.concatenate([stallion[b, :T, None, :], mares[b, :T]], axis=1)
        positions = positions + rng.normal(0.0, measurement_noise, size=positions.shape)
        traj = Trajectories(
            positions,
            fps=fps,
            ids=("stallion", *ids),
            herder="stallion",
            instance=str(b),
            units="BL",
        )
        if smoothing_cutoff is None:
            traj = lowpass(traj)
        elif smoothing_cutoff > 0:
            traj = lowpass(traj, cutoff=smoothing_cutoff)
        instances.append(traj)

    shared = pd.DataFrame(
        [(ids[m], names[k], float(base[m, k])) for m in range(n_mares) for k in range(k_terms)],
        columns=["individual", "term", "value"],
    )
    specific = pd.DataFrame(
        [
            (str(b), ids[m], names[k], float(coef[b, m, k]))
            for b in range(n_instances)
            for m in range(n_mares)
            if active[b, m]
            for k in range(k_terms)
        ],
        columns=["instance", "individual", "term", "value"],
    )
    truth = HaremTruth(
        library=library,
        shared=shared,
        specific=specific,
        radii=r,
        resting={str(b): tuple(ids[m] for m in np.flatnonzero(resting[b])) for b in range(n_instances)},
        change=change,
        change_frame=change_frame,
        push_direction={str(b): push[b].copy() for b in range(n_instances)},
        delays={name: delay for name, delay in delays.items()},
    )
    return TrajectorySet(instances), truth


def _stallion_step(
    stallion: np.ndarray,
    mares: np.ndarray,
    active: np.ndarray,
    push: np.ndarray,
    fps: float,
    rng: np.random.Generator,
    speed: float,
    chase_distance: float,
    behind: float,
) -> np.ndarray:
    """One frame of the stallion's rules for every instance at once (shapes (B, 2), (B, N, 2))."""
    along = np.einsum("bnk,bk->bn", mares, push)
    along = np.where(active, along, np.inf)
    laggard = mares[np.arange(mares.shape[0]), np.argmin(along, axis=1)]
    count = active.sum(axis=1, keepdims=True)
    centre = np.where(active[..., None], mares, 0.0).sum(axis=1) / count
    far = np.linalg.norm(stallion - laggard, axis=1) > chase_distance
    target = np.where(far[:, None], centre - behind * push, laggard - behind * push)
    step = target - stallion
    distance = np.linalg.norm(step, axis=1, keepdims=True)
    heading = np.divide(step, distance, out=np.zeros_like(step), where=distance > 0)
    jitter = rng.normal(0.0, 0.15, size=heading.shape[0])
    cos, sin = np.cos(jitter)[:, None], np.sin(jitter)[:, None]
    heading = np.concatenate(
        [cos * heading[:, :1] - sin * heading[:, 1:], sin * heading[:, :1] + cos * heading[:, 1:]],
        axis=1,
    )
    move = np.minimum(speed / fps, distance)
    return stallion + heading * move


def summary(data: TrajectorySet) -> pd.DataFrame:
    """Per instance: duration (s), initial mean pairwise distance of the followers (BL), and
    how many followers move at least 2 BL."""
    rows: list[dict[str, Any]] = []
    for traj in data:
        f = np.asarray(traj.followers)
        start = traj.positions[0, f]
        disp = np.linalg.norm(traj.positions[:, f] - start[None], axis=-1)
        rows.append(
            {
                "instance": traj.instance,
                "duration_s": traj.duration,
                "initial_mean_pairwise_bl": mean_pairwise_distance(start[np.isfinite(start).all(axis=1)]),
                "moving_followers": int((np.nanmax(disp, axis=0) >= 2.0).sum()),
            }
        )
    return pd.DataFrame(rows)


__all__ = [
    "DEFAULT_COEFFICIENTS",
    "THESIS_RADII",
    "CoefficientChange",
    "HaremTruth",
    "harem",
    "mean_pairwise_distance",
    "summary",
]
