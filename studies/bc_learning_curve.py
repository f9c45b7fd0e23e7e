"""The learning curve of behavioural cloning (thesis section 3.4, Figs. 3.2 and 3.3), and DAgger.

::

    python -m studies.bc_learning_curve [--out DIR] [--quick] [--demos 5 10 20 40 80 125 160]
        [--seeds 0 1 2] [--sheep 25] [--encodings thesis relative] [--epochs E] [--eval-episodes 125]
        [--eval-seed 1000] [--dagger-rounds 4] [--n-jobs 2] [--quiet]

What is run. For every number of demonstration episodes t, every training seed s and both
encodings (the thesis's ten values, and the relative encoding of :mod:`dogsim.encodings`), the
heuristic dog demonstrates t episodes with N = 25 sheep (episodes 0..t-1 of seed s,
:func:`dogsim.demos.collect_demonstrations`), a :class:`dogsim.bc.BCPolicy` with the thesis's
network is trained on them (plain behavioural cloning), and it herds the same 125 evaluation
episodes (seed 1000, never a training seed) for at most 500 steps. The error rate is
1 - success (section 3.4). Epochs: E = :data:`dogsim.bc.DEFAULT_EPOCHS` of the encoding (80 for
the thesis's, 20 for the relative one) unless ``--epochs`` sets it, in two schedules: *fixed*, E
for every t (fewer demonstrations are then also fewer gradient updates, as in a plain reading of
the thesis), and *equal_updates*, ``max(E, ceil(E * 40 / t))``, so that every policy gets at
least the gradient updates of t = 40 and the curve measures the data alone. The two share the
cells with t >= 40.

Beyond plain cloning, from the policy trained on t = 125 demonstrations of each seed, DAgger
(:func:`dogsim.bc.dagger`) lets the learner drive for ``dagger_rounds`` rounds of 40 episodes
(episodes 125.. of the training seed, 25 sheep), the heuristic labels the visited states, and the
policy is trained 5 more epochs on everything after each round; it is evaluated after every
round on the same 125 episodes. Its points are plotted against the number of expert-labelled
episodes (125 + 40 r).

The states where the heuristic stands still (its 3 r_a stop rule) are kept, labelled with its
desired direction; the study also trains, for the first seed and both encodings, t = 125 with
those states left out (plain and DAgger) and reports the comparison (``stopped.csv``).

Emergent phases (Fig. 3.3): for the first seed's policies trained on few, middling and many
demonstrations (20, 80, 125) and the DAgger policy, and for the heuristic, the mean over the
evaluation episodes of the distance from the flock's centre to its furthest sheep and to the goal
at every step (finished episodes held at their last state), and one sample trajectory each.

Files in ``--out`` (default ``results/bc_learning_curve``): ``cells.csv`` (one row per trained
policy and evaluation), ``learning_curve.csv`` (mean and variance over seeds per t),
``learning_curve.png`` (Fig. 3.2 a-c), ``phases_<encoding>.png`` (Fig. 3.3), ``stopped.csv``,
``summary.json`` (settings, measured numbers beside the thesis's claims, run time),
``report.md``; ``cache/`` holds one JSON (and the policy, ``.joblib``) per finished cell, so an
interrupted run resumes (delete it to recompute).

The defaults train 56 plain policies and 8 DAgger runs; ``summary.json`` records the run time and
the CPU seconds of the cells (see the report of issue 5 for the measured figures).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dogsim.evaluate import wilson_interval
from studies._common import (
    digest,
    log,
    markdown_table,
    read_cell,
    run_cells,
    write_json_atomically,
    write_summary,
)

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
#: the two epoch schedules of the plain-BC curve (see the module docstring)
SCHEDULES = ("fixed", "equal_updates")
#: bump when a cell's computation changes, so stale caches are not reused
CELL_VERSION = 2  # cells of both schedules share it: a spec holds its epochs


@dataclass(frozen=True)
class LearningCurveConfig:
    """Settings of the learning-curve study (see the module docstring).

    Parameters
    ----------
    out : str or Path, default "results/bc_learning_curve"
    demos : tuple of int, default (5, 10, 20, 40, 80, 125)
        Numbers of demonstration episodes t.
    seeds : tuple of int, default (0, 1, 2)
        Training seeds (demonstrations and network initialisation).
    n_sheep : int, default 25
    encodings : tuple of str, default ("thesis", "relative")
    epochs : int or None, default None
        Epochs E for t >= ``reference_demos``; None: :func:`dogsim.bc.default_epochs` of each
        encoding (80 thesis, 20 relative).
    reference_demos : int, default 40
        Below this many demonstrations the epochs grow as ``ceil(E * reference_demos / t)``.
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
    phase_demos : tuple of int, default (20, 80, 125)
        Fig. 3.3's few, middling and many demonstrations (first seed).
    n_jobs : int, default 2
        joblib workers (one BLAS thread each); the numbers do not depend on it.
    quick : bool, default False
        A tiny version for tests: 6 sheep, t in (2, 4), 2 seeds, 4 evaluation episodes of at
        most 40 steps, a small network, 1 DAgger round.
    verbose : bool, default True
    """

    out: str | Path = "results/bc_learning_curve"
    demos: tuple[int, ...] = (5, 10, 20, 40, 80, 125)
    seeds: tuple[int, ...] = (0, 1, 2)
    n_sheep: int = 25
    encodings: tuple[str, ...] = ("thesis", "relative")
    epochs: int | None = None
    reference_demos: int = 40
    hidden_layer_sizes: tuple[int, ...] = (256, 256, 64)
    eval_episodes: int = 125
    eval_seed: int = 1000
    max_steps: int = 500
    dagger_demos: int = 125
    dagger_rounds: int = 4
    dagger_episodes: int = 40
    dagger_epochs: int = 5
    stopped_seeds: tuple[int, ...] = (0,)
    phase_demos: tuple[int, ...] = (20, 80, 125)
    n_jobs: int = 2
    quick: bool = False
    verbose: bool = True

    def effective(self) -> LearningCurveConfig:
        """The settings actually run (``quick`` applied), checked."""
        config = self
        if self.quick:
            config = replace(
                self, demos=(2, 4), seeds=(0, 1), n_sheep=6, epochs=2, reference_demos=4,
                hidden_layer_sizes=(16,), eval_episodes=4, max_steps=40, dagger_demos=4,
                dagger_rounds=1, dagger_episodes=3, dagger_epochs=1, stopped_seeds=(0,),
                phase_demos=(4,), quick=False,
            )
        config.validate()
        return config

    def validate(self) -> None:
        """Raise ValueError naming the setting that is out of range."""
        for name in ("demos", "seeds", "phase_demos", "hidden_layer_sizes"):
            values = getattr(self, name)
            minimum = 0 if name == "seeds" else 1
            if not values or any(isinstance(v, bool) or not isinstance(v, int | np.integer) or v < minimum for v in values):
                raise ValueError(f"{name} must be a non-empty tuple of integers >= {minimum}, got {values!r}")
        if self.epochs is not None and (isinstance(self.epochs, bool) or not isinstance(self.epochs, int) or self.epochs < 1):
            raise ValueError(f"epochs must be None or a positive integer, got {self.epochs!r}")
        for name in ("n_sheep", "reference_demos", "eval_episodes", "max_steps", "dagger_demos",
                     "dagger_episodes", "dagger_epochs", "n_jobs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if isinstance(self.dagger_rounds, bool) or not isinstance(self.dagger_rounds, int) or self.dagger_rounds < 0:
            raise ValueError(f"dagger_rounds must be a non-negative integer, got {self.dagger_rounds!r}")
        if self.eval_seed in self.seeds:
            raise ValueError(f"eval_seed must differ from the training seeds {list(self.seeds)}, got {self.eval_seed}")
        if self.dagger_rounds and self.dagger_demos not in self.demos:
            raise ValueError(f"dagger_demos must be one of demos {list(self.demos)}, got {self.dagger_demos}")
        missing = [t for t in self.phase_demos if t not in self.demos]
        if missing:
            raise ValueError(f"phase_demos must be among demos {list(self.demos)}, got {missing}")
        from dogsim.encodings import get_encoding

        if not self.encodings:
            raise ValueError("encodings must name at least one encoding")
        for encoding in self.encodings:
            get_encoding(encoding)

    def epochs_for(self, t: int, encoding: str, schedule: str = "equal_updates") -> int:
        """Training epochs for t demonstrations in ``encoding`` under ``schedule`` (:data:`SCHEDULES`)."""
        from dogsim.bc import default_epochs

        epochs = default_epochs(encoding) if self.epochs is None else self.epochs
        if schedule == "fixed":
            return epochs
        if schedule != "equal_updates":
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
        return max(epochs, math.ceil(epochs * self.reference_demos / t))


@dataclass
class LearningCurveResult:
    """What :func:`run` produced: ``config``, ``out``, ``tables``, ``figures``, ``summary``, ``seconds``."""

    config: LearningCurveConfig
    out: Path
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Path] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0



# -- cells (module level: joblib workers import them) ---------------------------------------------


def _key_path(cache: Path, spec: dict[str, Any]) -> Path:
    return cache / f"{spec['kind']}_{spec['encoding']}_{spec['stopped']}_t{spec['t']}_s{spec['seed']}_{digest(spec)}.json"


def _evaluation(policy: Any, spec: dict[str, Any]) -> dict[str, Any]:
    from dogsim.evaluate import evaluate

    result = evaluate(policy, spec["n_sheep"], spec["eval_episodes"], spec["eval_seed"], spec["max_steps"])
    return {
        "success_rate": result.success_rate,
        "n_success": result.n_success,
        "success": [bool(s) for s in result.success],
        "steps": [int(s) for s in result.steps],
        "eval_seconds": result.seconds,
    }


def _train_cell(spec: dict[str, Any], cache: str) -> dict[str, Any]:
    """Train (plain BC, or DAgger from the cached plain policy) and evaluate one cell; cached."""
    from dogsim.bc import BCPolicy, dagger
    from dogsim.demos import collect_demonstrations

    cache_dir = Path(cache)
    path = _key_path(cache_dir, spec)
    stored = read_cell(path, spec, field="spec")
    if stored is not None:
        return {**stored, "cached": True}
    started, cpu = time.perf_counter(), time.process_time()
    demos = collect_demonstrations(
        spec["n_sheep"], spec["t"], spec["seed"], encoding=spec["encoding"], stopped=spec["stopped"],
        max_steps=spec["max_steps"],
    )
    rounds: list[dict[str, Any]] = []
    if spec["kind"] == "bc":
        policy = BCPolicy(
            encoding=spec["encoding"], hidden_layer_sizes=tuple(spec["hidden_layer_sizes"]),
            max_iter=spec["epochs"], random_state=spec["seed"],
        ).fit(demos)
        evaluation = _evaluation(policy, spec)
    else:
        base = _key_path(cache_dir, spec["base"]).with_suffix(".joblib")
        policy = BCPolicy.load(base)

        def after_round(entry: dict[str, Any]) -> None:
            rounds.append({**entry, **_evaluation(policy, spec)})

        dagger(
            policy, demos, rounds=spec["rounds"], episodes_per_round=spec["episodes_per_round"],
            epochs=spec["dagger_epochs"], seed=spec["seed"], stopped=spec["stopped"],
            max_steps=spec["max_steps"], progress=after_round,
        )
        evaluation = {k: rounds[-1][k] for k in ("success_rate", "n_success", "success", "steps", "eval_seconds")}
    policy.save(path.with_suffix(".joblib"))
    cell = {
        "spec": spec,
        **evaluation,
        "n_samples": int(policy.n_samples_fit_),
        "epochs": int(policy.n_iter_),
        "demo_samples": len(demos),
        "rounds": rounds,
        "seconds": time.perf_counter() - started,
        "cpu_seconds": time.process_time() - cpu,
    }
    write_json_atomically(path, cell)
    cell["cached"] = False
    return cell


def _specs(config: LearningCurveConfig) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    plain: list[dict[str, Any]] = []
    for encoding in config.encodings:
        common = {
            "version": CELL_VERSION,
            "n_sheep": config.n_sheep,
            "encoding": encoding,
            "hidden_layer_sizes": list(config.hidden_layer_sizes),
            "eval_episodes": config.eval_episodes,
            "eval_seed": config.eval_seed,
            "max_steps": config.max_steps,
        }
        for schedule in SCHEDULES:
            for seed in config.seeds:
                for t in config.demos:
                    epochs = config.epochs_for(t, encoding, schedule)
                    spec = {**common, "kind": "bc", "t": t, "seed": seed, "stopped": "keep", "epochs": epochs}
                    if spec not in plain:  # at t >= reference_demos the two schedules are one cell
                        plain.append(spec)
        for seed in config.stopped_seeds:
            t = config.dagger_demos
            plain.append({**common, "kind": "bc", "t": t, "seed": seed, "stopped": "skip", "epochs": config.epochs_for(t, encoding)})
    daggers: list[dict[str, Any]] = []
    if config.dagger_rounds:
        bases = [p for p in plain if p["t"] == config.dagger_demos]
        for base in bases:
            common = {k: base[k] for k in ("version", "n_sheep", "encoding", "hidden_layer_sizes", "eval_episodes",
                                           "eval_seed", "max_steps")}
            daggers.append(
                {**common, "kind": "dagger", "t": base["t"], "seed": base["seed"], "stopped": base["stopped"],
                 "rounds": config.dagger_rounds, "episodes_per_round": config.dagger_episodes,
                 "dagger_epochs": config.dagger_epochs, "base": base}
            )
    return plain, daggers


def _run_cells(specs: list[dict[str, Any]], config: LearningCurveConfig, cache: Path, stage: str) -> list[dict[str, Any]]:
    def describe(cell: dict[str, Any]) -> str:
        s = cell["spec"]
        return (
            f"{s['kind']} {s['encoding']} t={s['t']} seed={s['seed']} stopped={s['stopped']}: "
            f"success {cell['success_rate']:.3f}"
        )

    arguments = [(spec, str(cache)) for spec in specs]
    return run_cells("bc_learning_curve", _train_cell, arguments, config.n_jobs, config.verbose, stage, describe)


# -- tables and figures -------------------------------------------------------------------------


def cells_table(cells: Sequence[dict[str, Any]], config: LearningCurveConfig) -> pd.DataFrame:
    """One row per cell and curve (and per DAgger round): kind, schedule, t, labelled episodes, seed, success, error.

    A plain cell appears once for each epoch schedule it belongs to (both at t >=
    ``reference_demos``); DAgger rows have the schedule ``"dagger"``.
    """
    rows = []
    for cell in cells:
        s = cell["spec"]
        if s["kind"] == "bc":
            entries = [
                (0, cell, schedule) for schedule in SCHEDULES if config.epochs_for(s["t"], s["encoding"], schedule) == s["epochs"]
            ]
        else:
            entries = [(r["round"], r, "dagger") for r in cell["rounds"]]
        for r, entry, schedule in entries:
            n = s["eval_episodes"]
            k = int(entry["n_success"])
            low, high = wilson_interval(k, n)
            labelled = s["t"] + (r * s["episodes_per_round"] if s["kind"] == "dagger" else 0)
            rows.append(
                {
                    "encoding": s["encoding"],
                    "kind": s["kind"],
                    "schedule": schedule,
                    "stopped": s["stopped"],
                    "t": s["t"],
                    "dagger_round": r,
                    "labelled_episodes": labelled,
                    "seed": s["seed"],
                    "success_rate": k / n,
                    "error_rate": 1.0 - k / n,
                    "ci95_low": low,
                    "ci95_high": high,
                    "n_samples": entry.get("n_samples", cell["n_samples"]),
                    "epochs": cell["epochs"] if s["kind"] == "bc" else None,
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
    from dogsim.runner import run as run_episodes

    result = run_episodes(policy, config.n_sheep, config.eval_episodes, config.eval_seed, max_steps=config.max_steps, record=True)
    rec = result.recording
    assert rec is not None
    spread = np.sqrt(((rec.sheep - rec.centre[:, :, None, :]) ** 2).sum(axis=-1)).max(axis=-1)
    goal = np.sqrt(((rec.centre - np.asarray(result.config.goal)) ** 2).sum(axis=-1))
    return {"recording": rec, "spread": spread, "goal": goal, "success": result.success, "steps": result.steps,
            "config": result.config}


def phases_figure(phases: dict[str, dict[str, Any]], n_sheep: int, r_a: float) -> Figure:
    """Fig. 3.3: mean distances centre-to-furthest and centre-to-goal over time; a sample trajectory."""
    from dogsim.evaluate import plot_episode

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
        f"{s['n_sheep']} sheep, network {tuple(s['hidden_layer_sizes'])}, training seeds {s['seeds']}, "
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


def run(config: LearningCurveConfig | None = None) -> LearningCurveResult:
    """Run the study (see the module docstring) and write its files."""
    from dogsim.bc import BCPolicy
    from dogsim.evaluate import evaluate
    from dogsim.flock import FlockParams

    started = time.perf_counter()
    config = (LearningCurveConfig() if config is None else config).effective()
    out = Path(config.out)
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    log("bc_learning_curve", config.verbose, f"t = {list(config.demos)}, seeds {list(config.seeds)}, {config.n_sheep} sheep, "
                         f"encodings {list(config.encodings)}")
    plain_specs, dagger_specs = _specs(config)
    plain = _run_cells(plain_specs, config, cache, "plain behavioural cloning")
    daggers = _run_cells(dagger_specs, config, cache, "DAgger")
    cells = cells_table(plain + daggers, config)
    curve = curve_table(cells)
    fits: dict[str, dict[str, dict[str, Any]]] = {}
    for encoding in config.encodings:
        for schedule in SCHEDULES:
            rows = curve[(curve["schedule"] == schedule) & (curve["encoding"] == encoding)]
            fit = loglog_slope(rows["labelled_episodes"].to_numpy(), rows["error_mean"].to_numpy())
            fits.setdefault(encoding, {})[schedule] = fit
    heuristic = evaluate("heuristic", config.n_sheep, config.eval_episodes, config.eval_seed, config.max_steps)

    stopped_rows = []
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
                stopped_rows.append(row)
    stopped = pd.DataFrame(stopped_rows)

    first = config.seeds[0]
    figures = {"learning_curve": out / "learning_curve.png"}
    heuristic_phases = _phase_curves("heuristic", config)
    phase_summary: dict[str, dict[str, Any]] = {}
    for encoding in config.encodings:
        phases: dict[str, dict[str, Any]] = {"heuristic": heuristic_phases}
        for spec in plain_specs:
            if (spec["encoding"] == encoding and spec["seed"] == first and spec["stopped"] == "keep"
                    and spec["t"] in config.phase_demos and spec["epochs"] == config.epochs_for(spec["t"], encoding, "fixed")):
                policy = BCPolicy.load(_key_path(cache, spec).with_suffix(".joblib"))
                phases[f"plain BC ({encoding}), {spec['t']} demonstrations"] = _phase_curves(policy, config)
        for spec in dagger_specs:
            if spec["encoding"] == encoding and spec["seed"] == first and spec["stopped"] == "keep":
                policy = BCPolicy.load(_key_path(cache, spec).with_suffix(".joblib"))
                name = f"BC + DAgger ({encoding}), {spec['t']} + {spec['rounds']}x{spec['episodes_per_round']} episodes"
                phases[name] = _phase_curves(policy, config)
        figures[f"phases_{encoding}"] = out / f"phases_{encoding}.png"
        phases_figure(phases, config.n_sheep, FlockParams().r_a).savefig(figures[f"phases_{encoding}"], dpi=80)
        for name, p in phases.items():
            mean_spread, mean_goal = p["spread"].mean(axis=1), p["goal"].mean(axis=1)
            middle = mean_spread.shape[0] // 2
            phase_summary[name] = {
                "success_rate": float(p["success"].mean()),
                "mean_spread_start_mid_end": [float(mean_spread[i]) for i in (0, middle, -1)],
                "mean_goal_distance_start_mid_end": [float(mean_goal[i]) for i in (0, middle, -1)],
            }

    cells.to_csv(out / "cells.csv", index=False)
    curve.to_csv(out / "learning_curve.csv", index=False)
    stopped.to_csv(out / "stopped.csv", index=False)
    learning_curve_figure(cells, curve, fits, 1.0 - heuristic.success_rate).savefig(figures["learning_curve"], dpi=110)

    seconds = time.perf_counter() - started
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(config).items()}
    summary = {
        "settings": settings,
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
        "cell_cpu_seconds": float(sum(c["cpu_seconds"] for c in plain + daggers)),
    }
    write_summary(out, summary)
    (out / "report.md").write_text(_markdown(summary, curve, stopped))
    if config.verbose:
        print(curve.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    slopes = {f"{e} {k}": f["slope"] for e, by in fits.items() for k, f in by.items()}
    log("bc_learning_curve", config.verbose, f"log-log slopes of plain BC: {slopes}; done in {seconds:.1f} s; files in {out}")
    return LearningCurveResult(config, out, {"cells": cells, "curve": curve, "stopped": stopped}, figures, summary, seconds)


#: the reduced sizes of ``python -m studies reproduce --quick`` (``make run``): both encodings at
#: three demonstration counts, one seed, one epoch schedule (every t trained with the default
#: epochs), 50 evaluation episodes, one DAgger round, no stop-rule comparison (the thesis's sizes
#: are the defaults; ``quick=True`` is a tiny version for tests)
REDUCED = {
    "demos": (5, 20, 40), "seeds": (0,), "eval_episodes": 50, "reference_demos": 5,
    "dagger_demos": 40, "dagger_rounds": 1, "dagger_episodes": 20, "phase_demos": (20, 40),
    "stopped_seeds": (),
}


def reproduce(out: Path, quick: bool = False, n_jobs: int = 1, verbose: bool = True) -> LearningCurveResult:
    """The study as ``python -m studies reproduce`` runs it, into ``out / "bc_learning_curve"``.

    ``quick`` runs the sizes of :data:`REDUCED`, else the thesis's.
    """
    sizes = REDUCED if quick else {}
    return run(LearningCurveConfig(out=Path(out) / "bc_learning_curve", n_jobs=n_jobs, verbose=verbose, **sizes))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m studies.bc_learning_curve",
        description="Error rate of behavioural cloning against the number of demonstrations (thesis Fig. 3.2).",
    )
    parser.add_argument("--out", default="results/bc_learning_curve", metavar="DIR")
    parser.add_argument("--quick", action="store_true", help="a tiny version (for tests)")
    parser.add_argument("--demos", type=int, nargs="+", default=list(LearningCurveConfig.demos), metavar="T")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(LearningCurveConfig.seeds))
    parser.add_argument("--sheep", type=int, default=25)
    parser.add_argument("--encodings", nargs="+", default=list(LearningCurveConfig.encodings))
    parser.add_argument("--epochs", type=int, default=LearningCurveConfig.epochs)
    parser.add_argument("--eval-episodes", type=int, default=125)
    parser.add_argument("--eval-seed", type=int, default=1000)
    parser.add_argument("--dagger-rounds", type=int, default=4)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--quiet", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 on refused input)."""
    args = build_parser().parse_args(argv)
    try:
        run(
            LearningCurveConfig(
                out=args.out, demos=tuple(args.demos), seeds=tuple(args.seeds), n_sheep=args.sheep,
                encodings=tuple(args.encodings), epochs=args.epochs, eval_episodes=args.eval_episodes,
                eval_seed=args.eval_seed, dagger_rounds=args.dagger_rounds, n_jobs=args.n_jobs,
                quick=args.quick, verbose=not args.quiet,
            )
        )
    except ValueError as error:
        print(f"studies.bc_learning_curve: error: {error}", file=sys.stderr)
        return 2
    return 0


__all__ = [
    "THESIS",
    "LearningCurveConfig",
    "LearningCurveResult",
    "build_parser",
    "cells_table",
    "curve_table",
    "learning_curve_figure",
    "loglog_slope",
    "main",
    "phases_figure",
    "reproduce",
    "run",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
