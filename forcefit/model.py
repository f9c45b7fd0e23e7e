"""ForceModel: a force library and a regressor, fitted per individual, per instance, or pooled.

The thesis fits the mare model two ways (section 4.3.1): *specific* coefficients, one vector per
mare per herding instance, and *shared* coefficients, one vector per mare across all instances.
:class:`ForceModel` does both, and *pooled* (one vector for everybody), for any library and any
non-negative regressor, solving all the fits of a grouping in one call of
:func:`forcefit.regressors.solve_many`.

Once fitted, a model predicts velocities frame by frame from the observed states
(:meth:`ForceModel.predict_velocity`) and rolls the followers forward from the first frame with
the herder taken from the data (:meth:`ForceModel.simulate`), which is how the thesis judges it
(rollout RMSE, eq. 4.8; directional error, eq. 4.9).
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import pandas as pd
from scipy.optimize import minimize
from sklearn.base import BaseEstimator
from sklearn.exceptions import NotFittedError

from forcefit._typing import FloatArray
from forcefit.data import Trajectories, TrajectorySet
from forcefit.geometry import History
from forcefit.library import (
    DesignMatrix,
    ForceLibrary,
    as_trajectory_set,
    harem,
    instance_frames,
)
from forcefit.metrics import directional_error, rollout_rmse
from forcefit.regressors import NonNegativeLeastSquares, solve_many
from forcefit.terms import Scene
from forcefit.validation import non_negative_number

Grouping = Literal["specific", "shared", "pooled"]
ALL = "*"


@dataclass(frozen=True)
class Rollout:
    """A model rolled forward over one instance next to the observed trajectories.

    Attributes
    ----------
    instance : str
    ids : tuple of str
        Follower ids, the agent axis of the arrays.
    times : ndarray of shape (n_frames,)
        Seconds from the first frame.
    observed, simulated : ndarray of shape (n_frames, n_followers, 2)
        Followers that were not rolled (no coefficients: resting individuals) are copied from
        the data into ``simulated``.
    observed_velocity, simulated_velocity : ndarray of shape (n_frames, n_followers, 2)
        Forward-difference velocities; NaN at the last frame.
    rolled : ndarray of bool, shape (n_followers,)
        Which followers the model moved.
    moving : ndarray of bool, shape (n_frames, n_followers)
        The frames in which each follower moves in the data (those that count in errors).
    herder : ndarray of shape (n_frames, 2) or None
    predicted_velocity : ndarray of shape (n_frames, n_followers, 2) or None
        The one-step velocities the model predicts from the observed states
        (:meth:`ForceModel.predict_velocity`), when :func:`simulate_models` was asked for them
        (``predict=True``); None otherwise.
    """

    instance: str
    ids: tuple[str, ...]
    times: FloatArray
    observed: FloatArray
    simulated: FloatArray
    observed_velocity: FloatArray
    simulated_velocity: FloatArray
    rolled: np.ndarray
    moving: np.ndarray
    herder: FloatArray | None
    predicted_velocity: FloatArray | None = None

    def rmse(self) -> FloatArray:
        """Position RMSE per follower (eq. 4.8 with the mean over time); NaN where not rolled."""
        err = rollout_rmse(self.simulated, self.observed)
        return np.where(self.rolled, err, np.nan)

    def directional_error(self) -> FloatArray:
        """``1 - cos`` between simulated and observed velocity per frame and follower (eq. 4.9).

        Shape (n_frames, n_followers); NaN outside the follower's moving frames and for
        followers that were not rolled.
        """
        mask = self.moving & self.rolled[None, :]
        return directional_error(self.simulated_velocity, self.observed_velocity, mask)


def refine_heading(
    features: FloatArray,
    headings: FloatArray,
    start: FloatArray,
    k_ref: int,
    free: np.ndarray,
    weights: FloatArray | None = None,
) -> tuple[FloatArray, str]:
    """The cosine refinement of a heading fit: maximise the (weighted) mean of ``u_r . unit(F_r c)``.

    Over ``c >= 0`` with ``c[k_ref]`` held at its start value (1), by L-BFGS-B from ``start``.
    :class:`ForceModel` (``heading_loss="cosine"``) calls it from the linear solution; a study
    can call it from another start to see whether that fit reached the maximum.

    Parameters
    ----------
    features : ndarray of shape (n_rows, 2, n_terms)
    headings : ndarray of shape (n_rows, 2)
        Unit vectors.
    start : ndarray of shape (n_terms,)
    k_ref : int
        The reference term (inertia), held fixed.
    free : ndarray of bool, shape (n_terms,)
        Terms with ``False`` stay at their start value.
    weights : ndarray of shape (n_rows,), optional
        Row weights.

    Returns
    -------
    coef : ndarray of shape (n_terms,)
    status : str

    Raises
    ------
    RuntimeError
        When the optimiser fails (with its message).
    """
    movable = free.copy()
    movable[k_ref] = False
    index = np.flatnonzero(movable)
    if index.size == 0:
        return start, "optimal"
    w = np.full(headings.shape[0], 1.0 / headings.shape[0]) if weights is None else weights / weights.sum()

    def loss(x: np.ndarray) -> tuple[float, np.ndarray]:
        c = start.copy()
        c[index] = x
        force = np.einsum("rak,k->ra", features, c)
        norm = np.sqrt(np.einsum("ra,ra->r", force, force)) + 1e-12
        unit = force / norm[:, None]
        cos = np.einsum("ra,ra->r", headings, unit)
        # d cos / d force = (u - cos * unit) / |force|
        dforce = (headings - cos[:, None] * unit) * (w / norm)[:, None]
        grad = np.einsum("ra,rak->k", dforce, features[..., index])
        return -float(w @ cos), -grad

    result = minimize(
        loss,
        np.maximum(start[index], 1e-6),
        jac=True,
        method="L-BFGS-B",
        bounds=[(0.0, None)] * index.size,
        options={"maxiter": 500, "gtol": 1e-10, "ftol": 1e-14},
    )
    if not np.isfinite(result.x).all():
        raise RuntimeError(f"heading refinement failed: {result.message}")
    if not result.success and "ABNORMAL" not in str(result.message):
        raise RuntimeError(f"heading refinement did not converge: {result.message}")
    out = start.copy()
    out[index] = result.x
    return out, "optimal"


def inactive_terms(
    X: FloatArray, min_activity: float, sample_weight: FloatArray | None = None
) -> np.ndarray:
    """The columns of one fit's design rows that barely act: RMS below ``min_activity``.

    :class:`ForceModel` leaves such terms out of that fit (``min_activity``); a search that fits
    column subsets of a design (:mod:`forcefit.search`) applies the same rule.

    Parameters
    ----------
    X : ndarray of shape (n_rows, n_terms)
        The fit's design rows.
    min_activity : float
    sample_weight : ndarray of shape (n_rows,), optional
        Row weights (the root-mean-square is then weighted).

    Returns
    -------
    ndarray of bool, shape (n_terms,)
    """
    square = X * X
    if sample_weight is None:
        mean_square = square.mean(axis=0)
    else:
        mean_square = (sample_weight @ square) / sample_weight.sum()
    return np.sqrt(mean_square) < min_activity


class ForceModel(BaseEstimator):
    """Non-negative force model of followers' motion (thesis eqs. 4.5-4.7).

    Parameters
    ----------
    library : ForceLibrary, default harem()
        The terms.
    regressor : estimator, default NonNegativeLeastSquares()
        One of the non-negative regressors of :mod:`forcefit.regressors`; its hyper-parameters
        apply to every fit.
    grouping : {"specific", "shared", "pooled"}, default "specific"
        One coefficient vector per individual per instance, per individual across instances,
        or one for all.
    target : {"velocity", "heading"}, default "velocity"
        See :mod:`forcefit.library`. With ``"heading"`` coefficients are relative to
        ``reference`` (which is 1).
    reference : str, default "inertia"
        Reference term of the heading target.
    min_speed : float, optional
        Frames slower than this (units/s) are not fitted; default of
        :func:`forcefit.preprocess.moving_mask`.
    min_displacement : float, default 2.0
        Individuals that stay within this distance of their start in an instance are not fitted
        in it (thesis: 2 BL) and are replayed from the data in rollouts.
    min_activity : float, default 0.01
        A term whose design column has a root-mean-square below this over a fit's rows barely
        acts in them (a neighbour grazing a zone's edge in a handful of frames); its coefficient
        would be set by a few rows of noise, so it is left out of that fit (0, and
        ``identified`` is False). A unit-vector feature acting in every frame has an RMS of
        about 0.7 in the velocity design.
    heading_loss : {"cosine", "perpendicular"}, default "cosine"
        Heading target only. ``"perpendicular"``: the linear least-squares fit of the predicted
        force's component across the observed heading (:mod:`forcefit.library`), solved with the
        regressor. ``"cosine"``: that solution refined to maximise the mean cosine between the
        observed heading and the predicted force, ``mean_r u_r . unit(F_r c)`` with ``c >= 0``
        and the reference fixed at 1 (L-BFGS-B from the linear solution). The linear fit is
        biased when headings are noisy; the cosine loss is consistent for noise symmetric about
        the force's direction (the ``sheep_recovery`` study compares the two on dogsim's sheep).
        Only the plain non-negative least squares regressor is refined.

    Attributes
    ----------
    library_ : ForceLibrary
    terms_ : tuple of str
        Term names, the columns of ``coef_``.
    groups_ : list of (instance, individual)
        Key of every fit; ``"*"`` stands for "all".
    coef_ : ndarray of shape (n_groups, n_terms)
    n_rows_ : ndarray of shape (n_groups,)
        Design rows in each fit.
    activity_ : DataFrame
        For each fit and term: the fraction of rows in which the term is non-zero
        (``active_fraction``) and the root-mean-square of its column (``rms``).
    reading_ : DataFrame
        What reading the data from their files did (:attr:`forcefit.data.TrajectorySet.reading`):
        the rows without a position and the frames without a row, per instance and agent, that
        the readers made missing observations and the fit therefore left out. Empty for data
        that were complete, and for a model fitted with :meth:`fit_design` or loaded with
        :meth:`from_coefficients` (a design matrix or a table carries no such record).

    Examples
    --------
    Noise-free synthetic mares (:func:`forcefit.synthetic.harem`, no smoothing): the shared fit
    recovers each mare's coefficients exactly.

    >>> from forcefit.model import ForceModel
    >>> from forcefit.synthetic import harem
    >>> data, truth = harem(
    ...     n_instances=2, n_mares=3, durations=[5.0, 5.0], seed=0, resting_probability=0.0,
    ...     process_noise=0.0, measurement_noise=0.0, smoothing_cutoff=0,
    ... )
    >>> model = ForceModel(library=truth.library, grouping="shared").fit(data)
    >>> model.groups_
    [('*', 'mare1'), ('*', 'mare2'), ('*', 'mare3')]
    >>> model.coef_.round(2)
    array([[1.  , 0.8 , 0.4 , 0.  , 0.3 , 0.15],
           [0.8 , 1.2 , 0.3 , 0.  , 0.5 , 0.1 ],
           [1.2 , 0.6 , 0.5 , 0.15, 0.2 , 0.25]])
    >>> truth.coefficients("mare3")
    array([1.2 , 0.6 , 0.5 , 0.15, 0.2 , 0.25])
    >>> print(model.equations(precision=2)[0])
    mare1: v = 1.00 inertia + 0.80 herder_repulsion + 0.40 repulsion + 0.00 attraction + 0.30 synchronisation + 0.15 centre_attraction
    >>> round(model.score(data), 3)  # R^2 of the velocities
    1.0
    """

    def __init__(
        self,
        library: ForceLibrary | None = None,
        regressor: Any = None,
        grouping: Grouping = "specific",
        target: str = "velocity",
        reference: str = "inertia",
        min_speed: float | None = None,
        min_displacement: float = 2.0,
        min_activity: float = 0.01,
        heading_loss: str = "cosine",
    ) -> None:
        self.library = library
        self.regressor = regressor
        self.grouping = grouping
        self.target = target
        self.reference = reference
        self.min_speed = min_speed
        self.min_displacement = min_displacement
        self.min_activity = min_activity
        self.heading_loss = heading_loss

    # -- fitting ---------------------------------------------------------------------------------
    def _resolved(self) -> tuple[ForceLibrary, Any]:
        library = harem() if self.library is None else self.library
        if not isinstance(library, ForceLibrary):
            raise TypeError(f"library must be a ForceLibrary, got {type(library).__name__}")
        regressor = NonNegativeLeastSquares() if self.regressor is None else self.regressor
        if self.heading_loss not in ("cosine", "perpendicular"):
            raise ValueError(
                f"heading_loss must be 'cosine' or 'perpendicular', got {self.heading_loss!r}"
            )
        if (
            self.target == "heading"
            and self.heading_loss == "cosine"
            and type(regressor) is not NonNegativeLeastSquares
        ):
            raise ValueError(
                "heading_loss='cosine' refines plain non-negative least squares only; with the "
                f"regressor {type(regressor).__name__} use heading_loss='perpendicular'"
            )
        if self.grouping not in ("specific", "shared", "pooled"):
            raise ValueError(
                f"grouping must be 'specific', 'shared' or 'pooled', got {self.grouping!r}"
            )
        return library, regressor

    def design(self, X: Any) -> DesignMatrix:
        """The design matrix this model fits on ``X`` (trajectories)."""
        library, _ = self._resolved()
        return library.design(
            X,
            self.target,  # type: ignore[arg-type]
            reference=self.reference,
            min_speed=self.min_speed,
            min_displacement=self.min_displacement,
        )

    def fit(self, X: TrajectorySet | Trajectories | Sequence[Trajectories], y: None = None) -> ForceModel:
        """Fit the coefficients to trajectories.

        Parameters
        ----------
        X : TrajectorySet, Trajectories or list of Trajectories
        y : None
            Ignored: the targets come from the trajectories themselves.
        """
        data = as_trajectory_set(X)
        self.fit_design(self.design(data))
        self.reading_ = data.reading
        return self

    def fit_design(self, design: DesignMatrix, sample_weight: np.ndarray | None = None) -> ForceModel:
        """Fit the coefficients to a design matrix built by :meth:`design`.

        Lets a design be built once and refitted many times, for instance with bootstrap
        weights (:func:`forcefit.selection.bootstrap_coefficients`).

        Parameters
        ----------
        design : DesignMatrix
            From :meth:`design` (same library and target).
        sample_weight : ndarray of shape (n_rows,), optional
            Non-negative row weights; an integer weight equals repeating the row. Rows of zero
            weight are left out, and a fit without any row is left out of ``groups_``.
        """
        library, regressor = self._resolved()
        names = library.names
        if design.target != self.target or design.feature_names != tuple(
            n for n in names if self.target == "velocity" or n != self.reference
        ):
            raise ValueError(
                f"the design ({design.target} target, terms {list(design.feature_names)}) was "
                f"not built by this model ({self.target} target, terms {list(names)})"
            )
        weights = None
        if sample_weight is not None:
            weights = np.asarray(sample_weight, dtype=float)
            if weights.shape != (design.n_rows,) or not np.isfinite(weights).all() or (weights < 0).any():
                raise ValueError(
                    f"sample_weight must be {design.n_rows} non-negative finite numbers, got "
                    f"shape {weights.shape}"
                )
        keys, rows = design.group_rows(self.grouping)
        if weights is not None:
            kept = [(k, r[weights[r] > 0]) for k, r in zip(keys, rows, strict=True)]
            kept = [(k, r) for k, r in kept if r.size]
            if not kept:
                raise ValueError("sample_weight is zero for every row")
            keys, rows = [k for k, _ in kept], [r for _, r in kept]
        used = np.concatenate(rows)
        dead = ~(design.X[used] != 0.0).any(axis=0)
        if dead.any():
            which = [design.feature_names[k] for k in np.flatnonzero(dead)]
            raise ValueError(
                f"singular design: the term(s) {which} are identically zero in these data (their "
                "zone is never occupied); drop them with library.without(...) or widen the zone"
            )
        if self.target == "heading" and not np.any(design.y[used] != 0.0):
            raise ValueError(
                f"singular design: the reference term {self.reference!r} is parallel to every "
                "observed heading (or zero), so the relative coefficients are undetermined"
            )
        non_negative_number(self.min_activity, "min_activity")
        blocks = []
        for r in rows:
            X_b = design.X[r]
            w_b = None if weights is None else weights[r]
            weak = inactive_terms(X_b, self.min_activity, w_b)
            if weak.any():
                X_b = X_b.copy()
                X_b[:, weak] = 0.0
            blocks.append((X_b, design.y[r]) if w_b is None else (X_b, design.y[r], w_b))
        # A term that never acts (or barely acts) in a block is left out of that block's fit:
        # its coefficient is 0 there and flagged as not identified.
        result = solve_many(
            regressor, blocks, feature_names=list(design.feature_names), zero_columns="drop"
        )
        coef = np.asarray(result.coef, dtype=float)
        active = ~np.asarray(result.dropped, dtype=bool)
        status = list(result.status)
        if self.target == "heading":
            k_ref = names.index(self.reference)
            coef = np.insert(coef, k_ref, 1.0, axis=1)
            active = np.insert(active, k_ref, True, axis=1)
            if self.heading_loss == "cosine":
                for g, r in enumerate(rows):
                    coef[g], status[g] = refine_heading(
                        design.features[r],
                        design.headings[r],
                        coef[g],
                        k_ref,
                        active[g],
                        None if weights is None else weights[r],
                    )
        if not np.isfinite(coef).all():
            raise RuntimeError("the solver returned non-finite coefficients")
        self.library_ = library
        self.regressor_ = regressor
        self.terms_ = names
        self.groups_ = list(keys)
        self.coef_ = coef
        self.identified_ = active
        self.n_rows_ = np.array([len(r) for r in rows])
        self.status_ = status
        self.activity_ = self._activity(design, keys, rows)
        self.reading_ = TrajectorySet([]).reading
        return self

    @classmethod
    def from_coefficients(
        cls,
        table: pd.DataFrame,
        *,
        library: ForceLibrary | None = None,
        target: str = "velocity",
        reference: str = "inertia",
        min_speed: float | None = None,
        min_displacement: float = 2.0,
    ) -> ForceModel:
        """A fitted model from a tidy coefficient table (as written by ``forcefit fit -o``).

        The grouping follows from the table: ``instance == "*"`` everywhere means shared (or
        pooled, when ``individual == "*"`` too), otherwise specific.
        """
        required = {"instance", "individual", "term", "value"}
        missing = required - set(table.columns)
        if missing:
            raise ValueError(f"coefficient table is missing the column(s) {sorted(missing)}")
        library = harem() if library is None else library
        names = library.names
        terms = list(dict.fromkeys(table["term"].astype(str)))
        if set(terms) != set(names):
            raise ValueError(
                f"the table's terms {terms} do not match the library's terms {list(names)}"
            )
        inst = table["instance"].astype(str)
        ind = table["individual"].astype(str)
        if (inst == ALL).all():
            grouping = "pooled" if (ind == ALL).all() else "shared"
        elif (inst == ALL).any():
            raise ValueError("coefficient table mixes shared ('*') and specific instances")
        else:
            grouping = "specific"
        values = pd.to_numeric(table["value"], errors="coerce")
        if not np.isfinite(values).all():
            raise ValueError("coefficient table has missing or non-numeric values")
        wide = (
            pd.DataFrame({"instance": inst, "individual": ind, "term": table["term"].astype(str), "value": values})
            .pivot_table(index=["instance", "individual"], columns="term", values="value", sort=False)
        )
        if wide.isna().any().any():
            raise ValueError("coefficient table lacks some term for some individual")
        model = cls(
            library=library,
            grouping=grouping,  # type: ignore[arg-type]
            target=target,
            reference=reference,
            min_speed=min_speed,
            min_displacement=min_displacement,
        )
        model.library_ = library
        model.regressor_ = None
        model.terms_ = names
        model.groups_ = [tuple(map(str, k)) for k in wide.index]
        model.coef_ = wide[list(names)].to_numpy(dtype=float)
        model.identified_ = np.ones_like(model.coef_, dtype=bool)
        model.n_rows_ = np.zeros(len(model.groups_), dtype=int)
        model.status_ = ["loaded"] * len(model.groups_)
        model.activity_ = pd.DataFrame(
            columns=["instance", "individual", "term", "active_fraction", "rms"]
        )
        model.reading_ = TrajectorySet([]).reading
        return model

    def _activity(self, design: DesignMatrix, keys: list[tuple[str, str]], rows: list[np.ndarray]) -> pd.DataFrame:
        records = []
        for key, r in zip(keys, rows, strict=True):
            X_b = design.X[r]
            frac = (X_b != 0.0).mean(axis=0)
            rms = np.sqrt(np.mean(X_b * X_b, axis=0))
            for name, value, level in zip(design.feature_names, frac, rms, strict=True):
                records.append((key[0], key[1], name, float(value), float(level)))
        return pd.DataFrame(
            records, columns=["instance", "individual", "term", "active_fraction", "rms"]
        )

    def _check_fitted(self) -> None:
        if not hasattr(self, "coef_"):
            raise NotFittedError(
                "This ForceModel is not fitted yet; call fit(trajectories) before using it"
            )

    @property
    def coefficients_(self) -> pd.DataFrame:
        """Tidy table of the fitted coefficients: columns instance, individual, term, value.

        ``instance`` is ``"*"`` for shared and pooled fits, ``individual`` is ``"*"`` for pooled
        ones. A term that never acts in a fit's rows gets 0, flagged by ``identified == False``.
        """
        self._check_fitted()
        n_groups, n_terms = self.coef_.shape
        inst = np.repeat([k[0] for k in self.groups_], n_terms)
        ind = np.repeat([k[1] for k in self.groups_], n_terms)
        term = np.tile(np.asarray(self.terms_, dtype=object), n_groups)
        return pd.DataFrame(
            {
                "instance": inst,
                "individual": ind,
                "term": term,
                "value": self.coef_.reshape(-1),
                "identified": self.identified_.reshape(-1),
            }
        )

    def coefficients(self, instance: str, individual: str) -> FloatArray | None:
        """The coefficient vector that applies to ``individual`` in ``instance``, or None."""
        self._check_fitted()
        if self.grouping == "specific":
            key = (str(instance), str(individual))
        elif self.grouping == "shared":
            key = (ALL, str(individual))
        else:
            key = (ALL, ALL)
        lookup = getattr(self, "_lookup", None)
        if lookup is None or lookup[0] is not self.coef_:
            lookup = (self.coef_, {k: g for g, k in enumerate(self.groups_)})
            self._lookup = lookup
        g = lookup[1].get(key)
        return None if g is None else self.coef_[g]

    # -- prediction ------------------------------------------------------------------------------
    def _coef_grid(self, traj: Trajectories) -> FloatArray:
        """Coefficients per follower of an instance, shape (n_followers, n_terms); NaN = none."""
        ids = [traj.ids[k] for k in traj.followers]
        grid = np.full((len(ids), len(self.terms_)), np.nan)
        for n, ident in enumerate(ids):
            c = self.coefficients(traj.instance, ident)
            if c is not None:
                grid[n] = c
        return grid

    def _velocity_from_features(
        self, features: FloatArray, coef: FloatArray, observed_speed: FloatArray | None
    ) -> FloatArray:
        """Model velocity from features (..., N, 2, K) and coefficients (..., N, K)."""
        v = np.einsum("...nak,...nk->...na", features, coef)
        if self.target == "heading":
            norm = np.linalg.norm(v, axis=-1, keepdims=True)
            direction = np.zeros_like(v)
            np.divide(v, norm, out=direction, where=norm > 0)
            direction = np.where(np.isfinite(norm), direction, np.nan)
            v = direction * observed_speed[..., None]
        return v

    def predict_velocity(self, X: TrajectorySet | Trajectories | Sequence[Trajectories]) -> list[FloatArray]:
        """One-step velocities predicted from the observed state of every frame.

        Returns
        -------
        list of ndarray of shape (n_frames, n_followers, 2)
            One per instance; NaN at the first and last frames and for followers without
            coefficients. For the heading target the speed is the observed one.
        """
        self._check_fitted()
        data = as_trajectory_set(X)
        self.library_.check_data(data)
        out = []
        for traj in data:
            frames = instance_frames(
                traj, min_speed=self.min_speed, min_displacement=self.min_displacement
            )
            features = self.library_.compute(self.library_.scene(frames))
            speed = np.linalg.norm(frames.velocity, axis=-1)
            coef = self._coef_grid(traj)
            v = self._velocity_from_features(features, coef[None], speed)
            full = np.full((traj.n_frames, len(traj.followers), 2), np.nan)
            full[frames.frames] = v
            out.append(full)
        return out

    def score(self, X: TrajectorySet | Trajectories | Sequence[Trajectories], y: None = None) -> float:
        """Goodness of the one-step prediction on the fitted rows of ``X`` (higher is better).

        R² of velocities for the velocity target; ``1 - mean directional error`` for the heading
        target, where speeds carry no information.
        """
        self._check_fitted()
        data = as_trajectory_set(X)
        predicted = self.predict_velocity(data)
        pred_rows, obs_rows = [], []
        for traj, pred in zip(data, predicted, strict=True):
            frames = instance_frames(
                traj, min_speed=self.min_speed, min_displacement=self.min_displacement
            )
            p = pred[frames.frames]
            ok = frames.fit_mask & np.isfinite(p).all(axis=-1) & np.isfinite(frames.velocity).all(axis=-1)
            pred_rows.append(p[ok])
            obs_rows.append(frames.velocity[ok])
        p = np.concatenate(pred_rows)
        o = np.concatenate(obs_rows)
        if p.shape[0] == 0:
            raise ValueError("no moving follower in X has coefficients in this model")
        if self.target == "heading":
            err = directional_error(p, o)
            return float(1.0 - np.nanmean(err))
        ss_res = float(np.sum((p - o) ** 2))
        ss_tot = float(np.sum((o - o.mean(axis=0)) ** 2))
        return 1.0 - ss_res / ss_tot if ss_tot > 0 else 0.0

    def simulate(
        self,
        X: TrajectorySet | Trajectories | Sequence[Trajectories],
        *,
        mode: Literal["together", "one"] = "together",
    ) -> list[Rollout]:
        """Roll the fitted model forward from the first frame, the herder taken from the data.

        The followers start at their observed positions of frames 0 and 1 (the step between them
        is the initial heading, which inertia needs); from then on every follower with
        coefficients moves by ``x(t + 1) = x(t) + v(t) / fps`` with ``v(t)`` the model's velocity
        in the simulated state. Followers without coefficients (not fitted: resting) are replayed
        from the data.

        Parameters
        ----------
        X : trajectories
        mode : {"together", "one"}
            ``"together"``: all followers are simulated at once and see each other's simulated
            positions (terms with a reaction delay read the simulated states that many frames
            back; before frame 1, the state of frame 1). ``"one"``: each follower is rolled on its own while the others are
            replayed from the data (isolates an individual's model from the others' errors).

        Returns
        -------
        list of Rollout
            One per instance.
        """
        self._check_fitted()
        if mode not in ("together", "one"):
            raise ValueError(f"mode must be 'together' or 'one', got {mode!r}")
        data = as_trajectory_set(X)
        self.library_.check_data(data)
        trajs = list(data)
        n_max = max(len(t.followers) for t in trajs)
        t_max = max(t.n_frames for t in trajs)
        grids = [self._coef_grid(t) for t in trajs]
        frames_of = [
            instance_frames(t, min_speed=self.min_speed, min_displacement=self.min_displacement)
            for t in trajs
        ]
        # batch rows: (instance, rolled-set)
        rows: list[tuple[int, np.ndarray]] = []
        for b, grid in enumerate(grids):
            has = np.isfinite(grid).all(axis=1) & frames_of[b].moving_individuals
            if mode == "together":
                rows.append((b, has))
            else:
                for n in np.flatnonzero(has):
                    one = np.zeros(len(has), dtype=bool)
                    one[n] = True
                    rows.append((b, one))
        n_rows = len(rows)
        k_terms = len(self.terms_)
        pos = np.full((n_rows, t_max, n_max, 2), np.nan)
        vel = np.full((n_rows, t_max, n_max, 2), np.nan)
        herder = np.full((n_rows, t_max, 2), np.nan) if self.library_.requires_herder else None
        coef = np.zeros((n_rows, n_max, k_terms))
        rolled = np.zeros((n_rows, n_max), dtype=bool)
        fps = np.ones(n_rows)
        threshold = np.zeros(n_rows)
        mean_speed = np.zeros((n_rows, n_max))
        moving_masks = []
        for traj, frames in zip(trajs, frames_of, strict=True):
            moving = np.zeros((traj.n_frames, len(traj.followers)), dtype=bool)
            moving[frames.frames] = frames.fit_mask
            moving_masks.append((moving, frames.min_speed))
        for r, (b, which) in enumerate(rows):
            traj = trajs[b]
            f = np.asarray(traj.followers)
            n = len(f)
            v_obs = traj.velocities()[:, f]
            pos[r, : traj.n_frames, :n] = traj.positions[:, f]
            vel[r, : traj.n_frames, :n] = v_obs
            if herder is not None and traj.herder is not None:
                herder[r, : traj.n_frames] = traj.positions[:, traj.herder]
            coef[r, :n] = np.nan_to_num(grids[b])
            rolled[r, :n] = which
            fps[r] = traj.fps
            threshold[r] = moving_masks[b][1]
            speed = np.linalg.norm(v_obs, axis=-1)
            ok = np.isfinite(speed)
            count = ok.sum(axis=0)
            mean_speed[r, :n] = np.where(count > 0, np.where(ok, speed, 0).sum(axis=0) / np.maximum(count, 1), 0.0)
        sim_pos, sim_vel = self._roll(pos, vel, herder, coef, rolled, fps, threshold, mean_speed)
        out = []
        for b, traj in enumerate(trajs):
            f = np.asarray(traj.followers)
            n, T = len(f), traj.n_frames
            observed = traj.positions[:, f]
            observed_velocity = traj.velocities()[:, f]
            simulated = observed.copy()
            simulated_velocity = observed_velocity.copy()
            was_rolled = np.zeros(n, dtype=bool)
            for r, (bb, which) in enumerate(rows):
                if bb != b:
                    continue
                w = which[:n]
                simulated[:, w] = sim_pos[r, :T, :n][:, w]
                simulated_velocity[:, w] = sim_vel[r, :T, :n][:, w]
                was_rolled |= w
            out.append(
                Rollout(
                    instance=traj.instance,
                    ids=tuple(traj.ids[k] for k in f),
                    times=np.arange(T) / traj.fps,
                    observed=observed.copy(),
                    simulated=simulated,
                    observed_velocity=observed_velocity,
                    simulated_velocity=simulated_velocity,
                    rolled=was_rolled,
                    moving=moving_masks[b][0],
                    herder=None if traj.herder is None else traj.positions[:, traj.herder].copy(),
                )
            )
        return out

    def _roll(
        self,
        pos: FloatArray,
        vel: FloatArray,
        herder: FloatArray | None,
        coef: FloatArray,
        rolled: np.ndarray,
        fps: FloatArray,
        threshold: FloatArray,
        mean_speed: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """Roll a batch forward: the stepping of :meth:`simulate` (and of
        :func:`forcefit.forecast.forecast_headings`).

        Row ``r`` of the batch is a copy of an instance whose agents ``rolled[r]`` move by the
        model from the positions of frames 0 and 1 on while the others replay the data.

        Parameters
        ----------
        pos, vel : ndarray of shape (n_rows, n_frames, n_agents, 2)
            Observed positions and forward-difference velocities (NaN padded); ``pos`` is
            overwritten with the simulated positions.
        herder : ndarray of shape (n_rows, n_frames, 2) or None
        coef : ndarray of shape (n_rows, n_agents, n_terms)
        rolled : ndarray of bool, shape (n_rows, n_agents)
        fps, threshold : ndarray of shape (n_rows,)
            Frame rate and moving threshold (speed) of every row.
        mean_speed : ndarray of shape (n_rows, n_agents)
            The speed of the heading target where the observed one is missing.

        Returns
        -------
        sim_pos, sim_vel : ndarray of shape (n_rows, n_frames, n_agents, 2)
            ``sim_vel`` NaN at the last frame.
        """
        n_rows, t_max = pos.shape[:2]
        observed_pos = pos.copy()
        observed_vel = vel
        sim_pos = pos  # rolled followers are overwritten from frame 2 on
        sim_vel = vel.copy()
        roll3 = rolled[:, :, None]
        delayed = any(self.library_.delays.values())
        if delayed:  # the simulated states a delayed term reads, kept as they are made
            seen_previous = np.full_like(sim_vel, np.nan)
            seen_moving = np.zeros(sim_vel.shape[:3], dtype=bool)
        for t in range(1, t_max - 1):
            current = sim_pos[:, t]
            previous = sim_vel[:, t - 1]
            with np.errstate(invalid="ignore"):
                moving_before = np.linalg.norm(previous, axis=-1) >= threshold[:, None]
            history = None
            if delayed:
                seen_previous[:, t], seen_moving[:, t] = previous, moving_before
                history = History(
                    sim_pos, seen_previous, herder, seen_moving, track=np.arange(n_rows),
                    time=np.full(n_rows, t), clamp=True, last=t, first=1,
                )
            scene = Scene(
                current,
                previous,
                herder=None if herder is None else herder[:, t],
                moving=moving_before,
                history=history,
            )
            features = self.library_.compute(scene)
            speed = np.linalg.norm(observed_vel[:, t], axis=-1)
            speed = np.where(np.isfinite(speed), speed, mean_speed)
            v = self._velocity_from_features(features, coef, speed)
            v = np.where(roll3, v, observed_vel[:, t])
            sim_vel[:, t] = v
            nxt = current + v / fps[:, None, None]
            sim_pos[:, t + 1] = np.where(roll3, nxt, observed_pos[:, t + 1])
        sim_vel[:, t_max - 1] = np.nan
        return sim_pos, sim_vel

    # -- display ---------------------------------------------------------------------------------
    def equations(self, precision: int = 3) -> list[str]:
        """The fitted equation of every fit, one string each."""
        self._check_fitted()
        lhs = "v =" if self.target == "velocity" else "heading ∝"
        lines = []
        for key, c in zip(self.groups_, self.coef_, strict=True):
            label = {
                "specific": f"{key[1]} in {key[0]}",
                "shared": f"{key[1]}",
                "pooled": "all",
            }[self.grouping]
            parts = [f"{v:.{precision}f} {name}" for v, name in zip(c, self.terms_, strict=True)]
            lines.append(f"{label}: {lhs} " + " + ".join(parts))
        return lines

    def __str__(self) -> str:
        if not hasattr(self, "coef_"):
            return self.__repr__() + " (not fitted)"
        head = (
            f"ForceModel: {self.grouping} coefficients, target {self.target}, "
            f"{len(self.terms_)} terms, {len(self.groups_)} fit(s)"
        )
        return "\n".join([head, *("  " + line for line in self.equations())])


def simulate_models(
    models: Mapping[Hashable, ForceModel],
    data: TrajectorySet | Trajectories | Sequence[Trajectories] | Mapping[Hashable, Any],
    *,
    mode: Literal["together", "one"] = "together",
    roll: Literal["moving", "fitted"] = "moving",
    predict: bool = False,
    library: ForceLibrary | None = None,
) -> dict[Hashable, list[Rollout]]:
    """Roll many fitted models over trajectories in one batched :meth:`ForceModel.simulate`.

    Every model gets its own copy of every instance of its data, with the coefficients the model
    gives that instance's followers (:meth:`ForceModel.coefficients`), and all the copies are
    simulated in one batch. The models must share the target, the reference and the moving
    thresholds, and one library must hold every term of every model: a model with fewer terms
    (an ablation) is rolled in that library with the coefficient 0 for the terms it lacks, which
    moves its followers as its own library does up to rounding. A model rolled in its own
    library with ``roll="moving"`` gives the rollouts of its own :meth:`ForceModel.simulate`.

    Parameters
    ----------
    models : mapping of name to ForceModel
        Fitted models, any grouping. The names key the result and the error messages.
    data : TrajectorySet, Trajectories, list of Trajectories, or mapping of name to one of these
        The same trajectories for every model, or each model's own (a mapping with the keys of
        ``models``: each fold's model on its held-out instances, say).
    mode : {"together", "one"}, default "together"
        As in :meth:`ForceModel.simulate`: all followers of an instance rolled at once, or each
        on its own with the others replayed from the data.
    roll : {"moving", "fitted"}, default "moving"
        Which followers with coefficients are rolled. ``"moving"``: those that move at least
        ``min_displacement`` in the instance, as :meth:`ForceModel.simulate` does. ``"fitted"``:
        only those with a frame that would enter a fit on the instance (moving at ``min_speed``
        between its second and next-to-last frames), the followers a held-out evaluation judges
        (:mod:`forcefit.selection`). The others are replayed from the data.
    predict : bool, default False
        Also give every rollout the one-step velocities predicted from the observed states
        (:meth:`ForceModel.predict_velocity`, in the same library) as ``predicted_velocity``.
    library : ForceLibrary, optional
        The library every model is rolled in; by default the library of the model with the most
        terms.

    Returns
    -------
    dict of name to list of Rollout
        For every model, one Rollout per instance of its data, in order, with the instance's own
        label.

    Raises
    ------
    ValueError
        When the models differ in target, reference or thresholds, a model has a term that the
        library lacks, ``data`` does not give every model its trajectories, or no model has
        coefficients for a follower it would roll.

    Examples
    --------
    The shared fit and the fit without attraction, rolled together over the same data:

    >>> from forcefit.model import ForceModel, simulate_models
    >>> from forcefit.synthetic import harem
    >>> data, truth = harem(n_instances=2, n_mares=3, durations=[5.0, 5.0], seed=0)
    >>> models = {
    ...     "shared": ForceModel(library=truth.library, grouping="shared").fit(data),
    ...     "no attraction": ForceModel(
    ...         library=truth.library.without("attraction"), grouping="shared"
    ...     ).fit(data),
    ... }
    >>> rollouts = simulate_models(models, data)
    >>> [len(rollouts[name]) for name in models]
    [2, 2]
    >>> rollouts["shared"][0].rmse().shape
    (3,)
    """
    if not isinstance(models, Mapping) or not models:
        raise ValueError(
            "models must be a non-empty mapping of name to fitted ForceModel, got "
            f"{type(models).__name__}{' (empty)' if isinstance(models, Mapping) else ''}"
        )
    names = list(models)
    for name in names:
        if not isinstance(models[name], ForceModel):
            raise TypeError(
                f"models[{name!r}] must be a fitted ForceModel, got {type(models[name]).__name__}"
            )
        models[name]._check_fitted()
    if mode not in ("together", "one"):
        raise ValueError(f"mode must be 'together' or 'one', got {mode!r}")
    if roll not in ("moving", "fitted"):
        raise ValueError(f"roll must be 'moving' or 'fitted', got {roll!r}")
    first = models[names[0]]
    for name in names[1:]:
        for attr in ("target", "reference", "min_speed", "min_displacement"):
            if getattr(models[name], attr) != getattr(first, attr):
                raise ValueError(
                    f"models {names[0]!r} and {name!r} differ in {attr} "
                    f"({getattr(first, attr)!r} and {getattr(models[name], attr)!r}); models rolled "
                    "in one batch must share the target, the reference and the moving thresholds"
                )
    if library is None:
        widest = max(names, key=lambda n: len(models[n].library_))
        library, owner = models[widest].library_, f"the library of model {widest!r}"
    elif not isinstance(library, ForceLibrary):
        raise TypeError(f"library must be a ForceLibrary or None, got {type(library).__name__}")
    else:
        owner = "library"
    for name in names:
        for term in models[name].library_:
            if term.name not in library or library[term.name] != term:
                raise ValueError(
                    f"model {name!r} has the term {term!r}, which {owner} lacks; models rolled "
                    "in one batch must have all their terms in one library"
                )
    if isinstance(data, Mapping):
        missing = [n for n in names if n not in data]
        unknown = [k for k in data if k not in models]
        if missing or unknown:
            raise ValueError(
                "data must map every model's name to its trajectories and no other name; "
                f"missing {missing}, unknown {unknown}"
            )
        sets = {name: as_trajectory_set(data[name]) for name in names}
    else:
        shared = as_trajectory_set(data)
        sets = dict.fromkeys(names, shared)
    # every model's copy of an instance is labelled "<instance>#<m>" (unique in the batch)
    terms = library.names
    rows: list[tuple[str, str, str, float]] = []
    batch: list[tuple[int, Trajectories, str]] = []
    for m, name in enumerate(names):
        model = models[name]
        for traj in sets[name]:
            label = f"{traj.instance}#{m}"
            if roll == "fitted":
                frames = instance_frames(
                    traj, min_speed=model.min_speed, min_displacement=model.min_displacement
                )
                moves = frames.fit_mask.any(axis=0)
                ids = [ident for ident, ok in zip(frames.ids, moves, strict=True) if ok]
            else:
                ids = list(traj.follower_ids)
            for ident in ids:
                coef = model.coefficients(traj.instance, ident)
                if coef is None:
                    continue
                value = dict(zip(model.terms_, coef.tolist(), strict=True))
                rows.extend((label, ident, t, float(value.get(t, 0.0))) for t in terms)
            batch.append((m, traj, label))
    if not rows:
        raise ValueError(
            "no model has coefficients for a follower of its trajectories that it would roll "
            f"(roll={roll!r}), so there is nothing to simulate; a model fitted with "
            "grouping='specific' has coefficients only for the instances it was fitted on"
        )
    combined = ForceModel.from_coefficients(
        pd.DataFrame(rows, columns=["instance", "individual", "term", "value"]),
        library=library,
        target=first.target,
        reference=first.reference,
        min_speed=first.min_speed,
        min_displacement=first.min_displacement,
    )
    relabelled = TrajectorySet(traj.replace(instance=label) for _, traj, label in batch)
    rollouts = combined.simulate(relabelled, mode=mode)
    predicted = combined.predict_velocity(relabelled) if predict else [None] * len(batch)
    out: dict[Hashable, list[Rollout]] = {name: [] for name in names}
    for (m, traj, _), rollout, velocity in zip(batch, rollouts, predicted, strict=True):
        out[names[m]].append(replace(rollout, instance=traj.instance, predicted_velocity=velocity))
    return out


__all__ = ["ALL", "ForceModel", "Rollout", "inactive_terms", "refine_heading", "simulate_models"]
