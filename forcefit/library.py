"""Force libraries: ordered, composable sets of typed terms, and the design matrices they build.

A :class:`ForceLibrary` is to a force model what a feature union is to a scikit-learn pipeline:
an ordered set of :class:`~forcefit.terms.ForceTerm` objects with unique names. Libraries
compose with ``+``, drop terms with :meth:`ForceLibrary.without` (ablation), and expose the
terms' parameters as ``<term>__<param>`` (``library.set_params(repulsion__radius=3.5)``), so a
``GridSearchCV`` can search over zone radii.

:meth:`ForceLibrary.design` turns trajectories into the linear problem of thesis eq. 4.6: one
row per moving follower, frame and axis, one column per term.

Two targets
-----------
``"velocity"`` (horses, any species with variable speed)
    ``v_i(t) = sum_k c_k F_k(t)`` (eq. 4.5), with ``v_i(t) = (x_i(t+1) - x_i(t)) * fps``.
    Two rows per agent and frame (x and y).
``"heading"`` (constant-speed species such as Strömbom's sheep)
    Only the direction of motion is observed, ``u_i(t) = unit(sum_k c_k F_k(t) + noise)``, so the
    speed carries no information about the coefficients and their overall scale is not
    identifiable. The fit asks the predicted force to be parallel to the observed heading: its
    component along ``u_perp`` (``u`` turned by 90 degrees) should vanish,
    ``sum_k c_k (u_perp . F_k) = 0``. That is homogeneous in ``c``; fixing the reference term's
    coefficient to 1 (a linear scale normalisation) makes it an ordinary non-negative least-squares
    problem ``sum_{k != ref} c_k (u_perp . F_k) = -(u_perp . F_ref)`` with one row per agent and
    frame (axis ``"perp"``), and the coefficients come out relative to the reference term, which
    is how Strömbom's parameters are stated (h : c : rho_a : rho_s). Rows need a step before the
    frame (the inertia of a constant-speed walker is the heading of its last step).

    That least-squares problem is biased when headings are noisy: the noisy heading enters both
    sides (errors in variables), and the ratios come out too small (``python -m
    studies.sheep_recovery`` measures by how much). :class:`forcefit.model.ForceModel` therefore
    refines its
    solution by maximising the mean cosine between the observed and the predicted heading,
    ``sum u . unit(F c)``, which is consistent for noise symmetric about the force's direction
    (the mean observed heading then points along the force); see ``heading_loss`` there.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pandas as pd

from forcefit._typing import FloatArray, IntArray
from forcefit.data import Trajectories, TrajectorySet
from forcefit.geometry import History
from forcefit.herding import SWITCHES, Chase, Collect, Drive
from forcefit.preprocess import moving_mask
from forcefit.terms import (
    CentreAttraction,
    DogRepulsion,
    ForceTerm,
    HerderRepulsion,
    Inertia,
    NeighbourAttraction,
    NeighbourRepulsion,
    Scene,
    StrombomRepulsion,
    Synchronisation,
)

Target = Literal["velocity", "heading"]


def as_trajectory_set(data: Any, what: str = "data") -> TrajectorySet:
    """Accept a TrajectorySet, one Trajectories, or a sequence of Trajectories."""
    if isinstance(data, TrajectorySet):
        return data
    if isinstance(data, Trajectories):
        return TrajectorySet([data])
    if isinstance(data, Sequence) and not isinstance(data, str | bytes) and len(data) > 0:
        if all(isinstance(item, Trajectories) for item in data):
            return TrajectorySet(list(data))
    raise TypeError(
        f"{what} must be a forcefit.data.TrajectorySet, a Trajectories or a list of them, "
        f"got {type(data).__name__}"
    )


@dataclass(frozen=True)
class InstanceFrames:
    """The states of one instance that the library evaluates: frames 1 .. n_frames - 2.

    Frame t needs the step before it (inertia, the heading of v(t - 1)) and the step after it
    (the target v(t)), so the first and last frames of an instance give no rows.
    """

    instance: str
    ids: tuple[str, ...]
    frames: IntArray  # (n_rows_frames,)
    positions: FloatArray  # (n, n_followers, 2) at frames
    previous_velocity: FloatArray  # (n, n_followers, 2): v(t - 1)
    velocity: FloatArray  # (n, n_followers, 2): v(t), the target
    herder: FloatArray | None  # (n, 2)
    fit_mask: np.ndarray  # (n, n_followers) bool: rows that enter a fit
    moving_individuals: np.ndarray  # (n_followers,) bool: moves >= min_displacement
    moving_before: np.ndarray  # (n, n_followers) bool: speed of v(t - 1) >= min_speed
    min_speed: float  # the speed threshold used for both masks
    #: a herder's frames (``focal="herder"``): the focal agent is the herder, and these are the
    #: followers that move in the instance (the others NaN), (n, n_followers, 2), and their v(t - 1)
    followers: FloatArray | None = None
    followers_previous_velocity: FloatArray | None = None
    history: History | None = None  # every frame's state, for terms with a reaction delay


def instance_frames(
    traj: Trajectories,
    *,
    min_speed: float | None = None,
    min_displacement: float = 2.0,
    focal: str = "followers",
) -> InstanceFrames:
    """Cut one instance into the aligned arrays the terms and targets need.

    With ``focal="herder"`` the focal agent (the one whose rows are fitted) is the herder: the
    arrays ``positions``, ``velocity``, ... hold the herder (one agent), its frames are fitted
    where it moves at least ``min_speed`` (and it gets ``min_displacement`` away from its start
    in the instance), and ``followers`` holds the followers that move in the instance (those
    that do not are left out of the herder's view, as of every fit).
    """
    if traj.n_frames < 3:
        raise ValueError(
            f"instance {traj.instance!r} has {traj.n_frames} frames; at least 3 are needed "
            "(inertia uses the step before a frame, the target the step after it)"
        )
    if focal not in ("followers", "herder"):
        raise ValueError(f"focal must be 'followers' or 'herder', got {focal!r}")
    followers = np.asarray(traj.followers, dtype=np.intp)
    velocity = traj.velocities()[:, followers]
    kwargs: dict[str, Any] = {"min_displacement": min_displacement}
    if min_speed is not None:
        kwargs["min_speed"] = min_speed
    mask = moving_mask(traj, **kwargs)
    speed = np.sqrt(np.einsum("tnk,tnk->tn", velocity, velocity))
    threshold = _min_speed_of(mask, min_speed)
    frames = np.arange(1, traj.n_frames - 1)
    with np.errstate(invalid="ignore"):
        moving_before = speed[frames - 1] >= threshold
    herder = None if traj.herder is None else traj.positions[frames, traj.herder]
    if focal == "herder":
        return _herder_frames(traj, mask, frames, velocity, threshold, min_displacement)
    # every frame's state (the step before it, NaN at frame 0), read by delayed terms
    before = np.concatenate([np.full_like(velocity[:1], np.nan), velocity[:-1]])
    with np.errstate(invalid="ignore"):
        moving_all = np.concatenate([np.zeros((1, len(followers)), dtype=bool), speed[:-1] >= threshold])
    history = History(
        traj.positions[None][:, :, followers],
        before[None],
        herder=None if traj.herder is None else traj.positions[None, :, traj.herder],
        moving=moving_all[None],
        track=np.zeros(len(frames), dtype=np.intp),
        time=frames,
    )
    return InstanceFrames(
        instance=traj.instance,
        ids=tuple(traj.ids[k] for k in followers),
        frames=frames,
        positions=traj.positions[frames][:, followers],
        previous_velocity=velocity[frames - 1],
        velocity=velocity[frames],
        herder=herder,
        fit_mask=np.asarray(mask.frames)[frames][:, followers],
        moving_individuals=np.asarray(mask.individuals)[followers],
        moving_before=moving_before,
        min_speed=threshold,
        history=history,
    )


def _herder_frames(
    traj: Trajectories,
    mask: Any,
    frames: IntArray,
    follower_velocity: FloatArray,
    threshold: float,
    min_displacement: float,
) -> InstanceFrames:
    """The herder's view of an instance (see :func:`instance_frames`)."""
    if traj.herder is None:
        raise ValueError(
            f"instance {traj.instance!r} has no herder, but a herder's rows are asked for "
            "(mark the herder with role 'herder')"
        )
    h = traj.herder
    followers = np.asarray(traj.followers, dtype=np.intp)
    own = traj.velocities()[:, h]  # (n_frames, 2)
    track = traj.positions[:, h]
    observed = np.isfinite(track).all(axis=1)
    with np.errstate(invalid="ignore"):
        speed = np.sqrt(np.einsum("tk,tk->t", own, own))
        first = track[observed.argmax()] if observed.any() else np.zeros(2)
        moved = bool(observed.any()) and bool(
            np.nanmax(np.linalg.norm(track[observed] - first, axis=1)) >= min_displacement
        )
        fit = (speed[frames] >= threshold) & moved
        before = speed[frames - 1] >= threshold
    kept = np.asarray(mask.individuals)[followers]  # followers that move in the instance
    positions = traj.positions[frames][:, followers]
    positions = np.where(kept[None, :, None], positions, np.nan)
    previous = np.where(kept[None, :, None], follower_velocity[frames - 1], np.nan)
    return InstanceFrames(
        instance=traj.instance,
        ids=(traj.ids[h],),
        frames=frames,
        positions=track[frames][:, None, :],
        previous_velocity=own[frames - 1][:, None, :],
        velocity=own[frames][:, None, :],
        herder=track[frames],
        fit_mask=fit[:, None],
        moving_individuals=np.array([moved]),
        moving_before=before[:, None],
        min_speed=threshold,
        followers=positions,
        followers_previous_velocity=previous,
    )


def _min_speed_of(mask: Any, min_speed: float | None) -> float:
    if min_speed is not None:
        return float(min_speed)
    value = getattr(mask, "min_speed", None)
    if value is None:
        raise AttributeError("forcefit.preprocess.moving_mask must report its min_speed")
    return float(value)


@dataclass(frozen=True)
class DesignMatrix:
    """The linear problem ``X c ~ y`` built from trajectories by :meth:`ForceLibrary.design`.

    Attributes
    ----------
    X : ndarray of shape (n_rows, n_features)
        One column per term (without the reference term for the ``"heading"`` target).
    y : ndarray of shape (n_rows,)
    feature_names : tuple of str
        Names of the columns of ``X``.
    target : {"velocity", "heading"}
    reference : str or None
        For the heading target, the term whose coefficient is fixed to 1.
    instance, frame, agent : ndarray of shape (n_rows,)
        Instance label (str), frame number (int) and agent id (str) of every row.
    axis : ndarray of shape (n_rows,)
        ``"x"``, ``"y"`` or ``"perp"``.
    features : ndarray of shape (n_rows, 2, n_terms) or None
        Heading target only: every term's 2-vector at each row (the reference included), for the
        cosine refinement of :class:`forcefit.model.ForceModel`.
    headings : ndarray of shape (n_rows, 2) or None
        Heading target only: the observed unit heading of each row.
    """

    X: FloatArray
    y: FloatArray
    feature_names: tuple[str, ...]
    target: str
    reference: str | None
    instance: np.ndarray
    frame: IntArray
    agent: np.ndarray
    axis: np.ndarray
    features: FloatArray | None = None
    headings: FloatArray | None = None
    _groups: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_rows(self) -> int:
        return int(self.X.shape[0])

    @property
    def index(self) -> pd.DataFrame:
        """Row index as a DataFrame with columns instance, frame, agent, axis."""
        return pd.DataFrame(
            {"instance": self.instance, "frame": self.frame, "agent": self.agent, "axis": self.axis}
        )

    def to_frame(self) -> pd.DataFrame:
        """Index, features and target in one table (for inspection)."""
        table = self.index
        for k, name in enumerate(self.feature_names):
            table[name] = self.X[:, k]
        table["target"] = self.y
        return table

    def group_rows(self, grouping: str) -> tuple[list[tuple[str, str]], list[IntArray]]:
        """Rows of each fit: per (instance, agent), per agent, or all.

        Returns the group keys, as (instance, individual) with ``"*"`` for "all", and the row
        indices of each group, in order of first appearance.
        """
        if grouping in self._groups:
            return self._groups[grouping]
        n = self.n_rows
        if grouping == "specific":
            columns = [self.instance, self.agent]
        elif grouping == "shared":
            columns = [np.full(n, "*", dtype=object), self.agent]
        elif grouping == "pooled":
            columns = [np.full(n, "*", dtype=object), np.full(n, "*", dtype=object)]
        else:
            raise ValueError(
                f"grouping must be 'specific', 'shared' or 'pooled', got {grouping!r}"
            )
        first_codes, first_values = pd.factorize(columns[0])
        second_codes, second_values = pd.factorize(columns[1])
        combined = first_codes.astype(np.int64) * max(len(second_values), 1) + second_codes
        row_codes, pair_codes = pd.factorize(combined)  # groups in order of first appearance
        n_groups = len(pair_codes)
        order = np.argsort(row_codes, kind="stable")
        bounds = np.searchsorted(row_codes[order], np.arange(n_groups + 1))
        rows = [order[bounds[g] : bounds[g + 1]] for g in range(n_groups)]
        width = max(len(second_values), 1)
        codes = [
            (str(first_values[c // width]), str(second_values[c % width])) for c in pair_codes
        ]
        result = (list(codes), rows)
        self._groups[grouping] = result
        return result


class ForceLibrary:
    """An ordered set of force terms with unique names.

    Parameters
    ----------
    terms : sequence of ForceTerm
        The terms, in column order.

    Examples
    --------
    >>> from forcefit.library import harem
    >>> lib = harem()
    >>> list(lib.get_feature_names_out())
    ['inertia', 'herder_repulsion', 'repulsion', 'attraction', 'synchronisation', 'centre_attraction']
    >>> list(lib.without("attraction").get_feature_names_out())[:3]
    ['inertia', 'herder_repulsion', 'repulsion']
    """

    def __init__(self, terms: Sequence[ForceTerm] = ()) -> None:
        self.terms = terms
        self._check()

    # -- structure -------------------------------------------------------------------------------
    def _check(self) -> None:
        terms = self.terms
        if isinstance(terms, ForceTerm) or not isinstance(terms, Iterable):
            raise TypeError(f"terms must be a sequence of ForceTerm, got {type(terms).__name__}")
        seen: set[str] = set()
        for term in terms:
            if not isinstance(term, ForceTerm):
                raise TypeError(f"every term must be a ForceTerm, got {type(term).__name__}")
            if term.name in seen:
                raise ValueError(
                    f"duplicate term name {term.name!r}; give one of them another name "
                    f"({type(term).__name__}(..., name='...'))"
                )
            seen.add(term.name)

    @property
    def names(self) -> tuple[str, ...]:
        """Term names in column order."""
        return tuple(term.name for term in self.terms)

    def get_feature_names_out(self, input_features: Any = None) -> np.ndarray:
        """Term names in column order, as scikit-learn's feature-name convention has them."""
        return np.asarray(self.names, dtype=object)

    def __len__(self) -> int:
        return len(self.terms)

    def __iter__(self) -> Iterator[ForceTerm]:
        return iter(self.terms)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def __getitem__(self, key: int | str) -> ForceTerm:
        if isinstance(key, str):
            for term in self.terms:
                if term.name == key:
                    return term
            raise KeyError(f"unknown term {key!r}; the library has {list(self.names)}")
        return list(self.terms)[key]

    def __add__(self, other: ForceLibrary | ForceTerm) -> ForceLibrary:
        if isinstance(other, ForceTerm):
            return ForceLibrary([*self.terms, other])
        if isinstance(other, ForceLibrary):
            return ForceLibrary([*self.terms, *other.terms])
        return NotImplemented

    def __radd__(self, other: ForceTerm) -> ForceLibrary:
        if isinstance(other, ForceTerm):
            return ForceLibrary([other, *self.terms])
        return NotImplemented

    def without(self, *names: str) -> ForceLibrary:
        """A new library without the named terms (for ablation)."""
        unknown = [n for n in names if n not in self.names]
        if unknown:
            raise KeyError(f"unknown term(s) {unknown}; the library has {list(self.names)}")
        kept = [t for t in self.terms if t.name not in names]
        if not kept:
            raise ValueError("cannot remove every term from the library")
        return ForceLibrary(kept)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ForceLibrary) and list(self.terms) == list(other.terms)

    def __hash__(self) -> int:
        return hash(tuple(self.terms))

    def __repr__(self) -> str:
        inner = ", ".join(repr(t) for t in self.terms)
        return f"ForceLibrary([{inner}])"

    # -- parameters (scikit-learn's composite convention) ----------------------------------------
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """``terms``, and with ``deep`` every term by name and its parameters as ``name__param``."""
        params: dict[str, Any] = {"terms": self.terms}
        if deep:
            for term in self.terms:
                params[term.name] = term
                for key, value in term.get_params().items():
                    params[f"{term.name}__{key}"] = value
        return params

    def set_params(self, **params: Any) -> ForceLibrary:
        """Set ``terms``, replace a term by name, or set ``<term>__<param>``; returns ``self``."""
        if "terms" in params:
            self.terms = params.pop("terms")
            self._check()
        for key, value in params.items():
            name, _, sub = key.partition("__")
            index = next((k for k, t in enumerate(self.terms) if t.name == name), None)
            if index is None:
                raise ValueError(
                    f"invalid parameter {key!r} for the library; its terms are {list(self.names)}"
                )
            if sub:
                self.terms[index].set_params(**{sub: value})
            else:
                terms = list(self.terms)
                terms[index] = value
                self.terms = terms
                self._check()
        return self

    # -- properties used by fits ---------------------------------------------------------------
    @property
    def focal(self) -> str:
        """Whose rows the library fits: ``"herder"`` if it holds herder terms, else ``"followers"``.

        Raises if it mixes terms that steer the herder with terms that steer the followers.
        """
        kinds = {t.focal for t in self.terms}
        if "herder" in kinds:
            others = [t.name for t in self.terms if t.focal == "followers"]
            if others:
                raise ValueError(
                    "a library steers either the followers or the herder: the herder terms "
                    f"{[t.name for t in self.terms if t.focal == 'herder']} cannot be fitted with "
                    f"the followers' terms {others}"
                )
            return "herder"
        return "followers"

    @property
    def requires_herder(self) -> bool:
        return any(t.requires_herder for t in self.terms)

    @property
    def min_agents(self) -> int:
        return max((t.min_agents for t in self.terms), default=1)

    @property
    def interaction_radius(self) -> float:
        """Largest neighbour distance any term looks at (one neighbour search serves them all)."""
        return max((t.interaction_radius for t in self.terms), default=0.0)

    @property
    def delays(self) -> dict[str, int]:
        """Every term's reaction delay in frames, by name (0 for terms without one)."""
        return {t.name: int(t.delay) for t in self.terms}

    # -- evaluation --------------------------------------------------------------------------------
    def compute(self, scene: Scene) -> FloatArray:
        """Every term on ``scene``: an array of shape (n_batch, n_agents, 2, n_terms)."""
        radius = self.interaction_radius
        if radius > 0 and math.isfinite(radius):
            scene.prepare_neighbours(radius)
        return np.stack([term(scene) for term in self.terms], axis=-1)

    def check_data(self, data: TrajectorySet) -> None:
        """Raise if the data cannot feed this library (no herder, too few followers, pixels)."""
        for traj in data:
            if self.requires_herder and traj.herder is None:
                needing = [t.name for t in self.terms if t.requires_herder]
                raise ValueError(
                    f"instance {traj.instance!r} has no herder, but the term(s) {needing} need one "
                    "(mark the herder with role 'herder', or drop those terms)"
                )
            n_followers = len(traj.followers)
            if n_followers < self.min_agents:
                needing = [t.name for t in self.terms if t.min_agents > n_followers]
                raise ValueError(
                    f"instance {traj.instance!r} has {n_followers} follower(s), but the term(s) "
                    f"{needing} need at least {self.min_agents}"
                )
            for term in self.terms:
                if abs(int(term.delay)) >= traj.n_frames - 2:
                    raise ValueError(
                        f"the term {term.name!r} has delay={int(term.delay)} frames, longer than "
                        f"instance {traj.instance!r} allows ({traj.n_frames} frames: its rows are "
                        f"frames 1 .. {traj.n_frames - 2}, so |delay| must be below "
                        f"{traj.n_frames - 2})"
                    )
            if traj.units == "px" and self.interaction_radius > 0:
                warnings.warn(
                    f"instance {traj.instance!r} is in pixels while the library's zone radii are "
                    "lengths in the data's units; convert with forcefit.preprocess.to_body_lengths",
                    UserWarning,
                    stacklevel=3,
                )

    def scene(self, frames: InstanceFrames) -> Scene:
        """The scene of an instance's frames, as the terms see it (a herder's scene for a
        herder's frames)."""
        return Scene(
            frames.positions,
            frames.previous_velocity,
            herder=frames.herder,
            moving=frames.moving_before,
            history=frames.history,
            followers=frames.followers,
            followers_previous_velocity=frames.followers_previous_velocity,
        )

    def frames(
        self, traj: Trajectories, *, min_speed: float | None = None, min_displacement: float = 2.0
    ) -> InstanceFrames:
        """:func:`instance_frames` of one instance for this library's focal agents."""
        return instance_frames(
            traj, min_speed=min_speed, min_displacement=min_displacement, focal=self.focal
        )

    def design(
        self,
        data: TrajectorySet | Trajectories | Sequence[Trajectories],
        target: Target = "velocity",
        *,
        reference: str = "inertia",
        min_speed: float | None = None,
        min_displacement: float = 2.0,
    ) -> DesignMatrix:
        """Build the design matrix and target of thesis eq. 4.6.

        Parameters
        ----------
        data : TrajectorySet, Trajectories or list of Trajectories
            Positions in the units of the terms' radii (body lengths for the built-in defaults).
        target : {"velocity", "heading"}
            See the module docstring.
        reference : str, default "inertia"
            For ``target="heading"``: the term whose coefficient is fixed to 1.
        min_speed : float, optional
            Speed (units per second) below which a frame of an agent is not fitted and the agent
            is not "moving" for synchronisation; the default of
            :func:`forcefit.preprocess.moving_mask` when not given.
        min_displacement : float, default 2.0
            Individuals that never get this far from their first position in an instance are
            left out of that instance's fit (thesis: 2 BL).

        Returns
        -------
        DesignMatrix
            Rows for moving followers at frames 1 .. n_frames - 2 with finite features and target.
        """
        if target not in ("velocity", "heading"):
            raise ValueError(f"target must be 'velocity' or 'heading', got {target!r}")
        data = as_trajectory_set(data)
        if len(self.terms) == 0:
            raise ValueError("the library has no terms")
        if target == "heading":
            if reference not in self.names:
                raise ValueError(
                    f"reference term {reference!r} is not in the library {list(self.names)}"
                )
            if len(self.terms) < 2:
                raise ValueError("the heading target needs at least two terms (one is the reference)")
        self.check_data(data)
        parts = [
            self._design_instance(
                self.frames(t, min_speed=min_speed, min_displacement=min_displacement),
                target,
                reference,
            )
            for t in data
        ]
        X = np.concatenate([p[0] for p in parts])
        y = np.concatenate([p[1] for p in parts])
        names = self.names if target == "velocity" else tuple(n for n in self.names if n != reference)
        if X.shape[0] == 0 and self.focal == "herder":
            raise ValueError(
                "no moving frames: the herder never moves in these data (it stays within "
                f"min_displacement={min_displacement} of its start, or no frame reaches min_speed)"
            )
        if X.shape[0] == 0:
            raise ValueError(
                "no moving frames: no follower moves in these data (every individual stays within "
                f"min_displacement={min_displacement} of its start, or no frame reaches min_speed)"
            )
        return DesignMatrix(
            X=X,
            y=y,
            feature_names=names,
            target=target,
            reference=reference if target == "heading" else None,
            instance=np.concatenate([p[2] for p in parts]),
            frame=np.concatenate([p[3] for p in parts]),
            agent=np.concatenate([p[4] for p in parts]),
            axis=np.concatenate([p[5] for p in parts]),
            features=None if target == "velocity" else np.concatenate([p[6] for p in parts]),
            headings=None if target == "velocity" else np.concatenate([p[7] for p in parts]),
        )

    def _design_instance(
        self, frames: InstanceFrames, target: str, reference: str
    ) -> tuple[np.ndarray, ...]:
        features = self.compute(self.scene(frames))  # (n, N, 2, K)
        velocity = frames.velocity
        ok = frames.fit_mask & np.isfinite(features).all(axis=(2, 3)) & np.isfinite(velocity).all(axis=2)
        if target == "heading":
            # the inertia of a constant-speed walker is the heading of its last step: an agent
            # that stood still over the previous step has none, so those rows cannot be used
            ok &= frames.moving_before
        t_idx, a_idx = np.nonzero(ok)  # row order: frame, then agent
        ids = np.asarray(frames.ids, dtype=object)
        if target == "velocity":
            F = features[t_idx, a_idx]  # (m, 2, K)
            X = F.reshape(-1, F.shape[-1])
            y = velocity[t_idx, a_idx].reshape(-1)
            rep = 2
            axis = np.tile(np.array(["x", "y"], dtype=object), t_idx.shape[0])
            row_features = row_headings = None
        else:
            k_ref = self.names.index(reference)
            u = velocity[t_idx, a_idx]
            u = u / np.linalg.norm(u, axis=1, keepdims=True)
            perp = np.stack([-u[:, 1], u[:, 0]], axis=1)  # (m, 2)
            projected = np.einsum("mk,mkj->mj", perp, features[t_idx, a_idx])  # (m, K)
            y = -projected[:, k_ref]
            X = np.delete(projected, k_ref, axis=1)
            rep = 1
            axis = np.full(t_idx.shape[0], "perp", dtype=object)
            row_features = features[t_idx, a_idx]
            row_headings = u
        instance = np.full(t_idx.shape[0] * rep, frames.instance, dtype=object)
        frame = np.repeat(frames.frames[t_idx], rep)
        agent = np.repeat(ids[a_idx], rep)
        return X, y, instance, frame, agent, axis, row_features, row_headings


# -- presets --------------------------------------------------------------------------------------
def harem(
    repulsion: float = 4.0,
    attraction: float = 7.0,
    herder: float = 9.0,
    synchronisation: float = 10.0,
    width: float = 0.0,
) -> ForceLibrary:
    """The thesis's six-term mare model (section 4.3), zone radii in body lengths.

    inertia, herder repulsion within ``herder`` (eq. 4.1), mean repulsion from mares closer than
    ``repulsion`` (eq. 4.2), mean attraction to mares in [``repulsion``, ``attraction``) (eq. 4.3),
    synchronisation with the nearest moving mare closer than ``synchronisation``, attraction to
    the mares' centre of mass (eq. 4.4). The thesis identified 4, 7, 9 and 10 BL by hand.
    ``width`` > 0 gives every zone a smooth edge of that width (:func:`forcefit.terms.zone_gate`);
    0 is the thesis's hard edges.

    Examples
    --------
    >>> from forcefit.library import harem
    >>> lib = harem(repulsion=3.5, width=1.0)
    >>> lib.names
    ('inertia', 'herder_repulsion', 'repulsion', 'attraction', 'synchronisation', 'centre_attraction')
    >>> lib["attraction"]
    NeighbourAttraction(inner=3.5, outer=7.0, width=1.0)
    >>> lib.get_params()["herder_repulsion__radius"]
    9.0
    """
    return ForceLibrary(
        [
            Inertia(),
            HerderRepulsion(radius=herder, width=width),
            NeighbourRepulsion(radius=repulsion, width=width),
            NeighbourAttraction(inner=repulsion, outer=attraction, width=width),
            Synchronisation(radius=synchronisation, width=width),
            CentreAttraction(),
        ]
    )


def sheep(r_a: float = 2.0, r_s: float = 65.0, n_neighbours: int | None = None) -> ForceLibrary:
    """Strömbom's sheep (thesis eqs. 2.1-2.6): inertia, centre attraction, repulsion, dog repulsion.

    Fitted with ``target="heading"`` and ``reference="inertia"`` the coefficients are Strömbom's
    ratios c/h, rho_a/h and rho_s/h (1.05/0.5, 2/0.5, 1/0.5 for the defaults of
    :class:`dogsim.flock.FlockParams`).

    Examples
    --------
    Two sheep side by side, moving east and north, with the dog 10 m to their west; one row of
    features per sheep, one column per term:

    >>> import numpy as np
    >>> from forcefit.library import sheep
    >>> from forcefit.terms import Scene
    >>> lib = sheep()
    >>> lib.names
    ('inertia', 'centre_attraction', 'repulsion', 'dog_repulsion')
    >>> scene = Scene(
    ...     np.array([[[0.0, 0.0], [1.0, 0.0]]]),
    ...     previous_velocity=np.array([[[1.0, 0.0], [0.0, 1.0]]]),
    ...     herder=np.array([[-10.0, 0.0]]),
    ... )
    >>> features = lib.compute(scene)  # (batch, sheep, x/y, term)
    >>> features[0, 0].T
    array([[ 1.,  0.],
           [ 1.,  0.],
           [-1.,  0.],
           [ 1.,  0.]])
    """
    return ForceLibrary(
        [
            Inertia(),
            CentreAttraction(n_neighbours=n_neighbours),
            StrombomRepulsion(radius=r_a),
            DogRepulsion(radius=r_s),
        ]
    )


def herder(
    threshold: float = 10.0,
    collect_offset: float = 2.0,
    drive_offset: float = 6.0,
    *,
    switch: str = "spread",
    goal: Sequence[float] | None = None,
    width: float = 1.0,
    arrive: float = 0.0,
) -> ForceLibrary:
    """The herder's own rules (:mod:`forcefit.herding`): inertia, two gated points, the centre.

    The library's rows are the herder's (its focal agent is the herder). With
    ``switch="spread"`` (default) the two points are Strömbom's dog's: collect
    (:class:`~forcefit.herding.Collect`, ``collect_offset`` beyond the furthest follower) while
    the furthest follower is further than ``threshold`` from the centre, drive
    (:class:`~forcefit.herding.Drive`, ``drive_offset`` behind the centre) otherwise. With
    ``switch="rear_distance"`` they are the synthetic stallion's: drive while the herder is
    further than ``threshold`` from the rearmost follower, chase
    (:class:`~forcefit.herding.Chase`, ``collect_offset`` behind the rearmost follower) when
    closer. "Behind" is relative to ``goal`` when given, else to the group's own direction of
    motion. Fit the threshold and offsets with :func:`forcefit.nonlinear.fit_herder`
    (``width`` > 0, the smooth gate); predict with ``width=0``. A positive ``arrive`` (the start of
    the fitted arrival distance) makes the herder slow down at its point (see
    :class:`~forcefit.herding.HerderTerm`); 0 keeps unit headings.

    Examples
    --------
    >>> from forcefit.library import herder
    >>> herder().names
    ('inertia', 'collect', 'drive', 'centre_attraction')
    >>> herder(switch="rear_distance").names
    ('inertia', 'drive', 'chase', 'centre_attraction')
    >>> herder().focal
    'herder'
    """
    if switch not in SWITCHES:
        raise ValueError(f"switch must be one of {sorted(SWITCHES)}, got {switch!r}")
    common = {"threshold": threshold, "switch": switch, "width": width, "goal": goal, "arrive": arrive}
    if switch == "spread":
        gated: list[ForceTerm] = [
            Collect(offset=collect_offset, when="above", **common),
            Drive(offset=drive_offset, when="below", **common),
        ]
    else:
        gated = [
            Drive(offset=drive_offset, when="above", **common),
            Chase(offset=collect_offset, when="below", **common),
        ]
    return ForceLibrary([Inertia(), *gated, CentreAttraction()])


PRESETS = {"harem": harem, "herder": herder, "sheep": sheep}

__all__ = [
    "PRESETS",
    "DesignMatrix",
    "ForceLibrary",
    "InstanceFrames",
    "as_trajectory_set",
    "harem",
    "herder",
    "instance_frames",
    "sheep",
]
