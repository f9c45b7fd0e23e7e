"""Fitting kernels and reading them back: :func:`fit_kernels` (penalty and strength by grouped
cross-validation, bootstrap bands), :class:`KernelFit`, :func:`kernel_zones`, :func:`plot_kernels`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from forcefit.kernels.basis import PENALTIES, Kernel, _check_kernels, basis_matrix
from forcefit.kernels.regression import KernelRegression, _Stats
from forcefit.library import DesignMatrix, ForceLibrary
from forcefit.validation import non_negative_int, non_negative_number, one_of

# ---------------------------------------------------------------------------------------------
# zones


def kernel_zones(
    distance: Any,
    value: Any,
    tolerance: float = 0.1,
    lower: Any = None,
    upper: Any = None,
) -> dict[str, float]:
    """Where a kernel changes sign and where it vanishes, by a stated tolerance rule.

    The rule: the kernel counts as zero at a distance where ``|f|`` is at most ``tolerance``
    times its largest ``|f|``, or where its band ``[lower, upper]`` (a bootstrap band, when
    given) contains 0. It *vanishes beyond* the smallest distance past which it is zero
    everywhere (the threshold crossing interpolated linearly), and *changes sign* at the first
    crossing from positive to negative (interpolated) between two non-zero distances before it
    vanishes. NaN where there is no such crossing.

    Parameters
    ----------
    distance : array-like of shape (n,)
        Increasing distances.
    value : array-like of shape (n,)
    tolerance : float, default 0.1
    lower, upper : array-like of shape (n,), optional
        A band around ``value``.

    Returns
    -------
    dict with ``sign_change``, ``vanishes_beyond`` and ``first_zone_ends``

    Examples
    --------
    >>> import numpy as np
    >>> from forcefit.kernels import kernel_zones
    >>> d = np.linspace(0, 10, 101)
    >>> f = np.where(d < 4, 1.0, np.where(d < 7, -0.5, 0.0))
    >>> {k: round(v, 2) for k, v in kernel_zones(d, f).items()}
    {'sign_change': 3.97, 'vanishes_beyond': 6.98, 'first_zone_ends': 3.97}
    """
    d = np.asarray(distance, dtype=float)
    f = np.asarray(value, dtype=float)
    if d.shape != f.shape or d.ndim != 1 or d.size < 2:
        raise ValueError(
            f"distance and value must be 1-d of one length >= 2, got {d.shape} and {f.shape}"
        )
    non_negative_number(tolerance, "tolerance")
    peak = float(np.abs(f).max())
    if peak == 0:
        return {
            "sign_change": math.nan,
            "vanishes_beyond": float(d[0]),
            "first_zone_ends": float(d[0]),
        }
    threshold = tolerance * peak
    big = np.abs(f) > threshold
    if lower is not None and upper is not None:
        lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        if lo.shape != f.shape or hi.shape != f.shape:
            raise ValueError(f"lower and upper must have the shape {f.shape} of value")
        finite = np.isfinite(lo) & np.isfinite(hi)
        big &= ~(finite & (lo <= 0) & (hi >= 0))
    if not big.any():
        return {
            "sign_change": math.nan,
            "vanishes_beyond": float(d[0]),
            "first_zone_ends": float(d[0]),
        }
    last = int(np.flatnonzero(big)[-1])
    if last + 1 < d.size:
        f0, f1 = abs(f[last]), abs(f[last + 1])
        share = (f0 - threshold) / (f0 - f1) if f0 > f1 and f1 <= threshold else 0.5
        vanish = float(d[last] + (d[last + 1] - d[last]) * min(max(share, 0.0), 1.0))
    else:
        vanish = float(d[-1])
    # the first zone: from the first non-zero distance to where the kernel is zero or turns
    first = int(np.flatnonzero(big)[0])
    after = np.flatnonzero(~big[first:] | (np.sign(f[first:]) != np.sign(f[first])))
    if after.size == 0:
        first_end = float(d[-1])
    else:
        k = first + int(after[0])
        f0, f1 = abs(f[k - 1]), f[k] * np.sign(f[first])
        share = (f0 - threshold) / (f0 - f1) if f0 > f1 else 0.5
        if f1 < 0:  # a turn of sign: where it crosses zero
            share = f0 / (f0 - f1)
        first_end = float(d[k - 1] + (d[k] - d[k - 1]) * min(max(share, 0.0), 1.0))
    sign_change = math.nan
    signs = np.sign(f) * big
    idx = np.flatnonzero(big)
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        if signs[a] > 0 and signs[b] < 0:
            seg = np.arange(a, b + 1)
            k = seg[np.flatnonzero((f[seg[:-1]] > 0) & (f[seg[1:]] <= 0))[-1]]
            sign_change = float(d[k] + (d[k + 1] - d[k]) * f[k] / (f[k] - f[k + 1]))
            break
    return {"sign_change": sign_change, "vanishes_beyond": vanish, "first_zone_ends": first_end}


# ---------------------------------------------------------------------------------------------
# fitting from a design: cross-validation and bootstrap


@dataclass
class KernelFit:
    """The kernels fitted by :func:`fit_kernels`.

    Attributes
    ----------
    kernels : list of Kernel
    regressor : KernelRegression
        Fitted on all rows at the chosen smoothness.
    columns : tuple of str
    cv_scores : DataFrame
        Held-out error per candidate penalty and strength (columns ``penalty``, ``smoothness``,
        ``mse`` or ``directional_error``, ``sem``); empty without a choice.
    bootstrap : dict of (kernel, bearing) -> ndarray of shape (n_bootstrap, n_basis)
    confidence : float
    """

    kernels: list[Kernel]
    regressor: KernelRegression
    columns: tuple[str, ...]
    cv_scores: pd.DataFrame
    bootstrap: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)
    confidence: float = 0.9

    @property
    def smoothness(self) -> float:
        """The chosen strength of the roughness penalty."""
        return float(self.regressor.smoothness)

    @property
    def penalty(self) -> str:
        """The chosen roughness penalty (``"second_difference"`` or ``"total_variation"``)."""
        return str(self.regressor.penalty)

    @property
    def typed_coef(self) -> dict[str, float]:
        """Coefficients of the columns that belong to no kernel."""
        own = {c for k in self.kernels for c in k.columns}
        return {
            c: float(v)
            for c, v in zip(self.columns, self.regressor.coef_, strict=True)
            if c not in own
        }

    def table(self, n_points: int = 200) -> pd.DataFrame:
        """The kernels as a tidy table: kernel, bearing, distance, value, lower, upper.

        ``lower`` and ``upper`` are the bootstrap percentile band (NaN without a bootstrap).
        """
        rows = []
        alpha = (1.0 - self.confidence) / 2.0
        for kernel in self.kernels:
            d = np.linspace(kernel.knots[0], kernel.max_range, int(n_points), endpoint=False)
            B = basis_matrix(d, kernel.knots, kernel.basis)
            for bearing in kernel.bearings:
                key = (kernel.name, bearing)
                value = B @ self.regressor.kernel_coef_[key]
                samples = self.bootstrap.get(key)
                if samples is not None and len(samples):
                    curves = samples @ B.T
                    lower, upper = np.quantile(curves, [alpha, 1.0 - alpha], axis=0)
                else:
                    lower = upper = np.full(d.size, np.nan)
                rows.append(
                    pd.DataFrame(
                        {
                            "kernel": kernel.name,
                            "bearing": bearing,
                            "distance": d,
                            "value": value,
                            "lower": lower,
                            "upper": upper,
                        }
                    )
                )
        return pd.concat(rows, ignore_index=True)

    def functions(self) -> dict[str, Any]:
        """The fitted kernels as functions of distance, by kernel name (kernels without bearing)."""
        out = {}
        for kernel in self.kernels:
            if kernel.bearing:
                continue
            coef = self.regressor.kernel_coef_[(kernel.name, "all")]
            out[kernel.name] = lambda d, k=kernel, c=coef: float(k.evaluate(c, [d])[0])
        return out

    def error(self, truth: Mapping[str, Any], n_points: int = 400) -> float:
        """Root-mean-square difference between the fitted kernels and true ones, over distance.

        ``truth`` maps each kernel's name to a function of distance (every kernel and bearing
        counts, on ``n_points`` distances each from its first knot to its maximum range).
        """
        table = self.table(n_points)
        missing = sorted(set(table["kernel"]) - set(truth))
        if missing:
            raise ValueError(f"truth lacks the kernel(s) {missing}")
        true = np.array(
            [truth[k](d) for k, d in zip(table["kernel"], table["distance"], strict=True)],
            dtype=float,
        )
        return float(np.sqrt(np.mean((table["value"].to_numpy() - true) ** 2)))

    def zones(self, tolerance: float = 0.1, n_points: int = 400, band: bool = True) -> pd.DataFrame:
        """Each kernel's :func:`kernel_zones`: where it changes sign and where it vanishes.

        With ``band`` (and a bootstrap) a kernel also counts as zero where its band holds 0.
        """
        table = self.table(n_points)
        rows = []
        for (name, bearing), part in table.groupby(["kernel", "bearing"], sort=False):
            bands = (part["lower"].to_numpy(), part["upper"].to_numpy()) if band else (None, None)
            zone = kernel_zones(
                part["distance"].to_numpy(), part["value"].to_numpy(), tolerance, *bands
            )
            rows.append({"kernel": name, "bearing": bearing, **zone, "tolerance": tolerance})
        return pd.DataFrame(rows)

    def model(
        self,
        library: ForceLibrary,
        target: str = "velocity",
        reference: str = "inertia",
        **options: Any,
    ) -> Any:
        """The fitted kernels as a pooled :class:`~forcefit.model.ForceModel` on ``library``.

        ``library`` is the one the design was built from (:func:`kernel_library`); for the
        heading target the reference term's coefficient is 1. The model predicts and rolls
        forward like any other (its coefficients may be negative).
        """
        from forcefit.model import ForceModel

        values = dict(zip(self.columns, self.regressor.coef_, strict=True))
        if target == "heading":
            values[reference] = 1.0
        missing = [n for n in library.names if n not in values]
        if missing:
            raise ValueError(f"library has terms {missing} that the fit does not know")
        table = pd.DataFrame(
            {
                "instance": "*",
                "individual": "*",
                "term": list(library.names),
                "value": [float(values[n]) for n in library.names],
            }
        )
        return ForceModel.from_coefficients(
            table, library=library, target=target, reference=reference, **options
        )

    def plot(self, ax: Any = None, truth: Mapping[str, Any] | None = None) -> Any:
        """Plot every kernel (one panel each) with its band, and its truth when given.

        ``truth`` maps a kernel name to a function of distance. Returns the figure.
        """
        return plot_kernels(self.table(), truth=truth, ax=ax)


def plot_kernels(
    table: pd.DataFrame, truth: Mapping[str, Any] | None = None, ax: Any = None
) -> Any:
    """Plot a kernel table (:meth:`KernelFit.table`), one panel per kernel; returns the figure."""
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(table["kernel"]))
    if ax is None:
        fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.2), squeeze=False)
        axes = list(axes[0])
    else:
        axes = list(np.atleast_1d(ax))
        fig = axes[0].figure
    for axis, name in zip(axes, names, strict=False):
        part = table[table["kernel"] == name]
        for bearing, curve in part.groupby("bearing", sort=False):
            label = "fitted" if bearing == "all" else f"fitted ({bearing})"
            axis.plot(curve["distance"], curve["value"], label=label)
            if curve["lower"].notna().any():
                axis.fill_between(curve["distance"], curve["lower"], curve["upper"], alpha=0.25)
        if truth is not None and name in truth:
            d = np.sort(part["distance"].unique())
            axis.plot(d, [truth[name](x) for x in d], "k--", label="truth")
        axis.axhline(0.0, color="grey", lw=0.6)
        axis.set_title(name)
        axis.set_xlabel("distance")
        axis.legend(fontsize=8)
    axes[0].set_ylabel("kernel value")
    fig.tight_layout()
    return fig


def fit_kernels(
    design: DesignMatrix,
    kernels: Sequence[Kernel],
    *,
    smoothness: float | Sequence[float] | Mapping[str, Any] = (1e-4, 1e-3, 1e-2, 1e-1, 1.0),
    penalty: str | Sequence[str] = "second_difference",
    sparsity: float = 0.0,
    signs: Mapping[str, Any] | None = None,
    monotone: Mapping[str, Any] | None = None,
    nonnegative: bool = True,
    loss: str = "squared",
    library: ForceLibrary | None = None,
    cv: Any = 5,
    groups: Any = None,
    n_bootstrap: int = 50,
    confidence: float = 0.9,
    seed: int | np.random.Generator | None = 0,
    tol: float = 1e-9,
) -> KernelFit:
    """Fit kernels to a design, choosing the penalty and its strength by grouped cross-validation.

    Parameters
    ----------
    design : DesignMatrix
        From :meth:`forcefit.library.ForceLibrary.design` on a :func:`kernel_library`.
    kernels : sequence of Kernel
    smoothness : float, sequence of float, or mapping
        One value, or the candidates (the one of least held-out error is refitted on all rows);
        a mapping ``{penalty: strengths}`` gives each penalty its own candidates (a total
        variation and a squared second difference have different scales).
    penalty : str or sequence of str, default "second_difference"
        The roughness penalty (:class:`KernelRegression`), or several: every penalty is tried
        with every ``smoothness`` and the pair of least held-out error wins. Ignored when
        ``smoothness`` is a mapping.
    sparsity, signs, monotone, nonnegative, tol
        As for :class:`KernelRegression`.
    loss : {"squared", "cosine"}, default "squared"
        ``"cosine"`` (heading designs only): the squared-loss solution refined to maximise the
        mean cosine between the observed headings and the predicted force, as
        :class:`forcefit.model.ForceModel` does for typed terms (``heading_loss="cosine"``); the
        linear heading fit is biased when headings are noisy. Held-out error is then the mean
        directional error ``1 - cos``. Takes sign constraints (on hat or step kernels) and
        smoothness only.
    library : ForceLibrary, optional
        The library of the design; needed for ``loss="cosine"`` (where its reference term is).
    cv : int or splitter, default 5
        Folds of groups (:class:`sklearn.model_selection.GroupKFold`), or any splitter with
        ``split(X, y, groups)`` (:class:`forcefit.splitters.ContiguousBlocks` on rows, say).
    groups : array-like of shape (n_rows,), optional
        The groups held out together; the design's instances by default.
    n_bootstrap : int, default 50
        Bootstrap resamples of the groups (with replacement), refitted at the chosen smoothness,
        for the bands of :meth:`KernelFit.table`; 0 for none.
    confidence : float, default 0.9
    seed : int or Generator
    """
    from sklearn.model_selection import GroupKFold

    from forcefit.validation import positive_int, probability, random_generator

    if not isinstance(design, DesignMatrix):
        raise TypeError(
            f"design must be a forcefit.library.DesignMatrix, got {type(design).__name__}"
        )
    kernels = _check_kernels(kernels)
    one_of(("squared", "cosine"))(loss, "loss")
    k_ref = -1
    if loss == "cosine":
        if design.target != "heading" or design.features is None:
            raise ValueError(
                f"loss='cosine' needs a heading design, got the {design.target!r} target"
            )
        if not isinstance(library, ForceLibrary) or design.reference not in library.names:
            raise ValueError(
                "loss='cosine' needs the design's library (library=...), with its reference term"
            )
        k_ref = library.names.index(design.reference)
    columns = tuple(design.feature_names)
    n_bootstrap = non_negative_int(n_bootstrap, "n_bootstrap")
    probability(confidence, "confidence")

    def make(candidate: tuple[str, float]) -> KernelRegression:
        return KernelRegression(
            kernels,
            columns,
            candidate[1],
            sparsity,
            signs,
            monotone,
            nonnegative,
            tol,
            penalty=candidate[0],
        )

    X, y = design.X, design.y
    candidates = _penalty_candidates(smoothness, penalty)
    make(candidates[0])._check_reach(X, columns)
    groups = design.instance if groups is None else np.asarray(groups)
    if groups.shape != (design.n_rows,):
        raise ValueError(f"groups must have shape ({design.n_rows},), got {groups.shape}")
    codes, labels = pd.factorize(groups)
    group_stats = [_Stats.of(X[codes == g], y[codes == g]) for g in range(len(labels))]
    total = group_stats[0]
    for s in group_stats[1:]:
        total = total + s

    def fitted(
        candidate: tuple[str, float], stats: _Stats, rows: Any = None, weights: Any = None
    ) -> KernelRegression:
        regressor = make(candidate)._fit_stats(stats)
        if loss == "cosine":
            chosen_rows = slice(None) if rows is None else rows
            regressor._refine_cosine(
                design.features[chosen_rows], design.headings[chosen_rows], k_ref, weights
            )
        return regressor

    def held_out_error(regressor: KernelRegression, test: np.ndarray, held: _Stats) -> float:
        if loss == "squared":
            return held.mse(regressor.coef_)
        coef = np.insert(regressor.coef_, k_ref, 1.0)
        force = np.einsum("rak,k->ra", design.features[test], coef)
        norm = np.linalg.norm(force, axis=1) + 1e-12
        return float(1.0 - np.mean(np.einsum("ra,ra->r", force, design.headings[test]) / norm))

    metric = "mse" if loss == "squared" else "directional_error"
    scores = pd.DataFrame(columns=["penalty", "smoothness", metric, "sem"])
    if len(candidates) > 1:
        if isinstance(cv, int | np.integer):
            n_folds = positive_int(cv, "cv")
            if n_folds < 2 or n_folds > len(labels):
                raise ValueError(f"cv must be between 2 and the {len(labels)} groups, got {cv}")
            splitter: Any = GroupKFold(n_splits=n_folds)
        else:
            splitter = cv
        folds = []
        for train, test in splitter.split(X, y, groups):
            held = _Stats.of(X[test], y[test])
            folds.append((train, test, total - held, held))
        errors = np.array(
            [
                [
                    held_out_error(fitted(s, stats, train), test, held)
                    for train, test, stats, held in folds
                ]
                for s in candidates
            ]
        )
        mean = errors.mean(axis=1)
        sem = (
            errors.std(axis=1, ddof=1) / np.sqrt(errors.shape[1])
            if errors.shape[1] > 1
            else np.zeros(len(candidates))
        )
        scores = pd.DataFrame(
            {
                "penalty": [c[0] for c in candidates],
                "smoothness": [c[1] for c in candidates],
                metric: mean,
                "sem": sem,
            }
        )
        chosen = candidates[int(np.argmin(mean))]
    else:
        chosen = candidates[0]
    regressor = fitted(chosen, total)
    boot: dict[tuple[str, str], list] = {key: [] for key in regressor.kernel_coef_}
    rng = random_generator(seed)
    grams = np.stack([s.gram for s in group_stats])
    crosses = np.stack([s.cross for s in group_stats])
    yys = np.array([s.yy for s in group_stats])
    sizes = np.array([s.weight for s in group_stats])
    for _ in range(n_bootstrap):
        counts = np.bincount(
            rng.integers(0, len(labels), len(labels)), minlength=len(labels)
        ).astype(float)
        stats = _Stats(
            np.tensordot(counts, grams, 1),
            counts @ crosses,
            float(counts @ yys),
            float(counts @ sizes),
        )
        row_weights = counts[codes]
        used = np.flatnonzero(row_weights > 0)
        replica = fitted(chosen, stats, used, row_weights[used])
        for key, value in replica.kernel_coef_.items():
            boot[key].append(value)
    bootstrap = {
        key: np.array(v, dtype=float).reshape(len(v), len(regressor.kernel_coef_[key]))
        for key, v in boot.items()
    }
    return KernelFit(kernels, regressor, columns, scores, bootstrap, float(confidence))


def _penalty_candidates(smoothness: Any, penalty: Any) -> list[tuple[str, float]]:
    """The (penalty, strength) pairs that the cross-validation of :func:`fit_kernels` compares."""
    if isinstance(smoothness, Mapping):
        spec = dict(smoothness)
    else:
        penalties = [penalty] if isinstance(penalty, str) else list(penalty)
        if not penalties:
            raise ValueError(
                f"penalty must be one of {PENALTIES} or a non-empty sequence, got {penalty!r}"
            )
        spec = {p: smoothness for p in penalties}
    candidates = []
    for name, values in spec.items():
        one_of(PENALTIES)(name, "penalty")
        values = [values] if np.ndim(values) == 0 else list(values)
        if not values:
            raise ValueError(
                f"smoothness must be a number or a non-empty sequence of numbers, got {values!r} "
                f"for the penalty {name!r}"
            )
        candidates += [(name, non_negative_number(v, "smoothness")) for v in values]
    if not candidates:
        raise ValueError("smoothness must name at least one penalty and strength")
    return candidates


def heldout_rmse(estimator: Any, design: DesignMatrix) -> float:
    """Root-mean-square error of a fitted estimator on a design's rows: ``y - X c``.

    ``estimator`` is a :class:`KernelRegression` or any regressor of :mod:`forcefit.regressors`
    (``predict(X)``) fitted on designs of the same library (held-out instances, say), or the
    coefficients of the design's columns.
    """
    if hasattr(estimator, "predict"):
        prediction = estimator.predict(design.X)
    else:
        coef = np.asarray(estimator, dtype=float)
        if coef.shape != (design.X.shape[1],):
            raise ValueError(
                f"estimator must be fitted or {design.X.shape[1]} coefficients, got shape {coef.shape}"
            )
        prediction = design.X @ coef
    residual = design.y - prediction
    return float(np.sqrt(np.mean(residual**2)))

