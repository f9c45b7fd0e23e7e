"""Radius search over blocks of data: every candidate term evaluated once, column subsets fitted.

A force library's zone radii (and any other term parameters) are chosen by cross-validation
over blocks of data (herding instances, or contiguous blocks of one recording made by
:func:`forcefit.splitters.contiguous_blocks`). A grid of radii has many candidate libraries but
few distinct terms: the 256 combinations of four repulsion, four attraction, four
synchronisation and four wall radii hold 4 + 16 + 4 + 4 terms. Fitting each candidate with
:class:`~forcefit.model.ForceModel` would evaluate every term once per candidate;
:class:`RadiusSearch` evaluates every distinct term once per block through
:meth:`forcefit.library.ForceLibrary.design` (:class:`BlockDesigns` keeps the columns), and a
candidate's design is then a choice of columns. Its fits are ForceModel's: the same rows, the
``min_activity`` rule (:func:`forcefit.model.inactive_terms`) and one
:func:`forcefit.regressors.solve_many` call for every candidate and group of a training set.
Heading fits are the linear (``"perpendicular"``) fit; :meth:`RadiusSearch.model` refits the
chosen candidate with ForceModel and its ``heading_loss``.

Candidates are scored by the one-step directional error (thesis eq. 4.9) on the held-out
blocks; :func:`nested_cross_validation` then judges the whole choice, radii chosen without the
block that scores them, against a baseline (inertia alone) fitted the same way::

    designs = BlockDesigns(blocks, min_speed=0.5)
    grid = tie_parameters(
        {"repulsion__radius": [0.5, 1.0, 2.0], "attraction__outer": [3.0, 5.0, 8.0]},
        {"attraction__inner": "repulsion__radius"},
    )
    search = RadiusSearch(designs, library, grid, target="heading", groupings=("pooled",))
    table = search.cross_validate()              # one row per candidate and grouping
    params, grouping = search.best(table)
    nested = nested_cross_validation(search)      # held-out error of the whole procedure

The library may be a function of the training data (``library(train) -> ForceLibrary``), for
terms whose parameters are estimated from the data, such as the arena's wall
(:func:`forcefit.arena.estimate_arena`): it is called once per training set.

A block's rows are those ForceModel fits: moving frames of moving followers where the reference
term (inertia) and the target are defined; a candidate uses the rows where all its terms are.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from forcefit._typing import FloatArray, IntArray
from forcefit.data import Trajectories, TrajectorySet
from forcefit.library import ForceLibrary, as_trajectory_set
from forcefit.metrics import directional_error
from forcefit.model import ForceModel, inactive_terms
from forcefit.preprocess import moving_mask
from forcefit.regressors import NonNegativeLeastSquares, NonNegativeLinearModel, solve_many
from forcefit.splitters import ContiguousBlocks
from forcefit.terms import ForceTerm, Inertia
from forcefit.validation import non_negative_number

__all__ = [
    "BlockDesigns",
    "CandidateFit",
    "NestedCrossValidation",
    "RadiusSearch",
    "held_out_errors",
    "nested_cross_validation",
]

LibrarySource = ForceLibrary | Callable[[TrajectorySet], ForceLibrary]
TermKey = tuple[Any, ...]


def _key(term: ForceTerm) -> TermKey:
    """What a term's feature depends on: its class and parameters (not its name)."""
    params = sorted(term.parameters.items())
    return (type(term), *((k, v if isinstance(v, Hashable) else repr(v)) for k, v in params))


def _apply(library: ForceLibrary, params: Mapping[str, Any]) -> ForceLibrary:
    """``library.set_params(**params)``, each term's parameters set (and checked) together."""
    by_term: dict[str, dict[str, Any]] = {}
    for key, value in params.items():
        name, _, sub = key.partition("__")
        if sub:
            by_term.setdefault(name, {})[sub] = value
        else:
            library.set_params(**{key: value})
    for name, sub in by_term.items():
        if name not in library:
            raise ValueError(
                f"invalid parameter {name}__...: the library's terms are {list(library.names)}"
            )
        library[name].set_params(**sub)
    return library


def _renamed(term: ForceTerm, name: str) -> ForceTerm:
    return _copied(term).set_params(name=name)


def _copied(term: ForceTerm) -> ForceTerm:
    """A new term with the same parameters (scikit-learn's clone of an estimator)."""
    return type(term)(**term.get_params())


def _copy_library(library: ForceLibrary) -> ForceLibrary:
    return ForceLibrary([_copied(t) for t in library])


@dataclass
class _Columns:
    """One block's design columns for one target, aligned on the rows of the reference term."""

    keys: pd.MultiIndex  # (instance, frame, agent) of every row state
    per_state: int  # design rows per state: 2 (velocity: x and y) or 1 (heading)
    y: FloatArray  # (n_rows,)
    agent: np.ndarray  # (n_rows,)
    index: dict[TermKey, int] = field(default_factory=dict)
    values: list[FloatArray] = field(default_factory=list)  # (n_rows,) each, NaN where undefined


class BlockDesigns:
    """Design columns of force terms on blocks of data, every term evaluated once per block.

    Parameters
    ----------
    blocks : sequence of TrajectorySet or Trajectories
        The blocks (at least 2); a block may hold several instances (pieces of a recording).
    reference : ForceTerm, optional
        The term every candidate library holds, whose coefficient is 1 in heading fits;
        default :class:`~forcefit.terms.Inertia`. Its rows are every block's rows.
    min_speed : float, optional
        As for :meth:`forcefit.library.ForceLibrary.design`.
    min_displacement : float, default 2.0
        As for :meth:`forcefit.library.ForceLibrary.design`.
    """

    def __init__(
        self,
        blocks: Sequence[TrajectorySet | Trajectories],
        *,
        reference: ForceTerm | None = None,
        min_speed: float | None = None,
        min_displacement: float = 2.0,
    ) -> None:
        if isinstance(blocks, TrajectorySet | Trajectories) or not isinstance(blocks, Sequence):
            raise TypeError(
                "blocks must be a list of TrajectorySet (one per block), got "
                f"{type(blocks).__name__}"
            )
        self.blocks = [as_trajectory_set(b, f"blocks[{k}]") for k, b in enumerate(blocks)]
        if len(self.blocks) < 2:
            raise ValueError(f"blocks must hold at least 2 blocks, got {len(self.blocks)}")
        self.reference = Inertia() if reference is None else reference
        if not isinstance(self.reference, ForceTerm):
            raise TypeError(f"reference must be a ForceTerm, got {type(self.reference).__name__}")
        self.min_speed = min_speed
        self.min_displacement = min_displacement
        self._columns: dict[tuple[int, str], _Columns] = {}

    @property
    def n_blocks(self) -> int:
        return len(self.blocks)

    def data(self, blocks: Sequence[int]) -> TrajectorySet:
        """The instances of ``blocks``, in that order."""
        return TrajectorySet([t for k in blocks for t in self.blocks[k]])

    def _design(self, block: int, terms: Sequence[ForceTerm], target: str) -> Any:
        library = ForceLibrary([_renamed(self.reference, "reference"), *terms])
        try:
            return library.design(
                self.blocks[block],
                target,  # type: ignore[arg-type]
                reference="reference",
                min_speed=self.min_speed,
                min_displacement=self.min_displacement,
            )
        except ValueError as error:
            raise ValueError(f"block {block}: {error}") from None

    def _base(self, block: int, target: str) -> _Columns:
        if (block, target) not in self._columns:
            # the heading target needs a term besides the reference: its twin, with its rows
            twin = [_renamed(self.reference, "twin")] if target == "heading" else []
            design = self._design(block, twin, target)
            per_state = 2 if target == "velocity" else 1
            keys = pd.MultiIndex.from_arrays(
                [a[::per_state] for a in (design.instance, design.frame, design.agent)]
            )
            columns = _Columns(keys, per_state, design.y, design.agent)
            if target == "velocity":
                columns.index[_key(self.reference)] = 0
                columns.values.append(design.X[:, 0])
            self._columns[block, target] = columns
        return self._columns[block, target]

    def columns(
        self,
        block: int,
        target: str,
        terms: Sequence[ForceTerm],
        keys: Sequence[TermKey] | None = None,
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """The design columns of ``terms`` on a block, evaluating those not evaluated yet.

        Parameters
        ----------
        block : int
        target : {"velocity", "heading"}
        terms : sequence of ForceTerm
            For the heading target, not the reference (it is the target there).
        keys : sequence, optional
            The terms' identities (class and parameters), when the caller has them.

        Returns
        -------
        X : ndarray of shape (n_rows, n_terms)
            NaN where a term is undefined (the rows are the reference term's).
        y : ndarray of shape (n_rows,)
        agent : ndarray of shape (n_rows,)
            The agent id of every row.
        """
        if target not in ("velocity", "heading"):
            raise ValueError(f"target must be 'velocity' or 'heading', got {target!r}")
        base = self._base(block, target)
        keys = [_key(t) for t in terms] if keys is None else list(keys)
        missing: dict[TermKey, ForceTerm] = {}
        for term, key in zip(terms, keys, strict=True):
            if key not in base.index and key not in missing:
                missing[key] = term
        if missing:
            named = [_renamed(t, f"term{j}") for j, t in enumerate(missing.values())]
            design = self._design(block, named, target)
            per = base.per_state
            states = pd.MultiIndex.from_arrays(
                [a[::per] for a in (design.instance, design.frame, design.agent)]
            )
            at = base.keys.get_indexer(states)  # the new rows are some of the reference's
            offset = 1 if target == "velocity" else 0  # the velocity design keeps the reference
            for j, key in enumerate(missing):
                column = np.full((len(base.keys), per), np.nan)
                column[at] = design.X[:, offset + j].reshape(-1, per)
                base.index[key] = len(base.values)
                base.values.append(column.reshape(-1))
        X = np.column_stack([base.values[base.index[k]] for k in keys])
        return X, base.y, base.agent


@dataclass(frozen=True)
class _Candidates:
    """The candidate libraries of one training set and their columns."""

    libraries: list[ForceLibrary | None]  # None: the grid point makes no valid library
    terms: list[ForceTerm]  # every distinct term, in order of first appearance
    keys: list[TermKey]  # their identities
    columns: IntArray  # (n_candidates, n_terms): each candidate's terms in ``terms``
    reference: IntArray  # (n_candidates,): position of the reference in the candidate
    names: tuple[str, ...]  # the candidates' term names


@dataclass(frozen=True)
class CandidateFit:
    """Coefficients of every candidate fitted on one training set (see :meth:`RadiusSearch.fit`).

    Attributes
    ----------
    train : tuple of int
        The training blocks.
    grouping : {"shared", "pooled"}
    groups : tuple of str
        The individuals (``"shared"``) or ``("*",)`` (``"pooled"``).
    coef : ndarray of shape (n_candidates, n_groups, n_terms)
        In the candidates' term order; NaN for an individual without rows, and for a candidate
        that is not a valid library or has a term that never acts in the training rows
        (ForceModel refuses such a singular design).
    """

    train: tuple[int, ...]
    grouping: str
    groups: tuple[str, ...]
    coef: FloatArray
    candidates: _Candidates = field(repr=False)


def _param_grid(param_grid: Any) -> list[dict[str, Any]]:
    """Every grid point, sub-grid by sub-grid, the last key varying fastest."""
    grids = [param_grid] if isinstance(param_grid, Mapping) else param_grid
    if not isinstance(grids, Sequence) or not grids:
        raise TypeError(
            "param_grid must be a dict of parameter -> values or a non-empty list of them, got "
            f"{type(param_grid).__name__}"
        )
    points = []
    for grid in grids:
        if not isinstance(grid, Mapping):
            raise TypeError(f"param_grid must hold dicts, got {type(grid).__name__}")
        for name, values in grid.items():
            if isinstance(values, str) or not isinstance(values, Sequence | np.ndarray):
                raise TypeError(f"param_grid[{name!r}] must be a list of values, got {values!r}")
        names = list(grid)
        for values in itertools.product(*(list(grid[n]) for n in names)):
            points.append(dict(zip(names, values, strict=True)))
    return points


def _plain_least_squares(regressor: NonNegativeLinearModel) -> bool:
    """Whether the regressor's objective is the plain residual sum of squares (no penalty
    scaled by the rows, no intercept), which a block's compressed factor gives exactly."""
    return type(regressor) is NonNegativeLeastSquares and not regressor.fit_intercept


def _compressed(X: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(R[:, :-1], R[:, -1])`` for the triangular factor R of ``[X y]``: the same residual
    sum of squares as ``(X, y)`` for every coefficient vector, on K + 1 rows."""
    R = np.linalg.qr(np.column_stack([X, y]), mode="r")
    return np.ascontiguousarray(R[:, :-1]), np.ascontiguousarray(R[:, -1])


class RadiusSearch:
    """Choose a library's parameters (zone radii) by leave-one-block-out directional error.

    Parameters
    ----------
    designs : BlockDesigns
        The blocks, with the columns already evaluated (several searches may share one).
    library : ForceLibrary or callable
        The library whose parameters are searched, or ``library(train) -> ForceLibrary``, a
        function of the training data (a TrajectorySet), for terms estimated from it. Every
        candidate holds the ``designs.reference`` term.
    param_grid : dict or list of dict
        ``<term>__<param>`` names (:meth:`~forcefit.library.ForceLibrary.set_params`) to lists
        of values, as for :class:`~sklearn.model_selection.GridSearchCV`; a list of dicts is a
        union of sub-grids (:func:`forcefit.selection.tie_parameters` makes one). Candidates are
        taken in grid order (the last key varies fastest); a point that makes an invalid term
        (an attraction zone with ``inner >= outer``) is left out.
    target : {"velocity", "heading"}, default "velocity"
    groupings : tuple of {"shared", "pooled"}, default ("shared",)
        The groupings searched along with the parameters.
    min_activity : float, default 0.01
        As for :class:`~forcefit.model.ForceModel`.
    regressor : NonNegativeLinearModel, optional
        Default :class:`~forcefit.regressors.NonNegativeLeastSquares`.
    cv : splitter, optional
        Splits a list of blocks given as ``groups``; default ``ContiguousBlocks(n_blocks=None)``,
        every block held out in turn.
    """

    def __init__(
        self,
        designs: BlockDesigns,
        library: LibrarySource,
        param_grid: Mapping[str, Sequence[Any]] | Sequence[Mapping[str, Sequence[Any]]],
        *,
        target: str = "velocity",
        groupings: Sequence[str] = ("shared",),
        min_activity: float = 0.01,
        regressor: NonNegativeLinearModel | None = None,
        cv: Any = None,
    ) -> None:
        if not isinstance(designs, BlockDesigns):
            raise TypeError(f"designs must be a BlockDesigns, got {type(designs).__name__}")
        if not (isinstance(library, ForceLibrary) or callable(library)):
            raise TypeError(
                "library must be a ForceLibrary or a function of the training data returning "
                f"one, got {type(library).__name__}"
            )
        if target not in ("velocity", "heading"):
            raise ValueError(f"target must be 'velocity' or 'heading', got {target!r}")
        groupings = tuple(groupings) if not isinstance(groupings, str) else (groupings,)
        if not groupings or any(g not in ("shared", "pooled") for g in groupings):
            raise ValueError(
                f"groupings must be a non-empty tuple of 'shared' and/or 'pooled', got {groupings!r}"
            )
        non_negative_number(min_activity, "min_activity")
        if regressor is not None and not isinstance(regressor, NonNegativeLinearModel):
            raise TypeError(
                f"regressor must be a forcefit non-negative regressor, got {type(regressor).__name__}"
            )
        self.designs = designs
        self.library = library
        self.params = _param_grid(param_grid)
        self.target = target
        self.groupings = groupings
        self.min_activity = float(min_activity)
        self.regressor = regressor
        self.cv = ContiguousBlocks(n_blocks=None) if cv is None else cv
        self._candidates: dict[tuple[int, ...], _Candidates] = {}
        self._fits: dict[tuple[tuple[int, ...], str], CandidateFit] = {}

    # -- candidates -------------------------------------------------------------------------------
    def base_library(self, train: Sequence[int]) -> ForceLibrary:
        """The library of fits on the blocks ``train`` (before the grid's parameters)."""
        if isinstance(self.library, ForceLibrary):
            return self.library
        library = self.library(self.designs.data(train))
        if not isinstance(library, ForceLibrary):
            raise TypeError(f"library(train) must return a ForceLibrary, got {type(library).__name__}")
        return library

    def candidates(self, train: Sequence[int]) -> _Candidates:
        """Every grid point's library for the training blocks ``train`` (cached)."""
        key = tuple(train) if not isinstance(self.library, ForceLibrary) else ()
        if key in self._candidates:
            return self._candidates[key]
        base = self.base_library(train)
        reference = _key(self.designs.reference)
        libraries: list[ForceLibrary | None] = []
        first_error = None
        for params in self.params:
            library = _copy_library(base)
            try:
                _apply(library, params)
            except ValueError as error:
                first_error = first_error or error
                library = None
            libraries.append(library)
        valid = [lib for lib in libraries if lib is not None]
        if not valid:
            raise ValueError(f"no point of param_grid makes a valid library: {first_error}")
        names = valid[0].names
        terms: dict[TermKey, ForceTerm] = {}
        columns, positions = [], []
        for library in libraries:
            if library is None:  # stands in the arrays as the first valid candidate
                library = valid[0]
            if library.names != names:
                raise ValueError(
                    f"every candidate must have the terms {list(names)}, got {list(library.names)}"
                )
            keys = [_key(t) for t in library.terms]
            if reference not in keys:
                raise ValueError(
                    f"every candidate must hold the reference term {self.designs.reference!r}; "
                    f"{library!r} does not"
                )
            for k, t in zip(keys, library.terms, strict=True):
                terms.setdefault(k, t)
            order = list(terms)
            columns.append([order.index(k) for k in keys])
            positions.append(keys.index(reference))
        candidates = _Candidates(
            libraries,
            list(terms.values()),
            list(terms),
            np.array(columns),
            np.array(positions),
            names,
        )
        self._candidates[key] = candidates
        return candidates

    # -- fits -------------------------------------------------------------------------------------
    def fit(self, train: Sequence[int], grouping: str) -> CandidateFit:
        """Fit every candidate to the blocks ``train``, as ForceModel fits it (cached).

        Parameters
        ----------
        train : sequence of int
        grouping : {"shared", "pooled"}

        Returns
        -------
        CandidateFit
        """
        train = tuple(int(k) for k in train)
        if (train, grouping) in self._fits:
            return self._fits[train, grouping]
        if grouping not in ("shared", "pooled"):
            raise ValueError(f"grouping must be 'shared' or 'pooled', got {grouping!r}")
        cand = self.candidates(train)
        heading = self.target == "heading"
        n_cand, n_terms = cand.columns.shape
        if heading:  # the reference is the target, not a column
            fitted = np.array(
                [np.delete(c, r) for c, r in zip(cand.columns, cand.reference, strict=True)]
            )
        else:
            fitted = cand.columns
        used = sorted(set(fitted.ravel().tolist()))
        local = {u: j for j, u in enumerate(used)}
        fitted = np.vectorize(local.get, otypes=[np.intp])(fitted)
        parts = [
            self.designs.columns(
                b, self.target, [cand.terms[u] for u in used], [cand.keys[u] for u in used]
            )
            for b in train
        ]
        X = np.concatenate([p[0] for p in parts])
        y = np.concatenate([p[1] for p in parts])
        agent = np.concatenate([p[2] for p in parts])
        if grouping == "shared":
            codes, labels = pd.factorize(agent)  # the individuals in order of first appearance
            groups = tuple(str(a) for a in labels)
        else:
            codes, groups = np.zeros(len(y), dtype=np.intp), ("*",)
        rows = [np.flatnonzero(codes == g) for g in range(len(groups))]
        finite = np.isfinite(X)
        every_finite = bool(finite.all())
        regressor = NonNegativeLeastSquares() if self.regressor is None else self.regressor
        if every_finite:  # every candidate has all rows: the rules per column, once
            acts = (X != 0.0).any(axis=0)
            by_group = [(X[r], y[r]) for r in rows]
            weak_by_group = [inactive_terms(X_g, self.min_activity) for X_g, _ in by_group]
            if _plain_least_squares(regressor):
                # ||X_S c - y|| = ||R[:, S] c - R[:, -1]|| for R of [X y]: each group's rows are
                # compressed once, and every candidate is fitted on its columns of R
                by_group = [_compressed(X_g, y_g) for X_g, y_g in by_group]
        # one block per candidate and group; identical blocks (the same columns, the same weak
        # ones zeroed) are solved once: ``members`` lists the (candidate, group) of each block
        blocks: list[tuple[FloatArray, FloatArray]] = []
        members: list[list[tuple[int, int]]] = []
        seen: dict[tuple[int, ...], int] = {}
        for c, library in enumerate(cand.libraries):
            cols = fitted[c]
            if library is None:
                continue
            valid = None if every_finite else finite[:, cols].all(axis=1)
            acting = acts[cols] if valid is None else (X[valid][:, cols] != 0.0).any(axis=0)
            if not acting.all():
                continue  # a term that never acts: ForceModel refuses the singular design
            for g, r in enumerate(rows):
                if valid is None:
                    weak = weak_by_group[g][cols]
                    key = (g, *np.where(weak, -1, cols).tolist())
                    if key in seen:
                        members[seen[key]].append((c, g))
                        continue
                    seen[key] = len(blocks)
                    X_b, y_b = by_group[g][0][:, cols], by_group[g][1]
                else:
                    r = r[valid[r]]
                    X_b, y_b = X[np.ix_(r, cols)], y[r]
                    weak = inactive_terms(X_b, self.min_activity)
                if len(y_b) == 0:
                    continue
                if weak.any():
                    X_b[:, weak] = 0.0
                blocks.append((X_b, y_b))
                members.append([(c, g)])
        coef = np.full((n_cand, len(groups), n_terms), np.nan)
        if blocks:
            # the blocks are columns of checked designs (finite, 2-d floats)
            result = solve_many(regressor, blocks, zero_columns="drop", check_input=False)
            solved = result.coef
            # a term at 0 takes no part in the optimum, but the solver's rounding of the others
            # still depends on its column: refitted without it, candidates that differ only in
            # terms at 0 (the same model) get the same coefficients and errors exactly
            idle = (solved == 0.0) & ~result.dropped
            again: dict[tuple[int, ...], list[int]] = {}  # the same reduced problem once
            for i in np.flatnonzero(idle.any(axis=1)):
                blocks[i][0][:, idle[i]] = 0.0
                c, g = members[i][0]
                kept = np.where(idle[i] | result.dropped[i], -1, fitted[c])
                again.setdefault((g, *kept.tolist()), []).append(int(i))
            if again:
                refit = [blocks[same[0]] for same in again.values()]
                coef_again = solve_many(regressor, refit, zero_columns="drop", check_input=False).coef
                for same, value in zip(again.values(), coef_again, strict=True):
                    solved[same] = value
            block = np.array([i for i, m in enumerate(members) for _ in m], dtype=np.intp)
            pairs = list(itertools.chain.from_iterable(members))
            c_idx, g_idx = (np.array(v, dtype=np.intp) for v in zip(*pairs, strict=True))
            solved = solved[block]
            if heading:
                full = np.empty((len(block), n_terms))
                free = np.ones((len(block), n_terms), dtype=bool)
                free[np.arange(len(block)), cand.reference[c_idx]] = False
                full[free] = solved.reshape(-1)
                full[~free] = 1.0
                solved = full
            coef[c_idx, g_idx] = solved
        fit = CandidateFit(train, grouping, groups, coef, cand)
        self._fits[train, grouping] = fit
        return fit

    def errors(self, fit: CandidateFit, block: int) -> FloatArray:
        """One-step directional error (eq. 4.9) of every candidate of ``fit`` on a block's rows.

        Returns
        -------
        ndarray of shape (n_candidates, n_rows)
            Over the block's velocity rows (moving frames of moving individuals); NaN where a
            candidate does not predict (no coefficients for the individual, a term undefined).
        """
        cand = fit.candidates
        used = sorted(set(cand.columns.ravel().tolist()))
        local = {u: j for j, u in enumerate(used)}
        columns = np.vectorize(local.get, otypes=[np.intp])(cand.columns)
        X, y, agent = self.designs.columns(
            block, "velocity", [cand.terms[u] for u in used], [cand.keys[u] for u in used]
        )
        m = len(y) // 2
        features = X.reshape(m, 2, len(used))
        defined = np.isfinite(features).all(axis=1)  # (m, n_used)
        filled = np.where(np.isfinite(X), X, 0.0)
        n_cand, n_groups, _ = fit.coef.shape
        # the coefficients as weights of all the block's columns: (n_used, n_cand * n_groups)
        weights = np.zeros((len(used), n_cand, n_groups))
        r = np.arange(n_cand)[:, None, None]
        g = np.arange(n_groups)[None, :, None]
        weights[columns[:, None, :], r, g] = fit.coef
        every = filled @ weights.reshape(len(used), -1)
        every = every.reshape(m, 2, n_cand, n_groups)
        if fit.grouping == "pooled":
            group = np.zeros(m, dtype=np.intp)
            known = np.ones(m, dtype=bool)
        else:
            lookup = {a: k for k, a in enumerate(fit.groups)}
            group = np.array([lookup.get(str(a), -1) for a in agent[::2]], dtype=np.intp)
            known = group >= 0
        predicted = every[np.arange(m), :, :, np.maximum(group, 0)].transpose(2, 0, 1)
        usable = known[None, :] & defined[:, columns].all(axis=2).T  # (n_cand, m)
        predicted = np.where(usable[..., None], predicted, np.nan)
        observed = y.reshape(m, 2)
        return directional_error(predicted, np.broadcast_to(observed, predicted.shape))

    def cross_validate(self, blocks: Sequence[int] | None = None) -> pd.DataFrame:
        """Held-out directional error of every candidate and grouping over ``blocks``.

        Each held-out block is scored by the fits of the other blocks (``cv``). A candidate's
        error is the mean over all its held-out rows, pooled over the blocks; NaN when it cannot
        be fitted in some training set.

        Parameters
        ----------
        blocks : sequence of int, optional
            Default every block.

        Returns
        -------
        DataFrame
            One row per candidate and grouping, in grid order within each grouping: the grid's
            parameters, ``candidate`` (the position in the grid), ``grouping``,
            ``directional_error``.
        """
        blocks = list(range(self.designs.n_blocks)) if blocks is None else [int(b) for b in blocks]
        labels = np.asarray(blocks)
        splits = [
            ([blocks[i] for i in train], [blocks[i] for i in test])
            for train, test in self.cv.split(labels, groups=labels)
        ]
        tables = []
        for grouping in self.groupings:
            total = count = None
            ever = None
            for train, test in splits:
                fit = self.fit(train, grouping)
                valid = np.array([lib is not None for lib in fit.candidates.libraries])
                ever = valid if ever is None else ever | valid
                dead = np.isnan(fit.coef).all(axis=(1, 2))
                for held in test:
                    err = self.errors(fit, held)
                    ok = np.isfinite(err)
                    part = np.where(ok, err, 0.0).sum(axis=1) + np.where(dead, np.nan, 0.0)
                    total = part if total is None else total + part
                    count = ok.sum(axis=1) if count is None else count + ok.sum(axis=1)
            assert total is not None and count is not None and ever is not None
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
            table = pd.DataFrame(self.params)
            table["candidate"] = np.arange(len(self.params))
            table["grouping"] = grouping
            table["directional_error"] = mean
            tables.append(table[ever])
        return pd.concat(tables, ignore_index=True)

    def best(self, table: pd.DataFrame) -> tuple[dict[str, Any], str]:
        """The parameters and grouping of least error in a :meth:`cross_validate` table.

        The first in grid order on ties.

        Raises
        ------
        ValueError
            When no candidate could be fitted in every training set.
        """
        valid = table.dropna(subset=["directional_error"])
        if valid.empty:
            raise ValueError(
                "no candidate can be fitted: some zone is empty in every training set; widen "
                "the radius grids"
            )
        row = valid.loc[valid["directional_error"].idxmin()]
        return dict(self.params[int(row["candidate"])]), str(row["grouping"])

    def library_of(self, params: Mapping[str, Any], train: Sequence[int]) -> ForceLibrary:
        """The library of a grid point for fits on the blocks ``train``."""
        return _apply(_copy_library(self.base_library(train)), params)

    def model(
        self,
        params: Mapping[str, Any],
        grouping: str,
        train: Sequence[int],
        heading_loss: str = "cosine",
    ) -> ForceModel:
        """A grid point's ForceModel fitted to the blocks ``train`` (with ``heading_loss``)."""
        library = self.library_of(params, train)
        reference = next(t.name for t in library.terms if _key(t) == _key(self.designs.reference))
        return ForceModel(
            library,
            regressor=self.regressor,
            grouping=grouping,  # type: ignore[arg-type]
            target=self.target,
            reference=reference,
            min_speed=self.designs.min_speed,
            min_displacement=self.designs.min_displacement,
            min_activity=self.min_activity,
            heading_loss=heading_loss,
        ).fit(self.designs.data(train))


def held_out_errors(
    model: ForceModel, baseline: ForceModel, data: TrajectorySet | Trajectories
) -> pd.DataFrame:
    """One-step directional errors (eq. 4.9) of a model and a baseline on held-out data.

    Parameters
    ----------
    model, baseline : ForceModel
        Fitted; the moving frames are the model's (``min_speed``, ``min_displacement``).
    data : TrajectorySet or Trajectories

    Returns
    -------
    DataFrame
        One row per (instance, frame, agent) where both predict on a moving frame of a moving
        follower: columns instance, frame, agent, model, baseline.
    """
    data = as_trajectory_set(data)
    frames = []
    predicted = zip(model.predict_velocity(data), baseline.predict_velocity(data), strict=True)
    for traj, (pm, pb) in zip(data, predicted, strict=True):
        followers = np.asarray(traj.followers, dtype=np.intp)
        observed = traj.velocities()[:, followers]
        mask = moving_mask(
            traj, min_displacement=model.min_displacement, min_speed=model.min_speed
        ).frames[:, followers]
        em = directional_error(pm, observed, mask)
        eb = directional_error(pb, observed, mask)
        t, a = np.nonzero(np.isfinite(em) & np.isfinite(eb))
        frames.append(
            pd.DataFrame(
                {
                    "instance": traj.instance,
                    "frame": t,
                    "agent": np.asarray(traj.ids, dtype=object)[followers][a],
                    "model": em[t, a],
                    "baseline": eb[t, a],
                }
            )
        )
    return pd.concat(frames, ignore_index=True)


@dataclass
class NestedCrossValidation:
    """What :func:`nested_cross_validation` found, fold by fold.

    Attributes
    ----------
    folds : DataFrame
        One row per held-out block: ``block``, the chosen parameters, ``grouping``, ``n_rows``
        (scored rows), mean ``model`` and ``baseline`` errors.
    rows : DataFrame
        Every scored row: block, instance, frame, agent, model, baseline.
    train : list of list of int
        The training blocks of every fold.
    params : list of dict
        The chosen parameters of every fold.
    models, baselines : list of ForceModel
        Fitted on each fold's training blocks.
    tables : list of DataFrame
        The inner :meth:`RadiusSearch.cross_validate` table of every fold.
    """

    folds: pd.DataFrame
    rows: pd.DataFrame
    train: list[list[int]]
    params: list[dict[str, Any]]
    models: list[ForceModel]
    baselines: list[ForceModel]
    tables: list[pd.DataFrame]


def nested_cross_validation(
    search: RadiusSearch,
    *,
    baseline: ForceLibrary | None = None,
    heading_loss: str = "cosine",
) -> NestedCrossValidation:
    """Judge the radius search itself: every block held out, the radii chosen without it.

    For every split of ``search.cv`` over all blocks, the parameters and grouping are chosen by
    :meth:`RadiusSearch.cross_validate` on the training blocks alone; that candidate
    (:meth:`RadiusSearch.model`, with ``heading_loss``) and the baseline, fitted to the same
    blocks with the same grouping (velocity target), predict the held-out blocks one step ahead
    (:func:`held_out_errors`).

    Parameters
    ----------
    search : RadiusSearch
    baseline : ForceLibrary, optional
        Default the reference term alone (inertia: the animal keeps its heading).
    heading_loss : {"cosine", "perpendicular"}, default "cosine"
        Of the heading-target models (:class:`~forcefit.model.ForceModel`).

    Returns
    -------
    NestedCrossValidation
    """
    designs = search.designs
    baseline = ForceLibrary([_copied(designs.reference)]) if baseline is None else baseline
    labels = np.arange(designs.n_blocks)
    records, all_rows = [], []
    result = NestedCrossValidation(pd.DataFrame(), pd.DataFrame(), [], [], [], [], [])
    for train_pos, test_pos in search.cv.split(labels, groups=labels):
        train = [int(k) for k in train_pos]
        table = search.cross_validate(train)
        params, grouping = search.best(table)
        model = search.model(params, grouping, train, heading_loss)
        base = ForceModel(
            baseline,
            grouping=grouping,  # type: ignore[arg-type]
            target="velocity",
            min_speed=designs.min_speed,
            min_displacement=designs.min_displacement,
            min_activity=search.min_activity,
        ).fit(designs.data(train))
        for held in test_pos:
            rows = held_out_errors(model, base, designs.blocks[held])
            rows.insert(0, "block", int(held))
            all_rows.append(rows)
            records.append(
                {
                    "block": int(held),
                    **params,
                    "grouping": grouping,
                    "n_rows": len(rows),
                    "model": float(rows["model"].mean()),
                    "baseline": float(rows["baseline"].mean()),
                }
            )
        result.train.append(train)
        result.params.append(params)
        result.models.append(model)
        result.baselines.append(base)
        result.tables.append(table)
    result.folds = pd.DataFrame(records)
    result.rows = pd.concat(all_rows, ignore_index=True)
    return result
