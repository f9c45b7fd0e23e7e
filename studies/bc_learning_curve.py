"""The learning curve of behavioural cloning (thesis section 3.4, Figs. 3.2 and 3.3), and DAgger.

::

    python -m studies.bc_learning_curve [--out DIR] [--quick] [--demos 5 10 20 40 80 100 125 150]
        [--seeds 0 1 2] [--sheep 25] [--encodings thesis relative] [--epochs E] [--eval-episodes 125]
        [--eval-seed 1000] [--dagger-rounds 4] [--n-jobs 2] [--quiet]

What is run. For every number of demonstration episodes t, every training seed s and every
encoding (the thesis's ten values, and the relative encoding of :mod:`dogsim.encodings`), one
:class:`dogsim.bc.CloningRecipe`: the heuristic dog demonstrates t episodes with N = 25 sheep
(episodes 0..t-1 of seed s), a :class:`dogsim.bc.BCPolicy` with the thesis's network is trained
on them (plain behavioural cloning), and it herds the same 125 evaluation episodes (seed 1000,
never a training seed) for at most 500 steps (:func:`dogsim.evaluate.evaluate`). The error rate
is 1 - success (section 3.4). Epochs (:func:`dogsim.bc.training_epochs`): E =
:data:`dogsim.bc.DEFAULT_EPOCHS` of the encoding unless ``--epochs`` sets it, in two schedules:
*fixed*, E for every t (fewer demonstrations are then also fewer gradient updates, as in a plain
reading of the thesis), and *equal_updates*, ``max(E, ceil(E * 40 / t))``, so that every policy
gets at least the gradient updates of t = 40 and the curve measures the data alone. The two
share the cells with t >= 40.

Beyond plain cloning, from the policy trained on t = 125 demonstrations of each seed, DAgger
(:func:`dogsim.bc.dagger`) lets the learner drive for ``dagger_rounds`` rounds of 40 episodes
(episodes 125.. of the training seed, 25 sheep), the heuristic labels the visited states, and the
policy is trained 5 more epochs on everything after each round; it is evaluated after every
round on the same 125 episodes. Its points are plotted against the number of expert-labelled
episodes (125 + 40 r).

The states where the heuristic stands still (its 3 r_a stop rule) are kept, labelled with its
desired direction; the study also trains, for the first seed and every encoding, t = 125 with
those states left out (plain and DAgger) and reports the comparison (``stopped.csv``).

Emergent phases (Fig. 3.3): for the first seed's policies trained on few, middling and many
demonstrations (20, 100, 150, as in the thesis) and the DAgger policy, and for the heuristic, the mean over the
evaluation episodes of the distance from the flock's centre to its furthest sheep and to the goal
at every step (finished episodes held at their last state), and one sample trajectory each.

Files in ``--out`` (default ``results/bc_learning_curve``): ``cells.csv`` (one row per trained
policy and evaluation), ``learning_curve.csv`` (mean and variance over seeds per t),
``learning_curve.png`` (Fig. 3.2 a-c), ``phases_<encoding>.png`` (Fig. 3.3), ``stopped.csv``,
``summary.json`` (settings, measured numbers beside the thesis's claims), ``run.json`` (times),
``report.md``; ``cache/`` holds one JSON and the policy (``.joblib``) per finished cell, so an
interrupted run resumes (delete it to recompute). The measured numbers are on the study's page,
``docs/studies/bc_learning_curve.md``.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dogsim.bc import SCHEDULES, BCPolicy, CloningRecipe, training_epochs
from dogsim.encodings import ENCODINGS
from dogsim.evaluate import evaluate, plot_episode, wilson_interval
from dogsim.flock import FlockParams
from dogsim.runner import run as run_episodes
from studies._common import (
    Result,
    StudyConfig,
    StudyDefinition,
    digest,
    finish,
    fmt,
    items_of,
    json_ready,
    markdown_table,
    non_negative_int,
    non_negative_ints,
    nonzero_int,
    optional,
    positive_int,
    positive_ints,
    run_cells,
    sequence_of,
    setting,
    start,
)
from studies._common.cells import cached_cell

#: the thesis's claims (section 3.4) that this study measures
THESIS = {
    "learning_curve_slope": -2.0,
    "claim": (
        "error rates averaged over 125 runs decrease with the number of demonstrations t, with a "
        "learning curve of order t^-2 (Fig. 3.2b); their variance decreases too (Fig. 3.2c); few "
        "demonstrations (<30): neither collecting nor driving; ~100: collecting but stuck; 150: "
        "collecting then driving to the goal (Fig. 3.3)"
    ),
}
#: bump when a cell's computation changes, so stale caches are not reused
CELL_VERSION = 3  # cells of both schedules share it: a recipe holds its epochs

#: a cloned dog's defaults (the thesis's network, time limit, demonstrations and DAgger rounds)
_DOG = CloningRecipe()

#: the settings of a cloned dog and of its evaluation that both behavioural-cloning studies take
#: (:func:`dog_setting`): the thesis's network, time limit, DAgger rounds and evaluation episodes
_DOG_SETTINGS: dict[str, dict[str, Any]] = {
    "hidden_layer_sizes": dict(default=_DOG.hidden_layer_sizes, quick=(16,), metavar="UNITS", check=positive_ints,
                               help="hidden layers of the network"),
    "eval_episodes": dict(default=125, quick=4, check=positive_int,
                          help="evaluation episodes, the same for every policy and the heuristic"),
    "eval_seed": dict(default=1000, check=non_negative_int,
                      help="seed of the evaluation episodes; not one of the training seeds"),
    "max_steps": dict(default=_DOG.max_steps, quick=40, metavar="STEPS", check=positive_int,
                      help="time limit of every episode (demonstrations, DAgger, evaluation)"),
    "dagger_episodes": dict(default=_DOG.dagger_episodes, quick=3, check=positive_int,
                            help="learner episodes per DAgger round"),
    "dagger_epochs": dict(default=_DOG.dagger_epochs, quick=1, check=positive_int,
                          help="training epochs after each DAgger round"),
    "n_jobs": dict(default=2, check=nonzero_int,
                   help="joblib workers (one BLAS thread each); the numbers do not depend on them"),
}


def dog_setting(name: str, **changes: Any) -> Any:
    """The Config field ``name`` of a cloned dog's settings, as both behavioural-cloning studies take it.

    Its default (from :class:`dogsim.bc.CloningRecipe`), quick value, checker and help are
    written once, here; ``changes`` (keywords of :func:`~studies._common.setting`) replace some
    of them for one study. :mod:`studies.bc_generalisation` imports it from here.
    """
    return setting(**{**_DOG_SETTINGS[name], **changes})


def with_dagger(recipe: CloningRecipe, config: Any, dagger_sheep: int) -> CloningRecipe:
    """``recipe`` continued by DAgger with ``dagger_sheep`` sheep and ``config``'s DAgger rounds,
    episodes and epochs (``dagger_rounds``, ``dagger_episodes``, ``dagger_epochs``)."""
    return replace(recipe, dagger_rounds=config.dagger_rounds, dagger_sheep=dagger_sheep,
                   dagger_episodes=config.dagger_episodes, dagger_epochs=config.dagger_epochs)


@dataclass(frozen=True)
class LearningCurveConfig(StudyConfig):
    """Settings of the learning-curve study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    demos : tuple of int, default (5, 10, 20, 40, 80, 100, 125, 150)
        (the thesis's curve goes to 150, Fig. 3.2)
        Numbers of demonstration episodes t.
    seeds : tuple of int, default (0, 1, 2)
        Training seeds (demonstrations and network initialisation).
    n_sheep : int, default 25
        Sheep of the demonstrations, the DAgger episodes and the evaluation (``--sheep``).
    encodings : tuple of str, default ("thesis", "relative")
    epochs : int or None, default None
        Epochs E for t >= ``reference_demos``; None: :func:`dogsim.bc.default_epochs` of each
        encoding.
    reference_demos : int, default 40
        Below this many demonstrations the equal_updates schedule trains
        ``ceil(E * reference_demos / t)`` epochs (:func:`dogsim.bc.training_epochs`).
    hidden_layer_sizes : tuple of int, default (256, 256, 64)
    eval_episodes : int, default 125
    eval_seed : int, default 1000
        Must differ from every training seed.
    max_steps : int, default 500
    dagger_demos : int, default 125
        DAgger continues from the plain policy trained on this many demonstrations.
    dagger_rounds, dagger_episodes, dagger_epochs : int, default 4, 40, 5
    stopped_seeds : tuple of int, default (0,)
        Seeds for which t = dagger_demos is also trained without the expert's stopped states.
    phase_demos : tuple of int, default (20, 100, 150)
        Fig. 3.3's few, middling and many demonstrations (first seed), as in the thesis.
    n_jobs : int, default 2
        joblib workers (one BLAS thread each); the numbers do not depend on it.
    out, quick, verbose
        As in :class:`~studies._common.StudyConfig` (``out`` default
        ``results/bc_learning_curve``); quick mode is a tiny version for tests (6 sheep, t in
        (2, 4), 2 seeds, 4 evaluation episodes of at most 40 steps, a small network, 1 DAgger
        round).
    """

    study: ClassVar[str] = "bc_learning_curve"

    demos: tuple[int, ...] = setting((5, 10, 20, 40, 80, 100, 125, 150), quick=(2, 4), metavar="T", check=positive_ints,
                                     help="numbers of demonstration episodes t")
    seeds: tuple[int, ...] = setting((0, 1, 2), quick=(0, 1), check=non_negative_ints,
                                     help="training seeds (demonstrations and network initialisation)")
    n_sheep: int = setting(_DOG.n_sheep, option="--sheep", quick=6, check=positive_int,
                           help="sheep of the demonstrations, the DAgger episodes and the evaluation")
    encodings: tuple[str, ...] = setting(("thesis", "relative"), check=items_of(tuple(ENCODINGS)),
                                         help="what the policies observe (dogsim.encodings)")
    epochs: int | None = setting(None, quick=2, check=optional(positive_int),
                                 help="epochs E of plain cloning at t >= reference_demos (default: "
                                      "dogsim.bc.default_epochs of each encoding, 80 thesis, 20 relative)")
    reference_demos: int = setting(40, quick=4, metavar="T", check=positive_int,
                                   help="below this many demonstrations the equal_updates schedule trains "
                                        "ceil(E * reference_demos / t) epochs")
    hidden_layer_sizes: tuple[int, ...] = dog_setting("hidden_layer_sizes")
    eval_episodes: int = dog_setting("eval_episodes")
    eval_seed: int = dog_setting("eval_seed")
    max_steps: int = dog_setting("max_steps")
    dagger_demos: int = setting(125, quick=4, metavar="T", check=positive_int,
                                help="DAgger continues from the plain policies trained on this many demonstrations")
    dagger_rounds: int = setting(4, quick=1, check=non_negative_int, help="DAgger rounds (0: no DAgger)")
    dagger_episodes: int = dog_setting("dagger_episodes")
    dagger_epochs: int = dog_setting("dagger_epochs")
    stopped_seeds: tuple[int, ...] = setting(
        (0,), nargs="*", metavar="SEED", check=sequence_of(non_negative_int, empty=True),
        help="seeds whose policies on dagger_demos demonstrations are also trained without the expert's stopped states",
    )
    phase_demos: tuple[int, ...] = setting((20, 100, 150), quick=(4,), metavar="T", check=positive_ints,
                                           help="Fig. 3.3's demonstration counts (first seed), among demos")
    n_jobs: int = dog_setting("n_jobs")

    def check(self) -> None:
        """The rules between settings: a separate evaluation seed; DAgger and phases among the demos."""
        if self.eval_seed in self.seeds:
            raise ValueError(f"eval_seed must differ from the training seeds {list(self.seeds)}, got {self.eval_seed}")
        if self.dagger_rounds and self.dagger_demos not in self.demos:
            raise ValueError(f"dagger_demos must be one of demos {list(self.demos)}, got {self.dagger_demos}")
        missing = [t for t in self.phase_demos if t not in self.demos]
        if missing:
            raise ValueError(f"phase_demos must be among demos {list(self.demos)}, got {missing}")

    def epochs_for(self, t: int, encoding: str, schedule: str = "equal_updates") -> int:
        """Training epochs for t demonstrations in ``encoding`` under ``schedule`` (:data:`dogsim.bc.SCHEDULES`)."""
        return training_epochs(t, encoding, epochs=self.epochs, schedule=schedule,
                               reference_demos=self.reference_demos)

    def evaluation(self) -> dict[str, int]:
        """The evaluation every policy of the study gets: flock size, episodes, seed, time limit."""
        return {"n_sheep": self.n_sheep, "eval_episodes": self.eval_episodes, "eval_seed": self.eval_seed,
                "max_steps": self.max_steps}


# -- cells (module level: joblib workers import them) ---------------------------------------------


def _kind(recipe: CloningRecipe) -> str:
    return "dagger" if recipe.dagger_rounds else "bc"


def _key(recipe: CloningRecipe, evaluation: dict[str, int]) -> dict[str, Any]:
    return {"version": CELL_VERSION, "recipe": json_ready(asdict(recipe)), **evaluation}


def _cell_path(cache: Path, recipe: CloningRecipe, evaluation: dict[str, int]) -> Path:
    """The cell's JSON; its policy is beside it, as ``.joblib``."""
    tag = f"{_kind(recipe)}_{recipe.encoding}_{recipe.stopped}_t{recipe.n_demos}_s{recipe.seed}"
    return cache / f"{tag}_{digest(_key(recipe, evaluation))}.json"


def _evaluation(policy: BCPolicy, evaluation: dict[str, int]) -> dict[str, Any]:
    result = evaluate(policy, evaluation["n_sheep"], evaluation["eval_episodes"], evaluation["eval_seed"],
                      evaluation["max_steps"])
    return {"success_rate": result.success_rate, "n_success": result.n_success, "success": result.success.tolist(),
            "steps": result.steps.tolist(), "eval_seconds": result.seconds}


def _cell(recipe: CloningRecipe, evaluation: dict[str, int], cache: str) -> dict[str, Any]:
    """Train one recipe (DAgger from its cached plain policy) and evaluate it (after every round); cached."""
    path = _cell_path(Path(cache), recipe, evaluation)
    policy_file = path.with_suffix(".joblib")

    def compute() -> dict[str, Any]:
        rounds: list[dict[str, Any]] = []
        if recipe.dagger_rounds:
            base = BCPolicy.load(_cell_path(Path(cache), recipe.plain, evaluation).with_suffix(".joblib"))
            trained = recipe.train(base, progress=lambda entry: rounds.append({**entry, **_evaluation(base, evaluation)}))
            result = {k: rounds[-1][k] for k in ("success_rate", "n_success", "success", "steps", "eval_seconds")}
        else:
            trained = recipe.train()
            result = _evaluation(trained.policy, evaluation)
        trained.policy.save(policy_file)
        return {**result, "n_samples": int(trained.policy.n_samples_fit_), "epochs": int(trained.policy.n_iter_),
                "rounds": rounds}

    return cached_cell(path, _key(recipe, evaluation), compute, field="spec", files=(policy_file,))


def recipes(config: LearningCurveConfig) -> tuple[list[CloningRecipe], list[CloningRecipe]]:
    """The plain-cloning recipes of the curve (and of the stop-rule comparison), and the DAgger ones.

    A recipe trained under both epoch schedules (t >= ``reference_demos``) is listed once.
    """
    plain: list[CloningRecipe] = []
    for encoding in config.encodings:
        common = {"encoding": encoding, "n_sheep": config.n_sheep, "hidden_layer_sizes": config.hidden_layer_sizes,
                  "max_steps": config.max_steps}
        for schedule in SCHEDULES:
            for seed in config.seeds:
                for t in config.demos:
                    recipe = CloningRecipe(**common, n_demos=t, seed=seed, epochs=config.epochs_for(t, encoding, schedule))
                    if recipe not in plain:
                        plain.append(recipe)
        for seed in config.stopped_seeds:
            t = config.dagger_demos
            plain.append(CloningRecipe(**common, n_demos=t, seed=seed, stopped="skip",
                                       epochs=config.epochs_for(t, encoding)))
    daggers = [with_dagger(base, config, config.n_sheep)
               for base in plain if config.dagger_rounds and base.n_demos == config.dagger_demos]
    return plain, daggers


def _run_cells(chosen: list[CloningRecipe], config: LearningCurveConfig, cache: Path, stage: str) -> list[dict[str, Any]]:
    def describe(cell: dict[str, Any]) -> str:
        r = cell["spec"]["recipe"]
        kind = "dagger" if r["dagger_rounds"] else "bc"
        return (f"{kind} {r['encoding']} t={r['n_demos']} seed={r['seed']} stopped={r['stopped']}: "
                f"success {cell['success_rate']:.3f}")

    arguments = [(recipe, config.evaluation(), str(cache)) for recipe in chosen]
    return run_cells(config.study, _cell, arguments, config.n_jobs, config.verbose, stage, describe)


# -- tables and figures -------------------------------------------------------------------------


def cells_table(cells: Sequence[dict[str, Any]], config: LearningCurveConfig) -> pd.DataFrame:
    """One row per cell and curve (and per DAgger round): kind, schedule, t, labelled episodes, seed, success, error.

    A plain cell appears once for each epoch schedule it belongs to (both at t >=
    ``reference_demos``); DAgger rows have the schedule ``"dagger"``.
    """
    rows = []
    for cell in cells:
        r = cell["spec"]["recipe"]
        kind = "dagger" if r["dagger_rounds"] else "bc"
        if kind == "bc":
            entries = [(0, cell, schedule) for schedule in SCHEDULES
                       if config.epochs_for(r["n_demos"], r["encoding"], schedule) == r["epochs"]]
        else:
            entries = [(entry["round"], entry, "dagger") for entry in cell["rounds"]]
        for k, entry, schedule in entries:
            n = cell["spec"]["eval_episodes"]
            successes = int(entry["n_success"])
            low, high = wilson_interval(successes, n)
            rows.append(
                {
                    "encoding": r["encoding"],
                    "kind": kind,
                    "schedule": schedule,
                    "stopped": r["stopped"],
                    "t": r["n_demos"],
                    "dagger_round": k,
                    "labelled_episodes": r["n_demos"] + (k * r["dagger_episodes"] if kind == "dagger" else 0),
                    "seed": r["seed"],
                    "success_rate": successes / n,
                    "error_rate": 1.0 - successes / n,
                    "ci95_low": low,
                    "ci95_high": high,
                    "n_samples": entry.get("n_samples", cell["n_samples"]),
                    "epochs": cell["epochs"] if kind == "bc" else None,
                    "seconds": cell["seconds"],
                }
            )
    order = ["encoding", "kind", "schedule", "stopped", "labelled_episodes", "seed"]
    return pd.DataFrame(rows).sort_values(order).reset_index(drop=True)


def curve_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Mean, variance and standard deviation of the error over seeds per (encoding, kind, schedule, labelled episodes)."""
    kept = cells[cells["stopped"] == "keep"]
    keys = ["encoding", "kind", "schedule", "labelled_episodes"]
    table = kept.groupby(keys)["error_rate"].agg(["mean", "var", "std", "count"]).reset_index()
    table.columns = [*keys, "error_mean", "error_var", "error_sd", "n_seeds"]
    return table


def loglog_slope(t: np.ndarray, error: np.ndarray) -> dict[str, Any]:
    """Least-squares slope of log(error) on log(t) over the points with error > 0, with its standard error."""
    t, error = np.asarray(t, float), np.asarray(error, float)
    keep = error > 0
    if keep.sum() < 2:
        return {"slope": None, "slope_se": None, "n_points": int(keep.sum())}
    x, y = np.log(t[keep]), np.log(error[keep])
    design = np.stack([np.ones_like(x), x], axis=1)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    dof = x.size - 2
    se = None
    if dof > 0:
        residual = y - design @ coef
        sigma2 = float(residual @ residual) / dof
        se = math.sqrt(sigma2 / float(((x - x.mean()) ** 2).sum()))
    return {"slope": float(coef[1]), "intercept": float(coef[0]), "slope_se": se, "n_points": int(keep.sum())}


def learning_curve_figure(
    cells: pd.DataFrame, curve: pd.DataFrame, fits: dict[str, dict[str, dict[str, Any]]], heuristic_error: float
) -> Figure:
    """Fig. 3.2: (a) error vs t, (b) log-log with the fitted slopes, (c) variance over seeds."""
    figure = Figure(figsize=(15, 4.6))
    a, b, c = figure.subplots(1, 3)
    colours = {"thesis": "tab:blue", "relative": "tab:red"}
    styles = {
        "fixed": ("o", "-", "plain BC, fixed epochs"),
        "equal_updates": ("^", "-.", "plain BC, equal updates"),
        "dagger": ("s", "--", "+ DAgger"),
    }
    kept = cells[cells["stopped"] == "keep"]
    for (encoding, kind, schedule), rows in curve.groupby(["encoding", "kind", "schedule"]):
        marker, line, what = styles[str(schedule)]
        colour = colours.get(str(encoding), "tab:gray")
        label = f"{encoding}: {what}"
        x = rows["labelled_episodes"].to_numpy()
        a.errorbar(x, rows["error_mean"], yerr=rows["error_sd"].fillna(0), marker=marker, ls=line, color=colour,
                   capsize=3, label=label)
        points = kept[(kept["schedule"] == schedule) & (kept["encoding"] == encoding)]
        a.scatter(points["labelled_episodes"], points["error_rate"], s=10, color=colour, alpha=0.4)
        positive = (rows["error_mean"] > 0).to_numpy()
        b.loglog(x[positive], rows["error_mean"].to_numpy()[positive], marker=marker, color=colour, ls="none", label=label)
        c.plot(x, rows["error_var"], marker=marker, ls=line, color=colour, label=label)
        fit = fits.get(str(encoding), {}).get(str(schedule)) if kind == "bc" else None
        if fit is not None and fit.get("slope") is not None:
            grid = np.geomspace(x.min(), x.max(), 50)
            b.loglog(grid, np.exp(fit["intercept"]) * grid ** fit["slope"], color=colour, lw=1, ls=line,
                     label=f"{encoding}, {schedule}: t^{fit['slope']:.2f}")
    for ax in (a, b):
        ax.axhline(heuristic_error, color="0.4", ls=":", label=f"heuristic ({heuristic_error:.3f})")
    bc = curve[curve["kind"] == "bc"]
    if not bc.empty:
        grid = np.geomspace(bc["labelled_episodes"].min(), bc["labelled_episodes"].max(), 50)
        b.loglog(grid, 0.9 * (grid / grid[0]) ** -2.0, color="0.6", ls="--", lw=1, label="thesis: t^-2 (slope only)")
    a.set_xlabel("expert-labelled episodes (demonstrations t; DAgger: t + 40 per round)")
    a.set_ylabel("error rate (1 - success within 500 steps)")
    a.set_ylim(-0.02, 1.02)
    a.set_title("(a) error rate, mean ± sd over seeds")
    b.set_xlabel("expert-labelled episodes")
    b.set_ylabel("mean error rate")
    b.set_title("(b) log-log")
    c.set_xlabel("expert-labelled episodes")
    c.set_ylabel("variance of the error over training seeds")
    c.set_title("(c) variance")
    for ax in (a, b, c):
        ax.legend(fontsize=7, loc="best")
    figure.tight_layout()
    return figure


def _phase_curves(policy: Any, config: LearningCurveConfig) -> dict[str, Any]:
    """The distances of Fig. 3.3 over the evaluation episodes of ``policy`` (recorded), and its outcomes."""
    result = run_episodes(policy, config.n_sheep, config.eval_episodes, config.eval_seed, max_steps=config.max_steps, record=True)
    rec = result.recording
    assert rec is not None
    spread = np.sqrt(((rec.sheep - rec.centre[:, :, None, :]) ** 2).sum(axis=-1)).max(axis=-1)
    goal = np.sqrt(((rec.centre - np.asarray(result.config.goal)) ** 2).sum(axis=-1))
    return {"recording": rec, "spread": spread, "goal": goal, "success": result.success, "steps": result.steps,
            "config": result.config}


def phases_figure(phases: dict[str, dict[str, Any]], n_sheep: int, r_a: float) -> Figure:
    """Fig. 3.3: mean distances centre-to-furthest and centre-to-goal over time; a sample trajectory."""
    rows = len(phases)
    figure = Figure(figsize=(14, 3.6 * rows))
    axes = figure.subplots(rows, 2, squeeze=False)
    threshold = r_a * n_sheep ** (2 / 3)
    for (name, p), (left, right) in zip(phases.items(), axes, strict=True):
        time_axis = np.arange(p["spread"].shape[0])
        left.plot(time_axis, p["spread"].mean(axis=1), color="tab:orange", label="centre to furthest sheep (mean)")
        left.plot(time_axis, p["goal"].mean(axis=1), color="tab:green", label="centre to goal (mean)")
        left.plot(time_axis, p["spread"][:, 0], color="tab:orange", lw=0.6, ls="--", label="furthest, episode 0")
        left.plot(time_axis, p["goal"][:, 0], color="tab:green", lw=0.6, ls="--", label="goal, episode 0")
        left.axhline(threshold, color="0.5", ls=":", lw=1, label="f_N (collect above)")
        left.set_yscale("log")
        left.set_xlabel("step")
        left.set_ylabel("distance (m)")
        left.set_title(f"{name}: success {p['success'].mean():.2f}")
        left.legend(fontsize=7, loc="upper right")
        outcome = "success" if p["success"][0] else "time-out"
        plot_episode(p["recording"], 0, p["config"], ax=right, title=f"{name}, episode 0: {outcome} after {p['steps'][0]} steps")
        right.legend().remove()
    figure.tight_layout()
    return figure


def _markdown(summary: dict[str, Any], curve: pd.DataFrame, stopped: pd.DataFrame) -> str:
    m = summary["measured"]
    s = summary["settings"]
    lines = [
        "# Learning curve of behavioural cloning (thesis Figs. 3.2, 3.3)",
        "",
        f"{s['n_sheep']} sheep, network {tuple(s['hidden_layer_sizes'])}, training seeds {tuple(s['seeds'])}, "
        f"epochs per schedule, encoding and t: {summary['epochs_per_t']}; "
        f"evaluation on {s['eval_episodes']} episodes of seed {s['eval_seed']} within {s['max_steps']} steps, the "
        f"same episodes for every policy. Heuristic on those episodes: success {m['heuristic_success']:.3f} "
        f"(error {1 - m['heuristic_success']:.3f}). DAgger: from the policy trained on {s['dagger_demos']} "
        f"demonstrations, {s['dagger_rounds']} rounds of {s['dagger_episodes']} learner episodes labelled by the "
        f"heuristic, {s['dagger_epochs']} epochs after each.",
        "",
        "Schedules: *fixed*, the same epochs for every t (the thesis's protocol, as far as it says: fewer "
        "demonstrations are also fewer gradient updates); *equal_updates*, more epochs below "
        f"{s['reference_demos']} demonstrations, so that every policy gets at least the updates of t = "
        f"{s['reference_demos']} and the curve measures the data alone.",
        "",
        "| encoding | schedule | expert-labelled episodes | mean error | sd over seeds | variance | seeds |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for row in curve.itertuples():
        var = "n/a" if pd.isna(row.error_var) else f"{row.error_var:.4f}"
        sd = "n/a" if pd.isna(row.error_sd) else f"{row.error_sd:.3f}"
        lines.append(
            f"| {row.encoding} | {row.schedule} | {row.labelled_episodes} | {row.error_mean:.3f} | {sd} | {var} | {row.n_seeds} |"
        )
    lines += ["", "Log-log slope of the plain-BC mean error against t (least squares over the points with error > 0):", ""]
    for encoding, by_schedule in m["bc_fit"].items():
        for schedule, fit in by_schedule.items():
            slope = "n/a" if fit["slope"] is None else f"{fit['slope']:.2f}" + (
                f" ± {fit['slope_se']:.2f} (standard error)" if fit["slope_se"] is not None else ""
            )
            lines.append(f"* {encoding}, {schedule}: **{slope}** over {fit['n_points']} points (thesis: about -2)")
    lines += [
        "",
        "States where the heuristic stands still (its 3 r_a rule), kept (labelled with its desired direction) or "
        "skipped, success on the evaluation episodes:",
        "",
        markdown_table(stopped),
        "",
        f"Thesis: {THESIS['claim']}.",
        "",
        "![learning curve](learning_curve.png)",
        "",
    ]
    for encoding in s["encodings"]:
        lines += [f"Emergent phases, {encoding} encoding:", "", f"![phases]({'phases_' + encoding + '.png'})", ""]
    return "\n".join(lines)



def stopped_table(cells: pd.DataFrame, config: LearningCurveConfig) -> pd.DataFrame:
    """Success at t = ``dagger_demos`` with the expert's stopped states kept and skipped, per encoding, seed and kind."""
    rows = []
    for encoding in config.encodings:
        for seed in config.stopped_seeds:
            for kind in ("bc", "dagger"):
                pick = cells[(cells["kind"] == kind) & (cells["seed"] == seed) & (cells["t"] == config.dagger_demos)
                             & (cells["encoding"] == encoding)]
                if kind == "dagger":
                    pick = pick[pick["dagger_round"] == config.dagger_rounds]
                if pick.empty:
                    continue
                row: dict[str, Any] = {"encoding": encoding, "kind": kind, "seed": seed, "t": config.dagger_demos}
                for choice in ("keep", "skip"):
                    chosen = pick[pick["stopped"] == choice]
                    row[f"success_{choice}"] = float(chosen["success_rate"].iloc[0]) if not chosen.empty else math.nan
                rows.append(row)
    return pd.DataFrame(rows)


def _phases(config: LearningCurveConfig, cache: Path, plain: list[CloningRecipe], daggers: list[CloningRecipe],
            out: Path) -> tuple[dict[str, Path], dict[str, dict[str, Any]]]:
    """Fig. 3.3 per encoding (saved), and the mean distances at the start, middle and end of each phase curve."""
    first = config.seeds[0]
    heuristic = _phase_curves("heuristic", config)
    figures: dict[str, Path] = {}
    summary: dict[str, dict[str, Any]] = {}
    for encoding in config.encodings:
        phases: dict[str, dict[str, Any]] = {"heuristic": heuristic}
        for recipe in plain:
            if (recipe.encoding == encoding and recipe.seed == first and recipe.stopped == "keep"
                    and recipe.n_demos in config.phase_demos
                    and recipe.epochs == config.epochs_for(recipe.n_demos, encoding, "fixed")):
                policy = BCPolicy.load(_cell_path(cache, recipe, config.evaluation()).with_suffix(".joblib"))
                phases[f"plain BC ({encoding}), {recipe.n_demos} demonstrations"] = _phase_curves(policy, config)
        for recipe in daggers:
            if recipe.encoding == encoding and recipe.seed == first and recipe.stopped == "keep":
                policy = BCPolicy.load(_cell_path(cache, recipe, config.evaluation()).with_suffix(".joblib"))
                name = (f"BC + DAgger ({encoding}), {recipe.n_demos} + {recipe.dagger_rounds}x{recipe.dagger_episodes}"
                        " episodes")
                phases[name] = _phase_curves(policy, config)
        figures[f"phases_{encoding}"] = out / f"phases_{encoding}.png"
        phases_figure(phases, config.n_sheep, FlockParams().r_a).savefig(figures[f"phases_{encoding}"], dpi=80)
        for name, p in phases.items():
            mean_spread, mean_goal = p["spread"].mean(axis=1), p["goal"].mean(axis=1)
            middle = mean_spread.shape[0] // 2
            summary[name] = {
                "success_rate": float(p["success"].mean()),
                "mean_spread_start_mid_end": [float(mean_spread[i]) for i in (0, middle, -1)],
                "mean_goal_distance_start_mid_end": [float(mean_goal[i]) for i in (0, middle, -1)],
            }
    return figures, summary


def run(config: LearningCurveConfig | None = None) -> Result:
    """Run the study (see the module docstring) and write its files.

    Returns
    -------
    Result
        Tables ``"cells"``, ``"curve"`` and ``"stopped"``; figures ``"learning_curve"`` and
        ``"phases_<encoding>"``.
    """
    config, out, clock = start(LearningCurveConfig, config)
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    config.log(f"t = {list(config.demos)}, seeds {list(config.seeds)}, {config.n_sheep} sheep, "
               f"encodings {list(config.encodings)}")
    plain_recipes, dagger_recipes = recipes(config)
    trained = _run_cells(plain_recipes, config, cache, "plain behavioural cloning")
    trained += _run_cells(dagger_recipes, config, cache, "DAgger")
    cells = cells_table(trained, config)
    curve = curve_table(cells)
    fits: dict[str, dict[str, dict[str, Any]]] = {}
    for encoding in config.encodings:
        for schedule in SCHEDULES:
            rows = curve[(curve["schedule"] == schedule) & (curve["encoding"] == encoding)]
            fits.setdefault(encoding, {})[schedule] = loglog_slope(rows["labelled_episodes"].to_numpy(),
                                                                   rows["error_mean"].to_numpy())
    heuristic = evaluate("heuristic", config.n_sheep, config.eval_episodes, config.eval_seed, config.max_steps)
    stopped = stopped_table(cells, config)
    figures = {"learning_curve": out / "learning_curve.png"}
    phase_figures, phase_summary = _phases(config, cache, plain_recipes, dagger_recipes, out)
    figures.update(phase_figures)

    cells.to_csv(out / "cells.csv", index=False)
    curve.to_csv(out / "learning_curve.csv", index=False)
    stopped.to_csv(out / "stopped.csv", index=False)
    learning_curve_figure(cells, curve, fits, 1.0 - heuristic.success_rate).savefig(figures["learning_curve"], dpi=110)

    seconds = clock()
    summary = {
        "settings": config.record(),
        "epochs_per_t": {
            schedule: {e: {str(t): config.epochs_for(t, e, schedule) for t in config.demos} for e in config.encodings}
            for schedule in SCHEDULES
        },
        "thesis": THESIS,
        "measured": {
            "heuristic_success": heuristic.success_rate,
            "bc_fit": fits,
            "curve": json.loads(curve.to_json(orient="records")),
            "stopped_states": json.loads(stopped.to_json(orient="records")),
            "phases": phase_summary,
        },
        "cells": json.loads(cells.to_json(orient="records")),
        "seconds": seconds,
        "cell_cpu_seconds": float(sum(c["cpu_seconds"] for c in trained)),
    }
    slopes = {f"{e} {k}": f["slope"] for e, by in fits.items() for k, f in by.items()}
    config.log(f"log-log slopes of plain BC: {slopes}")
    return finish(Result(config, out, {"cells": cells, "curve": curve, "stopped": stopped}, figures, seconds=seconds),
                  summary, _markdown(summary, curve, stopped),
                  shown=[curve.to_string(index=False, float_format=lambda v: f"{v:.4f}")])


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's row: the log-log slope of plain cloning (fixed epochs) per encoding."""
    fits = summary["measured"]["bc_fit"]
    ours = "; ".join(
        f"{encoding} {'n/a' if by['fixed']['slope'] is None else format(by['fixed']['slope'], '+.2f')}"
        for encoding, by in fits.items()
    )
    return [("log-log slope of the error rate against demonstrations", fmt(summary["thesis"]["learning_curve_slope"], 1),
             ours)]


#: the reduced sizes of ``python -m studies reproduce --quick`` (``make run``): both encodings at
#: three demonstration counts, one seed, one epoch schedule (every t trained with the default
#: epochs), 50 evaluation episodes, one DAgger round, no stop-rule comparison (the thesis's sizes
#: are the defaults; ``quick=True`` is a tiny version for tests)
REDUCED = {
    "demos": (5, 20, 40), "seeds": (0,), "eval_episodes": 50, "reference_demos": 5,
    "dagger_demos": 40, "dagger_rounds": 1, "dagger_episodes": 20, "phase_demos": (20, 40),
    "stopped_seeds": (),
}

#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    LearningCurveConfig, run, headline_rows,
    description="Error rate of behavioural cloning against the number of demonstrations (thesis Fig. 3.2).",
    quick_reproduction=REDUCED,
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = [
    "REDUCED",
    "STUDY",
    "THESIS",
    "LearningCurveConfig",
    "cells_table",
    "curve_table",
    "dog_setting",
    "headline_rows",
    "learning_curve_figure",
    "loglog_slope",
    "main",
    "phases_figure",
    "recipes",
    "reproduce",
    "run",
    "stopped_table",
    "with_dagger",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
