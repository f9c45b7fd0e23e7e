"""Behavioural cloning beyond the thesis: its chapter 3 setup beside ours, and curriculum learning.

::

    python -m studies.bc_curriculum [--out DIR] [--quick] [--setups chapter2 chapter3]
        [--encodings thesis relative] [--curve-demos 5 20 40 80 125 150] [--test-sizes 5 25 50 70 100 150]
        [--budget 40] [--schedules 5,10,25 10,25,50 5::15,10::25,25] [--eval-episodes 125] [--n-jobs 2]
        [--vision-radii 10 20 40 80] [--vision-sizes 25 100]
        [--ablations goal_radius time_limit r_s grazing chapter2_sheep] [--ablation-sizes 25 70 100]

What is run, per setup (``chapter2``: the toolkit's task, the thesis's chapter 2 field;
``chapter3``: :meth:`dogsim.env.HerdingConfig.thesis_chapter3`, the environment of the thesis's
chapter 3 experiments, shepherd_gym's) and per encoding:

* **the heuristic** on ``eval_episodes`` episodes (seed ``eval_seed``) at every test size and at
  25, 70 and 100 sheep, beside shepherd_gym's own heuristic (40/40 at 25, 11/16 at 70, 3/10 at
  100). In chapter 2 the heuristic is Strömbom's dog (:class:`dogsim.shepherd.HeuristicDog`, as in
  the other studies); in chapter 3 it is shepherd_gym's, the heuristic snapped to the eight actions
  (:class:`dogsim.demos.SnappedExpert`), which is also every setup's demonstrator;
* **the learning curve**: plain cloning (:class:`dogsim.bc.CloningRecipe` with ``setup=``) on t
  demonstrations with ``train_sheep`` sheep, its error rate at ``train_sheep`` against t, with the
  log-log slope beside the thesis's t^-2;
* **generalisation and curriculum at an equal budget** of ``budget`` demonstration episodes:
  plain cloning on ``train_sheep`` sheep, DAgger (the same demonstrations, then
  ``dagger_rounds`` rounds of the learner driving with ``train_sheep`` sheep), and every
  curriculum schedule of ``schedules`` (:func:`dogsim.bc.parse_curriculum`: the budget split over
  the stages, ``N::SPREAD`` a stage whose sheep start within +-SPREAD;
  :func:`dogsim.bc.train_curriculum`), each evaluated at every test size;
* **a limited-vision dog by cloning** (chapter 2 setup): for every radius r of ``vision_radii``
  the heuristic that sees only the sheep within r (``HerdingConfig(vision_radius=r)``, searching
  when it sees none) demonstrates ``budget`` episodes with ``train_sheep`` sheep, a policy of each
  encoding is cloned from them (:class:`dogsim.bc.CloningRecipe` with ``vision_radius=r``; its
  observations are computed from what the dog sees, :mod:`dogsim.encodings`), and both it and
  that heuristic are evaluated with the same vision at every size of ``vision_sizes``, beside
  the full-vision rows of the equal-budget comparison;
* **what makes the chapter 3 heuristic fall with the flock size**: that heuristic at every size of
  ``ablation_sizes`` in the chapter 3 setup with one point changed at a time (``ablations``, names
  of :data:`ABLATIONS`: chapter 2's goal radius, twice the actions, chapter 2's r_s, chapter 2's
  grazing, chapter 2's sheep), on the same episodes as the setup as it is.

Every policy trains on seed ``seed``'s episodes and is evaluated on the same episodes of
``eval_seed`` (never a training seed). ``max_steps`` counts decisions: 500 actions in either
setup (1,500 simulator steps in chapter 3). Files in ``--out`` (default
``results/bc_curriculum``): ``heuristic.csv``, ``curve.csv``, ``grid.csv`` (one row per policy,
setup, encoding and test size, with Wilson intervals), ``vision.csv``, ``ablation.csv``,
``curve.png``, ``grid.png``, ``vision.png``, ``ablation.png``, ``summary.json``, ``report.md``; ``cache/`` holds one JSON per
finished cell.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dogsim.bc import (
    BCPolicy,
    CloningRecipe,
    parse_curriculum,
    setup_config,
    train_curriculum,
    training_epochs,
)
from dogsim.demos import SnappedExpert
from dogsim.encodings import ENCODINGS
from dogsim.env import SETUPS, HerdingConfig
from dogsim.evaluate import evaluate, wilson_interval
from studies._common import (
    Result,
    StudyConfig,
    StudyDefinition,
    digest,
    finish,
    items_of,
    json_ready,
    non_negative_int,
    optional,
    positive_int,
    positive_ints,
    positive_number,
    run_cells,
    sequence_of,
    setting,
    start,
)
from studies._common.cells import cached_cell
from studies.bc_learning_curve import dog_setting, loglog_slope

#: bump when a cell's computation changes, so stale caches are not reused
CELL_VERSION = 1

#: shepherd_gym's heuristic in its own environment (successes, episodes) by flock size, and the
#: thesis's cloned dog (Fig. 3.4: trained on 25 sheep, 50 % up to 70 sheep, 20 % up to 100)
REFERENCE = {
    "shepherd_gym_heuristic": {25: (40, 40), 70: (11, 16), 100: (3, 10)},
    "thesis_bc_trained_on_25": {70: 0.5, 100: 0.2},
    "thesis_learning_curve_slope": -2.0,
}

_CHAPTER2, _CHAPTER3 = HerdingConfig(), HerdingConfig.thesis_chapter3()
#: the chapter 3 setup with one point changed (to chapter 2's, or the time limit doubled), to find
#: what makes its heuristic fall with the flock size: name -> (what changes, the changed setup)
ABLATIONS: dict[str, tuple[str, Callable[[HerdingConfig], HerdingConfig]]] = {
    "goal_radius": (f"goal radius {_CHAPTER2.goal_radius:g} (chapter 2's) instead of {_CHAPTER3.goal_radius:g}",
                    lambda c: c.replace(goal_radius=_CHAPTER2.goal_radius)),
    "time_limit": ("twice the actions", lambda c: c.replace(max_steps=2 * c.max_steps)),
    "r_s": (f"r_s = {_CHAPTER2.flock.r_s:g} (chapter 2's) instead of {_CHAPTER3.flock.r_s:g}",
            lambda c: c.replace(flock={"r_s": _CHAPTER2.flock.r_s})),
    "grazing": (f"grazing sheep: p = {_CHAPTER2.flock.p:g} (chapter 2's) instead of {_CHAPTER3.flock.p:g}",
                lambda c: c.replace(flock={"p": _CHAPTER2.flock.p})),
    "chapter2_sheep": (f"chapter 2's sheep: p = {_CHAPTER2.flock.p:g} and r_s = {_CHAPTER2.flock.r_s:g}",
                       lambda c: c.replace(flock={"p": _CHAPTER2.flock.p, "r_s": _CHAPTER2.flock.r_s})),
}


def _schedule_check(value: Any, name: str) -> tuple[str, ...]:
    values = tuple(str(v) for v in value)
    for v in values:
        parse_curriculum(v, n_demos=max(1, len(v.split(","))))
    return values


@dataclass(frozen=True)
class CurriculumConfig(StudyConfig):
    """Settings of the study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    setups : tuple of str, default ("chapter2", "chapter3")
    encodings : tuple of str, default ("thesis", "relative")
    train_sheep : int, default 25
        Flock size of plain cloning, DAgger and the learning curve.
    curve_demos : tuple of int, default (5, 20, 40, 80, 125, 150)
    test_sizes : tuple of int, default (5, 25, 50, 70, 100, 150)
    budget : int, default 40
        Demonstration episodes of every policy of the equal-budget comparison.
    schedules : tuple of str, default ("5,10,25", "10,25,50", "5::15,10::25,25")
    dagger_rounds : int, default 2
    curve_setups : tuple of str, default ("chapter2", "chapter3")
        The setups where the learning curve is trained.
    compare_setups : tuple of str, default ("chapter2", "chapter3")
        The setups where DAgger and the curricula are trained (plain cloning runs in every setup).
    heuristic_sizes : tuple of int, default (25, 70, 100)
    seed, eval_seed : int, default 0, 1000
    epochs : int or None
        Epochs of plain cloning and of every curriculum stage (default: the encoding's).
    hidden_layer_sizes, eval_episodes, max_steps, dagger_episodes, dagger_epochs, n_jobs
        As in :mod:`studies.bc_learning_curve`.
    vision_radii : tuple of float, default (10, 20, 40, 80)
        Vision radii of the limited-vision section (chapter 2 setup); empty: no section.
    vision_sizes : tuple of int, default (25, 100)
    ablations : tuple of str, default every name of :data:`ABLATIONS`
        The chapter 3 setup with one point changed, each run with its heuristic (needs
        ``"chapter3"`` in ``setups``); empty: no ablation section.
    ablation_sizes : tuple of int, default (25, 70, 100)
    """

    study: ClassVar[str] = "bc_curriculum"

    setups: tuple[str, ...] = setting(SETUPS, check=items_of(SETUPS), help="the tasks (dogsim.env.SETUPS)")
    encodings: tuple[str, ...] = setting(("thesis", "relative"), check=items_of(tuple(ENCODINGS)),
                                         help="what the policies observe (dogsim.encodings)")
    train_sheep: int = setting(25, quick=6, check=positive_int, help="flock size of plain cloning and DAgger")
    curve_demos: tuple[int, ...] = setting((5, 20, 40, 80, 125, 150), quick=(2, 4), metavar="T", check=positive_ints,
                                           help="demonstration counts of the learning curve")
    test_sizes: tuple[int, ...] = setting((5, 25, 50, 70, 100, 150), quick=(4, 6), metavar="N", check=positive_ints,
                                          help="flock sizes every equal-budget policy is tested on")
    budget: int = setting(40, quick=3, check=positive_int, help="demonstrations of every equal-budget policy")
    schedules: tuple[str, ...] = setting(("5,10,25", "10,25,50", "5::15,10::25,25"), quick=("3,6",),
                                         metavar="SCHEDULE", check=_schedule_check,
                                         help="curriculum schedules N[:DEMOS[:SPREAD]],... (dogsim train --curriculum)")
    dagger_rounds: int = setting(2, quick=1, check=non_negative_int, help="DAgger rounds at the equal budget (0: none)")
    curve_setups: tuple[str, ...] = setting(SETUPS, check=items_of(SETUPS),
                                            help="the setups where the learning curve is trained (the equal-budget "
                                                 "plain cloning is its point at t = budget everywhere)")
    compare_setups: tuple[str, ...] = setting(SETUPS, check=items_of(SETUPS),
                                              help="the setups where DAgger and the curricula are trained beside plain "
                                                   "cloning (plain cloning and the curve run in every setup)")
    heuristic_sizes: tuple[int, ...] = setting((25, 70, 100), quick=(6,), metavar="N", check=positive_ints,
                                               help="flock sizes of the heuristic's check against shepherd_gym's")
    seed: int = setting(0, check=non_negative_int, help="training seed")
    eval_seed: int = dog_setting("eval_seed")
    epochs: int | None = setting(None, quick=2, check=optional(positive_int),
                                 help="epochs of plain cloning and of each curriculum stage (default: the encoding's)")
    hidden_layer_sizes: tuple[int, ...] = dog_setting("hidden_layer_sizes")
    eval_episodes: int = dog_setting("eval_episodes")
    max_steps: int = dog_setting("max_steps", help="time limit of every episode in decisions (actions)")
    dagger_episodes: int = dog_setting("dagger_episodes")
    dagger_epochs: int = dog_setting("dagger_epochs")
    n_jobs: int = dog_setting("n_jobs")
    vision_radii: tuple[float, ...] = setting((10.0, 20.0, 40.0, 80.0), quick=(20.0,), metavar="R", nargs="*",
                                              check=sequence_of(positive_number, empty=True),
                                              help="vision radii of the limited-vision heuristic and its clones "
                                                   "(chapter 2; none: no vision section)")
    vision_sizes: tuple[int, ...] = setting((25, 100), quick=(6,), metavar="N", check=positive_ints,
                                            help="flock sizes the limited-vision dogs are tested on")
    ablations: tuple[str, ...] = setting(tuple(ABLATIONS), quick=("grazing",), nargs="*",
                                         check=items_of(tuple(ABLATIONS), empty=True),
                                         help="the chapter 3 setup with one point changed, run with its heuristic "
                                              "(none: no ablation section)")
    ablation_sizes: tuple[int, ...] = setting((25, 70, 100), quick=(6,), metavar="N", check=positive_ints,
                                              help="flock sizes of the ablation of the chapter 3 setup")

    def check(self) -> None:
        """A separate evaluation seed."""
        if self.seed == self.eval_seed:
            raise ValueError(f"eval_seed must differ from the training seed {self.seed}, got {self.eval_seed}")

    def recipe(self, setup: str, encoding: str, n_demos: int, dagger: bool = False,
               vision: float | None = None) -> CloningRecipe:
        """Plain cloning (or DAgger) on ``n_demos`` demonstrations with ``train_sheep`` sheep (and ``vision``)."""
        return CloningRecipe(
            encoding=encoding, n_sheep=self.train_sheep, n_demos=n_demos, seed=self.seed,
            epochs=training_epochs(n_demos, encoding, epochs=self.epochs), hidden_layer_sizes=self.hidden_layer_sizes,
            max_steps=self.max_steps, setup=setup, dagger_rounds=self.dagger_rounds if dagger else 0,
            dagger_episodes=self.dagger_episodes, dagger_epochs=self.dagger_epochs, vision_radius=vision,
        )


# -- cells (module level: joblib workers import them) ---------------------------------------------

#: the settings a trained policy's cell depends on (its cache key)
_CELL_SETTINGS = ("train_sheep", "budget", "dagger_rounds", "seed", "eval_seed", "epochs", "hidden_layer_sizes",
                  "eval_episodes", "max_steps", "dagger_episodes", "dagger_epochs")


def _task(setup: str, config: CurriculumConfig, vision: float | None = None,
          ablation: str | None = None) -> HerdingConfig:
    """The configuration a cell's dogs are evaluated in: the setup, with that vision radius or
    changed by that ablation of :data:`ABLATIONS`."""
    task = setup_config(setup, config.max_steps)
    if vision is not None:
        task = task.replace(vision_radius=vision)
    if ablation is not None:
        task = ABLATIONS[ablation][1](task)
    return task


def _evaluate_all(policy: Any, setup: str, sizes: tuple[int, ...], config: CurriculumConfig,
                  vision: float | None = None, ablation: str | None = None) -> dict[str, Any]:
    task = _task(setup, config, vision, ablation)
    out = {}
    for n in sizes:
        result = evaluate(policy, n, config.eval_episodes, config.eval_seed, config=task)
        out[str(n)] = {"success": result.success.tolist(), "steps": result.steps.tolist()}
    return out


def _heuristic_cell(config: CurriculumConfig, setup: str, sizes: tuple[int, ...], cache: str,
                    vision: float | None = None, ablation: str | None = None) -> dict[str, Any]:
    """The setup's heuristic at ``sizes`` (with that ``vision``, or in the setup changed by the
    ``ablation`` of :data:`ABLATIONS`); cached."""
    key = {"version": CELL_VERSION, "setup": setup, "sizes": list(sizes), "episodes": config.eval_episodes,
           "eval_seed": config.eval_seed, "max_steps": config.max_steps}
    if vision is not None:
        key["vision_radius"] = vision
    if ablation is not None:
        key["ablation"] = ablation
        key["ablated_setup"] = _task(setup, config, ablation=ablation).to_dict()

    def compute() -> dict[str, Any]:
        dog = SnappedExpert() if setup == "chapter3" else "heuristic"
        return {"name": "heuristic", "setup": setup, "vision_radius": vision, "ablation": ablation,
                "by_size": _evaluate_all(dog, setup, sizes, config, vision, ablation)}

    tag = f"heuristic_{setup}" + ("" if vision is None else f"_vision{vision:g}")
    tag += "" if ablation is None else f"_{ablation}"
    return cached_cell(Path(cache) / f"{tag}_{digest(key)}.json", key, compute)


def _policy_cell(config: CurriculumConfig, setup: str, encoding: str, kind: str, spec: Any,
                 sizes: tuple[int, ...], cache: str, vision: float | None = None) -> dict[str, Any]:
    """Train one policy (``kind`` "bc", "dagger" with ``spec`` demonstrations, or "curriculum" with
    ``spec`` a schedule; "bc" with a ``vision`` radius too) and evaluate it at ``sizes`` (with that
    vision); cached."""
    settings = {name: getattr(config, name) for name in _CELL_SETTINGS}
    key = {"version": CELL_VERSION, "setup": setup, "encoding": encoding, "kind": kind, "spec": spec,
           "sizes": list(sizes), "settings": json_ready(settings)}
    if vision is not None:
        if kind != "bc":
            raise ValueError(f"a limited-vision cell is plain cloning (kind 'bc'), got kind {kind!r}")
        key["vision_radius"] = vision

    def compute() -> dict[str, Any]:
        if kind == "curriculum":
            stages = parse_curriculum(spec, n_demos=config.budget)
            if config.epochs is not None:
                stages = [type(s)(**{**s.__dict__, "epochs": config.epochs}) for s in stages]
            policy = BCPolicy(encoding=encoding, hidden_layer_sizes=config.hidden_layer_sizes,
                              random_state=config.seed)
            trained = train_curriculum(policy, stages, seed=config.seed, config=setup_config(setup, config.max_steps),
                                       episodes_per_round=config.dagger_episodes, dagger_epochs=config.dagger_epochs)
        else:
            trained = config.recipe(setup, encoding, int(spec), dagger=kind == "dagger", vision=vision).train()
        policy = trained.policy
        return {"name": f"{kind} {spec}", "setup": setup, "encoding": encoding, "kind": kind, "spec": spec,
                "vision_radius": vision, "n_samples": int(policy.n_samples_fit_), "epochs": int(policy.n_iter_),
                "by_size": _evaluate_all(policy, setup, sizes, config, vision)}

    tag = f"{kind}_{setup}_{encoding}_{str(spec).replace(',', '-').replace(':', '_')}"
    tag += "" if vision is None else f"_vision{vision:g}"
    return cached_cell(Path(cache) / f"{tag}_{digest(key)}.json", key, compute)


# -- tables and figures ---------------------------------------------------------------------------


def rows_of(cells: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per (cell, flock size): success with its Wilson interval, median steps."""
    rows = []
    for cell in cells:
        for n, record in cell["by_size"].items():
            success = np.asarray(record["success"], dtype=bool)
            k = int(success.sum())
            low, high = wilson_interval(k, success.size)
            steps = np.asarray(record["steps"])[success]
            rows.append({"setup": cell["setup"], "encoding": cell.get("encoding", "-"), "kind": cell.get("kind", "heuristic"),
                         "policy": cell["name"], "vision_radius": cell.get("vision_radius"),
                         "ablation": cell.get("ablation"), "n_sheep": int(n), "successes": k, "n_episodes": int(success.size),
                         "success_rate": k / success.size, "ci95_low": low, "ci95_high": high,
                         "median_steps": float(np.median(steps)) if k else math.nan})
    return pd.DataFrame(rows)


def grid_table(grid: pd.DataFrame, heuristic: pd.DataFrame) -> pd.DataFrame:
    """Success per policy (rows) and test size (columns), per setup and encoding, with the heuristic's rows."""
    wide = grid.pivot_table(index=["setup", "encoding", "policy"], columns="n_sheep", values="success_rate")
    expert = heuristic[heuristic["n_sheep"].isin(wide.columns)].pivot_table(
        index=["setup", "encoding", "policy"], columns="n_sheep", values="success_rate")
    return pd.concat([wide, expert]).sort_index()


def vision_table(vision: pd.DataFrame, heuristic: pd.DataFrame, grid: pd.DataFrame, config: CurriculumConfig) -> pd.DataFrame:
    """Success of the limited-vision heuristic and its clones per vision radius and N, with full vision's rows.

    One row per (radius, N, dog), the dog ``"heuristic"`` or ``"BC (<encoding>)"``; the full-vision
    rows (radius ``inf``) are the chapter 2 heuristic's and the equal-budget plain cloning's.
    """
    columns = ["vision_radius", "n_sheep", "dog", "successes", "n_episodes", "success_rate", "ci95_low", "ci95_high",
               "median_steps"]
    if vision.empty:
        return pd.DataFrame(columns=columns)
    full = pd.concat([heuristic[heuristic["setup"] == "chapter2"],
                      grid[(grid["setup"] == "chapter2") & (grid["policy"] == f"bc {config.budget}")]])
    full = full[full["n_sheep"].isin(config.vision_sizes)].assign(vision_radius=math.inf)
    rows = pd.concat([vision.assign(vision_radius=vision["vision_radius"].astype(float)), full], ignore_index=True)
    rows["dog"] = np.where(rows["kind"] == "heuristic", "heuristic", "BC (" + rows["encoding"] + ")")
    return rows[columns].sort_values(["n_sheep", "vision_radius", "dog"]).reset_index(drop=True)


def vision_figure(table: pd.DataFrame) -> Figure:
    """Success against the vision radius per flock size: the heuristic and each encoding's clone."""
    sizes = sorted(table["n_sheep"].unique())
    figure = Figure(figsize=(4.5 * len(sizes), 3.8))
    axes = np.atleast_1d(figure.subplots(1, len(sizes)))
    for ax, n in zip(axes, sizes, strict=True):
        at = table[table["n_sheep"] == n]
        radii = sorted(at["vision_radius"].unique())
        labels = ["all" if math.isinf(r) else f"{r:g}" for r in radii]
        for dog, rows in at.groupby("dog"):
            rows = rows.set_index("vision_radius").reindex(radii)
            style = {"color": "k", "ls": "--"} if dog == "heuristic" else {}
            ax.errorbar(labels, rows["success_rate"], yerr=[rows["success_rate"] - rows["ci95_low"],
                                                            rows["ci95_high"] - rows["success_rate"]],
                        marker="o", capsize=3, label=dog, **style)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("vision radius (m)")
        ax.set_ylabel("success rate")
        ax.set_title(f"{n} sheep, limited vision (chapter 2)")
        ax.legend(fontsize=8)
    figure.tight_layout()
    return figure


def curve_figure(curve: pd.DataFrame, heuristic: pd.DataFrame, train_sheep: int) -> Figure:
    """Error rate against demonstrations (log-log), per setup and encoding, with the heuristic's level."""
    setups = sorted(curve["setup"].unique())
    figure = Figure(figsize=(5 * len(setups), 4))
    axes = np.atleast_1d(figure.subplots(1, len(setups)))
    for ax, setup in zip(axes, setups, strict=True):
        for encoding, rows in curve[curve["setup"] == setup].groupby("encoding"):
            rows = rows.sort_values("demos")
            ax.plot(rows["demos"], np.maximum(1 - rows["success_rate"], 1e-3), marker="o", label=f"BC ({encoding})")
        h = heuristic[(heuristic["setup"] == setup) & (heuristic["n_sheep"] == train_sheep)]
        if len(h):
            ax.axhline(max(1 - float(h["success_rate"].iloc[0]), 1e-3), color="k", ls="--", label="heuristic")
        t = np.array([curve["demos"].min(), curve["demos"].max()], float)
        ax.plot(t, 0.5 * (t / t[0]) ** -2.0, color="0.6", ls=":", label="t^-2 (thesis)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("demonstration episodes t")
        ax.set_ylabel(f"error rate at {train_sheep} sheep")
        ax.set_title(setup)
        ax.legend(fontsize=8)
    figure.tight_layout()
    return figure


def grid_figure(grid: pd.DataFrame, heuristic: pd.DataFrame) -> Figure:
    """Success against test size per setup (columns) and encoding (rows), every policy and the heuristic."""
    setups, encodings = sorted(grid["setup"].unique()), sorted(grid["encoding"].unique())
    figure = Figure(figsize=(5 * len(setups), 3.6 * len(encodings)))
    axes = np.asarray(figure.subplots(len(encodings), len(setups), squeeze=False))
    for i, encoding in enumerate(encodings):
        for j, setup in enumerate(setups):
            ax = axes[i, j]
            for name, rows in grid[(grid["setup"] == setup) & (grid["encoding"] == encoding)].groupby("policy"):
                rows = rows.sort_values("n_sheep")
                ax.plot(rows["n_sheep"], rows["success_rate"], marker="o", label=name)
            h = heuristic[heuristic["setup"] == setup].sort_values("n_sheep")
            ax.plot(h["n_sheep"], h["success_rate"], color="k", ls="--", label="heuristic")
            ax.set_ylim(-0.02, 1.02)
            ax.set_title(f"{setup}, {encoding} encoding")
            ax.set_xlabel("sheep at test")
            ax.set_ylabel("success rate")
            ax.legend(fontsize=7)
    figure.tight_layout()
    return figure


def ablation_table(rows: pd.DataFrame, heuristic: pd.DataFrame, config: CurriculumConfig) -> pd.DataFrame:
    """The chapter 3 heuristic as it is and under each ablation, one row per (ablation, N).

    ``ablation`` is ``"as it is"`` for the setup unchanged, else a name of :data:`ABLATIONS`, with
    ``change`` what it changes.
    """
    columns = ["ablation", "change", "n_sheep", "successes", "n_episodes", "success_rate", "ci95_low", "ci95_high",
               "median_steps"]
    if rows.empty:
        return pd.DataFrame(columns=columns)
    base = heuristic[(heuristic["setup"] == "chapter3") & heuristic["n_sheep"].isin(config.ablation_sizes)]
    table = pd.concat([base.assign(ablation="as it is"), rows], ignore_index=True)
    order = {name: i for i, name in enumerate(["as it is", *config.ablations])}
    table["change"] = [ABLATIONS[a][0] if a in ABLATIONS else "the chapter 3 setup as it is" for a in table["ablation"]]
    table = table.assign(order=table["ablation"].map(order)).sort_values(["order", "n_sheep"])
    return table[columns].reset_index(drop=True)


def ablation_figure(table: pd.DataFrame) -> Figure:
    """Success of the chapter 3 heuristic per flock size, as it is and under each ablation (95 % intervals)."""
    names = list(dict.fromkeys(table["ablation"]))
    sizes = sorted(table["n_sheep"].unique())
    figure = Figure(figsize=(3.0 + 0.45 * len(names) * len(sizes), 3.8))
    ax = figure.subplots()
    width = 0.8 / len(names)
    for i, name in enumerate(names):
        rows = table[table["ablation"] == name].set_index("n_sheep").reindex(sizes)
        x = np.arange(len(sizes)) + (i - (len(names) - 1) / 2) * width
        ax.bar(x, rows["success_rate"], width, label=name,
               yerr=[rows["success_rate"] - rows["ci95_low"], rows["ci95_high"] - rows["success_rate"]], capsize=2)
    ax.set_xticks(np.arange(len(sizes)), [str(n) for n in sizes])
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("sheep")
    ax.set_ylabel("success rate")
    ax.set_title("chapter 3 heuristic, one point of the setup changed")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    figure.tight_layout()
    return figure


def _ablation_findings(table: pd.DataFrame) -> list[str]:
    """Per N: the chapter 3 heuristic's successes as it is and under each ablation."""
    out = []
    for n, rows in table.groupby("n_sheep"):
        out.append(f"chapter 3 heuristic, one point changed, N={n}: " + ", ".join(
            f"{r.ablation} {r.successes}/{r.n_episodes}" for r in rows.itertuples()))
    return out


def _fmt_rate(value: Any) -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.2f}"


def _markdown(config: CurriculumConfig, summary: dict[str, Any], heuristic: pd.DataFrame, curve: pd.DataFrame,
              table: pd.DataFrame, vision: pd.DataFrame, largest: pd.DataFrame, ablation: pd.DataFrame) -> str:
    lines = ["# Behavioural cloning in the thesis's two setups, and curriculum learning", "",
             f"Training seed {config.seed}; every dog evaluated on the same {config.eval_episodes} episodes of seed "
             f"{config.eval_seed} per flock size, at most {config.max_steps} actions (95 % Wilson intervals).", "",
             "## The heuristic against shepherd_gym's", "",
             "| setup | N | ours | 95 % interval | shepherd_gym | its 95 % interval | intervals overlap |",
             "|---|---:|---:|---|---:|---|---|"]
    for row in summary["heuristic_check"]:
        lines.append(f"| {row['setup']} | {row['n_sheep']} | {row['successes']}/{row['n_episodes']} | "
                     f"{row['ci95_low']:.2f}-{row['ci95_high']:.2f} | {row['reference']} | "
                     f"{row['reference_low']:.2f}-{row['reference_high']:.2f} | {row['overlap']} |")
    lines += ["", "## Learning curve (plain cloning, error rate at "
              f"{config.train_sheep} sheep)", "",
              "| setup | encoding | " + " | ".join(f"t={t}" for t in config.curve_demos) + " | log-log slope (thesis -2) |",
              "|---|---|" + "---:|" * (len(config.curve_demos) + 1)]
    for (setup, encoding), rows in curve.groupby(["setup", "encoding"]):
        by_t = dict(zip(rows["demos"], 1 - rows["success_rate"], strict=True))
        fit = summary["slopes"][setup][encoding]
        lines.append(f"| {setup} | {encoding} | " + " | ".join(_fmt_rate(by_t.get(t)) for t in config.curve_demos)
                     + f" | {_fmt_rate(fit['slope'])} |")
    if len(largest):
        lines += ["", f"Plain cloning on the curve's largest t ({max(config.curve_demos)} demonstrations with "
                  f"{config.train_sheep} sheep) at the heuristic's sizes; the thesis's dog trained on 25 sheep: 0.50 "
                  "at 70 and 0.20 at 100 (Fig. 3.4).", "",
                  "| setup | encoding | policy | " + " | ".join(f"N={n}" for n in largest.columns) + " |",
                  "|---|---|---|" + "---:|" * len(largest.columns)]
        for (setup, encoding, policy), values in largest.iterrows():
            lines.append(f"| {setup} | {encoding} | {policy} | " + " | ".join(_fmt_rate(v) for v in values) + " |")
    lines += ["", "![learning curve](curve.png)", "",
              f"## Equal budget: {config.budget} demonstrations (plain cloning and DAgger with {config.train_sheep} "
              "sheep, curricula)", "",
              "Success rate by test size; the thesis's dog trained on 25 sheep: 0.50 at 70 and 0.20 at 100 (Fig. 3.4).", "",
              "| setup | encoding | policy | " + " | ".join(f"N={n}" for n in table.columns) + " |",
              "|---|---|---|" + "---:|" * len(table.columns)]
    for (setup, encoding, policy), values in table.iterrows():
        lines.append(f"| {setup} | {encoding} | {policy} | " + " | ".join(_fmt_rate(v) for v in values) + " |")
    lines += ["", "![success by test size](grid.png)", ""]
    if len(vision):
        lines += [f"## Limited vision: the heuristic and its clones ({config.budget} demonstrations with "
                  f"{config.train_sheep} sheep, chapter 2)", "",
                  "Success (successes / episodes) by vision radius; \"all\" is full vision (the rows above).", "",
                  "| vision radius | N | " + " | ".join(sorted(vision["dog"].unique())) + " |",
                  "|---:|---:|" + "---:|" * vision["dog"].nunique()]
        for (n, radius), rows in vision.groupby(["n_sheep", "vision_radius"]):
            by_dog = {r.dog: f"{r.success_rate:.2f} ({r.successes}/{r.n_episodes})" for r in rows.itertuples()}
            lines.append(f"| {'all' if math.isinf(radius) else f'{radius:g}'} | {n} | "
                         + " | ".join(by_dog.get(d, "n/a") for d in sorted(vision["dog"].unique())) + " |")
        lines += ["", "![success by vision radius](vision.png)", ""]
    if len(ablation):
        lines += ["## What makes the chapter 3 heuristic fall with the flock size", "",
                  "shepherd_gym's heuristic in the chapter 3 setup with one point changed at a time, on the same "
                  "episodes (successes / episodes, 95 % interval).", "",
                  "| setup | " + " | ".join(f"N={n}" for n in sorted(ablation["n_sheep"].unique())) + " |",
                  "|---|" + "---:|" * ablation["n_sheep"].nunique()]
        for change, rows in ablation.groupby("change", sort=False):
            lines.append(f"| {change} | " + " | ".join(
                f"{r.successes}/{r.n_episodes} ({r.ci95_low:.2f}-{r.ci95_high:.2f})"
                for r in rows.sort_values("n_sheep").itertuples()) + " |")
        lines += ["", "![the chapter 3 heuristic under each ablation](ablation.png)", ""]
    lines += ["## Findings", ""]
    lines += [f"- {line}" for line in summary["findings"]]
    return "\n".join(lines) + "\n"


def _findings(config: CurriculumConfig, grid: pd.DataFrame, heuristic_check: list[dict[str, Any]]) -> list[str]:
    out = []
    agree = [r for r in heuristic_check if r["setup"] == "chapter3"]
    if agree:
        out.append("chapter 3 heuristic against shepherd_gym's: " + ", ".join(
            f"N={r['n_sheep']} {r['success_rate']:.2f} vs {r['reference']} ({'overlapping' if r['overlap'] else 'disjoint'} intervals)"
            for r in agree))
    for setup in sorted(grid["setup"].unique()):
        for encoding in sorted(grid["encoding"].unique()):
            rows = grid[(grid["setup"] == setup) & (grid["encoding"] == encoding)]
            plain = rows[rows["kind"] == "bc"]
            for n in (70, 100):
                at = rows[rows["n_sheep"] == n]
                cur = at[at["kind"] == "curriculum"]
                base = plain[plain["n_sheep"] == n]
                if cur.empty or base.empty:
                    continue
                best = cur.sort_values("success_rate", ascending=False).iloc[0]
                ref = float(base["success_rate"].iloc[0])
                out.append(f"{setup}, {encoding}: best schedule at N={n} is {best['policy']} "
                           f"({best['success_rate']:.2f}, plain cloning {ref:.2f}: {best['success_rate'] - ref:+.2f})")
    return out


def _vision_findings(vision: pd.DataFrame) -> list[str]:
    """Per N: each clone's success against the heuristic's, radius by radius."""
    out = []
    for n, rows in vision.groupby("n_sheep"):
        radii = sorted(rows["vision_radius"].unique())
        wide = rows.pivot_table(index="vision_radius", columns="dog", values="success_rate").reindex(radii)
        if "heuristic" not in wide.columns:
            continue
        for dog in [d for d in wide.columns if d != "heuristic"]:
            pairs = ", ".join(f"{'all' if math.isinf(r) else f'r={r:g}'} {wide.at[r, dog]:.2f}/{wide.at[r, 'heuristic']:.2f}"
                              for r in radii)
            out.append(f"limited vision, N={n}, {dog} / heuristic: {pairs}")
    return out


def _sight(cell: dict[str, Any]) -> str:
    radius = cell.get("vision_radius")
    return "" if radius is None else f", vision {radius:g}"


def run(config: CurriculumConfig | None = None) -> Result:
    """Run the study (see the module docstring) and write its files."""
    config, out, clock = start(CurriculumConfig, config)
    cache = out / "cache"
    cache.mkdir(exist_ok=True)
    sizes = tuple(sorted(set(config.test_sizes) | set(config.heuristic_sizes) | {config.train_sheep}))
    radii = tuple(float(r) for r in config.vision_radii)
    vision_sizes = tuple(config.vision_sizes)
    ablations = tuple(config.ablations) if "chapter3" in config.setups else ()
    # the chapter 3 heuristic as it is also at every ablation size: the ablation table's first row
    baseline = tuple(sorted(set(sizes) | set(config.ablation_sizes))) if ablations else sizes
    heuristic_jobs = [(config, s, baseline if s == "chapter3" else sizes, str(cache)) for s in config.setups]
    heuristic_jobs += [(config, "chapter2", vision_sizes, str(cache), r) for r in radii]
    heuristic_jobs += [(config, "chapter3", tuple(config.ablation_sizes), str(cache), None, a) for a in ablations]
    heuristic_cells = run_cells(config.study, _heuristic_cell, heuristic_jobs, config.n_jobs, config.verbose, "heuristic",
                                lambda c: f"heuristic, {c['setup']}" + _sight(c)
                                + ("" if c.get("ablation") is None else f", {c['ablation']}"))
    jobs = []
    largest_sizes = tuple(sorted({config.train_sheep, *config.heuristic_sizes}))
    for setup in config.setups:
        for encoding in config.encodings:
            for t in config.curve_demos if setup in config.curve_setups else ():
                if t != config.budget:
                    # the curve's largest t is also tested at the heuristic's sizes (the thesis's Fig. 3.4)
                    at = (config.train_sheep,) if t != max(config.curve_demos) else largest_sizes
                    jobs.append((config, setup, encoding, "bc", int(t), at, str(cache)))
            jobs.append((config, setup, encoding, "bc", config.budget, tuple(config.test_sizes), str(cache)))
            if setup not in config.compare_setups:
                continue
            if config.dagger_rounds:
                jobs.append((config, setup, encoding, "dagger", config.budget, tuple(config.test_sizes), str(cache)))
            for schedule in config.schedules:
                jobs.append((config, setup, encoding, "curriculum", schedule, tuple(config.test_sizes), str(cache)))
    for encoding in config.encodings:
        jobs += [(config, "chapter2", encoding, "bc", config.budget, vision_sizes, str(cache), r) for r in radii]
    cells = run_cells(config.study, _policy_cell, jobs, config.n_jobs, config.verbose, "policies",
                      lambda c: f"{c['name']} ({c['setup']}, {c['encoding']}{_sight(c)}): {c['n_samples']} samples, "
                                f"{c['epochs']} epochs")
    seeing = [c for c in heuristic_cells + cells if c.get("vision_radius") is not None]
    as_it_is = rows_of([c for c in heuristic_cells if c.get("vision_radius") is None and c.get("ablation") is None])
    ablation = ablation_table(rows_of([c for c in heuristic_cells if c.get("ablation") is not None]), as_it_is,
                              config)
    heuristic = as_it_is[as_it_is["n_sheep"].isin(sizes)].reset_index(drop=True)
    everything = rows_of([c for c in cells if c.get("vision_radius") is None])
    trained_on = everything[everything["n_sheep"] == config.train_sheep]
    curve = trained_on[trained_on["kind"] == "bc"].copy()
    curve["demos"] = curve["policy"].str.split(" ").str[1].astype(int)
    curve = curve[curve["demos"].isin(config.curve_demos)].drop_duplicates(["setup", "encoding", "demos"])
    budget_names = {f"bc {config.budget}", f"dagger {config.budget}", *(f"curriculum {s}" for s in config.schedules)}
    grid = everything[everything["policy"].isin(budget_names) & everything["n_sheep"].isin(config.test_sizes)]
    table = grid_table(grid, heuristic.assign(encoding="-"))
    largest = everything[(everything["policy"] == f"bc {max(config.curve_demos)}")
                         & everything["n_sheep"].isin(config.heuristic_sizes)]
    largest_table = (grid_table(largest, heuristic[heuristic["n_sheep"].isin(config.heuristic_sizes)].assign(encoding="-"))
                     if len(largest) else pd.DataFrame())
    vision = vision_table(rows_of(seeing), heuristic, grid, config)

    heuristic_check = []
    for row in heuristic[heuristic["n_sheep"].isin(config.heuristic_sizes)].itertuples():
        ref = REFERENCE["shepherd_gym_heuristic"].get(row.n_sheep)
        if ref is None:
            continue
        low, high = wilson_interval(*ref)
        heuristic_check.append({"setup": row.setup, "n_sheep": row.n_sheep, "successes": row.successes,
                                "n_episodes": row.n_episodes, "success_rate": row.success_rate,
                                "ci95_low": row.ci95_low, "ci95_high": row.ci95_high,
                                "reference": f"{ref[0]}/{ref[1]}", "reference_low": low, "reference_high": high,
                                "overlap": bool(row.ci95_low <= high and low <= row.ci95_high)})
    slopes = {setup: {encoding: loglog_slope(rows["demos"].to_numpy(), 1 - rows["success_rate"].to_numpy())
                      for encoding, rows in curve[curve["setup"] == setup].groupby("encoding")}
              for setup in curve["setup"].unique()}
    heuristic.to_csv(out / "heuristic.csv", index=False)
    curve.to_csv(out / "curve.csv", index=False)
    grid.to_csv(out / "grid.csv", index=False)
    vision.to_csv(out / "vision.csv", index=False)
    ablation.to_csv(out / "ablation.csv", index=False)
    figures = {"curve": out / "curve.png", "grid": out / "grid.png"}
    curve_figure(curve, heuristic, config.train_sheep).savefig(figures["curve"], dpi=110)
    grid_figure(grid, heuristic).savefig(figures["grid"], dpi=110)
    if len(vision):
        figures["vision"] = out / "vision.png"
        vision_figure(vision).savefig(figures["vision"], dpi=110)
    if len(ablation):
        figures["ablation"] = out / "ablation.png"
        ablation_figure(ablation).savefig(figures["ablation"], dpi=110)
    findings = _findings(config, grid, heuristic_check) + _vision_findings(vision) + _ablation_findings(ablation)
    summary = {
        "settings": config.record(),
        "reference": json_ready({k: ({str(n): v for n, v in r.items()} if isinstance(r, dict) else r)
                                 for k, r in REFERENCE.items()}),
        "heuristic_check": heuristic_check,
        "slopes": slopes,
        "grid": {f"{s}|{e}|{p}": {str(n): float(v) for n, v in values.items() if not math.isnan(v)}
                 for (s, e, p), values in table.iterrows()},
        "largest_curve_point": {f"{s}|{e}|{p}": {str(n): float(v) for n, v in values.items() if not math.isnan(v)}
                                for (s, e, p), values in largest_table.iterrows() if p != "heuristic"},
        "vision": {f"{'all' if math.isinf(r.vision_radius) else f'{r.vision_radius:g}'}|{r.n_sheep}|{r.dog}":
                   float(r.success_rate) for r in vision.itertuples()},
        "setup_ablation": {name: {str(r.n_sheep): {"successes": int(r.successes), "n_episodes": int(r.n_episodes),
                                                   "success_rate": float(r.success_rate)} for r in rows.itertuples()}
                           for name, rows in ablation.groupby("ablation", sort=False)},
        "findings": findings,
    }
    seconds = clock()
    tables = {"heuristic": heuristic, "curve": curve, "grid": grid, "vision": vision, "ablation": ablation}
    return finish(Result(config, out, tables, figures, seconds=seconds),
                  summary, _markdown(config, summary, heuristic, curve, table, vision, largest_table, ablation),
                  shown=findings)


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's rows: the chapter 3 heuristic, and the findings at 70 and 100 sheep."""
    rows = []
    check = [r for r in summary.get("heuristic_check", []) if r["setup"] == "chapter3"]
    if check:
        rows.append(("heuristic in the chapter 3 setup (shepherd_gym)", ", ".join(r["reference"] for r in check),
                     ", ".join(f"{r['successes']}/{r['n_episodes']}" for r in check)))
    rows += [("curriculum vs plain cloning", "(not in the thesis)", line) for line in summary.get("findings", [])[1:3]]
    rows += [("limited-vision dog by cloning", "(not in the thesis)", line)
             for line in summary.get("findings", []) if line.startswith("limited vision")][:2]
    rows += [("what makes the chapter 3 heuristic fall", "(not in the thesis)", line)
             for line in summary.get("findings", []) if line.startswith("chapter 3 heuristic, one point")][-1:]
    return rows


#: the reduced sizes of ``python -m studies reproduce --quick`` (``make run``): a smoke run of the
#: pipeline (chapter 2, the relative encoding, one schedule, 10 demonstrations, 20 episodes at 25
#: and 70 sheep; one vision radius, 20, at 25 sheep), kept small so that ``make run`` stays within its budget; the full sizes are the
#: defaults
REDUCED = {
    "setups": ("chapter2",), "encodings": ("relative",), "curve_demos": (5,), "test_sizes": (25, 70),
    "budget": 10, "schedules": ("5,10,25",), "dagger_rounds": 0, "eval_episodes": 20, "heuristic_sizes": (25,),
    "vision_radii": (20.0,), "vision_sizes": (25,), "ablations": (),
}

#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    CurriculumConfig, run, headline_rows,
    description="Behavioural cloning in the thesis's chapter 3 setup beside ours, and curriculum learning.",
    quick_reproduction=REDUCED,
)
main = STUDY.main
reproduce = STUDY.reproduce

__all__ = ["ABLATIONS", "REFERENCE", "STUDY", "CurriculumConfig", "ablation_figure", "ablation_table", "curve_figure",
           "grid_figure", "grid_table", "headline_rows", "main", "reproduce", "rows_of", "run", "vision_figure",
           "vision_table"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
