"""How far a cloned dog generalises to other flock sizes (thesis sections 3.4.1-3.4.2, Figs. 3.4-3.6).

::

    python -m studies.bc_generalisation [--out DIR] [--quick] [--train-sizes 25 30 40]
        [--test-sizes 5 10 25 50 70 100 150] [--kinds bc-thesis bc-relative dagger-thesis
        dagger-relative] [--limit-sizes 3 10 25 50 85] [--seed 0] [--eval-seed 1000] [--n-jobs 2]
        [--quiet]

Policy kinds, each a :class:`dogsim.bc.CloningRecipe`. ``bc-<encoding>``: plain behavioural
cloning, :data:`dogsim.bc.DEFAULT_EPOCHS` epochs (80 for the thesis encoding, 20 for the relative
one) on 125 demonstrations of the heuristic dog (episodes 0..124 of the training seed);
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

Evaluation (:func:`dogsim.evaluate.evaluate`): the same 125 episodes (seed 1000, which no
training uses) per flock size for every policy and for the heuristic, at most 500 steps; success
rates with 95 % Wilson intervals, and the paired difference learner - heuristic on those episodes
with a 95 % normal interval (:func:`dogsim.evaluate.paired_difference`).

Files in ``--out`` (default ``results/bc_generalisation``): ``evaluations.csv`` (one row per
policy and test size), ``comparison.csv`` (kinds x test sizes for training with 25 sheep),
``fig3_4.png``, ``fig3_5.png``, ``fig3_6.png``, ``summary.json`` (settings, the thesis's claims
beside the measured numbers, the targets), ``run.json`` (times), ``report.md``; ``cache/`` holds
every trained policy (``.joblib`` and ``.json``) and every evaluation, so an interrupted run
resumes. The measured numbers are on the study's page, ``docs/studies/bc_generalisation.md``.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dogsim.bc import BCPolicy, CloningRecipe, setup_config, training_epochs
from dogsim.demos import SnappedExpert
from dogsim.encodings import ENCODINGS
from dogsim.env import SETUPS
from dogsim.evaluate import evaluate, paired_difference, wilson_interval
from studies._common import (
    Result,
    StudyConfig,
    StudyDefinition,
    digest,
    finish,
    fmt,
    json_ready,
    markdown_table,
    non_negative_int,
    optional,
    positive_int,
    positive_ints,
    run_cells,
    sequence_of,
    setting,
    start,
)
from studies._common.cells import cached_cell
from studies.bc_learning_curve import dog_setting, with_dagger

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
#: the policy kinds: plain cloning or DAgger, with either encoding
KINDS = ("bc-thesis", "bc-relative", "dagger-thesis", "dagger-relative")
#: bump when a cell's computation changes
CELL_VERSION = 3


@dataclass(frozen=True)
class GeneralisationConfig(StudyConfig):
    """Settings of the generalisation study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    train_sizes : tuple of int, default (25, 30, 40)
        Flock sizes of the training (Fig. 3.4); the first is the reference of the comparison
        and of the demonstrations of Fig. 3.5.
    test_sizes : tuple of int, default (5, 10, 25, 50, 70, 100, 150)
    kinds : tuple of str, default all four of :data:`KINDS`
    n_demos : int, default 125
    seed : int, default 0
        Training seed (demonstrations, DAgger episodes, network initialisation).
    eval_episodes : int, default 125
    eval_seed : int, default 1000
        Must differ from ``seed``.
    max_steps : int, default 500
        Time limit in decisions (actions; 1,500 simulator steps in chapter 3).
    setup : {"chapter2", "chapter3"}, default "chapter2"
        The task (:meth:`dogsim.env.HerdingConfig.named`); in chapter 3 the heuristic is
        shepherd_gym's, :class:`dogsim.demos.SnappedExpert`.
    epochs : int or None, default None
        Epochs of plain cloning; None: :func:`dogsim.bc.default_epochs` of each encoding.
    hidden_layer_sizes : tuple of int, default (256, 256, 64)
    dagger_rounds, dagger_episodes, dagger_epochs : int, default 4, 40, 5
    limit_sizes : tuple of int, default (3, 10, 25, 50, 85)
        N_train of the limiting conditions (Figs. 3.5, 3.6); empty to skip them.
    limit_test_sizes : tuple of int, default (3, 5, 10, 25, 50, 85)
    limit_encoding : str, default "thesis"
    n_jobs : int, default 2
        joblib workers (one BLAS thread each); the numbers do not depend on it.
    out, quick, verbose
        As in :class:`~studies._common.StudyConfig` (``out`` default
        ``results/bc_generalisation``); quick mode is a tiny version for tests.
    """

    study: ClassVar[str] = "bc_generalisation"

    train_sizes: tuple[int, ...] = setting(
        (25, 30, 40), quick=(6, 8), metavar="N", check=positive_ints,
        help="flock sizes of the training (Fig. 3.4); the first is the reference of the comparison and of Fig. 3.5",
    )
    test_sizes: tuple[int, ...] = setting((5, 10, 25, 50, 70, 100, 150), quick=(4, 6), metavar="N", check=positive_ints,
                                          help="flock sizes of the tests (Fig. 3.4)")
    kinds: tuple[str, ...] = setting(KINDS, choices=KINDS,
                                     help="policy kinds: plain cloning (bc) or DAgger, with either encoding")
    n_demos: int = setting(CloningRecipe.n_demos, quick=2, check=positive_int,
                           help="demonstration episodes of every policy")
    seed: int = setting(0, check=non_negative_int,
                        help="training seed (demonstrations, DAgger episodes, network initialisation)")
    eval_episodes: int = dog_setting(
        "eval_episodes", help="evaluation episodes per flock size, the same for every policy and the heuristic")
    eval_seed: int = dog_setting("eval_seed", help="seed of the evaluation episodes; not the training seed")
    max_steps: int = dog_setting("max_steps")
    epochs: int | None = setting(None, quick=1, check=optional(positive_int),
                                 help="epochs of plain cloning (default: dogsim.bc.default_epochs of each encoding, "
                                      "80 thesis, 20 relative)")
    hidden_layer_sizes: tuple[int, ...] = dog_setting("hidden_layer_sizes")
    dagger_rounds: int = setting(4, quick=1, check=positive_int, help="DAgger rounds")
    dagger_episodes: int = dog_setting("dagger_episodes", quick=2)
    dagger_epochs: int = dog_setting("dagger_epochs")
    limit_sizes: tuple[int, ...] = setting(
        (3, 10, 25, 50, 85), quick=(3, 6), nargs="*", metavar="N", check=sequence_of(positive_int, empty=True),
        help="N_train of the limiting conditions (Figs. 3.5, 3.6); none to skip them",
    )
    limit_test_sizes: tuple[int, ...] = setting(
        (3, 5, 10, 25, 50, 85), quick=(3, 6), nargs="*", metavar="N", check=sequence_of(positive_int, empty=True),
        help="flock sizes of the tests of the limiting conditions",
    )
    limit_encoding: str = setting("thesis", choices=tuple(ENCODINGS),
                                  help="encoding of the limiting conditions' DAgger policies")
    setup: str = setting("chapter2", choices=SETUPS,
                         help="the task: chapter2 (the default) or chapter3, the thesis's chapter 3 experiments' own "
                              "(dogsim.env.HerdingConfig.thesis_chapter3; max_steps counts actions)")
    n_jobs: int = dog_setting("n_jobs")

    def check(self) -> None:
        """The rules between settings: test sizes for the limiting conditions, a separate evaluation seed."""
        if self.limit_sizes and not self.limit_test_sizes:
            raise ValueError("limit_test_sizes must not be empty when limit_sizes is given")
        if self.seed == self.eval_seed:
            raise ValueError(f"eval_seed must differ from the training seed {self.seed}, got {self.eval_seed}")

    def recipe(self, encoding: str, demo_sheep: int, dagger_sheep: int | None = None) -> CloningRecipe:
        """The policy of ``encoding`` cloned from demonstrations with ``demo_sheep`` sheep; with
        ``dagger_sheep``, then DAgger with that many sheep (the plain one's settings otherwise)."""
        recipe = CloningRecipe(
            encoding=encoding, n_sheep=demo_sheep, n_demos=self.n_demos, seed=self.seed,
            epochs=training_epochs(self.n_demos, encoding, epochs=self.epochs),
            hidden_layer_sizes=self.hidden_layer_sizes, max_steps=self.max_steps, setup=self.setup,
        )
        if dagger_sheep is None:
            return recipe
        return with_dagger(recipe, self, dagger_sheep)

    def evaluation(self) -> dict[str, int]:
        """The evaluation of every policy and the heuristic, per flock size: episodes, seed, time limit."""
        return {"version": CELL_VERSION, "eval_episodes": self.eval_episodes, "eval_seed": self.eval_seed,
                "max_steps": self.max_steps, **({"setup": self.setup} if self.setup != "chapter2" else {})}


# -- policies and evaluations (module level: joblib workers import them) --------------------------


def policy_name(recipe: CloningRecipe) -> str:
    """A readable name: ``dagger-thesis d25 e50`` (demonstrations with 25 sheep, training with 50)."""
    if not recipe.dagger_rounds:
        return f"bc-{recipe.encoding} d{recipe.n_sheep}"
    return f"dagger-{recipe.encoding} d{recipe.n_sheep} e{recipe.dagger_sheep or recipe.n_sheep}"


def _key(recipe: CloningRecipe) -> dict[str, Any]:
    return {"version": CELL_VERSION, "recipe": json_ready(asdict(recipe))}


def _policy_path(cache: Path, recipe: CloningRecipe) -> Path:
    tag = policy_name(recipe).replace(" ", "_")
    return cache / f"policy_{tag}_{digest(_key(recipe))}.joblib"


def _train_policy(recipe: CloningRecipe, cache: str) -> dict[str, Any]:
    """Train one policy (DAgger from its cached plain stage); cached on disk, beside its record."""
    path = _policy_path(Path(cache), recipe)

    def compute() -> dict[str, Any]:
        trained = recipe.train(_policy_path(Path(cache), recipe.plain) if recipe.dagger_rounds else None)
        trained.policy.save(path)
        return {"name": policy_name(recipe), "n_samples": int(trained.policy.n_samples_fit_),
                "epochs": int(trained.policy.n_iter_), "dagger": trained.history}

    return cached_cell(path.with_suffix(".json"), _key(recipe), compute, field="spec", files=(path,))


def _evaluate_cell(recipe: CloningRecipe | None, n_sheep: int, settings: dict[str, Any], cache: str) -> dict[str, Any]:
    """Evaluate one policy (None: the heuristic) on one flock size; cached on disk."""
    key = {"policy": None if recipe is None else _key(recipe), "n_sheep": n_sheep, **settings}
    name = "heuristic" if recipe is None else policy_name(recipe)

    def compute() -> dict[str, Any]:
        setup = settings.get("setup", "chapter2")
        expert: Any = SnappedExpert() if setup == "chapter3" else "heuristic"  # each setup's own heuristic
        policy: Any = expert if recipe is None else BCPolicy.load(_policy_path(Path(cache), recipe))
        result = evaluate(policy, n_sheep, settings["eval_episodes"], settings["eval_seed"],
                          config=setup_config(setup, settings["max_steps"]))
        return {"name": name, "n_sheep": n_sheep, "success": result.success.tolist(), "steps": result.steps.tolist()}

    path = Path(cache) / f"eval_{name.replace(' ', '_')}_n{n_sheep}_{digest(key)}.json"
    return cached_cell(path, key, compute)


def policies(config: GeneralisationConfig) -> dict[str, Any]:
    """The policies to train, by role: ``fig3_4`` by (kind, N), ``fig3_5`` and ``fig3_6`` by N_train.

    ``reference_sheep`` is the first training size: the comparison's, and the demonstrations' of
    Fig. 3.5.
    """
    fig34: dict[tuple[str, int], CloningRecipe] = {}
    for kind in config.kinds:
        method, encoding = kind.split("-", 1)
        for n in config.train_sizes:
            fig34[(kind, n)] = config.recipe(encoding, n) if method == "bc" else config.recipe(encoding, n, n)
    reference = config.train_sizes[0]
    fig35 = {n: config.recipe(config.limit_encoding, reference, n) for n in config.limit_sizes}
    fig36 = {n: config.recipe(config.limit_encoding, n, n) for n in config.limit_sizes}
    return {"fig3_4": fig34, "fig3_5": fig35, "fig3_6": fig36, "reference_sheep": reference}


def _cells(function: Any, argument_lists: list[tuple[Any, ...]], config: GeneralisationConfig, stage: str,
           describe: Any) -> list[dict[str, Any]]:
    return run_cells(config.study, function, argument_lists, config.n_jobs, config.verbose, stage, describe)


def _train(config: GeneralisationConfig, wanted: Sequence[CloningRecipe], cache: Path) -> list[dict[str, Any]]:
    """Train every wanted policy once: the plain stages first, then the DAgger ones."""
    trained = list(dict.fromkeys(wanted))
    plain = list(dict.fromkeys(recipe.plain for recipe in trained))
    daggers = [recipe for recipe in trained if recipe.dagger_rounds]
    config.log(f"{len(plain)} plain and {len(daggers)} DAgger policies; seed {config.seed}, "
               f"evaluation seed {config.eval_seed}")

    def describe(record: dict[str, Any]) -> str:
        return f"{record['name']}: {record['n_samples']} samples, {record['epochs']} epochs"

    records = _cells(_train_policy, [(r, str(cache)) for r in plain], config, "plain behavioural cloning", describe)
    return records + _cells(_train_policy, [(r, str(cache)) for r in daggers], config, "DAgger", describe)


# -- tables and figures ---------------------------------------------------------------------------


def evaluation_table(evaluations: dict[tuple[str, int], dict[str, Any]], heuristic: dict[int, dict[str, Any]]) -> pd.DataFrame:
    """One row per (policy, test size): success with Wilson interval, heuristic, paired difference."""
    rows = []
    for (name, n), record in sorted(evaluations.items()):
        success = np.asarray(record["success"], dtype=bool)
        expert = np.asarray(heuristic[n]["success"], dtype=bool)
        k = int(success.sum())
        low, high = wilson_interval(k, success.size)
        diff, diff_low, diff_high = paired_difference(success, expert)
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




def _evaluate(config: GeneralisationConfig, roles: dict[str, Any], cache: Path) -> list[dict[str, Any]]:
    """Every policy on its test sizes and the heuristic on all of them, the longest evaluations first."""
    wanted = [(r, config.test_sizes) for r in roles["fig3_4"].values()]
    wanted += [(r, config.limit_test_sizes) for r in (*roles["fig3_5"].values(), *roles["fig3_6"].values())]
    cells: dict[tuple[str, int], tuple[CloningRecipe | None, int]] = {}
    for recipe, sizes in wanted:
        for n in sizes:
            cells[(policy_name(recipe), n)] = (recipe, n)
    for n in sorted(set(config.test_sizes) | set(config.limit_test_sizes if config.limit_sizes else ())):
        cells[("heuristic", n)] = (None, n)
    # the long evaluations first, so that the workers finish together
    order = sorted(cells.values(), key=lambda c: -c[1])
    return _cells(
        _evaluate_cell, [(recipe, n, config.evaluation(), str(cache)) for recipe, n in order], config, "evaluation",
        lambda r: f"{r['name']} on {r['n_sheep']} sheep: success {np.mean(r['success']):.3f}",
    )


def _figures(config: GeneralisationConfig, roles: dict[str, Any], table: pd.DataFrame, out: Path) -> dict[str, Path]:
    """Figs. 3.4 (one panel per training size) and, with limiting conditions, 3.5 and 3.6; saved."""
    reference = roles["reference_sheep"]
    names34 = {f"trained with {n} sheep": {kind: policy_name(roles["fig3_4"][(kind, n)]) for kind in config.kinds}
               for n in config.train_sizes}
    panels = [("fig3_4", names34, "Generalisation to other flock sizes (thesis Fig. 3.4)", config.test_sizes)]
    if config.limit_sizes:
        names35 = {f"N_train={n}": policy_name(r) for n, r in sorted(roles["fig3_5"].items())}
        names36 = {f"N={n}": policy_name(r) for n, r in sorted(roles["fig3_6"].items())}
        panels += [
            ("fig3_5", {f"demonstrations with {reference} sheep, DAgger with N_train ({config.limit_encoding})": names35},
             "Limiting conditions (thesis Fig. 3.5)", config.limit_test_sizes),
            ("fig3_6", {f"demonstrations and DAgger both with N sheep ({config.limit_encoding})": names36},
             "Limiting conditions (thesis Fig. 3.6)", config.limit_test_sizes),
        ]
    figures = {}
    for name, names, title, sizes in panels:
        figures[name] = out / f"{name}.png"
        success_figure(table, names, title, sizes).savefig(figures[name], dpi=100)
    return figures


def targets_table(config: GeneralisationConfig, roles: dict[str, Any], table: pd.DataFrame) -> dict[str, dict[str, Any]]:
    """Per kind trained with the reference size: within 2 points of the heuristic everywhere, the
    worst difference and where, and the success at 70 and 100 sheep (the thesis's numbers)."""

    def rate(name: str, n: int) -> float | None:
        hit = table[(table["policy"] == name) & (table["test_sheep"] == n)]
        return float(hit["success_rate"].iloc[0]) if not hit.empty else None

    targets = {}
    for kind in config.kinds:
        name = policy_name(roles["fig3_4"][(kind, roles["reference_sheep"])])
        rows = table[(table["policy"] == name) & table["test_sheep"].isin(config.test_sizes)]
        targets[kind] = {
            "policy": name,
            "every_size_within_2_points_of_heuristic": bool(rows["within_2_points"].all()),
            "worst_difference": float(rows["difference"].min()),
            "worst_size": int(rows.loc[rows["difference"].idxmin(), "test_sheep"]),
            "success_at_70": rate(name, 70),
            "success_at_100": rate(name, 100),
        }
    return targets


def _markdown(config: GeneralisationConfig, roles: dict[str, Any], table: pd.DataFrame, comparison: pd.DataFrame,
              targets: dict[str, dict[str, Any]], heuristic: dict[int, dict[str, Any]]) -> str:
    reference = roles["reference_sheep"]
    epochs = "the default epochs per encoding (thesis 80, relative 20)" if config.epochs is None else config.epochs
    lines = [
        "# Generalisation of the cloned dog to other flock sizes (thesis 3.4.1-3.4.2)",
        "",
        f"Training seed {config.seed}, {config.n_demos} demonstrations, {epochs} epochs of plain BC; DAgger "
        f"{config.dagger_rounds} rounds x {config.dagger_episodes} episodes, {config.dagger_epochs} epochs each. "
        f"Evaluation: {config.eval_episodes} episodes of seed {config.eval_seed} per flock size, the same for every "
        f"policy and the heuristic, at most {config.max_steps} steps"
        + (f" (actions), in the {config.setup} setup." if config.setup != "chapter2" else "."),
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
        lines.append(f"| {kind} | {t['every_size_within_2_points_of_heuristic']} | {t['worst_difference']:+.3f} "
                     f"({t['worst_size']}) |")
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
            names = {policy_name(r): f"N_train={n}" for n, r in sorted(roles[role].items())}
            wide = table[table["policy"].isin(names) & table["test_sheep"].isin(config.limit_test_sizes)].pivot(
                index="policy", columns="test_sheep", values="success_rate"
            )
            wide = wide.loc[[name for name in names if name in wide.index]]
            wide.index = [names[i] for i in wide.index]
            wide.loc["heuristic"] = [float(np.mean(heuristic[n]["success"])) for n in wide.columns]
            wide.columns = [f"N={c}" for c in wide.columns]
            lines += [f"{label}:", "", markdown_table(wide, index=True), ""]
    return "\n".join(lines)


def run(config: GeneralisationConfig | None = None) -> Result:
    """Run the study (see the module docstring) and write its files.

    Returns
    -------
    Result
        Tables ``"evaluations"`` (one row per policy and test size) and ``"comparison"``;
        figures ``"fig3_4"`` and, with limiting conditions, ``"fig3_5"`` and ``"fig3_6"``.
    """
    config, out, clock = start(GeneralisationConfig, config)
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    roles = policies(config)
    records = _train(config, [*roles["fig3_4"].values(), *roles["fig3_5"].values(), *roles["fig3_6"].values()],
                     cache)
    evaluated = _evaluate(config, roles, cache)
    heuristic = {r["n_sheep"]: r for r in evaluated if r["name"] == "heuristic"}
    table = evaluation_table({(r["name"], r["n_sheep"]): r for r in evaluated if r["name"] != "heuristic"}, heuristic)
    reference = roles["reference_sheep"]
    names = {kind: policy_name(roles["fig3_4"][(kind, reference)]) for kind in config.kinds}
    comparison = comparison_table(table[table["test_sheep"].isin(config.test_sizes)], names)
    figures = _figures(config, roles, table, out)
    table.to_csv(out / "evaluations.csv", index=False)
    comparison.to_csv(out / "comparison.csv")
    targets = targets_table(config, roles, table)
    seconds = clock()
    summary = {
        "settings": config.record(),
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
        "policies": [{k: r[k] for k in ("name", "n_samples", "epochs", "dagger", "seconds", "cpu_seconds")}
                     for r in records],
        "seconds": seconds,
        "cell_cpu_seconds": float(sum(r["cpu_seconds"] for r in (*records, *evaluated))),
    }
    return finish(Result(config, out, {"evaluations": table, "comparison": comparison}, figures, seconds=seconds),
                  summary, _markdown(config, roles, table, comparison, targets, heuristic),
                  shown=[comparison.to_string(float_format=lambda v: f"{v:.3f}")])


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's rows: success at 70 and 100 sheep of every kind trained on the reference size."""
    thesis = summary["thesis"]
    targets = summary["measured"]["targets_trained_on_reference"]
    reference = summary["settings"]["train_sizes"][0]
    rows = []
    for size in (70, 100):
        key = f"success_at_{size}"
        ours = "; ".join(f"{kind} {fmt(v[key], 2)}" for kind, v in targets.items() if v.get(key) is not None)
        if ours:
            rows.append((f"success at {size} sheep, trained on {reference}",
                         fmt(thesis[f"success_at_{size}_trained_on_25"], 2), ours))
    return rows


#: the reduced sizes of ``python -m studies reproduce --quick`` (``make run``): dogs trained on 25
#: sheep with 30 demonstrations, tested on 5-100 sheep (the thesis's 70 and 100 among them) with 40
#: evaluation episodes, one DAgger round, one limiting condition (trained on 3 sheep) (the thesis's
#: sizes are the defaults; ``quick=True`` is a tiny version for tests)
REDUCED = {
    "train_sizes": (25,), "test_sizes": (5, 25, 50, 70, 100), "n_demos": 30, "eval_episodes": 40,
    "dagger_rounds": 1, "dagger_episodes": 20, "limit_sizes": (3,), "limit_test_sizes": (3, 5, 10),
}

#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    GeneralisationConfig, run, headline_rows,
    description="Success of cloned dogs on flock sizes they were not trained on (thesis Figs. 3.4-3.6).",
    quick_reproduction=REDUCED,
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = [
    "KINDS",
    "REDUCED",
    "STUDY",
    "THESIS",
    "GeneralisationConfig",
    "comparison_table",
    "evaluation_table",
    "headline_rows",
    "main",
    "policies",
    "policy_name",
    "reproduce",
    "run",
    "success_figure",
    "targets_table",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
