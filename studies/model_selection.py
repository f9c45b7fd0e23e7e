"""Which force library generalises to held-out herding instances? (beyond the thesis)

::

    python -m studies.model_selection [--out DIR] [--quick] [--data FILE.csv [--fps FPS]]
                                      [--n-jobs N] [--seed N] [--no-harem] [--no-sheep] [--fresh]
                                      [--alphas A ...] [--radii R ...] [--candidates NAME ...]

The thesis chose its mare model by eye and one ablation (section 4.5). This study ranks candidate
libraries by how well they predict *instances they were not fitted to*
(:func:`forcefit.selection.compare_libraries`, leave-one-instance-out), and searches the
regularisation strength and the zone radii with scikit-learn's ``GridSearchCV`` on
instance-grouped folds.

Harem (:func:`forcefit.datasets.load_harem`, 12 synthetic instances whose generating library is
the six-term model with 1 BL soft zone edges; ``--quick``: four 8 s instances)
    candidates: the six-term model, each five-term ablation, the thesis's hard-edged six-term
    model, and three smaller ones (inertia + herder + synchronisation, inertia + herder, inertia
    only). Shared coefficients (one vector per mare) fitted on 11 instances predict the 12th;
    ranked by held-out rollout RMSE. The true library should come first.
    ``GridSearchCV`` over ``regressor__alpha`` (non-negative ridge) and the repulsion radius
    (with the attraction zone's inner edge tied to it), scored by :meth:`ForceModel.score`
    (held-out one-step velocity R²); and a sweep of the repulsion radius scored by held-out
    rollout RMSE.
Sheep (``dogsim.datasets.herding_trajectories``: Strömbom's sheep herded by the heuristic dog)
    candidates: Strömbom's four terms, each ablation (inertia is the reference of the heading
    target, so it stays), and the four terms plus an alignment term that is not in the
    generating model. Pooled coefficients relative to inertia (``target="heading"``),
    leave-one-episode-out, ranked by held-out one-step directional error; ``GridSearchCV`` over
    the sheep repulsion radius r_a and the dog-detection radius r_s. Skipped with a message
    when ``dogsim.datasets`` is not available.

Your data: ``--data FILE.csv`` (a long CSV, :func:`forcefit.data.read_csv`; ``--fps`` for one
without an fps column) replaces the built-in data of every part that runs, its instances the
folds: ``--no-sheep`` ranks the harem candidates on it (a herder and followers in body lengths),
``--no-harem`` the sheep candidates (Strömbom's terms with the simulator's radii in m and speeds
in m per step). The generating library is then unknown, so no rank of it is reported; with
``--quick`` only the grids are small.

Files in ``--out`` (default ``results/model_selection``): ``harem_comparison.csv``,
``harem_folds.csv``, ``harem_grid_search.csv``, ``harem_radius_sweep.csv``,
``sheep_comparison.csv``, ``sheep_folds.csv``, ``sheep_grid_search.csv``, the figures
``harem_comparison.png``, ``harem_grid_search.png``, ``sheep_comparison.png``,
``summary.json`` and ``report.md``. Finished steps are cached in ``DIR/cache`` (keyed by the settings), so an
interrupted run resumes; ``--fresh`` ignores the cache.

The helpers :func:`harem_setup`, :func:`sheep_setup`, :func:`harem_model`, :func:`sheep_model`
and :func:`strombom_truth`, and the run of the parts (:func:`run_parts`, :func:`cache_settings`),
are shared with :mod:`studies.ablation`.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from sklearn.model_selection import ParameterGrid

from forcefit.data import TrajectorySet, read_csv
from forcefit.library import ForceLibrary
from forcefit.library import harem as harem_library
from forcefit.library import sheep as sheep_library
from forcefit.model import ForceModel
from forcefit.regressors import NonNegativeRidge
from forcefit.selection import (
    compare_libraries,
    grid_search,
    tie_parameters,
)
from forcefit.synthetic import HaremTruth
from forcefit.terms import HerderRepulsion, Inertia, Synchronisation
from studies._common import (
    Cache,
    Clock,
    Progress,
    Result,
    StudyConfig,
    StudyDefinition,
    data_setting,
    file_digest,
    finish,
    fmt,
    fps_setting,
    json_ready,
    non_negative_int,
    non_negative_numbers,
    records,
    setting,
    start,
)

NAME = "model_selection"

#: the thesis's zone radii (BL), section 4.3.1
RADII = {"repulsion": 4.0, "attraction": 7.0, "herder": 9.0, "synchronisation": 10.0}
#: width (BL) of the soft zone edges of the synthetic harem (forcefit.synthetic.harem)
ZONE_WIDTH = 1.0
#: durations (s) of the instances of the quick synthetic harem
QUICK_DURATIONS = (8.0, 8.0, 8.0, 8.0)
#: the sheep fit: speeds below this (m per step, fps 1) are standing frames; the Strömbom sheep
#: steps 1 m when it moves
SHEEP_MIN_SPEED = 0.5
#: radius (m) of the alignment term added to the sheep library as a decoy
SHEEP_ALIGNMENT_RADIUS = 10.0

THESIS = {
    "model_choice": (
        "by eye: the attraction coefficients were near zero, and removing the term left the "
        "shared-coefficient RMSE at 1.68 BL (section 4.5)"
    ),
    "radii": "repulsion 4, attraction 7, herder 9, synchronisation 10 BL, identified by hand (4.3.1)",
}


# -- shared helpers -----------------------------------------------------------------------------
def save_figure(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def harem_setup(quick: bool, seed: int) -> tuple[TrajectorySet, HaremTruth, str]:
    """The harem data, what generated them (``truth.library``, ``truth.shared``), a description.

    Default: :func:`forcefit.datasets.load_harem` (12 instances, seed 0). Quick: four 8 s
    instances of :func:`forcefit.synthetic.harem` with ``seed``.
    """
    if quick:
        from forcefit.synthetic import harem as synthetic_harem

        data, truth = synthetic_harem(
            n_instances=len(QUICK_DURATIONS), durations=list(QUICK_DURATIONS), seed=seed
        )
        description = f"synthetic harem, {len(data)} instances of 8 s (seed {seed})"
    else:
        from forcefit.datasets import HAREM_SEED, load_harem

        data, truth = load_harem(return_truth=True)
        description = f"forcefit.datasets.load_harem(): {len(data)} instances (seed {HAREM_SEED})"
    return data, truth, description


def harem_model(library: ForceLibrary | None = None) -> ForceModel:
    """Shared coefficients (one vector per mare across instances), NNLS."""
    return ForceModel(library=harem_library(width=ZONE_WIDTH, **RADII) if library is None else library,
                      grouping="shared")


def harem_candidates() -> dict[str, ForceLibrary]:
    """The harem libraries compared: the first is the generating one."""
    full = harem_library(width=ZONE_WIDTH, **RADII)
    candidates: dict[str, ForceLibrary] = {"six terms": full}
    for name in full.names:
        candidates[f"without {name}"] = full.without(name)
    candidates["six terms, hard edges (thesis)"] = harem_library(width=0.0, **RADII)
    candidates["inertia + herder + synchronisation"] = full.without(
        "repulsion", "attraction", "centre_attraction"
    )
    candidates["inertia + herder"] = ForceLibrary(
        [Inertia(), HerderRepulsion(radius=RADII["herder"], width=ZONE_WIDTH)]
    )
    candidates["inertia only"] = ForceLibrary([Inertia()])
    return candidates


def sheep_model(library: ForceLibrary | None = None) -> ForceModel:
    """Strömbom's sheep: pooled coefficients relative to inertia, from headings."""
    return ForceModel(
        library=sheep_library() if library is None else library,
        grouping="pooled",
        target="heading",
        reference="inertia",
        min_speed=SHEEP_MIN_SPEED,
    )


def sheep_candidates() -> dict[str, ForceLibrary]:
    """The sheep libraries compared: the first is the generating one."""
    full = sheep_library()
    candidates: dict[str, ForceLibrary] = {"Strömbom (four terms)": full}
    for name in full.names:
        if name != "inertia":
            candidates[f"without {name}"] = full.without(name)
    candidates["Strömbom + alignment"] = full + Synchronisation(radius=SHEEP_ALIGNMENT_RADIUS)
    return candidates


def sheep_setup(quick: bool, seed: int) -> tuple[TrajectorySet | None, str]:
    """Sheep herded by the heuristic dog, or None and the reason they are not available."""
    try:
        from dogsim.datasets import herding_trajectories
    except ImportError as exc:
        return None, (
            "skipped: dogsim.datasets.herding_trajectories is not available yet "
            f"({type(exc).__name__}: {exc})"
        )
    n_episodes, max_steps = (4, 150) if quick else (12, 300)
    data = herding_trajectories(n_sheep=25, n_episodes=n_episodes, max_steps=max_steps, seed=seed)
    return data, f"dogsim.datasets.herding_trajectories: 25 sheep, {len(data)} episodes of up to {max_steps} steps (seed {seed})"


def strombom_truth() -> dict[str, float] | None:
    """Strömbom's weights relative to inertia (c/h, rho_a/h, rho_s/h), from dogsim's defaults."""
    try:
        from dogsim.flock import FlockParams
    except ImportError:
        return None
    p = FlockParams()
    return {
        "centre_attraction": p.c / p.h,
        "repulsion": p.rho_a / p.h,
        "dog_repulsion": p.rho_s / p.h,
        "r_a": p.r_a,
        "r_s": p.r_s,
    }


def read_data(path: str | Path, fps: float | None = None) -> tuple[TrajectorySet, str]:
    """A user's long CSV (:func:`forcefit.data.read_csv`) and its description."""
    data = read_csv(path, fps=fps)
    return data, f"{Path(path).name}: {len(data)} instances"


def cache_settings(config: Any, **extra: Any) -> dict[str, Any]:
    """What the cached steps of a run depend on: its recorded settings but ``out``, ``n_jobs``,
    ``cache`` and ``verbose``, the SHA-1 of its ``data`` file (as ``data_sha1``), and ``extra``."""
    settings = {k: v for k, v in config.record().items() if k not in ("out", "n_jobs", "cache", "verbose")}
    if config.data is not None:
        settings["data_sha1"] = file_digest(config.data)
    return {**settings, **extra}


#: a part of the study: ``part(cache, progress, result)`` adds its tables and figures to
#: ``result`` and returns its section of the summary
Part = Callable[[Cache, Progress, Result], dict[str, Any]]


def run_parts(
    config: Any, clock: Clock, summary: dict[str, Any], parts: dict[str, Part], report: Callable[[dict[str, Any]], str]
) -> Result:
    """The run of this study and of :mod:`studies.ablation`, after :func:`~studies._common.start`.

    Each part of ``parts`` whose switch is on (``config.harem``, ``config.sheep``), in order,
    gets a cache of its finished steps in ``out/cache``, keyed by ``config.cache_settings(name)``
    (none with ``config.cache`` False), and its section of the summary goes into
    ``summary[name]``. Then every table is written as ``<name>.csv``, ``summary`` gets the
    timings, the run time and the list of files, and ``report(summary)`` is ``report.md``
    (:func:`~studies._common.finish`).
    """
    out = Path(config.out)
    progress = Progress(config.study, config.verbose)
    result = Result(config=config, out=out)
    cache_dir = out / "cache" if config.cache else None
    for name, part in parts.items():
        if getattr(config, name):
            summary[name] = part(Cache(cache_dir, config.cache_settings(name)), progress, result)
    for name, table in result.tables.items():
        table.to_csv(out / f"{name}.csv", index=False)
    result.seconds = clock()
    summary["timings_s"] = progress.timings
    summary["seconds"] = round(result.seconds, 2)
    summary["files"] = sorted([f"{n}.csv" for n in result.tables] + [p.name for p in result.figures.values()])
    summary["files"].append("report.md")
    return finish(result, summary, report(json_ready(summary)))


# -- configuration ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Config(StudyConfig):
    """Settings of the model-selection study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    quick : bool, default False
        Four 8 s harem instances, four short sheep episodes, and the small grids below.
    data : str or Path, optional
        A long CSV (``instance,frame,id,role,x,y[,fps]``, :func:`forcefit.data.read_csv`) that
        replaces the built-in data of every part that runs (``harem=False`` or ``sheep=False``
        to rank one candidate set only); its instances are the folds.
    fps : float, optional
        Frame rate of a ``data`` CSV without an ``fps`` column.
    seed : int, default 0
        Seed of the quick harem and of the sheep episodes.
    harem, sheep : bool, default True
        Which parts to run.
    alphas : tuple of float, default (0, 10, 100, 1000, 10000)
        Ridge strengths of the harem grid search (quick (0, 1000)).
    radii : tuple of float, default (3, 3.5, 4, 4.5, 5)
        Repulsion radii (BL) of the harem grid search and sweep (quick (3, 4, 5)).
    sheep_radii, sheep_dog_radii : tuple of float, default (1, 1.5, 2, 2.5, 3) and (45, 65, 85)
        r_a and r_s (m) of the sheep grid search (quick (1, 2, 3) and (65,)).
    candidates : tuple of str, optional
        Only these harem candidates (names of :func:`harem_candidates`).
    cache : bool, default True
        Reuse finished steps from ``out/cache``.
    out, n_jobs, verbose
        As in :class:`~studies._common.StudyConfig`; the ``n_jobs`` workers run the comparisons
        and grid searches.

    A grid given explicitly is kept in quick mode.
    """

    study: ClassVar[str] = NAME

    quick: bool = setting(False, quick=True,
                          help="four 8 s harem instances, four short sheep episodes, small grids")
    data: str | Path | None = data_setting(
        "whose instances replace the built-in data of every part that runs (--no-sheep: rank the harem "
        "candidates only)", "the built-in data",
    )
    fps: float | None = fps_setting()
    seed: int = setting(0, check=non_negative_int, help="seed of the quick harem and the sheep episodes")
    harem: bool = setting(True, help="skip the harem part")
    sheep: bool = setting(True, help="skip the sheep part")
    alphas: tuple[float, ...] = setting(
        (0.0, 10.0, 100.0, 1000.0, 10000.0), quick=(0.0, 1000.0), metavar="ALPHA", check=non_negative_numbers,
        help="ridge strengths of the harem grid search",
    )
    radii: tuple[float, ...] = setting(
        (3.0, 3.5, 4.0, 4.5, 5.0), quick=(3.0, 4.0, 5.0), metavar="BL", check=non_negative_numbers,
        help="repulsion radii of the harem grid search and sweep",
    )
    sheep_radii: tuple[float, ...] = setting(
        (1.0, 1.5, 2.0, 2.5, 3.0), quick=(1.0, 2.0, 3.0), metavar="M", check=non_negative_numbers,
        help="sheep repulsion radii r_a of the sheep grid search",
    )
    sheep_dog_radii: tuple[float, ...] = setting(
        (45.0, 65.0, 85.0), quick=(65.0,), metavar="M", check=non_negative_numbers,
        help="dog-detection radii r_s of the sheep grid search",
    )
    candidates: tuple[str, ...] | None = setting(None, metavar="NAME",
                                                 help="only these harem candidates (default: all)")
    cache: bool = setting(True, option="--fresh", help="ignore the cache of finished steps")

    def check(self) -> None:
        for r in self.radii:
            if not 0 < r < RADII["attraction"]:
                raise ValueError(
                    f"radii must lie in (0, {RADII['attraction']}) BL (the attraction zone "
                    f"[radius, {RADII['attraction']}) must not be empty), got {r}"
                )
        if self.candidates is not None:
            unknown = sorted(set(self.candidates) - set(harem_candidates()))
            if unknown:
                raise ValueError(f"unknown candidates {unknown}; the candidates are {list(harem_candidates())}")

    def cache_settings(self, part: str) -> dict[str, Any]:
        """What the cached steps of ``part`` depend on (:func:`cache_settings`)."""
        return cache_settings(self, part=part)


# -- figures ------------------------------------------------------------------------------------
def comparison_figure(table: pd.DataFrame, metrics: Sequence[tuple[str, str]], title: str, highlight: str) -> Figure:
    """Mean ± SE over held-out folds of each metric, one row per library (best at the top)."""
    fig = Figure(figsize=(4.2 * len(metrics), 0.45 * len(table) + 1.5))
    axes = fig.subplots(1, len(metrics), sharey=True, squeeze=False)[0]
    y = np.arange(len(table))[::-1]
    for ax, (metric, label) in zip(axes, metrics, strict=True):
        mean = table[f"{metric}_mean"].to_numpy(dtype=float)
        se = table[f"{metric}_se"].to_numpy(dtype=float)
        colours = ["tab:red" if name == highlight else "tab:blue" for name in table["library"]]
        ax.barh(y, mean, xerr=se, color=colours, alpha=0.8, capsize=3)
        ax.set_xlabel(label)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, [f"{r}. {n}" for r, n in zip(table["rank"], table["library"], strict=True)])
    fig.suptitle(title)
    return fig


def grid_figure(results: pd.DataFrame, x: str, y: str, score: str, title: str) -> Figure:
    """Mean held-out score over a two-parameter grid."""
    pivot = results.pivot_table(index=y, columns=x, values=score)
    fig = Figure(figsize=(1.1 * pivot.shape[1] + 3, 0.6 * pivot.shape[0] + 2))
    ax = fig.subplots()
    image = ax.imshow(pivot.to_numpy(), aspect="auto", cmap="viridis", origin="lower")
    ax.set_xticks(range(pivot.shape[1]), [f"{v:g}" for v in pivot.columns])
    ax.set_yticks(range(pivot.shape[0]), [f"{v:g}" for v in pivot.index])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    for (i, j), value in np.ndenumerate(pivot.to_numpy()):
        ax.text(j, i, f"{value:.4f}", ha="center", va="center", color="w", fontsize=8)
    fig.colorbar(image, ax=ax, label=score)
    ax.set_title(title)
    return fig


def _grid_table(search: Any) -> pd.DataFrame:
    cv = search.cv_results_
    table = pd.DataFrame({k: v for k, v in cv.items() if k.startswith("param_")})
    table.columns = [c.removeprefix("param_") for c in table.columns]
    for key in cv:
        if key.startswith(("mean_test_", "std_test_", "rank_test_")):
            table[key] = cv[key]
    for column in table.columns:
        if table[column].dtype == object:
            try:
                table[column] = pd.to_numeric(table[column])
            except (TypeError, ValueError):
                table[column] = table[column].astype(str)
    return table


# -- the study ----------------------------------------------------------------------------------
def _harem_part(config: Config, cache: Cache, progress: Progress, result: Result) -> dict[str, Any]:
    out = result.out
    with progress.step("harem: data"):
        if config.data is None:
            data, truth, description = harem_setup(config.quick, config.seed)
        else:
            (data, description), truth = read_data(config.data, config.fps), None
    candidates = harem_candidates()
    if config.candidates is not None:
        candidates = {k: v for k, v in candidates.items() if k in config.candidates}
    # the generating library, known for the built-in data only
    true_name = "six terms" if truth is not None else None
    if true_name in candidates and candidates[true_name] != truth.library:
        raise RuntimeError("the harem data were not generated by the 'six terms' candidate")
    progress.say(f"{description}; {len(candidates)} candidate libraries, leave one instance out")

    table = _compare("harem", candidates, data, harem_model(), config, cache, progress, result)
    fig = comparison_figure(
        table,
        [("rmse", "held-out rollout RMSE (BL)"), ("directional_error", "held-out directional error"),
         ("r2", "held-out one-step velocity R²")],
        f"Harem: libraries on held-out instances ({description})",
        true_name,
    )
    result.figures["harem_comparison"] = save_figure(fig, out / "harem_comparison.png")

    # GridSearchCV: ridge strength x repulsion radius (attraction's inner edge tied to it)
    grid = tie_parameters(
        {"regressor__alpha": list(config.alphas), "library__repulsion__radius": list(config.radii)},
        {"library__attraction__inner": "library__repulsion__radius"},
    )
    search_model = ForceModel(
        library=harem_library(width=ZONE_WIDTH, **RADII), regressor=NonNegativeRidge(alpha=0.0),
        grouping="shared",
    )
    grid_table, best = _search("harem", search_model, grid, data, config, cache, progress, result)
    fig = grid_figure(
        grid_table, "library__repulsion__radius", "regressor__alpha", "mean_test_score",
        "Harem GridSearchCV: held-out one-step velocity R² (shared, ridge)",
    )
    result.figures["harem_grid_search"] = save_figure(fig, out / "harem_grid_search.png")

    # repulsion radius judged by held-out rollouts (batched: one rollout call per radius)
    sweep = {
        f"repulsion {r:g}": harem_library(width=ZONE_WIDTH, **{**RADII, "repulsion": r})
        for r in config.radii
    }
    with progress.step(f"harem: repulsion radius by rollout RMSE, {len(sweep)} radii"):
        sweep_table = cache.get(
            "harem_radius_sweep",
            lambda: compare_libraries(
                sweep, data, model=harem_model(), criteria=False, n_jobs=config.n_jobs
            ),
        )
    sweep_table.insert(1, "repulsion_radius", [float(n.split()[-1]) for n in sweep_table["library"]])
    result.tables["harem_radius_sweep"] = sweep_table

    ranking = table["library"].tolist()
    return {
        "data": description,
        "model": "shared coefficients (one vector per mare), NNLS, leave one instance out",
        "true_library": true_name,
        "true_library_rank": None if true_name is None else _rank_of(table, true_name),
        "ranking_by": "held-out rollout RMSE (BL), mean over folds",
        "ranking": ranking,
        "comparison": records(
            table[["library", "rank", "rmse_mean", "rmse_se", "delta", "delta_se",
                   "directional_error_mean", "r2_mean", "step_directional_error_mean",
                   "n_params", "delta_aic", "delta_bic"]]
        ),
        "best_by_aic": str(table.loc[table["aic"].idxmin(), "library"]),
        "best_by_bic": str(table.loc[table["bic"].idxmin(), "library"]),
        "best_by_r2": str(table.loc[table["r2_mean"].idxmax(), "library"]),
        "grid_search": {
            "scoring": "ForceModel.score on the held-out instance (one-step velocity R²)",
            "best_params": best["best_params"],
            "best_score": best["best_score"],
            "true_repulsion_radius": None if truth is None else RADII["repulsion"],
        },
        "radius_sweep": {
            "scoring": "held-out rollout RMSE (BL)",
            "best_radius": float(sweep_table.iloc[0]["repulsion_radius"]),
            "rmse": {f"{r:g}": float(v) for r, v in zip(sweep_table["repulsion_radius"], sweep_table["rmse_mean"], strict=True)},
        },
    }


def _rank_of(table: pd.DataFrame, name: str) -> int | None:
    rows = table.loc[table["library"] == name, "rank"]
    return int(rows.iloc[0]) if len(rows) else None


def _compare(part: str, candidates: dict[str, ForceLibrary], data: TrajectorySet, model: ForceModel, config: Config,
             cache: Cache, progress: Progress, result: Result) -> pd.DataFrame:
    """The candidates of ``part`` on held-out folds (:func:`compare_libraries`), cached; the tables
    ``<part>_comparison`` (returned) and ``<part>_folds``."""
    with progress.step(f"{part}: compare libraries"):
        table, folds = cache.get(
            f"{part}_comparison",
            lambda: compare_libraries(candidates, data, model=model, return_folds=True, n_jobs=config.n_jobs),
        )
    result.tables[f"{part}_comparison"] = table
    result.tables[f"{part}_folds"] = folds
    return table


def _run_search(model: ForceModel, grid: Any, data: TrajectorySet, n_jobs: int) -> tuple[pd.DataFrame, dict[str, Any]]:
    search = grid_search(model, grid, data, n_jobs=n_jobs)
    best = {"best_params": json_ready(dict(search.best_params_)), "best_score": float(search.best_score_)}
    return _grid_table(search), best


def _search(part: str, model: ForceModel, grid: Any, data: TrajectorySet, config: Config, cache: Cache,
            progress: Progress, result: Result) -> tuple[pd.DataFrame, dict[str, Any]]:
    """``GridSearchCV`` of ``model`` over ``grid`` on held-out folds, cached: the table
    ``<part>_grid_search`` and the best parameters and score."""
    with progress.step(f"{part}: GridSearchCV, {len(ParameterGrid(grid))} candidates x {len(data)} folds"):
        grid_table, best = cache.get(f"{part}_grid_search", lambda: _run_search(model, grid, data, config.n_jobs))
    result.tables[f"{part}_grid_search"] = grid_table
    return grid_table, best


def _sheep_part(config: Config, cache: Cache, progress: Progress, result: Result) -> dict[str, Any]:
    out = result.out
    with progress.step("sheep: data"):
        if config.data is None:
            data, description = sheep_setup(config.quick, config.seed)
        else:
            data, description = read_data(config.data, config.fps)
    if data is None:
        progress.say(f"sheep {description}")
        return {"skipped": description}
    candidates = sheep_candidates()
    progress.say(f"{description}; {len(candidates)} candidate libraries, leave one episode out")
    table = _compare("sheep", candidates, data, sheep_model(), config, cache, progress, result)
    true_name = "Strömbom (four terms)" if config.data is None else None
    fig = comparison_figure(
        table, [("step_directional_error", "held-out directional error (one step)")],
        f"Sheep: libraries on held-out episodes ({len(data)} episodes)", true_name,
    )
    result.figures["sheep_comparison"] = save_figure(fig, out / "sheep_comparison.png")
    grid = {
        "library__repulsion__radius": list(config.sheep_radii),
        "library__dog_repulsion__radius": list(config.sheep_dog_radii),
    }
    _, best = _search("sheep", sheep_model(), grid, data, config, cache, progress, result)
    truth = strombom_truth() if config.data is None else None
    return {
        "data": description,
        "model": (
            "pooled coefficients relative to inertia (target 'heading'), frames with speed >= "
            f"{SHEEP_MIN_SPEED} m/step, leave one episode out"
        ),
        "true_library": true_name,
        "true_library_rank": None if true_name is None else _rank_of(table, true_name),
        "ranking_by": "held-out one-step directional error (1 - ForceModel.score)",
        "ranking": table["library"].tolist(),
        "comparison": records(
            table[["library", "rank", "step_directional_error_mean", "step_directional_error_se",
                   "delta", "delta_se", "n_params", "delta_aic", "delta_bic"]]
        ),
        "best_by_aic": str(table.loc[table["aic"].idxmin(), "library"]),
        "best_by_bic": str(table.loc[table["bic"].idxmin(), "library"]),
        "grid_search": {
            "scoring": "ForceModel.score on the held-out episode (1 - directional error)",
            "best_params": best["best_params"],
            "best_score": best["best_score"],
            "true_radii": None if truth is None else {"r_a": truth["r_a"], "r_s": truth["r_s"]},
        },
    }


def run(config: Config | None = None) -> Result:
    """Run the study, write every table, figure and ``summary.json`` to ``config.out``.

    Returns
    -------
    Result
        Tables ``harem_comparison``, ``harem_folds``, ``harem_grid_search``,
        ``harem_radius_sweep``, ``sheep_comparison``, ``sheep_folds``, ``sheep_grid_search`` (of
        the parts run) and their figures.
    """
    config, _, clock = start(Config, config)
    summary: dict[str, Any] = {
        "study": NAME,
        "config": config.record(),
        "metrics": {
            "rmse": "rollout position RMSE per individual (eq. 4.8 with the mean over time), mean over the rolled individuals of a held-out fold",
            "directional_error": "1 - cos between rolled and observed velocity (eq. 4.9), mean over moving frames",
            "r2": "R² of one-step velocity predictions on the moving frames of a held-out fold",
            "step_directional_error": "directional error of the one-step predictions",
            "se": "standard error over folds (SD with ddof=1 / sqrt(n_folds))",
            "delta": "paired difference to the best candidate over the same folds (positive = worse), with its standard error",
            "aic_bic": "in-sample Gaussian AIC/BIC of the design rows, k = coefficients fitted",
        },
        "thesis": THESIS,
    }
    return run_parts(config, clock, summary, {"harem": partial(_harem_part, config), "sheep": partial(_sheep_part, config)},
                     report)


def report(summary: dict[str, Any]) -> str:
    """``report.md``: the ranking tables, the grid-search winners, the figures."""
    lines = ["# Model selection on held-out instances", ""]
    harem = summary.get("harem")
    if harem:
        lines += [
            f"Harem: {harem['data']}; {harem['model']}. Ranked by {harem['ranking_by']}; delta is "
            "the paired difference to the best over the same folds (± its standard error).",
            "",
            "| rank | library | RMSE (BL) | ± SE | delta | ± SE | directional error | R² | ΔAIC | ΔBIC |",
            "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in harem["comparison"]:
            lines.append(
                f"| {r['rank']} | {r['library']} | {fmt(r['rmse_mean'])} | {fmt(r['rmse_se'])} | "
                f"{fmt(r['delta'])} | {fmt(r['delta_se'])} | {fmt(r['directional_error_mean'])} | "
                f"{fmt(r['r2_mean'], 4)} | {fmt(r['delta_aic'], 0)} | {fmt(r['delta_bic'], 0)} |"
            )
        gs = harem["grid_search"]
        generating = (
            f"The generating library ({harem['true_library']}) ranks {harem['true_library_rank']}; best"
            if harem["true_library"] is not None else "Best"
        )
        true_radius = (
            f"; true repulsion radius {gs['true_repulsion_radius']} BL"
            if gs["true_repulsion_radius"] is not None else ""
        )
        lines += [
            "",
            f"{generating} by AIC: {harem['best_by_aic']}, by BIC: {harem['best_by_bic']}, by R²: "
            f"{harem['best_by_r2']}.",
            "",
            f"GridSearchCV ({gs['scoring']}): best {gs['best_params']} (score {fmt(gs['best_score'], 4)})"
            f"{true_radius}. Repulsion radius by held-out rollout RMSE: "
            f"{harem['radius_sweep']['best_radius']} BL.",
            "",
            "![harem comparison](harem_comparison.png)",
            "",
            "![harem grid search](harem_grid_search.png)",
            "",
        ]
    sheep = summary.get("sheep")
    if sheep and "skipped" in sheep:
        lines += [f"Sheep: {sheep['skipped']}", ""]
    elif sheep:
        lines += [
            f"Sheep: {sheep['data']}; {sheep['model']}. Ranked by {sheep['ranking_by']}.",
            "",
            "| rank | library | directional error | ± SE | delta | ± SE | ΔAIC | ΔBIC |",
            "|---:|---|---:|---:|---:|---:|---:|---:|",
        ]
        for r in sheep["comparison"]:
            lines.append(
                f"| {r['rank']} | {r['library']} | {fmt(r['step_directional_error_mean'], 4)} | "
                f"{fmt(r['step_directional_error_se'], 4)} | {fmt(r['delta'], 4)} | "
                f"{fmt(r['delta_se'], 4)} | {fmt(r['delta_aic'], 0)} | {fmt(r['delta_bic'], 0)} |"
            )
        gs = sheep["grid_search"]
        lines += [
            "",
            f"GridSearchCV ({gs['scoring']}): best {gs['best_params']} (score "
            f"{fmt(gs['best_score'], 4)})"
            + (f"; Strömbom's radii {gs['true_radii']}." if sheep["true_library"] is not None else "."),
            "",
            "![sheep comparison](sheep_comparison.png)",
            "",
        ]
    lines += [f"Run time {summary['seconds']} s.", ""]
    return "\n".join(lines)


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's row: the best harem library on held-out rollouts."""
    harem = summary["harem"]
    best = harem["comparison"][0]
    rank = harem["true_library_rank"]
    known = "" if rank is None else f"; true library rank {rank}"
    return [("best library on held-out rollouts", "six terms, attraction dropped by eye",
             f"{harem['ranking'][0]} (RMSE {best['rmse_mean']:.2f} BL{known})")]


#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    Config, run, headline_rows,
    description="Rank force libraries on held-out instances; GridSearchCV over radii and ridge strength.",
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = [
    "STUDY",
    "Cache",
    "Config",
    "Part",
    "Progress",
    "Result",
    "cache_settings",
    "harem_candidates",
    "harem_model",
    "harem_setup",
    "headline_rows",
    "json_ready",
    "main",
    "read_data",
    "records",
    "report",
    "reproduce",
    "run",
    "run_parts",
    "sheep_candidates",
    "sheep_model",
    "sheep_setup",
    "strombom_truth",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
