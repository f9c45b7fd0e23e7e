"""How far a cloned dog generalises to other flock sizes (thesis sections 3.4.1-3.4.2, Figs. 3.4-3.6).

::

    python -m studies.bc_generalisation [--out DIR] [--quick] [--train-sizes 25 30 40]
        [--test-sizes 5 10 25 50 70 100 150] [--kinds bc-thesis bc-relative dagger-thesis
        dagger-relative] [--limit-sizes 3 10 25 50 85] [--seed 0] [--eval-seed 1000] [--n-jobs 2]
        [--quiet]

Policy kinds. ``bc-<encoding>``: plain behavioural cloning, :data:`dogsim.bc.DEFAULT_EPOCHS`
epochs (80 for the thesis encoding, 20 for the relative one) on 125 demonstrations of the
heuristic dog (episodes 0..124 of the training seed, :func:`dogsim.demos.collect_demonstrations`);
``dagger-<encoding>``: that policy, then DAgger (:func:`dogsim.bc.dagger`): 4 rounds in which it
drives 40 episodes (later episodes of the training seed), the heuristic labels the states it
visits, and it is trained 5 more epochs on everything. Encodings: ``thesis`` (the ten values of
section 3.2.1) and ``relative`` (relative to the dog, lengths in units of r_a N^(2/3);
:mod:`dogsim.encodings`).

Experiments.

* **Generalisation (Fig. 3.4)**: every kind trained with 25, 30 and 40 sheep, tested on 5..150
  sheep. The last column of the comparison table (beyond the thesis) sets the kinds side by side
  for training with 25 sheep.
* **Limiting conditions (section 3.4.2).** The thesis is terse; the reading implemented is
  DAgger-style training with the thesis's encoding: (Fig. 3.5) the expert's demonstrations have
  25 sheep, while the learner trains (drives, and has its states labelled) in an environment with
  N_train = 3..85 sheep; (Fig. 3.6) demonstrations and training both with N sheep. Tested on
  3..85 sheep.

Evaluation: the same 125 episodes (seed 1000, which no training uses) per flock size for every
policy and for the heuristic, at most 500 steps; success rates with 95 % Wilson intervals, and the
paired difference learner - heuristic on those episodes with a 95 % normal interval.

Files in ``--out`` (default ``results/bc_generalisation``): ``evaluations.csv`` (one row per
policy and test size), ``comparison.csv`` (kinds x test sizes for training with 25 sheep),
``fig3_4.png``, ``fig3_5.png``, ``fig3_6.png``, ``summary.json`` (settings, the thesis's claims
beside the measured numbers, the targets, run time), ``report.md``; ``cache/`` holds every
trained policy (``.joblib`` and ``.json``) and every evaluation, so an interrupted run resumes.

Run time with the defaults on 2 cores: see ``summary.json`` (``seconds``, and the CPU seconds of
the cells).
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

#: the thesis's statements (sections 3.4.1-3.4.2) beside which the numbers are reported
THESIS = {
    "generalisation": (
        "trained with 25 sheep, the dog herded up to 70 sheep 50 % of the time and up to 100 sheep "
        "20 % of the time (Fig. 3.4); success decreases with the number of sheep but is comparable "
        "to the phenomenological model's"
    ),
    "success_at_70_trained_on_25": 0.5,
    "success_at_100_trained_on_25": 0.2,
    "limiting_3_5": "training with very few sheep (demonstrations with 25) is inferior to training with more (Fig. 3.5)",
    "limiting_3_6": (
        "demonstrations and training both with 3 sheep: unstable, herding mostly fails beyond 5 sheep; "
        "more sheep improve performance, but only marginally beyond some size (Fig. 3.6)"
    ),
}
KINDS = ("bc-thesis", "bc-relative", "dagger-thesis", "dagger-relative")
#: bump when a cell's computation changes
CELL_VERSION = 2


@dataclass(frozen=True)
class GeneralisationConfig:
    """Settings of the generalisation study (see the module docstring).

    Parameters
    ----------
    out : str or Path, default "results/bc_generalisation"
    train_sizes : tuple of int, default (25, 30, 40)
    test_sizes : tuple of int, default (5, 10, 25, 50, 70, 100, 150)
    kinds : tuple of str, default all four of :data:`KINDS`
    n_demos : int, default 125
    seed : int, default 0
        Training seed (demonstrations, DAgger episodes, network initialisation).
    eval_episodes : int, default 125
    eval_seed : int, default 1000
    max_steps : int, default 500
    epochs : int or None, default None
        Epochs of plain BC; None: :func:`dogsim.bc.default_epochs` of each encoding.
    hidden_layer_sizes : tuple of int, default (256, 256, 64)
    dagger_rounds, dagger_episodes, dagger_epochs : int, default 4, 40, 5
    limit_sizes : tuple of int, default (3, 10, 25, 50, 85)
        N_train of the limiting conditions (Figs. 3.5, 3.6); empty to skip them.
    limit_test_sizes : tuple of int, default (3, 5, 10, 25, 50, 85)
    limit_encoding : str, default "thesis"
    n_jobs : int, default 2
    quick : bool, default False
        A tiny version for tests.
    verbose : bool, default True
    """

    out: str | Path = "results/bc_generalisation"
    train_sizes: tuple[int, ...] = (25, 30, 40)
    test_sizes: tuple[int, ...] = (5, 10, 25, 50, 70, 100, 150)
    kinds: tuple[str, ...] = KINDS
    n_demos: int = 125
    seed: int = 0
    eval_episodes: int = 125
    eval_seed: int = 1000
    max_steps: int = 500
    epochs: int | None = None
    hidden_layer_sizes: tuple[int, ...] = (256, 256, 64)
    dagger_rounds: int = 4
    dagger_episodes: int = 40
    dagger_epochs: int = 5
    limit_sizes: tuple[int, ...] = (3, 10, 25, 50, 85)
    limit_test_sizes: tuple[int, ...] = (3, 5, 10, 25, 50, 85)
    limit_encoding: str = "thesis"
    n_jobs: int = 2
    quick: bool = False
    verbose: bool = True

    def effective(self) -> GeneralisationConfig:
        """The settings actually run (``quick`` applied), checked."""
        config = self
        if self.quick:
            config = replace(
                self, train_sizes=(6, 8), test_sizes=(4, 6), n_demos=2, eval_episodes=4, max_steps=40,
                epochs=1, hidden_layer_sizes=(16,), dagger_rounds=1, dagger_episodes=2, dagger_epochs=1,
                limit_sizes=(3, 6), limit_test_sizes=(3, 6), quick=False,
            )
        config.validate()
        return config

    def validate(self) -> None:
        """Raise ValueError naming the setting that is out of range."""
        from dogsim.encodings import get_encoding

        for name in ("train_sizes", "test_sizes", "hidden_layer_sizes"):
            values = getattr(self, name)
            if not values or any(isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1 for v in values):
                raise ValueError(f"{name} must be a non-empty tuple of positive integers, got {values!r}")
        for name in ("limit_sizes", "limit_test_sizes"):
            values = getattr(self, name)
            if any(isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1 for v in values):
                raise ValueError(f"{name} must be a tuple of positive integers, got {values!r}")
        if self.limit_sizes and not self.limit_test_sizes:
            raise ValueError("limit_test_sizes must not be empty when limit_sizes is given")
        unknown = [k for k in self.kinds if k not in KINDS]
        if not self.kinds or unknown:
            raise ValueError(f"kinds must be a non-empty tuple of {list(KINDS)}, got {list(self.kinds)}")
        if self.epochs is not None and (isinstance(self.epochs, bool) or not isinstance(self.epochs, int) or self.epochs < 1):
            raise ValueError(f"epochs must be None or a positive integer, got {self.epochs!r}")
        for name in ("n_demos", "eval_episodes", "max_steps", "dagger_rounds", "dagger_episodes",
                     "dagger_epochs", "n_jobs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        for name in ("seed", "eval_seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
        if self.seed == self.eval_seed:
            raise ValueError(f"eval_seed must differ from the training seed {self.seed}, got {self.eval_seed}")
        get_encoding(self.limit_encoding)


@dataclass
class GeneralisationResult:
    """What :func:`run` produced: ``config``, ``out``, ``tables``, ``figures``, ``summary``, ``seconds``."""

    config: GeneralisationConfig
    out: Path
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Path] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0



# -- policies and evaluations (module level: joblib workers import them) --------------------------


def policy_name(spec: dict[str, Any]) -> str:
    """A readable name: ``dagger-thesis d25 e50`` (demonstrations with 25 sheep, training with 50)."""
    text = f"{spec['kind']}-{spec['encoding']} d{spec['demo_sheep']}"
    return text + (f" e{spec['env_sheep']}" if spec["kind"] == "dagger" else "")


def _policy_path(cache: Path, spec: dict[str, Any]) -> Path:
    tag = policy_name(spec).replace(" ", "_")
    return cache / f"policy_{tag}_{digest(spec)}.joblib"


def _train_policy(spec: dict[str, Any], cache: str) -> dict[str, Any]:
    """Train one policy (plain BC, or DAgger from its cached plain base); cached on disk."""
    from dogsim.bc import BCPolicy, dagger
    from dogsim.demos import collect_demonstrations

    path = _policy_path(Path(cache), spec)
    info = path.with_suffix(".json")
    stored = read_cell(info, spec, field="spec") if path.is_file() else None
    if stored is not None:
        return {**stored, "cached": True}
    started, cpu = time.perf_counter(), time.process_time()
    history: list[dict[str, Any]] = []
    demos = collect_demonstrations(
        spec["demo_sheep"], spec["n_demos"], spec["seed"], encoding=spec["encoding"], max_steps=spec["max_steps"]
    )
    if spec["kind"] == "bc":
        policy = BCPolicy(
            encoding=spec["encoding"], hidden_layer_sizes=tuple(spec["hidden_layer_sizes"]),
            max_iter=spec["epochs"], random_state=spec["seed"],
        ).fit(demos)
    else:
        policy = BCPolicy.load(_policy_path(Path(cache), spec["base"]))
        history = dagger(
            policy, demos, rounds=spec["rounds"], n_sheep=spec["env_sheep"],
            episodes_per_round=spec["episodes_per_round"], epochs=spec["dagger_epochs"], seed=spec["seed"],
            max_steps=spec["max_steps"],
        ).history
    path.parent.mkdir(parents=True, exist_ok=True)
    policy.save(path)
    record = {
        "spec": spec,
        "name": policy_name(spec),
        "n_samples": int(policy.n_samples_fit_),
        "epochs": int(policy.n_iter_),
        "dagger": history,
        "seconds": time.perf_counter() - started,
        "cpu_seconds": time.process_time() - cpu,
    }
    write_json_atomically(info, record)
    return {**record, "cached": False}


def _evaluate_cell(policy_spec: dict[str, Any] | None, n_sheep: int, settings: dict[str, Any], cache: str) -> dict[str, Any]:
    """Evaluate one policy (None: the heuristic) on one flock size; cached on disk."""
    from dogsim.bc import BCPolicy
    from dogsim.evaluate import evaluate

    key = {"policy": policy_spec, "n_sheep": n_sheep, **settings}
    name = "heuristic" if policy_spec is None else policy_name(policy_spec)
    path = Path(cache) / f"eval_{name.replace(' ', '_')}_n{n_sheep}_{digest(key)}.json"
    stored = read_cell(path, key)
    if stored is not None:
        return {**stored, "cached": True}
    started, cpu = time.perf_counter(), time.process_time()
    policy: Any = "heuristic" if policy_spec is None else BCPolicy.load(_policy_path(Path(cache), policy_spec))
    result = evaluate(policy, n_sheep, settings["eval_episodes"], settings["eval_seed"], settings["max_steps"])
    record = {
        "key": key,
        "name": name,
        "n_sheep": n_sheep,
        "success": [bool(s) for s in result.success],
        "steps": [int(s) for s in result.steps],
        "seconds": time.perf_counter() - started,
        "cpu_seconds": time.process_time() - cpu,
    }
    write_json_atomically(path, record)
    return {**record, "cached": False}


def _policy_specs(config: GeneralisationConfig) -> dict[str, Any]:
    """The policies to train, by role: ``fig3_4`` (kind, N) and the limiting conditions."""
    from dogsim.bc import default_epochs

    common = {
        "version": CELL_VERSION,
        "n_demos": config.n_demos,
        "seed": config.seed,
        "max_steps": config.max_steps,
        "hidden_layer_sizes": list(config.hidden_layer_sizes),
    }

    def plain(encoding: str, n: int) -> dict[str, Any]:
        epochs = default_epochs(encoding) if config.epochs is None else config.epochs
        return {**common, "kind": "bc", "encoding": encoding, "demo_sheep": n, "epochs": epochs}

    def dagger(encoding: str, demo_n: int, env_n: int) -> dict[str, Any]:
        return {
            **common, "kind": "dagger", "encoding": encoding, "demo_sheep": demo_n, "env_sheep": env_n,
            "rounds": config.dagger_rounds, "episodes_per_round": config.dagger_episodes,
            "dagger_epochs": config.dagger_epochs, "base": plain(encoding, demo_n),
        }

    fig34: dict[tuple[str, int], dict[str, Any]] = {}
    for kind in config.kinds:
        method, encoding = kind.split("-", 1)
        for n in config.train_sizes:
            fig34[(kind, n)] = plain(encoding, n) if method == "bc" else dagger(encoding, n, n)
    reference = config.train_sizes[0]
    fig35 = {n: dagger(config.limit_encoding, reference, n) for n in config.limit_sizes}
    fig36 = {n: dagger(config.limit_encoding, n, n) for n in config.limit_sizes}
    return {"fig3_4": fig34, "fig3_5": fig35, "fig3_6": fig36, "reference_sheep": reference}


def _cells(function: Any, argument_lists: list[tuple[Any, ...]], config: GeneralisationConfig, stage: str,
           describe: Any) -> list[dict[str, Any]]:
    return run_cells("bc_generalisation", function, argument_lists, config.n_jobs, config.verbose, stage, describe)


def _unique(specs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    seen: dict[str, dict[str, Any]] = {}
    for spec in specs:
        seen.setdefault(digest(spec), spec)
    return list(seen.values())


# -- tables and figures ---------------------------------------------------------------------------


def _paired(learner: np.ndarray, heuristic: np.ndarray) -> tuple[float, float, float]:
    difference = learner.astype(float) - heuristic.astype(float)
    mean = float(difference.mean())
    half = 1.959963984540054 * float(difference.std(ddof=1)) / math.sqrt(difference.size) if difference.size > 1 else math.nan
    return mean, mean - half, mean + half


def evaluation_table(evaluations: dict[tuple[str, int], dict[str, Any]], heuristic: dict[int, dict[str, Any]]) -> pd.DataFrame:
    """One row per (policy, test size): success with Wilson interval, heuristic, paired difference."""
    rows = []
    for (name, n), record in sorted(evaluations.items()):
        success = np.asarray(record["success"], dtype=bool)
        expert = np.asarray(heuristic[n]["success"], dtype=bool)
        k = int(success.sum())
        low, high = wilson_interval(k, success.size)
        diff, diff_low, diff_high = _paired(success, expert)
        rows.append(
            {
                "policy": name,
                "test_sheep": n,
                "n_episodes": int(success.size),
                "success_rate": k / success.size,
                "ci95_low": low,
                "ci95_high": high,
                "heuristic_success_rate": float(expert.mean()),
                "difference": diff,
                "difference_ci95_low": diff_low,
                "difference_ci95_high": diff_high,
                "within_2_points": bool(diff >= -0.02),
                "median_steps": float(np.median(np.asarray(record["steps"])[success])) if k else math.nan,
            }
        )
    return pd.DataFrame(rows)


def comparison_table(table: pd.DataFrame, names: dict[str, str]) -> pd.DataFrame:
    """Success rate of each named policy (rows) per test size (columns), with the heuristic's."""
    wide = table[table["policy"].isin(names.values())].pivot(index="policy", columns="test_sheep", values="success_rate")
    order = [n for n in names.values() if n in wide.index]
    wide = wide.loc[order]
    wide.index = [k for k, v in names.items() if v in order]
    heuristic = table.drop_duplicates("test_sheep").set_index("test_sheep")["heuristic_success_rate"]
    wide.loc["heuristic"] = heuristic.reindex(wide.columns).to_numpy()
    wide.columns = [f"N={c}" for c in wide.columns]
    return wide


def _success_axes(ax: Any, rows: pd.DataFrame, label: str, **style: Any) -> None:
    rows = rows.sort_values("test_sheep")
    rate = rows["success_rate"].to_numpy()
    error = np.clip(np.stack([rate - rows["ci95_low"].to_numpy(), rows["ci95_high"].to_numpy() - rate]), 0, None)
    ax.errorbar(rows["test_sheep"], rate, yerr=error, capsize=2, label=label, **style)


def success_figure(
    table: pd.DataFrame, panels: dict[str, dict[str, str]], title: str, sizes: Sequence[int] | None = None
) -> Figure:
    """One panel per entry of ``panels`` (label -> policy name), success vs test size (only ``sizes``,
    when given), with the heuristic on the same episodes."""
    if sizes is not None:
        table = table[table["test_sheep"].isin(sizes)]
    figure = Figure(figsize=(5.2 * len(panels), 4.2))
    axes = np.atleast_1d(figure.subplots(1, len(panels)))
    for ax, (panel, names) in zip(axes, panels.items(), strict=True):
        shown = table[table["policy"].isin(names.values())]
        heuristic = table[table["test_sheep"].isin(shown["test_sheep"])].drop_duplicates("test_sheep").sort_values("test_sheep")
        ax.plot(heuristic["test_sheep"], heuristic["heuristic_success_rate"], color="k", ls=":", marker="x", label="heuristic")
        for label, name in names.items():
            _success_axes(ax, table[table["policy"] == name], label, marker="o", lw=1.2)
        ax.set_xlabel("sheep in the test")
        ax.set_ylabel("success rate within 500 steps (95 % Wilson)")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(panel, fontsize=10)
        ax.legend(fontsize=7, loc="best")
    figure.suptitle(title)
    figure.tight_layout()
    return figure


def run(config: GeneralisationConfig | None = None) -> GeneralisationResult:
    """Run the study (see the module docstring) and write its files."""
    started = time.perf_counter()
    config = (GeneralisationConfig() if config is None else config).effective()
    out = Path(config.out)
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    roles = _policy_specs(config)
    wanted: list[tuple[dict[str, Any], tuple[int, ...]]] = [(s, config.test_sizes) for s in roles["fig3_4"].values()]
    wanted += [(s, config.limit_test_sizes) for s in (*roles["fig3_5"].values(), *roles["fig3_6"].values())]
    trained = _unique([s for s, _ in wanted])
    plain = _unique([s if s["kind"] == "bc" else s["base"] for s in trained])
    daggers = [s for s in trained if s["kind"] == "dagger"]
    log("bc_generalisation", config.verbose, f"{len(plain)} plain and {len(daggers)} DAgger policies; seed {config.seed}, evaluation seed {config.eval_seed}")

    def describe_policy(record: dict[str, Any]) -> str:
        return f"{record['name']}: {record['n_samples']} samples, {record['epochs']} epochs"

    records = _cells(_train_policy, [(s, str(cache)) for s in plain], config, "plain behavioural cloning", describe_policy)
    records += _cells(_train_policy, [(s, str(cache)) for s in daggers], config, "DAgger", describe_policy)

    settings = {"version": CELL_VERSION, "eval_episodes": config.eval_episodes, "eval_seed": config.eval_seed,
                "max_steps": config.max_steps}
    cells: dict[tuple[str, int], tuple[dict[str, Any] | None, int]] = {}
    for spec, sizes in wanted:
        for n in sizes:
            cells[(policy_name(spec), n)] = (spec, n)
    for n in sorted(set(config.test_sizes) | set(config.limit_test_sizes if config.limit_sizes else ())):
        cells[("heuristic", n)] = (None, n)
    # the long evaluations first, so that the workers finish together
    order = sorted(cells.values(), key=lambda c: -c[1])
    evaluated = _cells(
        _evaluate_cell, [(spec, n, settings, str(cache)) for spec, n in order], config, "evaluation",
        lambda r: f"{r['name']} on {r['n_sheep']} sheep: success {np.mean(r['success']):.3f}",
    )
    heuristic = {r["n_sheep"]: r for r in evaluated if r["name"] == "heuristic"}
    learners = {(r["name"], r["n_sheep"]): r for r in evaluated if r["name"] != "heuristic"}
    table = evaluation_table(learners, heuristic)

    reference = roles["reference_sheep"]
    names34 = {f"trained with {n} sheep": {kind: policy_name(roles["fig3_4"][(kind, n)]) for kind in config.kinds}
               for n in config.train_sizes}
    comparison = comparison_table(table[table["test_sheep"].isin(config.test_sizes)], names34[f"trained with {reference} sheep"])
    figures = {"fig3_4": out / "fig3_4.png"}
    success_figure(table, names34, "Generalisation to other flock sizes (thesis Fig. 3.4)", config.test_sizes).savefig(
        figures["fig3_4"], dpi=100
    )
    if config.limit_sizes:
        names35 = {f"N_train={n}": policy_name(s) for n, s in sorted(roles["fig3_5"].items())}
        names36 = {f"N={n}": policy_name(s) for n, s in sorted(roles["fig3_6"].items())}
        figures["fig3_5"] = out / "fig3_5.png"
        figures["fig3_6"] = out / "fig3_6.png"
        success_figure(
            table, {f"demonstrations with {reference} sheep, DAgger with N_train ({config.limit_encoding})": names35},
            "Limiting conditions (thesis Fig. 3.5)", config.limit_test_sizes,
        ).savefig(figures["fig3_5"], dpi=100)
        success_figure(
            table, {f"demonstrations and DAgger both with N sheep ({config.limit_encoding})": names36},
            "Limiting conditions (thesis Fig. 3.6)", config.limit_test_sizes,
        ).savefig(figures["fig3_6"], dpi=100)

    table.to_csv(out / "evaluations.csv", index=False)
    comparison.to_csv(out / "comparison.csv")

    def rate(name: str, n: int) -> float | None:
        hit = table[(table["policy"] == name) & (table["test_sheep"] == n)]
        return float(hit["success_rate"].iloc[0]) if not hit.empty else None

    targets = {}
    for kind in config.kinds:
        name = policy_name(roles["fig3_4"][(kind, reference)])
        rows = table[(table["policy"] == name) & table["test_sheep"].isin(config.test_sizes)]
        targets[kind] = {
            "policy": name,
            "every_size_within_2_points_of_heuristic": bool(rows["within_2_points"].all()),
            "worst_difference": float(rows["difference"].min()),
            "worst_size": int(rows.loc[rows["difference"].idxmin(), "test_sheep"]),
            "success_at_70": rate(name, 70),
            "success_at_100": rate(name, 100),
        }
    seconds = time.perf_counter() - started
    summary = {
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(config).items()},
        "reading_of_3_4_2": (
            "limiting conditions as DAgger-style training with the thesis encoding: Fig. 3.5 demonstrations "
            f"with {reference} sheep, the learner drives and is labelled in an environment with N_train sheep; "
            "Fig. 3.6 demonstrations and DAgger environment both with N sheep"
        ),
        "thesis": THESIS,
        "measured": {
            "targets_trained_on_reference": targets,
            "comparison": json.loads(comparison.to_json(orient="index")),
            "heuristic": {str(n): float(np.mean(r["success"])) for n, r in sorted(heuristic.items())},
        },
        "evaluations": json.loads(table.to_json(orient="records")),
        "policies": [{k: r[k] for k in ("name", "n_samples", "epochs", "dagger", "seconds", "cpu_seconds")} for r in records],
        "seconds": seconds,
        "cell_cpu_seconds": float(sum(r["cpu_seconds"] for r in records) + sum(r["cpu_seconds"] for r in evaluated)),
    }
    write_summary(out, summary)
    lines = [
        "# Generalisation of the cloned dog to other flock sizes (thesis 3.4.1-3.4.2)",
        "",
        f"Training seed {config.seed}, {config.n_demos} demonstrations, "
        f"{'the default epochs per encoding (thesis 80, relative 20)' if config.epochs is None else config.epochs} "
        "epochs of plain BC; DAgger "
        f"{config.dagger_rounds} rounds x {config.dagger_episodes} episodes, {config.dagger_epochs} epochs each. "
        f"Evaluation: {config.eval_episodes} episodes of seed {config.eval_seed} per flock size, the same for every "
        "policy and the heuristic, at most 500 steps.",
        "",
        f"## Trained with {reference} sheep: success rate per test flock size (beyond the thesis: the four kinds)",
        "",
        markdown_table(comparison, index=True),
        "",
        f"Thesis: {THESIS['generalisation']}.",
        "",
        "| kind | within 2 points of the heuristic at every size | worst difference (at N) |",
        "|---|---|---|",
    ]
    for kind, t in targets.items():
        lines.append(f"| {kind} | {t['every_size_within_2_points_of_heuristic']} | {t['worst_difference']:+.3f} ({t['worst_size']}) |")
    lines += ["", "![Fig. 3.4](fig3_4.png)", ""]
    if config.limit_sizes:
        lines += [
            "## Limiting conditions (section 3.4.2), read as DAgger-style training",
            "",
            f"Thesis: {THESIS['limiting_3_5']}; {THESIS['limiting_3_6']}.",
            "",
            "![Fig. 3.5](fig3_5.png)",
            "",
            "![Fig. 3.6](fig3_6.png)",
            "",
        ]
        for label, role in (("Fig. 3.5", "fig3_5"), ("Fig. 3.6", "fig3_6")):
            names = {policy_name(s): f"N_train={n}" for n, s in sorted(roles[role].items())}
            wide = table[table["policy"].isin(names) & table["test_sheep"].isin(config.limit_test_sizes)].pivot(
                index="policy", columns="test_sheep", values="success_rate"
            )
            wide = wide.loc[[name for name in names if name in wide.index]]
            wide.index = [names[i] for i in wide.index]
            wide.loc["heuristic"] = [float(np.mean(heuristic[n]["success"])) for n in wide.columns]
            wide.columns = [f"N={c}" for c in wide.columns]
            lines += [f"{label}:", "", markdown_table(wide, index=True), ""]
    (out / "report.md").write_text("\n".join(lines))
    print(comparison.to_string(float_format=lambda v: f"{v:.3f}"))
    log("bc_generalisation", config.verbose, f"done in {seconds:.1f} s; files in {out}")
    return GeneralisationResult(config, out, {"evaluations": table, "comparison": comparison}, figures, summary, seconds)


#: the reduced sizes of ``python -m studies reproduce --quick`` (``make run``): dogs trained on 25
#: sheep with 30 demonstrations, tested on 5-100 sheep (the thesis's 70 and 100 among them) with 40 evaluation episodes, one DAgger
#: round, one limiting condition (trained on 3 sheep) (the thesis's sizes are the defaults;
#: ``quick=True`` is a tiny version for tests)
REDUCED = {
    "train_sizes": (25,), "test_sizes": (5, 25, 50, 70, 100), "n_demos": 30, "eval_episodes": 40,
    "dagger_rounds": 1, "dagger_episodes": 20, "limit_sizes": (3,), "limit_test_sizes": (3, 5, 10),
}


def reproduce(out: Path, quick: bool = False, n_jobs: int = 1, verbose: bool = True) -> GeneralisationResult:
    """The study as ``python -m studies reproduce`` runs it, into ``out / "bc_generalisation"``.

    ``quick`` runs the sizes of :data:`REDUCED`, else the thesis's.
    """
    sizes = REDUCED if quick else {}
    return run(GeneralisationConfig(out=Path(out) / "bc_generalisation", n_jobs=n_jobs, verbose=verbose, **sizes))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m studies.bc_generalisation",
        description="Success of cloned dogs on flock sizes they were not trained on (thesis Figs. 3.4-3.6).",
    )
    d = GeneralisationConfig
    parser.add_argument("--out", default="results/bc_generalisation", metavar="DIR")
    parser.add_argument("--quick", action="store_true", help="a tiny version (for tests)")
    parser.add_argument("--train-sizes", type=int, nargs="+", default=list(d.train_sizes), metavar="N")
    parser.add_argument("--test-sizes", type=int, nargs="+", default=list(d.test_sizes), metavar="N")
    parser.add_argument("--kinds", nargs="+", default=list(d.kinds), choices=KINDS)
    parser.add_argument("--limit-sizes", type=int, nargs="*", default=list(d.limit_sizes), metavar="N")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--eval-seed", type=int, default=d.eval_seed)
    parser.add_argument("--n-jobs", type=int, default=d.n_jobs)
    parser.add_argument("--quiet", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 on refused input)."""
    args = build_parser().parse_args(argv)
    try:
        run(
            GeneralisationConfig(
                out=args.out, train_sizes=tuple(args.train_sizes), test_sizes=tuple(args.test_sizes),
                kinds=tuple(args.kinds), limit_sizes=tuple(args.limit_sizes), seed=args.seed,
                eval_seed=args.eval_seed, n_jobs=args.n_jobs, quick=args.quick, verbose=not args.quiet,
            )
        )
    except ValueError as error:
        print(f"studies.bc_generalisation: error: {error}", file=sys.stderr)
        return 2
    return 0


__all__ = [
    "KINDS",
    "THESIS",
    "GeneralisationConfig",
    "GeneralisationResult",
    "build_parser",
    "comparison_table",
    "evaluation_table",
    "main",
    "policy_name",
    "reproduce",
    "run",
    "success_figure",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
