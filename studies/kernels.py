"""Interaction kernels learned without assumed zones, on two data sets of known truth.

::

    python -m studies.kernels [--out DIR] [--quick] [--seed SEED] [--quiet] ...

The thesis's mare model assumes its zones (repulsion within 4 BL, attraction to 7, the
stallion's reach 9); a kernel (:mod:`forcefit.kernels`) assumes no shape: the strength of each
interaction is a function of distance on a basis (``--basis``, steps by default: piecewise
constant, as the true zones are) every ``--harem-spacing`` BL, fitted with a roughness penalty,
squared second differences or the total variation, whose kind and weight grouped
cross-validation chooses (whole instances held out; second differences ring past a hard edge,
the total variation keeps the jump), with bootstrap bands over instances. Two data sets whose
truth is known:

**Synthetic harem** (:func:`forcefit.synthetic.harem`, hard zones at 4/7/9/10 BL, every mare
with the same coefficients so that one kernel is the truth): a herder kernel (to 16 BL) and a
neighbour kernel (to 12 BL) beside typed inertia, synchronisation and centre attraction,
velocity target, squared loss. The true neighbour kernel is ``+c_rep`` within 4 BL and
``-c_att`` in [4, 7); the true herder kernel ``c_herder`` within 9 BL. Every fourth instance is
held out; the held-out RMSE of the kernel model stands beside that of the typed model with the
true radii (:func:`forcefit.library.harem`) fitted on the same instances.

**Dogsim's sheep** (:func:`dogsim.datasets.herding_trajectories`, Strömbom's r_a = 2, r_s = 65):
a neighbour kernel (to 6 m), a dog kernel and a centre kernel (the centre attraction as a
function of the dog's distance: a dogsim sheep is attracted to the centre only while the dog is
within r_s) to ``--sheep-dog-range`` (100 m), beside typed inertia (the reference, coefficient
1), heading target, the cosine loss (``loss="cosine"``: the
linear heading fit is biased by noisy headings, as the sheep_recovery study shows), beside the
typed Strömbom model with the true radii fitted the same way (:class:`forcefit.model.ForceModel`
with ``heading_loss="cosine"``). True kernels, relative to inertia: rho_a/h = 4 within 2 m,
rho_s/h = 2 within 65 m, and c/h = 2.1 within 65 m of the dog.

Each kernel is read back into zones (:func:`forcefit.kernels.kernel_zones`, tolerance 10 % of
its peak, bootstrap bands counted): where it changes sign, where its first zone ends and where
it vanishes. The kernel's error against the truth (root-mean-square over distance, every kernel
of the data set together) is measured on nested training sets of growing size, and its slope on
log-log axes reported; beside it, the error against the kernels fitted on every training
instance (the estimator's own limit: its variance, without the bias that the design's noise and
smoothing give every fit of these data, typed or not).

Files in ``--out`` (default ``results/kernels``): ``kernels_harem.png``, ``kernels_sheep.png``
(each kernel against its truth, with its band), ``convergence.png`` (error against instances,
log-log, with slopes), ``kernels.csv`` (the tidy kernel tables), ``zones.csv``,
``convergence.csv``, ``summary.json``, ``report.md``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from forcefit.kernels import (
    BASES,
    PENALTIES,
    Kernel,
    fit_kernels,
    heldout_rmse,
    kernel_library,
    plot_kernels,
)
from forcefit.library import harem as harem_library
from forcefit.library import sheep as sheep_library
from forcefit.metrics import mean_directional_error
from forcefit.model import ForceModel
from forcefit.regressors import NonNegativeLeastSquares
from forcefit.synthetic import harem
from forcefit.terms import CentreAttraction, Inertia, Synchronisation
from studies._common import (
    Result,
    StudyConfig,
    StudyDefinition,
    finish,
    markdown_table,
    non_negative_int,
    one_of,
    positive_int,
    positive_ints,
    positive_number,
    positive_numbers,
    setting,
    start,
)

#: the synthetic mares' coefficients (library order: inertia, herder, repulsion, attraction,
#: synchronisation, centre), the same for every mare so that one kernel is the truth
HAREM_COEFFICIENTS = (1.0, 0.8, 0.5, 0.3, 0.3, 0.15)
#: the harem's true zones (BL)
HAREM_RADII = {"repulsion": 4.0, "attraction": 7.0, "herder": 9.0, "synchronisation": 10.0}
#: dogsim's sheep (FlockParams defaults): r_a, r_s and the weights relative to inertia
SHEEP_RADII = {"r_a": 2.0, "r_s": 65.0}
SHEEP_RATIOS = {"repulsion": 2.0 / 0.5, "dog": 1.0 / 0.5, "centre": 1.05 / 0.5}
#: the thresholds of the sheep fits (those of the sheep_recovery study)
SHEEP_MIN_SPEED = 0.5
#: zones: a kernel is zero where |f| <= TOLERANCE * max |f| or its band holds 0
TOLERANCE = 0.1
#: the penalties and strengths that the harem's cross-validation compares: the squared second
#: differences (a smooth kernel) and the total variation (a piecewise-constant one)
SMOOTHNESS = {
    "second_difference": (1e-5, 1e-4, 1e-3, 1e-2, 1e-1),
    "total_variation": (1e-5, 1e-4, 1e-3, 1e-2),
}


@dataclass(frozen=True)
class KernelsConfig(StudyConfig):
    """Settings of the kernels study (each field's help is its option's in ``--help``)."""

    study: ClassVar[str] = "kernels"

    seed: int = setting(0, check=non_negative_int, help="seed of both data sets and the bootstrap")
    harem_instances: int = setting(24, quick=8, check=positive_int, metavar="N",
                                   help="synthetic harem instances (every fourth held out)")
    harem_mares: int = setting(6, check=positive_int, metavar="N", help="mares per harem")
    harem_spacing: float = setting(0.5, check=positive_number, metavar="BL",
                                   help="distance between the harem kernels' knots")
    basis: str = setting("step", check=one_of(BASES), metavar="BASIS",
                         help="the kernels' basis (step: piecewise constant, as the true zones)")
    sheep_episodes: int = setting(16, quick=4, check=positive_int, metavar="N",
                                  help="dogsim episodes (every fourth held out)")
    sheep_n: int = setting(25, check=positive_int, metavar="N", help="sheep per episode")
    sheep_steps: int = setting(300, check=positive_int, metavar="STEPS",
                               help="steps per episode")
    sheep_neighbour_spacing: float = setting(0.5, check=positive_number, metavar="M",
                                             help="distance between the sheep neighbour kernel's knots")
    sheep_dog_spacing: float = setting(2.5, check=positive_number, metavar="M",
                                       help="distance between the dog kernel's knots")
    sheep_dog_range: float = setting(100.0, check=positive_number, metavar="M",
                                     help="largest range of the dog kernel (less where the data end)")
    sheep_smoothness: tuple[float, ...] = setting((1e-5, 1e-4, 1e-3), quick=(1e-4,),
                                                  check=positive_numbers, metavar="W",
                                                  help="smoothness candidates of the sheep's cross-validation "
                                                       "(each with both penalties)")
    n_bootstrap: int = setting(40, quick=3, check=non_negative_int,
                               help="bootstrap resamples of the harem's instances")
    sheep_bootstrap: int = setting(10, quick=2, check=non_negative_int,
                                   help="bootstrap resamples of the sheep's episodes (cosine fits are slow)")
    harem_counts: tuple[int, ...] = setting((2, 4, 8, 12, 18), quick=(2, 3, 6), check=positive_ints,
                                            metavar="N", help="training instances of the harem's convergence")
    sheep_counts: tuple[int, ...] = setting((2, 4, 8, 12), quick=(2, 3), check=positive_ints,
                                            metavar="N", help="training episodes of the sheep's convergence")

    def check(self) -> None:
        train_harem = self.harem_instances - self.harem_instances // 4
        if self.harem_instances < 4 or max(self.harem_counts) > train_harem or min(self.harem_counts) < 2:
            raise ValueError(
                f"harem_counts must not exceed the {train_harem} training instances of "
                f"harem_instances={self.harem_instances} (at least 4), nor fall below 2 (the "
                f"smoothness is cross-validated over instances), got {self.harem_counts}"
            )
        train_sheep = self.sheep_episodes - self.sheep_episodes // 4
        if self.sheep_episodes < 4 or max(self.sheep_counts) > train_sheep:
            raise ValueError(
                f"sheep_counts must not exceed the {train_sheep} training episodes of "
                f"sheep_episodes={self.sheep_episodes} (at least 4), got {self.sheep_counts}"
            )


# -- truths ----------------------------------------------------------------------------------
def harem_truth() -> dict[str, Any]:
    """The synthetic harem's true kernels (functions of distance) and their zones."""
    c = HAREM_COEFFICIENTS
    r = HAREM_RADII

    def neighbours(d: float) -> float:
        return c[2] if d < r["repulsion"] else (-c[3] if d < r["attraction"] else 0.0)

    def herder(d: float) -> float:
        return c[1] if d < r["herder"] else 0.0

    return {
        "functions": {"neighbours": neighbours, "herder": herder},
        "zones": {
            "neighbours": {"sign_change": r["repulsion"], "vanishes_beyond": r["attraction"],
                           "first_zone_ends": r["repulsion"]},
            "herder": {"sign_change": None, "vanishes_beyond": r["herder"], "first_zone_ends": r["herder"]},
        },
    }


def sheep_truth() -> dict[str, Any]:
    """Dogsim's sheep's true kernels relative to inertia, and their zones."""

    def neighbours(d: float) -> float:
        return SHEEP_RATIOS["repulsion"] if d < SHEEP_RADII["r_a"] else 0.0

    def herder(d: float) -> float:
        return SHEEP_RATIOS["dog"] if d < SHEEP_RADII["r_s"] else 0.0

    def centre(d: float) -> float:  # a function of the dog's distance: the threat response
        return SHEEP_RATIOS["centre"] if d < SHEEP_RADII["r_s"] else 0.0

    return {
        "functions": {"neighbours": neighbours, "herder": herder, "centre": centre},
        "zones": {
            "centre": {"sign_change": None, "vanishes_beyond": SHEEP_RADII["r_s"],
                       "first_zone_ends": SHEEP_RADII["r_s"]},
            "neighbours": {"sign_change": None, "vanishes_beyond": SHEEP_RADII["r_a"],
                           "first_zone_ends": SHEEP_RADII["r_a"]},
            "herder": {"sign_change": None, "vanishes_beyond": SHEEP_RADII["r_s"],
                       "first_zone_ends": SHEEP_RADII["r_s"]},
        },
    }


# -- the two data sets ---------------------------------------------------------------------------
def harem_kernels(spacing: float, basis: str = "step") -> list[Kernel]:
    """The harem's kernels: the herder to 16 BL, the neighbours to 12 BL (Lu et al.'s form)."""
    return [
        Kernel("herder", np.arange(0.0, 16.0 + 1e-9, spacing), basis=basis),
        Kernel("neighbours", np.arange(0.0, 12.0 + 1e-9, spacing), basis=basis, normalise="count"),
    ]


def sheep_kernels(neighbour_spacing: float, dog_spacing: float, dog_range: float = 100.0,
                  basis: str = "step") -> list[Kernel]:
    """The sheep's kernels: the neighbours to 6 m (Strömbom's unit sum), the dog to ``dog_range``,
    and the centre attraction as a function of the dog's distance (to ``dog_range``).

    The centre kernel is the model of what the truth has: a dogsim sheep is attracted to the
    flock's centre only while the dog is within r_s (beyond, it stands or grazes), so a centre
    attraction of constant strength is a term the truth lacks past r_s.
    """
    dog_knots = np.arange(0.0, dog_range + 1e-9, dog_spacing)
    return [
        Kernel("neighbours", np.arange(0.0, 6.0 + 1e-9, neighbour_spacing), basis=basis, normalise="unit"),
        Kernel("herder", dog_knots, basis=basis),
        Kernel("centre", dog_knots, basis=basis),
    ]


def dog_reach(data: Any, min_speed: float) -> float:
    """The largest dog distance among the rows a heading design of ``data`` fits."""
    from forcefit.library import instance_frames

    reach = 0.0
    for traj in data:
        frames = instance_frames(traj, min_speed=min_speed, min_displacement=0.0)
        rows = frames.fit_mask & frames.moving_before
        distance = np.linalg.norm(frames.positions - frames.herder[:, None, :], axis=-1)
        if rows.any():
            reach = max(reach, float(distance[rows].max()))
    return reach


def _split(data: Any) -> tuple[list[str], list[str]]:
    names = [t.instance for t in data]
    test = names[3::4]
    return [n for n in names if n not in test], test


def _zones(fit: Any, truth: dict[str, Any]) -> dict[str, Any]:
    zones = fit.zones(TOLERANCE)
    out = {}
    for row in zones.itertuples():
        recovered = {
            "sign_change": None if math.isnan(row.sign_change) else float(row.sign_change),
            "vanishes_beyond": float(row.vanishes_beyond),
            "first_zone_ends": float(row.first_zone_ends),
        }
        out[row.kernel] = {"true": truth["zones"][row.kernel], "recovered": recovered}
    return out


def _slope(counts: list[int], errors: list[float]) -> float | None:
    """The slope of log error against log count, over the positive errors (None below two)."""
    points = [(c, e) for c, e in zip(counts, errors, strict=True) if e > 0]
    if len(points) < 2:
        return None
    c, e = np.array(points, dtype=float).T
    return float(np.polyfit(np.log(c), np.log(e), 1)[0])


def run_harem(config: KernelsConfig) -> dict[str, Any]:
    """The synthetic harem: kernels, zones, held-out RMSE beside the typed model, convergence."""
    config.log(f"harem: {config.harem_instances} instances of {config.harem_mares} mares")
    coefficients = np.tile(HAREM_COEFFICIENTS, (config.harem_mares, 1))
    data, _ = harem(
        n_instances=config.harem_instances, n_mares=config.harem_mares, seed=config.seed,
        coefficients=coefficients, radii=HAREM_RADII, zone_width=0.0,
    )
    train, test = _split(data)
    kernels = harem_kernels(config.harem_spacing, config.basis)
    library = kernel_library(kernels, typed=[Inertia(), Synchronisation(HAREM_RADII["synchronisation"]),
                                             CentreAttraction()])
    typed = harem_library(**{k: HAREM_RADII[k] for k in ("repulsion", "attraction", "herder",
                                                         "synchronisation")})
    design = library.design(data.subset(train))
    fit = fit_kernels(design, kernels, smoothness=SMOOTHNESS, cv=min(4, len(train)), n_bootstrap=config.n_bootstrap,
                      seed=config.seed)
    held = library.design(data.subset(test))
    typed_fit = NonNegativeLeastSquares().fit(*_xy(typed.design(data.subset(train))))
    truth = harem_truth()
    rmse_kernel = heldout_rmse(fit.regressor, held)
    rmse_typed = heldout_rmse(typed_fit, typed.design(data.subset(test)))
    config.log(f"harem: held-out RMSE kernel {rmse_kernel:.4f}, typed {rmse_typed:.4f}")
    limit = fit.functions()  # the kernels fitted on every training instance
    convergence = []
    for n in config.harem_counts:
        part = library.design(data.subset(train[:n]))
        small = fit_kernels(part, kernels, smoothness=SMOOTHNESS, cv=min(4, n), n_bootstrap=0)
        convergence.append({"data": "harem", "instances": n, "error": small.error(truth["functions"]),
                            "error_vs_all": small.error(limit), "penalty": small.penalty,
                            "smoothness": small.smoothness})
        config.log(f"harem: {n} instances, kernel error {convergence[-1]['error']:.4f}")
    counts = [c["instances"] for c in convergence]
    return {
        "fit": fit, "truth": truth, "convergence": convergence,
        "summary": {
            "kernels": _zones(fit, truth),
            "heldout_rmse_kernel": rmse_kernel,
            "heldout_rmse_typed": rmse_typed,
            "rmse_ratio": rmse_kernel / rmse_typed,
            "convergence_slope": _slope(counts, [c["error"] for c in convergence]),
            "convergence_slope_vs_all": _slope(counts, [c["error_vs_all"] for c in convergence]),
            "convergence": convergence,
            "penalty": fit.penalty,
            "smoothness": fit.smoothness,
            "cv_scores": fit.cv_scores.to_dict(orient="list"),
            "typed_coefficients_kernel_model": fit.typed_coef,
            "typed_model_coefficients": dict(zip(typed.names, typed_fit.coef_.tolist(), strict=True)),
            "kernel_error": fit.error(truth["functions"]),
            "train_instances": train,
            "test_instances": test,
            "rows": int(design.n_rows),
        },
    }


def _xy(design: Any) -> tuple[np.ndarray, np.ndarray]:
    return design.X, design.y


def _directional_error(design: Any, coef_with_reference: np.ndarray) -> float:
    force = np.einsum("rak,k->ra", design.features, coef_with_reference)
    return mean_directional_error(force, design.headings)


def run_sheep(config: KernelsConfig) -> dict[str, Any]:
    """Dogsim's sheep: kernels (cosine loss), zones, held-out error beside the typed model."""
    from dogsim.datasets import herding_trajectories

    config.log(f"sheep: {config.sheep_episodes} episodes of {config.sheep_n} sheep, {config.sheep_steps} steps")
    data = herding_trajectories(n_sheep=config.sheep_n, n_episodes=config.sheep_episodes,
                                max_steps=config.sheep_steps, seed=config.seed)
    train, test = _split(data)
    # the dog kernels end where the data end: at --sheep-dog-range, or the last knot that the
    # smallest training set still reaches (a kernel beyond every pair is not identified)
    reach = min(dog_reach(data.subset(train[:n]), SHEEP_MIN_SPEED) for n in (len(train), *config.sheep_counts))
    spacing = config.sheep_dog_spacing
    # (one knot short of the reach, so that the last bin of a step basis holds rows too)
    dog_range = min(config.sheep_dog_range, spacing * (math.floor(reach / spacing - 1e-9) - 1))
    config.log(f"sheep: the dog kernel reaches {dog_range:g} m (the data reach {reach:.1f} m)")
    kernels = sheep_kernels(config.sheep_neighbour_spacing, spacing, dog_range, config.basis)
    library = kernel_library(kernels, typed=[Inertia()])
    options = {"min_speed": SHEEP_MIN_SPEED, "min_displacement": 0.0}
    design = library.design(data.subset(train), "heading", **options)
    fit = fit_kernels(design, kernels, smoothness=config.sheep_smoothness, penalty=PENALTIES, loss="cosine",
                      library=library, cv=min(4, len(train)),
                      n_bootstrap=config.sheep_bootstrap, seed=config.seed)
    held = library.design(data.subset(test), "heading", **options)
    typed = ForceModel(library=sheep_library(**SHEEP_RADII), target="heading", grouping="pooled",
                       heading_loss="cosine", min_speed=SHEEP_MIN_SPEED, min_displacement=0.0)
    typed.fit(data.subset(train))
    typed_held = typed.design(data.subset(test))
    truth = sheep_truth()
    typed_coef = typed.coef_[0]
    k_ref = typed.library_.names.index("inertia")
    rmse_kernel = heldout_rmse(fit.regressor, held)
    rmse_typed = heldout_rmse(np.delete(typed_coef, k_ref), typed_held)
    k_ref_kernel = library.names.index("inertia")
    direction_kernel = _directional_error(held, np.insert(fit.regressor.coef_, k_ref_kernel, 1.0))
    direction_typed = _directional_error(typed_held, typed_coef)
    config.log(f"sheep: held-out perpendicular RMSE kernel {rmse_kernel:.4f}, typed {rmse_typed:.4f}")
    limit = fit.functions()
    convergence = []
    for n in config.sheep_counts:
        part = library.design(data.subset(train[:n]), "heading", **options)
        small = fit_kernels(part, kernels, smoothness=fit.smoothness, penalty=fit.penalty, loss="cosine",
                            library=library, n_bootstrap=0)
        convergence.append({"data": "sheep", "instances": n, "error": small.error(truth["functions"]),
                            "error_vs_all": small.error(limit), "penalty": small.penalty,
                            "smoothness": small.smoothness})
        config.log(f"sheep: {n} episodes, kernel error {convergence[-1]['error']:.4f}")
    counts = [c["instances"] for c in convergence]
    return {
        "fit": fit, "truth": truth, "convergence": convergence,
        "summary": {
            "kernels": _zones(fit, truth),
            "dog_range": dog_range,
            "heldout_rmse_kernel": rmse_kernel,
            "heldout_rmse_typed": rmse_typed,
            "rmse_ratio": rmse_kernel / rmse_typed,
            "heldout_directional_error_kernel": direction_kernel,
            "heldout_directional_error_typed": direction_typed,
            "convergence_slope": _slope(counts, [c["error"] for c in convergence]),
            "convergence_slope_vs_all": _slope(counts, [c["error_vs_all"] for c in convergence]),
            "convergence": convergence,
            "penalty": fit.penalty,
            "smoothness": fit.smoothness,
            "cv_scores": fit.cv_scores.to_dict(orient="list"),
            "typed_coefficients_kernel_model": fit.typed_coef,
            "typed_model_coefficients": dict(zip(typed.library_.names, typed_coef.tolist(), strict=True)),
            "kernel_error": fit.error(truth["functions"]),
            "train_instances": train,
            "test_instances": test,
            "rows": int(design.n_rows),
        },
    }


# -- figures and report ------------------------------------------------------------------------
def kernels_figure(part: dict[str, Any], title: str) -> Figure:
    """Each kernel of a data set against its truth, with its bootstrap band."""
    n = len(part["fit"].kernels)
    figure = Figure(figsize=(4.5 * n, 3.4))
    axes = figure.subplots(1, n)
    plot_kernels(part["fit"].table(400), truth=part["truth"]["functions"], ax=axes)
    figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    return figure


def convergence_figure(table: pd.DataFrame, slopes: dict[str, float | None]) -> Figure:
    """The kernels' error against the amount of data, log-log, with the fitted slopes."""
    figure = Figure(figsize=(5, 3.6))
    axis = figure.subplots()
    for (name, part), colour in zip(table.groupby("data", sort=False), ("tab:blue", "tab:red"), strict=False):
        slope = slopes[name]
        label = f"{name} against the truth" + ("" if slope is None else f" (slope {slope:.2f})")
        axis.loglog(part["instances"], part["error"], "o-", color=colour, label=label)
        limit = part[part["error_vs_all"] > 0]
        axis.loglog(limit["instances"], limit["error_vs_all"], "s--", color=colour, alpha=0.7,
                    label=f"{name} against its all-data fit")
    axis.set_xlabel("training instances (harem) / episodes (sheep)")
    axis.set_ylabel("RMS kernel error against the truth")
    axis.legend(fontsize=8)
    figure.tight_layout()
    return figure


def _fmt(value: Any) -> str:
    return "—" if value is None else f"{value:.2f}"


def _report(summary: dict[str, Any], figures: dict[str, str]) -> str:
    lines = ["# Interaction kernels without assumed zones", ""]
    for name, title in (("harem", "Synthetic harem (hard zones 4/7/9 BL)"),
                        ("sheep", "Dogsim's sheep (r_a = 2 m, r_s = 65 m)")):
        part = summary[name]
        lines += [f"## {title}", "", "| kernel | sign change: true / recovered | first zone ends: true / "
                  "recovered | vanishes beyond: true / recovered |", "|---|---|---|---|"]
        for kernel, zone in part["kernels"].items():
            t, r = zone["true"], zone["recovered"]
            lines.append(
                f"| {kernel} | {_fmt(t['sign_change'])} / {_fmt(r['sign_change'])} | "
                f"{_fmt(t['first_zone_ends'])} / {_fmt(r['first_zone_ends'])} | "
                f"{_fmt(t['vanishes_beyond'])} / {_fmt(r['vanishes_beyond'])} |"
            )
        lines += [
            "",
            f"Held-out RMSE: kernel model {part['heldout_rmse_kernel']:.4f}, typed model with the "
            f"true radii {part['heldout_rmse_typed']:.4f} (ratio {part['rmse_ratio']:.3f}); "
            f"penalty chosen {part['penalty']} of strength {part['smoothness']:g}; kernel error against the truth "
            f"{part['kernel_error']:.4f}; its slope against the training instances on log-log axes "
            f"{_fmt(part['convergence_slope'])} (against the all-data fit "
            f"{_fmt(part['convergence_slope_vs_all'])}).",
        ]
        if "heldout_directional_error_kernel" in part:
            lines.append(
                f"Held-out directional error (1 - cos): kernel {part['heldout_directional_error_kernel']:.4f}, "
                f"typed {part['heldout_directional_error_typed']:.4f}."
            )
        lines += ["", f"![{name} kernels]({figures[name]})", ""]
    table = pd.DataFrame(summary["harem"]["convergence"] + summary["sheep"]["convergence"])
    lines += ["## Error against the amount of data", "", markdown_table(table), "",
              f"![convergence]({figures['convergence']})", ""]
    lines.append(
        f"Zones: a kernel counts as zero where |f| <= {TOLERANCE:g} of its peak or its "
        f"{int(100 * summary['confidence'])} % bootstrap band holds 0 (forcefit.kernels.kernel_zones)."
    )
    return "\n".join(lines)


def run(config: KernelsConfig | None = None) -> Result:
    """Run the study (see the module docstring) and write its files."""
    config, out, clock = start(KernelsConfig, config)
    parts = {"harem": run_harem(config), "sheep": run_sheep(config)}
    figures = {}
    for name, title in (("harem", "synthetic harem: kernels against the truth (dashed)"),
                        ("sheep", "dogsim's sheep: kernels relative to inertia against the truth (dashed)")):
        path = out / f"kernels_{name}.png"
        kernels_figure(parts[name], title).savefig(path, dpi=120)
        figures[name] = path
    convergence = pd.DataFrame(parts["harem"]["convergence"] + parts["sheep"]["convergence"])
    convergence.to_csv(out / "convergence.csv", index=False)
    slopes = {name: parts[name]["summary"]["convergence_slope"] for name in parts}
    path = out / "convergence.png"
    convergence_figure(convergence, slopes).savefig(path, dpi=120)
    figures["convergence"] = path
    tables = {name: parts[name]["fit"].table(200).assign(data=name) for name in parts}
    kernels = pd.concat(tables.values(), ignore_index=True)
    kernels.to_csv(out / "kernels.csv", index=False)
    zones = pd.concat([parts[n]["fit"].zones(TOLERANCE).assign(data=n) for n in parts], ignore_index=True)
    zones.to_csv(out / "zones.csv", index=False)
    summary = {
        "config": config.record(),
        "tolerance": TOLERANCE,
        "confidence": parts["harem"]["fit"].confidence,
        "harem": parts["harem"]["summary"],
        "sheep": parts["sheep"]["summary"],
    }
    seconds = clock()
    summary["seconds"] = seconds
    result = Result(config, out, {"kernels": kernels, "zones": zones, "convergence": convergence},
                    figures, seconds=seconds)
    return finish(result, summary, _report(summary, {k: p.name for k, p in figures.items()}),
                  shown=[zones.to_string(index=False)])


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's rows: the zones the kernels find against the assumed ones."""
    harem_zones = summary["harem"]["kernels"]
    sheep_zones = summary["sheep"]["kernels"]
    return [
        ("harem neighbour kernel: sign change / vanishes (BL)", "4 / 7 (assumed)",
         f"{_fmt(harem_zones['neighbours']['recovered']['sign_change'])} / "
         f"{_fmt(harem_zones['neighbours']['recovered']['vanishes_beyond'])}"),
        ("harem herder kernel vanishes (BL)", "9 (assumed)",
         _fmt(harem_zones["herder"]["recovered"]["vanishes_beyond"])),
        ("harem held-out RMSE, kernel / typed", "not in the thesis",
         f"{summary['harem']['heldout_rmse_kernel']:.4f} / {summary['harem']['heldout_rmse_typed']:.4f}"),
        ("sheep repulsion ends / dog repulsion ends (m)", "2 / 65 (Strömbom)",
         f"{_fmt(sheep_zones['neighbours']['recovered']['first_zone_ends'])} / "
         f"{_fmt(sheep_zones['herder']['recovered']['first_zone_ends'])}"),
    ]


#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    KernelsConfig, run, headline_rows,
    description="Interaction kernels learned without assumed zones, on the synthetic harem and dogsim's sheep.",
)
main = STUDY.main
reproduce = STUDY.reproduce

__all__ = [
    "HAREM_COEFFICIENTS",
    "HAREM_RADII",
    "SHEEP_RADII",
    "SHEEP_RATIOS",
    "STUDY",
    "KernelsConfig",
    "convergence_figure",
    "harem_kernels",
    "harem_truth",
    "headline_rows",
    "kernels_figure",
    "main",
    "reproduce",
    "run",
    "run_harem",
    "run_sheep",
    "sheep_kernels",
    "sheep_truth",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
