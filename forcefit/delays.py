"""Reaction delays estimated from data: per term, integer frames, by the profile of the fit.

Animals answer what they saw a moment ago, and simulators have an update order: every term that
reads other agents takes a ``delay`` (:mod:`forcefit.terms`; ``delay = d`` reads the
neighbours' and the herder's state ``d`` frames earlier, later when negative). Which delay do
the data say? :func:`estimate_delays` answers it for every term at once:

1. every term is evaluated at every candidate delay on every instance (one design per instance,
   :class:`forcefit.search.BlockDesigns`), and only the rows where **every** term is defined at
   **every** candidate are kept, so that the frames lost at an instance's edges are the same for
   every candidate and residual sums of squares compare;
2. the rows of each fit (``grouping`` as for :class:`forcefit.model.ForceModel`) are compressed
   to one triangular factor per instance (the same residual sums of squares for every choice of
   columns, on K + 1 rows), and the non-negative least-squares fits of any choice of delays are
   solved on those factors together (:func:`forcefit.regressors.solve_many`);
3. the delays are chosen by coordinate descent on the residual sum of squares (RSS): each term's
   delay in turn goes to the candidate of least RSS with the other terms at their current
   delays, sweep after sweep until none moves. The RSS of every candidate of every term with the
   other terms at their estimates is the **profile** of the fit. For the heading target
   (constant-speed walkers) the profile is one minus the mean cosine between the observed and
   the predicted headings of ForceModel's cosine fit instead (``criterion="cosine"``): the
   linear heading fit's RSS is biased by errors in variables, enough to move a delay by a frame;
4. a bootstrap over instances (resampled with replacement with a :class:`numpy.random.Generator`;
   the instances' factors are reused, weighted by how often each is drawn) repeats step 3 and
   gives an interval per term;
5. :class:`~forcefit.model.ForceModel` is fitted at the estimated delays, and
   :meth:`DelayFit.table` reports the coefficients with each term's delay and interval beside
   them.

Example::

    from forcefit.delays import estimate_delays
    fit = estimate_delays(data, library, range(0, 11), grouping="shared", n_bootstrap=200, seed=0)
    fit.delays            # {"herder_repulsion": 2, "repulsion": 0, ...}
    fit.intervals         # term, delay, low, high, agreement
    fit.table()           # the coefficients with delay, delay_low, delay_high per term
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from forcefit._typing import FloatArray
from forcefit.data import Trajectories, TrajectorySet
from forcefit.library import ForceLibrary, as_trajectory_set
from forcefit.model import ForceModel
from forcefit.regressors import NonNegativeLeastSquares, solve_many
from forcefit.search import BlockDesigns, _copied, _key
from forcefit.terms import ForceTerm
from forcefit.validation import integer, non_negative_int, number, one_of, random_generator

__all__ = ["DelayFit", "delayable_terms", "estimate_delays", "with_delays"]


def delayable_terms(library: ForceLibrary) -> tuple[str, ...]:
    """The names of the terms of ``library`` that take a reaction ``delay`` (and read others)."""
    return tuple(
        t.name for t in library.terms if t.reads_others and "delay" in t.get_params(deep=False)
    )


def with_delays(library: ForceLibrary, delays: Mapping[str, int]) -> ForceLibrary:
    """A copy of ``library`` with the given terms' delays (frames) set.

    Raises
    ------
    ValueError
        For a term that is not in the library or takes no delay.
    """
    terms = [_copied(t) for t in library.terms]
    out = ForceLibrary(terms)
    able = delayable_terms(out)
    for name, delay in delays.items():
        if name not in out:
            raise ValueError(f"delays names the term {name!r}, which is not in the library {list(out.names)}")
        if name not in able:
            raise ValueError(
                f"the term {name!r} ({type(out[name]).__name__}) takes no delay: it reads no other "
                "agent, or its constructor has no delay parameter"
            )
        out[name].set_params(delay=int(delay))
    return out


def _candidates(
    library: ForceLibrary, delays: Mapping[str, Sequence[int]] | Sequence[int] | range
) -> dict[str, tuple[int, ...]]:
    able = delayable_terms(library)
    if isinstance(delays, Mapping):
        chosen = dict(delays)
        for name in chosen:
            if name not in library:
                raise ValueError(f"delays names the term {name!r}, which is not in the library {list(library.names)}")
            if name not in able:
                raise ValueError(
                    f"the term {name!r} ({type(library[name]).__name__}) takes no delay: it reads "
                    "no other agent, or its constructor has no delay parameter"
                )
    else:
        chosen = {name: delays for name in able}
    if not chosen:
        raise ValueError(f"no term of the library takes a delay: {list(library.names)}")
    out = {}
    for name, values in chosen.items():
        if isinstance(values, str | bytes) or not isinstance(values, Sequence | range | np.ndarray):
            raise TypeError(f"delays[{name!r}] must be a sequence of integers, got {values!r}")
        checked = tuple(int(integer()(v, f"delays[{name!r}] value")) for v in values)
        if not checked or len(set(checked)) != len(checked):
            raise ValueError(f"delays[{name!r}] must be distinct integers, at least one, got {list(values)!r}")
        out[name] = checked
    return out


@dataclass
class DelayFit:
    """What :func:`estimate_delays` found.

    Attributes
    ----------
    delays : dict of str to int
        The estimated delay (frames) of every searched term.
    candidates : dict of str to tuple of int
    profile : DataFrame
        Columns term, delay, rss (the criterion with the other terms at their estimates: the
        residual sum of squares, or one minus the mean cosine), delta_rss (above the minimum),
        n_rows (the common rows of every candidate).
    intervals : DataFrame
        Columns term, delay, low, high (the bootstrap's ``confidence`` interval, integer frames),
        agreement (the fraction of bootstrap replicates that chose ``delay``).
    bootstrap : DataFrame
        Columns replicate, term, delay: every replicate's estimates.
    library : ForceLibrary
        The library at the estimated delays.
    model : ForceModel or None
        Fitted at the estimated delays to all the data (``fit_model=True``).
    n_rows : int
        Design rows common to every candidate (those the profile compares).
    criterion : {"rss", "cosine"}
    sweeps : int
        Coordinate-descent sweeps of the full-data estimate.
    """

    delays: dict[str, int]
    candidates: dict[str, tuple[int, ...]]
    profile: pd.DataFrame
    intervals: pd.DataFrame
    bootstrap: pd.DataFrame
    library: ForceLibrary
    model: ForceModel | None
    n_rows: int
    sweeps: int
    confidence: float = 0.95
    criterion: str = "rss"
    extra: dict[str, Any] = field(default_factory=dict, repr=False)

    def table(self) -> pd.DataFrame:
        """The fitted coefficients (:attr:`ForceModel.coefficients_`) with each term's delay.

        Columns instance, individual, term, value, identified, delay, delay_low, delay_high;
        the delay of a term that was not searched is its library's, with no interval.
        """
        if self.model is None:
            raise ValueError("no model was fitted (estimate_delays(..., fit_model=False))")
        coef = self.model.coefficients_.copy()
        own = self.library.delays
        by_term = self.intervals.set_index("term")
        coef["delay"] = coef["term"].map(own).astype(int)
        coef["delay_low"] = coef["term"].map(by_term["low"]).astype("Int64")
        coef["delay_high"] = coef["term"].map(by_term["high"]).astype("Int64")
        return coef


class _Profile:
    """The compressed fits of one data set (instances weighted) at any choice of delays."""

    def __init__(self, factors: list[list[FloatArray]], column: dict[tuple[str, int], int],
                 fixed: list[int], names: list[str]) -> None:
        self.factors = factors  # per group: the instances' factors of [X_all y]
        self.column = column  # (term, delay) -> column of X_all
        self.fixed = fixed  # columns of the terms not searched
        self.names = names  # the searched terms, in library order
        self.regressor = NonNegativeLeastSquares()

    def weighted(self, weights: np.ndarray | None) -> list[FloatArray]:
        """One factor per group for the instances weighted by ``weights`` (None: all once)."""
        out = []
        for per_instance in self.factors:
            parts = [
                R if weights is None else np.sqrt(weights[b]) * R
                for b, R in enumerate(per_instance)
                if R is not None and (weights is None or weights[b] > 0)
            ]
            if parts:
                out.append(np.linalg.qr(np.vstack(parts), mode="r"))
        return out

    def loss(self, groups: list[FloatArray], choices: list[dict[str, int]]) -> FloatArray:
        """The total RSS over the groups of every choice of delays, one solve for all."""
        blocks, owners = [], []
        for c, choice in enumerate(choices):
            cols = self.fixed + [self.column[name, choice[name]] for name in self.names]
            for R in groups:
                blocks.append((np.ascontiguousarray(R[:, cols]), np.ascontiguousarray(R[:, -1])))
                owners.append(c)
        coef = solve_many(self.regressor, blocks, zero_columns="drop", check_input=False).coef
        total = np.zeros(len(choices))
        for (X, y), c_vec, owner in zip(blocks, coef, owners, strict=True):
            r = X @ c_vec - y
            total[owner] += float(r @ r)
        return total

    def descend(self, groups: Any, start: dict[str, int],
                candidates: dict[str, tuple[int, ...]], max_sweeps: int
                ) -> tuple[dict[str, int], dict[str, FloatArray], int]:
        """Coordinate descent from ``start``; the final profile of every term."""
        current = dict(start)
        profile: dict[str, FloatArray] = {}
        for sweep in range(1, max_sweeps + 1):
            moved = False
            for name in self.names:
                choices = [{**current, name: d} for d in candidates[name]]
                values = self.loss(groups, choices)
                profile[name] = values
                best = candidates[name][int(np.argmin(values))]
                if best != current[name] and values.min() < values[candidates[name].index(current[name])]:
                    current[name] = best
                    moved = True
            if not moved:
                return current, profile, sweep
        return current, profile, max_sweeps


class _CosineProfile(_Profile):
    """The heading target's cosine fits (pooled) at any choice of delays.

    Every choice is fitted as :class:`~forcefit.model.ForceModel` fits headings: the linear
    (perpendicular) non-negative fit, refined to maximise the mean cosine between the observed
    and the predicted heading (:func:`forcefit.model.refine_heading`); its loss is one minus that
    mean cosine. The linear fit's RSS alone is biased by errors in variables, enough to move a
    delay by a frame.
    """

    def __init__(self, blocks: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]],
                 column: dict[tuple[str, int], int], fixed: list[int], names: list[str]) -> None:
        super().__init__([], column, fixed, names)
        self.blocks = blocks  # per instance: features (m, 2, 1 + K_all), headings, X, y

    def weighted(self, weights: np.ndarray | None) -> Any:
        keep = [b for b in range(len(self.blocks)) if weights is None or weights[b] > 0]
        features = np.concatenate([self.blocks[b][0] for b in keep])
        headings = np.concatenate([self.blocks[b][1] for b in keep])
        X = np.concatenate([self.blocks[b][2] for b in keep])
        y = np.concatenate([self.blocks[b][3] for b in keep])
        w = np.concatenate([
            np.full(len(self.blocks[b][3]), 1.0 if weights is None else float(weights[b])) for b in keep
        ])
        return features, headings, X, y, w

    def loss(self, groups: Any, choices: list[dict[str, int]]) -> FloatArray:
        from forcefit.model import refine_heading

        features, headings, X, y, w = groups
        root = np.sqrt(w)
        blocks, picks = [], []
        for choice in choices:
            cols = self.fixed + [self.column[name, choice[name]] for name in self.names]
            picks.append(cols)
            blocks.append((X[:, cols] * root[:, None], y * root))
        start = solve_many(self.regressor, blocks, zero_columns="drop", check_input=False).coef
        out = np.empty(len(choices))
        for c, (cols, linear) in enumerate(zip(picks, start, strict=True)):
            F = features[:, :, [0] + [k + 1 for k in cols]]
            first = np.concatenate([[1.0], linear])
            coef, _ = refine_heading(F, headings, first, 0, np.ones(len(first), dtype=bool), weights=w)
            force = np.einsum("rak,k->ra", F, coef)
            norm = np.sqrt(np.einsum("ra,ra->r", force, force))
            cos = np.einsum("ra,ra->r", headings, force) / np.maximum(norm, 1e-12)
            out[c] = 1.0 - float(w @ cos) / float(w.sum())
        return out


def estimate_delays(
    data: TrajectorySet | Trajectories | Sequence[Trajectories],
    library: ForceLibrary,
    delays: Mapping[str, Sequence[int]] | Sequence[int] | range = range(0, 11),
    *,
    target: str = "velocity",
    reference: str = "inertia",
    grouping: str = "shared",
    min_speed: float | None = None,
    min_displacement: float = 2.0,
    n_bootstrap: int = 200,
    confidence: float = 0.95,
    seed: int | np.random.Generator | None = 0,
    max_sweeps: int = 10,
    fit_model: bool = True,
    criterion: str | None = None,
) -> DelayFit:
    """Estimate every term's reaction delay (integer frames) by the profile of the fit.

    See the module docstring for the method.

    Parameters
    ----------
    data : TrajectorySet, Trajectories or list of Trajectories
        At least two instances (the bootstrap resamples instances).
    library : ForceLibrary
        The terms; the searched terms start from their own delays (or the nearest candidate).
    delays : sequence of int, or mapping of term name to sequence of int
        The candidate delays: one sequence for every term that takes a delay
        (:func:`delayable_terms`), or per term (the others keep their library delays).
    target : {"velocity", "heading"}, default "velocity"
    reference : str, default "inertia"
        The reference term (the heading target's coefficient-1 term); its rows are the rows.
    grouping : {"specific", "shared", "pooled"}, default "shared"
        Whose rows share a coefficient vector, as for :class:`~forcefit.model.ForceModel`; the
        delays are common to all.
    min_speed, min_displacement
        As for :meth:`forcefit.library.ForceLibrary.design`.
    n_bootstrap : int, default 200
        Bootstrap replicates over instances (0: no interval).
    confidence : float, default 0.95
        Of the bootstrap interval.
    seed : int or Generator
        Of the bootstrap.
    max_sweeps : int, default 10
        Of the coordinate descent.
    fit_model : bool, default True
        Fit :class:`~forcefit.model.ForceModel` at the estimated delays (for :meth:`DelayFit.table`).
    criterion : {"rss", "cosine"}, optional
        What the profile compares: the residual sum of squares of the non-negative linear fit
        (the default for the velocity target), or one minus the mean cosine between observed and
        predicted headings of the cosine-refined fit (the default for the heading target, pooled
        only), as :class:`~forcefit.model.ForceModel` fits headings: the linear heading fit's
        RSS is biased by errors in variables, and on dogsim's sheep that bias moved the dog's
        delay by a frame.

    Returns
    -------
    DelayFit

    Raises
    ------
    ValueError
        On a candidate delay longer than an instance (named), on fewer than two instances, on a
        term that takes no delay, or when no row is defined at every candidate.
    """
    data = as_trajectory_set(data)
    if not isinstance(library, ForceLibrary):
        raise TypeError(f"library must be a ForceLibrary, got {type(library).__name__}")
    one_of(("velocity", "heading"))(target, "target")
    one_of(("specific", "shared", "pooled"))(grouping, "grouping")
    n_bootstrap = non_negative_int(n_bootstrap, "n_bootstrap")
    confidence = number(0, 1, low_open=True, high_open=True)(confidence, "confidence")
    max_sweeps = integer(1)(max_sweeps, "max_sweeps")
    if len(data) < 2:
        raise ValueError(
            f"data must hold at least 2 instances (the bootstrap resamples instances), got {len(data)}"
        )
    if reference not in library:
        raise ValueError(f"reference term {reference!r} is not in the library {list(library.names)}")
    criterion = ("rss" if target == "velocity" else "cosine") if criterion is None else criterion
    one_of(("rss", "cosine"))(criterion, "criterion")
    if criterion == "cosine" and (target != "heading" or grouping != "pooled"):
        raise ValueError(
            "criterion='cosine' needs target='heading' and grouping='pooled', got "
            f"target={target!r}, grouping={grouping!r}"
        )
    candidates = _candidates(library, delays)
    if reference in candidates:
        raise ValueError(f"the reference term {reference!r} cannot be delayed here")
    # a candidate longer than an instance: the library's own check names term and instance
    for name, values in candidates.items():
        for d in (min(values), max(values)):
            with_delays(library, {name: d}).check_data(data)
    names = [n for n in library.names if n in candidates]
    fixed_terms = [t for t in library.terms if t.name not in candidates and not (target == "heading" and t.name == reference)]
    ref_term = library[reference]

    # every term at every candidate, as columns on the reference's rows of each instance
    designs = BlockDesigns(
        [TrajectorySet([t]) for t in data], reference=ref_term, min_speed=min_speed,
        min_displacement=min_displacement,
    )
    all_terms: list[ForceTerm] = list(fixed_terms)
    column: dict[tuple[str, int], int] = {}
    for name in names:
        for d in candidates[name]:
            column[name, d] = len(all_terms)
            all_terms.append(_copied(library[name]).set_params(delay=int(d)))
    keys = [_key(t) for t in all_terms]
    per_group: dict[Any, list[FloatArray | None]] = {}
    n_rows = 0
    cosine_blocks = []
    for traj in data if criterion == "cosine" else ():
        # every term at every candidate in one heading design: its rows are those where all are
        named = [_copied(ref_term).set_params(name="reference")]
        named += [_copied(t).set_params(name=f"term{j}") for j, t in enumerate(all_terms)]
        try:
            design = ForceLibrary(named).design(
                traj, "heading", reference="reference", min_speed=min_speed,
                min_displacement=min_displacement,
            )
        except ValueError as error:
            if "no moving frames" in str(error):
                continue
            raise
        assert design.features is not None and design.headings is not None
        cosine_blocks.append((design.features, design.headings, design.X, design.y))
        n_rows += design.n_rows
    for b, traj in enumerate(data) if criterion == "rss" else ():
        X, y, agent = designs.columns(b, target, all_terms, keys)
        ok = np.isfinite(X).all(axis=1) & np.isfinite(y)
        if target == "velocity":  # keep a state's x and y rows together
            ok = np.repeat(ok.reshape(-1, 2).all(axis=1), 2)
        X, y, agent = X[ok], y[ok], agent[ok]
        n_rows += len(y)
        if grouping == "pooled":
            labels = np.zeros(len(y), dtype=object)
        elif grouping == "shared":
            labels = agent
        else:
            labels = np.array([(traj.instance, a) for a in agent] if len(agent) else [], dtype=object)
        codes, uniques = pd.factorize(pd.Series(labels).astype(str)) if len(y) else (np.zeros(0, int), [])
        for g, label in enumerate(uniques):
            rows = codes == g
            R = np.linalg.qr(np.column_stack([X[rows], y[rows]]), mode="r")
            per_group.setdefault(label, [None] * len(data))[b] = R
    if n_rows == 0:
        raise ValueError(
            "no design row is defined at every candidate delay: the instances are too short for "
            f"the candidates {candidates}"
        )
    if criterion == "cosine":
        if len(cosine_blocks) < 2:
            raise ValueError("the cosine criterion needs at least 2 instances with moving frames")
        profile: _Profile = _CosineProfile(cosine_blocks, column, list(range(len(fixed_terms))), names)
        n_data = len(cosine_blocks)
    else:
        profile = _Profile(list(per_group.values()), column, list(range(len(fixed_terms))), names)
        n_data = len(data)
    own = library.delays
    start = {n: min(candidates[n], key=lambda d, n=n: (abs(d - own[n]), d)) for n in names}
    groups = profile.weighted(None)
    estimate, curves, sweeps = profile.descend(groups, start, candidates, max_sweeps)

    rows = []
    for name in names:
        values = curves[name]
        for d, value in zip(candidates[name], values, strict=True):
            rows.append({"term": name, "delay": int(d), "rss": float(value),
                         "delta_rss": float(value - values.min()), "n_rows": int(n_rows)})
    profile_table = pd.DataFrame(rows)

    rng = random_generator(seed)
    boot_rows = []
    for r in range(n_bootstrap):
        draw = rng.integers(0, n_data, size=n_data)
        weights = np.bincount(draw, minlength=n_data).astype(float)
        found, _, _ = profile.descend(profile.weighted(weights), estimate, candidates, max_sweeps)
        boot_rows.extend({"replicate": r, "term": n, "delay": int(found[n])} for n in names)
    boot = pd.DataFrame(boot_rows, columns=["replicate", "term", "delay"])
    alpha = (1.0 - confidence) / 2.0
    interval_rows = []
    for name in names:
        chosen = boot.loc[boot["term"] == name, "delay"].to_numpy()
        if len(chosen):
            low = int(np.quantile(chosen, alpha, method="lower"))
            high = int(np.quantile(chosen, 1.0 - alpha, method="higher"))
            agreement = float(np.mean(chosen == estimate[name]))
        else:
            low = high = estimate[name]
            agreement = float("nan")
        interval_rows.append({"term": name, "delay": int(estimate[name]), "low": low, "high": high,
                              "agreement": agreement})
    intervals = pd.DataFrame(interval_rows)

    fitted_library = with_delays(library, estimate)
    model = None
    if fit_model:
        model = ForceModel(
            fitted_library, grouping=grouping, target=target, reference=reference,  # type: ignore[arg-type]
            min_speed=min_speed, min_displacement=min_displacement,
        ).fit(data)
    return DelayFit(
        delays={n: int(estimate[n]) for n in names},
        candidates=candidates,
        profile=profile_table,
        intervals=intervals,
        bootstrap=boot,
        library=fitted_library,
        model=model,
        n_rows=int(n_rows),
        sweeps=int(sweeps),
        confidence=float(confidence),
        criterion=criterion,
    )
