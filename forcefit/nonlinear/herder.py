"""A herder's rules fitted from tracks: the switch threshold and the offsets, with the coefficients.

A library of herder terms (:mod:`forcefit.herding`, the preset :func:`forcefit.library.herder`)
fits the herder's rows. Its coefficients are linear; its switch threshold and its offsets are
nonlinear parameters, fitted together with the coefficients by :func:`forcefit.nonlinear.fit_radii`
through the smooth gate. :func:`fit_herder` does that and checks first that the switch can be
fitted at all: the measured quantity the switch reads must cross the threshold's range in the
fitted rows (a herder that never switches tells nothing of where it would). The threshold's
range defaults to the quantity's own range in the data (its 2nd to 98th percentile), so that no
guess of the answer enters the fit.

The result's :attr:`HerderFit.table` is the tidy coefficient table with one row more per
nonlinear parameter (``threshold``, ``collect_offset``, ...; instance and individual ``"*"``, as
they are common to every fit group); :attr:`HerderFit.predictive_library` has the hard gates.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from forcefit.data import Trajectories, TrajectorySet
from forcefit.geometry import ArrayGeometry
from forcefit.herding import SWITCHES, HerderTerm, switch_quantity
from forcefit.library import ForceLibrary, as_trajectory_set, herder
from forcefit.model import ALL, ForceModel
from forcefit.nonlinear.radii import RadiiFit, fit_radii, library_radii
from forcefit.validation import number

#: percentiles of the switch quantity that bound the threshold by default
DEFAULT_PERCENTILES = (2.0, 98.0)


def _gated(library: ForceLibrary) -> list[HerderTerm]:
    if not isinstance(library, ForceLibrary):
        raise TypeError(f"library must be a ForceLibrary, got {type(library).__name__}")
    if library.focal != "herder":
        raise ValueError(
            f"library must hold herder terms (forcefit.herding), got the followers' terms "
            f"{list(library.names)}"
        )
    gated = [t for t in library if isinstance(t, HerderTerm)]
    if not gated:
        raise ValueError(f"library has no gated herder term (Collect, Drive, Chase): {list(library.names)}")
    return gated


def herder_phases(
    data: TrajectorySet | Trajectories | Sequence[Trajectories],
    library: ForceLibrary,
    *,
    min_speed: float | None = None,
    min_displacement: float = 2.0,
) -> pd.DataFrame:
    """The herder's switch at every frame: the measured quantity and each gated term's phase.

    Parameters
    ----------
    data : trajectories with a herder
    library : ForceLibrary
        Of herder terms; its thresholds decide the phases (hard gates, whatever the widths).
    min_speed, min_displacement : float
        As in :meth:`forcefit.library.ForceLibrary.design` (``fitted`` marks the rows it fits).

    Returns
    -------
    DataFrame
        One row per instance and frame 1 .. n_frames - 2: ``instance``, ``frame``, one column
        per switch quantity used (``spread``, ``rear_distance``), ``on_<term>`` (bool) per gated
        term, and ``fitted`` (the herder moves: the row enters a fit).
    """
    gated = _gated(library)
    data = as_trajectory_set(data)
    library.check_data(data)
    tables = []
    for traj in data:
        frames = library.frames(traj, min_speed=min_speed, min_displacement=min_displacement)
        scene = library.scene(frames)
        g = ArrayGeometry(scene)
        table = {"instance": np.full(frames.frames.shape, frames.instance, dtype=object), "frame": frames.frames}
        for term in gated:
            if term.switch not in table:
                table[term.switch] = np.asarray(
                    switch_quantity(g, term.switch, term.goal), dtype=float
                ).reshape(-1)
        for term in gated:
            table[f"on_{term.name}"] = term.phase(scene)
        table["fitted"] = frames.fit_mask[:, 0]
        tables.append(pd.DataFrame(table))
    return pd.concat(tables, ignore_index=True)


@dataclass(frozen=True)
class HerderFit:
    """A herder model fitted by :func:`fit_herder`.

    Attributes
    ----------
    parameters : dict
        The fitted nonlinear parameters by name (``threshold``, ``collect_offset``, ...).
    coefficients : DataFrame
        The tidy coefficient table of the linear coefficients (instance, individual, term,
        value, identified).
    library : ForceLibrary
        The library at the fitted parameters, smooth gates (as fitted).
    switch : dict
        Per switch quantity used: its range in the fitted rows, ``(min, max)``.
    radii_fit : RadiiFit
        The underlying fit (starts, statuses, profiles).
    """

    parameters: dict[str, float]
    coefficients: pd.DataFrame
    library: ForceLibrary
    switch: dict[str, tuple[float, float]]
    radii_fit: RadiiFit

    @property
    def table(self) -> pd.DataFrame:
        """The coefficients and one row per nonlinear parameter (instance, individual ``"*"``)."""
        extra = pd.DataFrame(
            {
                "instance": ALL,
                "individual": ALL,
                "term": list(self.parameters),
                "value": [float(v) for v in self.parameters.values()],
                "identified": True,
            }
        )
        return pd.concat([self.coefficients, extra], ignore_index=True)

    @property
    def predictive_library(self) -> ForceLibrary:
        """The fitted library with hard gates (``width=0``): the model for prediction."""
        library = copy.deepcopy(self.library)
        for term in library:
            if isinstance(term, HerderTerm):
                term.set_params(width=0.0)
        return library

    @property
    def model(self) -> ForceModel:
        """A fitted :class:`~forcefit.model.ForceModel` of the herder's rows (smooth gates)."""
        return self.radii_fit.model

    def coefficient(self, term: str, individual: str | None = None) -> float:
        """The coefficient of ``term`` (of ``individual``, when there are several)."""
        rows = self.coefficients[self.coefficients["term"] == term]
        if individual is not None:
            rows = rows[rows["individual"] == individual]
        if len(rows) != 1:
            raise ValueError(
                f"term {term!r} has {len(rows)} coefficients; name the individual (one of "
                f"{sorted(set(self.coefficients['individual']))})"
            )
        return float(rows["value"].iloc[0])


def fit_herder(
    data: TrajectorySet | Trajectories | Sequence[Trajectories],
    library: ForceLibrary | None = None,
    grouping: str = "shared",
    *,
    bounds: Mapping[str, Sequence[float]] | None = None,
    starts: int | Sequence[Mapping[str, float]] = 4,
    seed: int | np.random.Generator | None = 0,
    scan: int = 1,
    scan_step: float | None = None,
    min_speed: float | None = None,
    min_displacement: float = 2.0,
    max_iter: int = 200,
    tol: float = 1e-8,
    verbose: bool = False,
) -> HerderFit:
    """Fit a herder's model: coefficients, switch threshold and offsets, on the herder's rows.

    Parameters
    ----------
    data : TrajectorySet, Trajectories or list of Trajectories
        With a herder in every instance.
    library : ForceLibrary, default :func:`forcefit.library.herder`
        Herder terms with smooth gates (``width > 0``).
    grouping : {"shared", "specific", "pooled"}, default "shared"
        As in :func:`forcefit.nonlinear.fit_radii` (one herder: "shared" fits it across
        instances).
    bounds : mapping, optional
        ``{name: (low, high)}`` of some parameters (names as in
        :func:`forcefit.nonlinear.library_radii`). A threshold's default is the range of its
        switch quantity in the fitted rows (percentiles :data:`DEFAULT_PERCENTILES`); the
        offsets' is a quarter to four times their value.
    starts, seed, scan, scan_step, min_speed, min_displacement, max_iter, tol, verbose
        As in :func:`forcefit.nonlinear.fit_radii`.

    Returns
    -------
    HerderFit

    Raises
    ------
    ValueError
        When the switch quantity never crosses its threshold's bounds in the fitted rows (the
        message names the quantity and both ranges), or the library holds no herder terms.
    """
    data = as_trajectory_set(data)
    library = herder() if library is None else library
    gated = _gated(library)
    phases = herder_phases(data, library, min_speed=min_speed, min_displacement=min_displacement)
    rows = phases[phases["fitted"].to_numpy(dtype=bool)]
    if rows.empty:
        raise ValueError(
            "no moving frames: the herder never moves in these data (it stays within "
            f"min_displacement={min_displacement} of its start, or no frame reaches min_speed)"
        )
    names = library_radii(library)
    box: dict[str, tuple[float, float]] = {}
    ranges: dict[str, tuple[float, float]] = {}
    for term in gated:
        q = rows[term.switch].to_numpy(dtype=float)
        q = q[np.isfinite(q)]
        if q.size == 0:
            raise ValueError(f"the switch quantity {term.switch!r} ({SWITCHES[term.switch]}) is never defined")
        ranges[term.switch] = (float(q.min()), float(q.max()))
        threshold = next(
            (n for n in names if "threshold" in n and (n == "threshold" or n.startswith(f"{term.name}__"))),
            None,
        )
        if threshold is None or threshold in box:
            continue
        if bounds is not None and threshold in bounds:
            low, high = (float(v) for v in bounds[threshold])
        else:
            low, high = (float(v) for v in np.percentile(q, DEFAULT_PERCENTILES))
        if q.max() <= low or q.min() >= high or not low < high:
            raise ValueError(
                f"the switch quantity {term.switch!r} ({SWITCHES[term.switch]}) ranges over "
                f"[{q.min():.4g}, {q.max():.4g}] in the fitted rows and never crosses the bounds "
                f"of {threshold!r}, [{low:.4g}, {high:.4g}]: the herder never switches there, so "
                "the threshold cannot be fitted"
            )
        box[threshold] = (low, high)
    if bounds is not None:
        for key, pair in bounds.items():
            if key not in box:
                box[key] = tuple(float(v) for v in pair)  # type: ignore[assignment]
    fit = fit_radii(
        data,
        library,
        grouping,  # type: ignore[arg-type]
        starts=starts,
        seed=seed,
        bounds=box,
        scan=scan,
        scan_step=scan_step,
        min_speed=min_speed,
        min_displacement=min_displacement,
        max_iter=max_iter,
        tol=tol,
        verbose=verbose,
    )
    return HerderFit(
        parameters=dict(fit.radii),
        coefficients=fit.coefficients,
        library=fit.library,
        switch=ranges,
        radii_fit=fit,
    )


def threshold_exponent(n: Sequence[float], thresholds: Sequence[float]) -> tuple[float, float]:
    """Slope and intercept of ``log threshold`` against ``log n`` (least squares).

    Strömbom's dog switches at ``r_a N^(2/3)``: slope 2/3, intercept ``log r_a``.

    Parameters
    ----------
    n, thresholds : sequences of positive numbers, the same length (at least 2)

    Returns
    -------
    (slope, intercept)
    """
    n_arr = np.asarray(n, dtype=float)
    t_arr = np.asarray(thresholds, dtype=float)
    if n_arr.shape != t_arr.shape or n_arr.ndim != 1 or n_arr.size < 2:
        raise ValueError(
            f"n and thresholds must be 1-d of one length >= 2, got shapes {n_arr.shape} and {t_arr.shape}"
        )
    for value in (*n_arr, *t_arr):
        number(0, low_open=True)(float(value), "n and thresholds")
    slope, intercept = np.polyfit(np.log(n_arr), np.log(t_arr), 1)
    return float(slope), float(intercept)


__all__ = ["DEFAULT_PERCENTILES", "HerderFit", "fit_herder", "herder_phases", "threshold_exponent"]
