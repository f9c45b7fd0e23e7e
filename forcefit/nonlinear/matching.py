"""Trajectory matching by multiple shooting with casadi and IPOPT, and rollout errors.

:func:`match_trajectories` starts from a fitted (velocity-matched)
:class:`~forcefit.model.ForceModel` and re-fits its coefficients so that rollouts of ``horizon``
frames match the observed positions. Every window starts from the observed positions (the
shooting nodes are the data), the followers are rolled forward together (they see each other's
simulated positions; the herder and the resting followers come from the data), and the squared
position error is summed over windows and instances.

The rollouts are the library's own formulas (:meth:`forcefit.terms.ForceTerm.forces`) evaluated
on one symbolic frame (:class:`~forcefit.nonlinear.symbolic.StateGeometry`); one casadi
``Function`` advances one window by one frame, mapped over all windows and chained ``horizon``
times, with ``expand=False`` (expanding the graph into scalar operations is slow to set up).
:func:`rollout_features` exposes that evaluation, to check it against
:meth:`forcefit.library.ForceLibrary.compute`.

Choices
-------
Nearest moving neighbour
    Synchronisation's "nearest" is a discrete choice: the identities are parameters of the NLP
    (one-hot selections per window, frame and follower) while the distance and heading are
    evaluated in the simulated state. By default they are re-evaluated in a rollout at the
    current coefficients, as :meth:`~forcefit.model.ForceModel.simulate` finds them, before each
    of a few solves, until they stop changing (``neighbours="simulated"``); the objective is then
    exactly the window RMSE that ``ForceModel.simulate`` gives. ``neighbours="data"`` takes them
    from the observed positions, in one solve.
Window headings
    The step into each window (``v(s - 1)``, whose heading is the inertia feature) is a
    difference of two noisy positions; held fixed, its noise is fitted by the coefficients, so
    by default the heading of that step is a nuisance variable per window and follower
    (``free_headings``), its speed the observed one.
Hessian
    By default IPOPT gets the Gauss-Newton Hessian ``2 J^T J / n`` of the least-squares
    objective (option ``hessian``). The rollouts cross the kinks of the zone means'
    ``max(1, sum g)`` as the coefficients move, so IPOPT stops once the objective has stopped
    changing (``tol``).
Resting followers
    Followers that do not move in an instance (``min_displacement``) are replayed from the data
    in trajectory matching and in :func:`rollout_errors`, as they have no rows in the velocity
    fit of that instance.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np
import pandas as pd
import scipy.sparse as sp

from forcefit._typing import FloatArray
from forcefit.data import Trajectories, TrajectorySet
from forcefit.geometry import NoSymbolicForm, Scene
from forcefit.library import ForceLibrary, as_trajectory_set, instance_frames
from forcefit.model import ALL, ForceModel
from forcefit.nonlinear.radii import CONVERGED
from forcefit.nonlinear.symbolic import StateGeometry, probe
from forcefit.regressors import SolverError
from forcefit.validation import integer, non_negative_number, one_of, positive_int

Hessian = Literal["gauss-newton", "exact", "limited-memory"]


# ---------------------------------------------------------------------------------------------
# rollouts in casadi


def _state_features(
    library: ForceLibrary, X: Any, Vp: Any, Hd: Any, Sel: Any, what: str
) -> list[tuple[Any, Any]]:
    """Every term's (x, y) columns (each (N, 1)) at one state of N followers, in casadi.

    ``X``, ``Vp``: (N, 2) positions and previous velocities; ``Hd``: (1, 2) herder position;
    ``Sel``: (N, N) one-hot rows selecting each follower's nearest moving neighbour (zero row:
    none). The terms' own formulas on a :class:`~forcefit.nonlinear.symbolic.StateGeometry`.
    """
    geometry = StateGeometry(X, Vp, Hd, Sel, what)
    out = []
    for term in library:
        geometry.term = term.name
        feature = term.forces(geometry, term.values())
        out.append((feature.x, feature.y))
    return out


def _check_rollout_library(library: ForceLibrary, what: str) -> None:
    """Raise unless every term has a symbolic form with smooth gates (it can be rolled)."""
    for term in library:
        try:
            probe(term, what)
        except NoSymbolicForm as error:
            raise ValueError(
                f"{what} cannot roll the term {term.name!r} ({type(term).__name__}): it has no "
                f"symbolic form ({error}); write its formula in forces(g, p) on forcefit.geometry"
            ) from None


class _RolloutFunctions:
    """casadi Functions of one frame of N followers, cached per N."""

    def __init__(self, library: ForceLibrary, what: str) -> None:
        self.library = library
        self.what = what
        self.K = len(library)
        self._features: dict[int, ca.Function] = {}
        self._steps: dict[tuple[int, float], ca.Function] = {}

    def features(self, n_agents: int) -> ca.Function:
        if n_agents not in self._features:
            N = n_agents
            X = ca.SX.sym("x", N, 2)
            Vp = ca.SX.sym("vp", N, 2)
            Hd = ca.SX.sym("h", 1, 2)
            Sel = ca.SX.sym("sel", N, N)
            cols = _state_features(self.library, X, Vp, Hd, Sel, self.what)
            Fx = ca.horzcat(*[c[0] for c in cols])
            Fy = ca.horzcat(*[c[1] for c in cols])
            self._features[N] = ca.Function("features", [X, Vp, Hd, Sel], [Fx, Fy])
        return self._features[n_agents]

    def step(self, n_agents: int, fps: float) -> ca.Function:
        """(X, Vp, Hd, C, Sel, X_data_next, V_data, rolled) -> (X_next, V)."""
        key = (n_agents, float(fps))
        if key not in self._steps:
            N, K = n_agents, self.K
            X = ca.SX.sym("x", N, 2)
            Vp = ca.SX.sym("vp", N, 2)
            Hd = ca.SX.sym("h", 1, 2)
            C = ca.SX.sym("c", N, K)
            Sel = ca.SX.sym("sel", N, N)
            Xd = ca.SX.sym("xd", N, 2)
            Vd = ca.SX.sym("vd", N, 2)
            roll = ca.SX.sym("roll", N, 1)
            cols = _state_features(self.library, X, Vp, Hd, Sel, self.what)
            vx = 0
            vy = 0
            for k, (fx, fy) in enumerate(cols):
                vx = vx + fx * C[:, k]
                vy = vy + fy * C[:, k]
            v = ca.horzcat(vx, vy)
            R = ca.repmat(roll, 1, 2)
            v_out = R * v + (1.0 - R) * Vd
            x_out = R * (X + v / float(fps)) + (1.0 - R) * Xd
            self._steps[key] = ca.Function(
                "step", [X, Vp, Hd, C, Sel, Xd, Vd, roll], [x_out, v_out]
            )
        return self._steps[key]


def _nearest_moving(positions: FloatArray, moving: np.ndarray) -> np.ndarray:
    """Each agent's nearest moving neighbour (-1: none), ties to the lower index.

    positions : (B, N, 2); moving : (B, N) bool. Returns (B, N) int.
    """
    B, N, _ = positions.shape
    diff = positions[:, :, None, :] - positions[:, None, :, :]
    with np.errstate(invalid="ignore"):
        d = np.sqrt(np.einsum("bijk,bijk->bij", diff, diff))
    eligible = moving[:, None, :] & ~np.eye(N, dtype=bool)[None] & np.isfinite(d)
    dd = np.where(eligible, d, np.inf)
    j = np.argmin(dd, axis=2)
    return np.where(np.isfinite(np.min(dd, axis=2)), j, -1)


def _selection(nearest: np.ndarray) -> FloatArray:
    """One-hot (B, N, N) rows from nearest indices (B, N)."""
    B, N = nearest.shape
    out = np.zeros((B, N, N))
    b, i = np.nonzero(nearest >= 0)
    out[b, i, nearest[b, i]] = 1.0
    return out


def _hstack(blocks: FloatArray) -> ca.DM:
    """(B, N, m) -> DM (N, B m): the horizontal concatenation that a casadi map expects."""
    B, N, m = blocks.shape
    return ca.DM(np.ascontiguousarray(blocks.transpose(1, 0, 2)).reshape(N, B * m))


def rollout_features(scene: Scene, library: ForceLibrary) -> FloatArray:
    """The library's features as the trajectory-matching rollouts compute them (casadi).

    The nearest moving neighbour of synchronisation is found in numpy from the scene (as
    :class:`forcefit.terms.Synchronisation` does); everything else is the casadi graph of
    :func:`match_trajectories`. Equals ``library.compute(scene)`` (checked in the tests).

    Parameters
    ----------
    scene : Scene
        Every follower present (finite); ``previous_velocity`` given; ``herder`` given when
        the library needs it.
    library : ForceLibrary
        Built-in terms with smooth zone edges (``width > 0``).

    Returns
    -------
    ndarray of shape (n_batch, n_agents, 2, n_terms)
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a forcefit.terms.Scene, got {type(scene).__name__}")
    _check_rollout_library(library, "rollout_features")
    positions = scene.positions
    B, N, _ = positions.shape
    if not np.isfinite(positions).all():
        raise ValueError("rollout_features needs every follower present (finite positions)")
    velocity = scene.require("previous_velocity", "rollout_features")
    herder = scene.herder if scene.herder is not None else np.zeros((B, 2))
    if library.requires_herder:
        scene.require("herder", "rollout_features")
    moving = scene.moving if scene.moving is not None else np.ones((B, N), dtype=bool)
    sel = _selection(_nearest_moving(positions, moving))
    fn = _RolloutFunctions(library, "rollout_features").features(N).map(B, "serial")
    Fx, Fy = fn(_hstack(positions), _hstack(velocity), _hstack(herder[:, None, :]), _hstack(sel))
    K = len(library)
    fx = np.asarray(Fx).reshape(N, B, K).transpose(1, 0, 2)
    fy = np.asarray(Fy).reshape(N, B, K).transpose(1, 0, 2)
    return np.stack([fx, fy], axis=2)


# ---------------------------------------------------------------------------------------------
# trajectory matching


@dataclass(frozen=True)
class _Windows:
    """The windows of one instance, with everything the rollout reads from the data."""

    instance: str
    ids: tuple[str, ...]
    fps: float
    starts: np.ndarray  # (W,)
    rolled: np.ndarray  # (N,) bool
    positions: FloatArray  # (n_frames, N, 2) followers
    velocity: FloatArray  # (n_frames, N, 2)
    herder: FloatArray  # (n_frames, 2)
    moving: np.ndarray  # (n_frames, N): |v(t)| >= min_speed
    threshold: float  # min_speed


def _instance_windows(
    traj: Trajectories,
    model: ForceModel,
    horizon: int,
    stride: int,
    first: int,
) -> _Windows | None:
    followers = np.asarray(traj.followers, dtype=np.intp)
    ids = tuple(traj.ids[k] for k in followers)
    frames = instance_frames(
        traj, min_speed=model.min_speed, min_displacement=model.min_displacement
    )
    fitted = np.asarray(frames.moving_individuals, dtype=bool)
    has = np.array([model.coefficients(traj.instance, i) is not None for i in ids])
    rolled = fitted & has
    if not rolled.any():
        return None
    positions = traj.positions[:, followers]
    velocity = traj.velocities()[:, followers]
    herder = (
        traj.positions[:, traj.herder] if traj.herder is not None else np.zeros((traj.n_frames, 2))
    )
    with np.errstate(invalid="ignore"):
        moving = np.linalg.norm(velocity, axis=-1) >= float(frames.min_speed)
    T = traj.n_frames
    candidates = np.arange(max(1, first), T - horizon, stride)
    ok = np.isfinite(positions).all(axis=(1, 2)) & np.isfinite(herder).all(axis=1)
    good = [s for s in candidates if ok[s - 1 : s + horizon + 1].all()]
    if not good:
        return None
    return _Windows(
        instance=traj.instance,
        ids=ids,
        fps=float(traj.fps),
        starts=np.asarray(good, dtype=np.intp),
        rolled=rolled,
        positions=positions,
        velocity=velocity,
        herder=herder,
        moving=moving,
        threshold=float(frames.min_speed),
    )


def _collect_windows(
    data: TrajectorySet, model: ForceModel, horizon: int, stride: int
) -> list[_Windows]:
    windows = [_instance_windows(t, model, horizon, stride, 1) for t in data]
    found = [w for w in windows if w is not None]
    if not found:
        raise ValueError(
            f"no window of horizon={horizon} frames fits in the data with a moving follower that "
            "has coefficients (instances too short, or no follower moves)"
        )
    return found


class _ShootingProblem:
    """Window rollouts of all instances as casadi expressions of the free coefficients.

    The nearest-moving-neighbour selections of synchronisation (one (N, N) one-hot matrix per
    window, frame and follower) are parameters of the NLP, so that they can be taken from the
    data or re-evaluated in a numeric rollout at given coefficients without rebuilding it.
    """

    def __init__(
        self,
        windows: list[_Windows],
        model: ForceModel,
        horizon: int,
        free: np.ndarray,
        ridge: float = 0.0,
        free_headings: bool = False,
    ) -> None:
        self.model = model
        self.horizon = horizon
        self.free_headings = bool(free_headings)
        self.K = len(model.terms_)
        self.free = free  # (G, K) bool
        self.n_free = int(free.sum())
        self.functions = _RolloutFunctions(model.library_, "match_trajectories")
        key_index = {k: g for g, k in enumerate(model.groups_)}
        self.c = ca.MX.sym("c", self.n_free)
        # coefficient matrix (G, K) as an expression: free entries symbolic, others fixed
        flat_free = np.flatnonzero(free.reshape(-1))
        scatter = sp.csc_matrix(
            (np.ones(self.n_free), (flat_free, np.arange(self.n_free))),
            shape=(free.size, self.n_free),
        )
        fixed = np.where(free, 0.0, model.coef_).reshape(-1)
        coef_flat = ca.mtimes(ca.DM(scatter), self.c) + ca.DM(fixed)  # row-major (G, K)
        coef = ca.reshape(coef_flat, self.K, len(model.groups_)).T  # (G, K)
        by_shape: dict[tuple[int, float], list[_Windows]] = {}
        for w in windows:
            by_shape.setdefault((len(w.ids), w.fps), []).append(w)
        self.groups: list[dict[str, Any]] = []
        residuals = []
        selections = []
        turns = []
        self.n_residuals = 0
        for (N, fps), group in by_shape.items():
            step = self.functions.step(N, fps)
            n_windows = sum(len(w.starts) for w in group)
            mapped = step.map(f"step_{N}_{n_windows}", "serial", n_windows, [], [])
            picks = []
            C_blocks = []
            for w in group:
                pick = np.zeros((N, len(model.groups_)))
                for n, ident in enumerate(w.ids):
                    if w.rolled[n]:
                        pick[n, key_index[_group_key(model, w.instance, ident)]] = 1.0
                picks.append(np.repeat(pick[None], len(w.starts), axis=0))
                C_blocks.append(ca.repmat(ca.mtimes(ca.DM(pick), coef), 1, len(w.starts)))
            C_all = ca.horzcat(*C_blocks)
            roll = np.concatenate(
                [np.repeat(w.rolled[None].astype(float), len(w.starts), axis=0) for w in group]
            )  # (W, N)
            threshold = np.concatenate(
                [np.full(len(w.starts), w.threshold) for w in group]
            )  # (W,)
            times = [np.add.outer(np.arange(horizon + 1), w.starts) for w in group]  # (H+1, W_i)

            def gather(attr: str, shift: int, group: list[_Windows] = group, times: list = times) -> FloatArray:
                """(H + 1, W, ...) data arrays at frames start + h + shift."""
                return np.concatenate(
                    [getattr(w, attr)[t + shift] for w, t in zip(group, times, strict=True)], axis=1
                )

            data = {
                "positions": gather("positions", 0),  # x(s + h)
                "velocity": gather("velocity", 0),  # v(s + h)
                "previous": gather("velocity", -1),  # v(s + h - 1)
                "moving_before": gather("moving", -1),
                "herder": gather("herder", 0),
            }
            X = _hstack(data["positions"][0])
            V = _hstack(data["previous"][0])
            roll_dm = _hstack(roll[:, :, None])
            mask = _hstack(np.repeat(roll[:, :, None], 2, axis=2))
            if self.free_headings:
                # the heading of each rolled follower's step into the window is a nuisance
                # variable: the window's initial velocity turned by an angle phi (speed kept)
                phi = ca.MX.sym(f"phi_{N}", N, n_windows)
                turns.append(phi)
                V = _turned(V, phi * ca.DM(roll.T), n_windows)
            for h in range(horizon):
                sel = ca.MX.sym(f"sel_{N}_{h}", N, N * n_windows)
                selections.append(sel)
                X, V = mapped(
                    X,
                    V,
                    _hstack(data["herder"][h][:, None, :]),
                    C_all,
                    sel,
                    _hstack(data["positions"][h + 1]),
                    _hstack(data["velocity"][h]),
                    roll_dm,
                )
                residuals.append(ca.vec((X - _hstack(data["positions"][h + 1])) * mask))
                self.n_residuals += int(roll.sum())
            self.groups.append(
                {
                    "N": N,
                    "fps": fps,
                    "n_windows": n_windows,
                    "mapped": mapped,
                    "pick": np.concatenate(picks),  # (W, N, G)
                    "roll": roll,
                    "threshold": threshold,
                    "data": data,
                }
            )
        self.p = ca.vertcat(*[ca.vec(s) for s in selections])
        self.phi = ca.vertcat(*[ca.vec(t) for t in turns]) if turns else ca.MX(0, 1)
        self.n_phi = int(self.phi.shape[0])
        self.x = ca.vertcat(self.c, self.phi)
        self.residual = ca.vertcat(*residuals)
        self.mse = ca.sumsqr(self.residual) / self.n_residuals
        self.loss = ca.Function("loss", [self.x, self.p], [self.mse])
        self.ridge = float(ridge)
        c0 = ca.DM(self.model.coef_[self.free])
        self.objective = self.mse + self.ridge * ca.sumsqr(self.c - c0) / self.n_free
        self.n_windows = sum(len(w.starts) for w in windows)

    # -- the selections of synchronisation ------------------------------------------------------
    def selections_from_data(self) -> FloatArray:
        """Nearest moving neighbours in the observed data at every window frame (flat p)."""
        parts = []
        for g in self.groups:
            d = g["data"]
            for h in range(self.horizon):
                sel = _selection(_nearest_moving(d["positions"][h], d["moving_before"][h]))
                parts.append(np.asarray(ca.vec(_hstack(sel))).ravel())
        return np.concatenate(parts)

    def selections_simulated(self, x: FloatArray) -> tuple[FloatArray, float]:
        """Nearest moving neighbours re-evaluated in a numeric rollout at the variables ``x``,
        as :meth:`forcefit.model.ForceModel.simulate` finds them, and that rollout's MSE."""
        coef = self.coefficients(x)
        parts = []
        total = 0.0
        offset = self.n_free
        for g in self.groups:
            d = g["data"]
            C = np.einsum("wng,gk->wnk", g["pick"], coef)
            roll = g["roll"]
            X = d["positions"][0].copy()
            V = d["previous"][0].copy()
            if self.free_headings:
                n_phi = g["N"] * g["n_windows"]
                phi = np.asarray(x[offset : offset + n_phi]).reshape(g["n_windows"], g["N"])
                offset += n_phi
                phi = phi * roll
                cos, sin = np.cos(phi), np.sin(phi)
                V = np.stack(
                    [cos * V[..., 0] - sin * V[..., 1], sin * V[..., 0] + cos * V[..., 1]], axis=-1
                )
            for h in range(self.horizon):
                moving = np.linalg.norm(V, axis=-1) >= g["threshold"][:, None]
                sel = _selection(_nearest_moving(X, moving))
                parts.append(np.asarray(ca.vec(_hstack(sel))).ravel())
                Xn, Vn = g["mapped"](
                    _hstack(X), _hstack(V), _hstack(d["herder"][h][:, None, :]), _hstack(C),
                    _hstack(sel), _hstack(d["positions"][h + 1]), _hstack(d["velocity"][h]),
                    _hstack(roll[:, :, None]),
                )
                X = _unstack(np.asarray(Xn), g["n_windows"])
                V = _unstack(np.asarray(Vn), g["n_windows"])
                err = (X - d["positions"][h + 1]) * roll[:, :, None]
                total += float(np.sum(err**2))
        return np.concatenate(parts), total / self.n_residuals

    def penalty(self, x: FloatArray) -> float:
        """The ridge term of the objective at the variables ``x``."""
        c = np.asarray(x)[: self.n_free]
        return self.ridge * float(np.sum((c - self.model.coef_[self.free]) ** 2)) / self.n_free

    # -- coefficients ---------------------------------------------------------------------------
    def start(self) -> FloatArray:
        """The variables at the velocity fit (no turn of the window headings)."""
        return np.concatenate([self.model.coef_[self.free], np.zeros(self.n_phi)])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        low = np.concatenate([np.zeros(self.n_free), np.full(self.n_phi, -np.pi)])
        high = np.concatenate([np.full(self.n_free, np.inf), np.full(self.n_phi, np.pi)])
        return low, high

    def coefficients(self, x: FloatArray) -> FloatArray:
        coef = self.model.coef_.copy()
        coef[self.free] = np.maximum(np.asarray(x)[: self.n_free], 0.0)
        return coef

    def solver(
        self, hessian: str, max_iter: int, tol: float, verbose: bool, scale: float
    ) -> ca.Function:
        options: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 5 if verbose else 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(max_iter),
            # the objective scaled to about 1 at the start, so that the tolerances are relative
            "ipopt.obj_scaling_factor": float(scale),
            "ipopt.tol": float(tol),
            # the kinks of max(1, sum g) slow the last digits: stop once the objective has
            # changed by less than 10 tol (relative to the start) for three iterations
            "ipopt.acceptable_tol": 1e-2,
            "ipopt.acceptable_obj_change_tol": 10.0 * float(tol),
            "ipopt.acceptable_iter": 3,
            # the start (the velocity fit) is good: keep IPOPT from pushing it off the bounds
            "ipopt.bound_push": 1e-8,
            "ipopt.bound_frac": 1e-8,
            "ipopt.mu_init": 1e-6,
            "expand": False,
        }
        if hessian == "gauss-newton":
            J = ca.jacobian(self.residual, self.x)
            lam_f = ca.MX.sym("lam_f")
            lam_g = ca.MX.sym("lam_g", 0)
            gram = (2.0 / self.n_residuals) * ca.mtimes(J.T, J)
            ridge = np.concatenate(
                [np.full(self.n_free, 2.0 * self.ridge / self.n_free), np.zeros(self.n_phi)]
            )
            gram = gram + ca.DM(sp.diags(ridge).tocsc())
            H = ca.triu(lam_f * gram)
            options["hess_lag"] = ca.Function("hess_gn", [self.x, self.p, lam_f, lam_g], [H])
        elif hessian == "limited-memory":
            options["ipopt.hessian_approximation"] = "limited-memory"
        nlp = {"x": self.x, "p": self.p, "f": self.objective}
        return ca.nlpsol("shooting", "ipopt", nlp, options)


def _turned(V: Any, phi: Any, n_windows: int) -> Any:
    """Velocities in the map layout (N, 2 W) (columns x_0, y_0, x_1, y_1, ...) turned by the
    angles (N, W)."""
    W = n_windows
    # permutation from (x_0 .. x_{W-1}, y_0 .. y_{W-1}) to the interleaved layout
    rows = np.concatenate([np.arange(W), W + np.arange(W)])
    cols = np.concatenate([2 * np.arange(W), 2 * np.arange(W) + 1])
    P = ca.DM(sp.csc_matrix((np.ones(2 * W), (rows, cols)), shape=(2 * W, 2 * W)))
    split = ca.mtimes(V, P.T)  # (N, 2 W): x block, then y block
    vx, vy = split[:, :W], split[:, W:]
    cos, sin = ca.cos(phi), ca.sin(phi)
    return ca.mtimes(ca.horzcat(cos * vx - sin * vy, sin * vx + cos * vy), P)


def _unstack(array: FloatArray, n_windows: int) -> FloatArray:
    """DM layout (N, W m) back to (W, N, m): the inverse of :func:`_hstack`."""
    N, total = array.shape
    return array.reshape(N, n_windows, total // n_windows).transpose(1, 0, 2)


def _group_key(model: ForceModel, instance: str, individual: str) -> tuple[str, str]:
    if model.grouping == "specific":
        return (str(instance), str(individual))
    if model.grouping == "shared":
        return (ALL, str(individual))
    return (ALL, ALL)


@dataclass(frozen=True)
class TrajectoryMatch:
    """Coefficients re-fitted by :func:`match_trajectories`, and how much they helped in-sample.

    Attributes
    ----------
    model : ForceModel
        A copy of the input model with the trajectory-matched coefficients.
    initial : ForceModel
        The input model (the velocity fit the matching started from).
    coefficients : DataFrame
        Tidy table of the new coefficients, with the starting value beside each (``initial``).
    horizon, stride : int
        Frames per window, and frames between window starts.
    n_windows : int
        Windows over all instances.
    neighbours : {"simulated", "data"}
        Where synchronisation's nearest moving neighbours came from.
    rmse_before, rmse_after : float
        In-sample window RMSE (BL) of the objective at the start and at the result: the root
        mean squared position error over every rolled follower and frame of every window, with
        the fitted window headings when ``free_headings`` (at the start: the observed ones). With
        ``neighbours="simulated"`` and ``free_headings=False`` these are exactly the numbers of
        :func:`window_rmse`.
    simulate_rmse_before, simulate_rmse_after : float
        :func:`window_rmse` of the two models: the same windows started from the data alone and
        rolled by :meth:`forcefit.model.ForceModel.simulate`.
    passes : DataFrame
        One row per IPOPT solve: status, iterations, the NLP's objective RMSE with the
        neighbours it was given, the RMSE with the neighbours re-evaluated at its result, and
        the fraction of (window, frame, follower) whose nearest moving neighbour then changed.
    status : str
        IPOPT's return status of the last solve.
    iterations : int
        IPOPT iterations over all passes.
    setup_seconds, solve_seconds : float
    hessian : str
    """

    model: ForceModel
    initial: ForceModel
    coefficients: pd.DataFrame
    horizon: int
    stride: int
    n_windows: int
    neighbours: str
    rmse_before: float
    rmse_after: float
    simulate_rmse_before: float
    simulate_rmse_after: float
    passes: pd.DataFrame
    status: str
    iterations: int
    setup_seconds: float
    solve_seconds: float
    hessian: str

    def report(self) -> pd.DataFrame:
        """In-sample window RMSE (BL) of the velocity fit and of the matched fit."""
        return pd.DataFrame(
            {
                "evaluation": [f"objective ({self.neighbours} neighbours)", "ForceModel.simulate windows"],
                "rmse_velocity_fit": [self.rmse_before, self.simulate_rmse_before],
                "rmse_matched": [self.rmse_after, self.simulate_rmse_after],
            }
        )


def _check_model(model: Any, what: str) -> ForceModel:
    if not isinstance(model, ForceModel):
        raise TypeError(f"model must be a fitted forcefit.model.ForceModel, got {type(model).__name__}")
    model._check_fitted()
    if model.target != "velocity":
        raise ValueError(f"{what} needs a model of the velocity target, got target={model.target!r}")
    return model


#: a matching window's length or step
_frames = integer(1, kind="a positive integer (frames)")


def _check_horizon(horizon: Any, stride: Any) -> tuple[int, int]:
    """A matching window's length and step in frames (the step defaults to the length)."""
    horizon = _frames(horizon, "horizon")
    return horizon, horizon if stride is None else _frames(stride, "stride")


def match_trajectories(
    data: TrajectorySet | Trajectories | Sequence[Trajectories],
    model: ForceModel,
    horizon: int = 30,
    *,
    stride: int | None = None,
    neighbours: Literal["simulated", "data"] = "simulated",
    passes: int = 2,
    ridge: float = 1e-6,
    free_headings: bool = True,
    hessian: Hessian = "gauss-newton",
    max_iter: int = 30,
    tol: float = 1e-5,
    verbose: bool = False,
) -> TrajectoryMatch:
    """Re-fit a model's coefficients so that rollouts of ``horizon`` frames match the data.

    Multiple shooting with the shooting nodes at the data: every ``stride`` frames a window
    starts from the observed positions and previous velocities of the followers; the followers
    that move in the instance and have coefficients are rolled forward together for ``horizon``
    frames (``x(t + 1) = x(t) + v(t) / fps``, ``v(t) = sum_k c_k F_k(t)`` in the simulated state,
    the herder and the resting followers from the data), and the mean squared position error
    over all windows, frames and rolled followers is minimised over ``c >= 0``, starting from the
    model's coefficients (its velocity fit). The zone radii stay fixed. Coefficients that the
    velocity fit could not identify (their term never acts in the fit's rows) stay fixed.

    Synchronisation's nearest moving neighbour is a discrete choice, fixed within one IPOPT
    solve. With ``neighbours="simulated"`` it is re-evaluated in a rollout at the current
    coefficients (as :meth:`~forcefit.model.ForceModel.simulate` does) before each of up to
    ``passes`` solves, until it no longer changes; the result is the pass with the lowest
    re-evaluated objective (never worse than the start). With ``"data"`` it is taken from the
    observed positions, in one solve.

    Parameters
    ----------
    data : trajectories
        The instances to match (the model's training instances, typically).
    model : ForceModel
        Fitted, velocity target, any grouping; its library's zone terms need smooth edges
        (``width > 0``).
    horizon : int, default 30
        Frames per window (30 is one second at 30 fps).
    stride : int, optional
        Frames between window starts; ``horizon`` by default (windows side by side).
    neighbours : {"simulated", "data"}, default "simulated"
    passes : int, default 2
        Most solves with re-evaluated neighbours.
    free_headings : bool, default True
        Make the heading of each rolled follower's step into each window a nuisance variable
        (the observed initial velocity turned by a fitted angle in [-pi, pi]; the speed and
        the positions stay the data's). The observed heading is a difference of two noisy
        positions; with it fixed, the coefficients learn to correct its noise (see the module
        docstring). Only the coefficients are kept. ``False`` starts every window from the data
        alone.
    ridge : float, default 1e-6
        Weight of the penalty ``ridge * mean((c - c_start)^2)`` (BL^2 per squared coefficient)
        that ties the coefficients to the velocity fit. The default only pins the directions the
        windows do not determine (a term that never acts in them would otherwise drift under
        IPOPT's barrier); larger values trade in-sample fit for stability.
    hessian : {"gauss-newton", "exact", "limited-memory"}, default "gauss-newton"
        What IPOPT uses as the Hessian (see the module docstring).
    max_iter : int, default 30
        IPOPT iterations per solve; a solve that stops there is kept only if it improved (the
        Gauss-Newton steps gain less than 1 % of the objective after about ten iterations on
        the default synthetic harem).
    tol : float, default 1e-5
        IPOPT's tolerance, relative to the starting objective. It also stops (status
        ``Solved_To_Acceptable_Level``) once the objective has changed by less than ``10 tol``
        of the starting objective for three iterations.
    verbose : bool
        Print IPOPT's iterations.

    Returns
    -------
    TrajectoryMatch

    Raises
    ------
    SolverError
        When IPOPT fails; the message carries its status.
    """
    model = _check_model(model, "match_trajectories")
    horizon, stride = _check_horizon(horizon, stride)
    one_of(("gauss-newton", "exact", "limited-memory"))(hessian, "hessian")
    one_of(("simulated", "data"))(neighbours, "neighbours")
    non_negative_number(ridge, "ridge")
    positive_int(passes, "passes")
    positive_int(max_iter, "max_iter")
    data = as_trajectory_set(data)
    library = model.library_
    _check_rollout_library(library, "match_trajectories")
    library.check_data(data)
    t0 = time.perf_counter()
    windows = _collect_windows(data, model, horizon, stride)
    used = np.zeros(len(model.groups_), dtype=bool)
    key_index = {k: g for g, k in enumerate(model.groups_)}
    for w in windows:
        for n, ident in enumerate(w.ids):
            if w.rolled[n]:
                used[key_index[_group_key(model, w.instance, ident)]] = True
    free = used[:, None] & np.asarray(model.identified_, dtype=bool)
    if not free.any():
        raise ValueError("no coefficient of the model acts in these windows")
    problem = _ShootingProblem(windows, model, horizon, free, ridge, free_headings)
    lbx, ubx = problem.bounds()
    x = problem.start()
    if neighbours == "simulated":
        p, before = problem.selections_simulated(x)
    else:
        p = problem.selections_from_data()
        before = float(problem.loss(x, p))
    if not (math.isfinite(before) and before > 0):
        raise ValueError(
            f"the rollouts of the starting model give a window MSE of {before}; nothing to match"
        )
    solver = problem.solver(hessian, int(max_iter), float(tol), verbose, 1.0 / before)
    setup = time.perf_counter() - t0
    # the pass kept is the one with the lowest objective (mse + ridge) with re-evaluated
    # neighbours; at the start the ridge term is 0
    best_x, best_f, best_mse = x, before, before
    records = []
    iterations = 0
    status = "not run"
    t1 = time.perf_counter()
    for k in range(passes if neighbours == "simulated" else 1):
        result = solver(x0=x, p=p, lbx=lbx, ubx=ubx)
        stats = solver.stats()
        status = str(stats["return_status"])
        iterations += int(stats["iter_count"])
        x_new = np.asarray(result["x"], dtype=float).ravel()
        f_nlp = float(result["f"])
        if status not in CONVERGED and status != "Maximum_Iterations_Exceeded":
            raise SolverError(f"IPOPT failed in trajectory matching (pass {k}): {status}")
        if not (np.isfinite(x_new).all() and math.isfinite(f_nlp)):
            raise SolverError(f"IPOPT returned non-finite coefficients (pass {k}, status {status})")
        x = np.clip(x_new, lbx, ubx)
        penalty = problem.penalty(x)
        if neighbours == "simulated":
            p_new, mse = problem.selections_simulated(x)
            changed = _changed_rows(problem, p, p_new)
        else:
            p_new, mse, changed = p, float(problem.loss(x, p)), 0.0
        records.append(
            {
                "pass": k,
                "status": status,
                "iterations": int(stats["iter_count"]),
                "rmse_nlp": math.sqrt(max(f_nlp - penalty, 0.0)),
                "rmse_reevaluated": math.sqrt(mse),
                "penalty": penalty,
                "changed_neighbours": changed,
            }
        )
        if mse + penalty < best_f:
            best_x, best_f, best_mse = x, mse + penalty, mse
        if np.array_equal(p_new, p):
            break
        p = p_new
    solve_seconds = time.perf_counter() - t1
    if not best_f < before and status not in CONVERGED:
        raise SolverError(f"IPOPT stopped ({status}) without improving the starting objective")
    matched = copy.deepcopy(model)
    matched.coef_ = problem.coefficients(best_x)
    matched.status_ = [f"trajectory-matched ({status})"] * len(matched.groups_)
    table = matched.coefficients_
    table["initial"] = model.coef_.reshape(-1)
    return TrajectoryMatch(
        model=matched,
        initial=model,
        coefficients=table,
        horizon=horizon,
        stride=stride,
        n_windows=problem.n_windows,
        neighbours=neighbours,
        rmse_before=math.sqrt(before),
        rmse_after=math.sqrt(best_mse),
        simulate_rmse_before=window_rmse(model, data, horizon, stride=stride),
        simulate_rmse_after=window_rmse(matched, data, horizon, stride=stride),
        passes=pd.DataFrame(records),
        status=status,
        iterations=iterations,
        setup_seconds=setup,
        solve_seconds=solve_seconds,
        hessian=hessian,
    )


def _changed_rows(problem: _ShootingProblem, old: FloatArray, new: FloatArray) -> float:
    """Fraction of (window, frame, follower) whose nearest moving neighbour differs."""
    changed = 0
    rows = 0
    offset = 0
    for g in problem.groups:
        N, W = g["N"], g["n_windows"]
        size = N * N * W
        for _ in range(problem.horizon):
            # vec() of an (N, N W) matrix is column-major: entry (i, w N + j) at (w N + j) N + i
            a = old[offset : offset + size].reshape(W, N, N)  # [w, j, i]
            b = new[offset : offset + size].reshape(W, N, N)
            changed += int(np.any(a != b, axis=1).sum())
            rows += W * N
            offset += size
    return changed / rows


# ---------------------------------------------------------------------------------------------
# evaluation


def rollout_errors(
    model: ForceModel, data: TrajectorySet | Trajectories | Sequence[Trajectories]
) -> pd.DataFrame:
    """Rollout RMSE (eq. 4.8, mean over time) of every follower that moves in each instance.

    Each instance is rolled from its first frame by :meth:`forcefit.model.ForceModel.simulate`,
    which moves the followers that move in it (``min_displacement``) and have coefficients and
    replays the others from the data.

    Parameters
    ----------
    model : ForceModel
        Fitted; for held-out instances use the shared (or pooled) grouping.
    data : trajectories

    Returns
    -------
    DataFrame
        Columns instance, individual, rmse (BL).
    """
    model = _check_model(model, "rollout_errors")
    data = as_trajectory_set(data)
    rows = []
    for rollout in model.simulate(data):
        errors = rollout.rmse()
        for n, ident in enumerate(rollout.ids):
            if rollout.rolled[n]:
                rows.append((rollout.instance, ident, float(errors[n])))
    if not rows:
        raise ValueError("no moving follower in these data has coefficients in the model")
    return pd.DataFrame(rows, columns=["instance", "individual", "rmse"])


def window_rmse(
    model: ForceModel,
    data: TrajectorySet | Trajectories | Sequence[Trajectories],
    horizon: int = 30,
    *,
    stride: int | None = None,
) -> float:
    """RMSE (BL) of rollouts of ``horizon`` frames started from the data every ``stride`` frames.

    The windows of :func:`match_trajectories`, rolled by :meth:`forcefit.model.ForceModel.simulate`
    (all windows at once): the root mean squared position error over every rolled follower (one
    that moves in its instance and has coefficients) and every frame after each window's start.

    Parameters
    ----------
    model : ForceModel
    data : trajectories
    horizon : int, default 30
    stride : int, optional
        ``horizon`` by default.

    Returns
    -------
    float
    """
    model = _check_model(model, "window_rmse")
    horizon, stride = _check_horizon(horizon, stride)
    data = as_trajectory_set(data)
    windows = _collect_windows(data, model, horizon, stride)
    by_instance = {t.instance: t for t in data}
    pieces = []
    records = []
    for w in windows:
        traj = by_instance[w.instance]
        for s in w.starts:
            label = f"{w.instance}@{int(s)}"
            piece = traj.select(frames=slice(int(s) - 1, int(s) + horizon + 1)).replace(instance=label)
            pieces.append(piece)
            for n, ident in enumerate(w.ids):
                if w.rolled[n]:
                    c = model.coefficients(w.instance, ident)
                    for term, value in zip(model.terms_, c, strict=True):  # type: ignore[arg-type]
                        records.append((label, ident, term, float(value)))
    table = pd.DataFrame(records, columns=["instance", "individual", "term", "value"])
    # every follower in the table is rolled: who moves was decided on the whole instance
    windowed = ForceModel.from_coefficients(
        table, library=model.library_, min_speed=model.min_speed, min_displacement=0.0
    )
    total = 0.0
    count = 0
    for rollout in windowed.simulate(TrajectorySet(pieces)):
        err = rollout.simulated[2:, rollout.rolled] - rollout.observed[2:, rollout.rolled]
        total += float(np.sum(err**2))
        count += err.shape[0] * err.shape[1]
    return math.sqrt(total / count)


__all__ = [
    "TrajectoryMatch",
    "match_trajectories",
    "rollout_errors",
    "rollout_features",
    "window_rmse",
]
