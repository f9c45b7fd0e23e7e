"""The herder's own rules fitted from tracks (thesis section 5.2's first future direction).

::

    python -m studies.herder [--out DIR] [--sizes N ...] [--fit-episodes E] [--eval-episodes E]
                             [--seed S] [--eval-seed S] [--width W] [--stallion-seeds K]
                             [--bc-demos E] [--bc-epochs K] [--quick] [--quiet]

Four parts, each on data whose truth is known:

1. **The heuristic dog** (:class:`dogsim.shepherd.HeuristicDog`), recorded at every flock size N
   (``--fit-episodes`` episodes of seed ``--seed``, 500 steps): the herder library
   (:func:`forcefit.library.herder`, collect and drive gated on the furthest sheep's distance
   from the centre, behind relative to the goal) fitted to the dog's rows by
   :func:`forcefit.nonlinear.fit_herder`. The fitted threshold against Strömbom's
   ``f_N = r_a N^(2/3)``, its exponent over N (:func:`forcefit.nonlinear.threshold_exponent`,
   2/3 for the dog), the fitted hard gate's collect/drive label against the simulator's own phase
   at every step (:func:`forcefit.nonlinear.herder_phases` against
   :attr:`dogsim.runner.Recording.collecting`), and the offsets against r_a and r_a sqrt(N).
2. **The synthetic stallion** (:func:`forcefit.synthetic.harem`): the library with the switch on
   the stallion's distance from the rearmost mare, behind relative to the harem's own direction
   of motion (the data have no goal), on the default harem and over ``--stallion-seeds`` seeds:
   chase distance (the threshold) and behind offset recovered; the two strategies side by side.
3. **Closing the loop**: the fitted model with hard gates drives the dog
   (:class:`dogsim.fitted.FittedDog`) on ``--eval-episodes`` episodes of seed ``--eval-seed``
   (held out from the fit), beside the heuristic on the same episodes and a behavioural-cloning
   policy of chapter 3 (:class:`dogsim.bc.BCPolicy`, 256-256-64, trained here on ``--bc-demos``
   heuristic demonstrations with 25 sheep, the thesis's setup, thesis encoding).
4. **Reaction delays** (:mod:`studies.herder.delays`).

Every herder is fitted with two libraries: *full*, the preset (with the herder's
:class:`~forcefit.terms.Inertia`), and *steering*, the same without inertia. Neither generator
has inertia (both head for their point every step); on tracks whose heading changes slowly (the
stallion's, 30 fps and low-pass filtered) the previous heading predicts the next one and takes
weight from the steering terms, which blurs their parameters. Both fits are reported for both
herders; the per-N keys of the summary are the full library's (the dog, whose rules and driving
are the questions there) and the stallion's keys the steering library's (its parameters are).

Files in ``--out`` (default ``results/herder``): ``dog.csv`` (one row per N), ``stallion.csv``,
``success.csv``, ``threshold.png`` (log-log, with the 2/3 line), ``phase.png`` (one episode's
switch quantity, fitted threshold and simulator phase), ``success.png``, ``summary.json``,
``report.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dogsim.bc import BCPolicy
from dogsim.datasets import recording_to_trajectories
from dogsim.demos import collect_demonstrations
from dogsim.env import HerdingConfig
from dogsim.evaluate import evaluate
from dogsim.fitted import FittedDog
from dogsim.runner import run as run_episodes
from dogsim.shepherd import collecting_threshold
from forcefit.data import TrajectorySet
from forcefit.library import herder
from forcefit.nonlinear import fit_herder, herder_phases, threshold_exponent
from forcefit.synthetic import harem as synthetic_harem
from studies._common import (
    Progress,
    Result,
    StudyConfig,
    StudyDefinition,
    at_most,
    finish,
    markdown_table,
    non_negative_int,
    optional,
    positive_int,
    positive_ints,
    positive_number,
    setting,
    start,
)
from studies.herder import delays as delays_section

#: the flock sizes of the issue (the thesis's generalisation sizes, with 10 for 5)
SIZES = (10, 25, 50, 100, 150)
#: the dog's data: one simulation step per frame, positions in metres
DOG_OPTIONS = {"min_speed": 0.1, "min_displacement": 1.0}
#: bounds of the dog's offsets (m): wide and the same at every N
OFFSET_BOUNDS = (0.25, 60.0)
#: the start of the dog's fitted arrival distance (forcefit.herding.HerderTerm ``arrive``): the
#: heuristic dog moves min(speed, distance to its point), which unit headings cannot state (their
#: fit put a heading for the centre in its place, and that dog pushed into large flocks)
ARRIVE_START = 1.0
#: the synthetic stallion's defaults (forcefit.synthetic.harem)
STALLION_TRUTH = {"chase_distance": 12.0, "behind": 2.0}


@dataclass(frozen=True)
class HerderConfig(StudyConfig):
    """Settings of the herder study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    flock_sizes : tuple of int, default (10, 25, 50, 100, 150)
        Numbers of sheep N (``--sizes``); quick mode (10, 25, 50).
    fit_episodes : int, default 125
        Recorded heuristic episodes per N that the dog's model is fitted to; quick at most 6.
    eval_episodes : int, default 125
        Held-out episodes per N on which the fitted dog, the heuristic and the BC policy are
        compared; quick at most 10.
    seed, eval_seed : int
        Seeds of the fitted and of the evaluation episodes.
    width : float, default 1.0
        Width (m, BL for the stallion) of the smooth gate in the fits.
    starts : int, default 2
        Starts of each fit.
    stallion_seeds : int, default 5
        Synthetic harems (seeds 0..K-1) for the stallion's recovery; quick 2.
    bc_demos : int, default 30
        Heuristic demonstration episodes (25 sheep) the BC policy is trained on; quick 3.
    bc_epochs : int, optional
        Training epochs of the BC policy (dogsim.bc's default when not given); quick 3.
    max_steps : int, default 500
        Steps of every episode, recorded or evaluated (the thesis's time limit).
    stallion_instances : int, optional
        Herding instances of each synthetic harem (:func:`forcefit.synthetic.harem`'s 12 when
        not given; fewer for tests).
    """

    study: ClassVar[str] = "herder"

    quick: bool = setting(False, quick=True, help="small sizes (three flock sizes, few episodes)")
    flock_sizes: tuple[int, ...] = setting(
        SIZES, option="--sizes", metavar="N", quick=(10, 25, 50), check=positive_ints, help="flock sizes N"
    )
    fit_episodes: int = setting(125, quick=at_most(6), check=positive_int,
                                help="recorded heuristic episodes per N fitted")
    eval_episodes: int = setting(125, quick=at_most(10), check=positive_int,
                                 help="held-out episodes per N for the success rates")
    seed: int = setting(0, check=non_negative_int, help="seed of the fitted episodes")
    eval_seed: int = setting(1000, check=non_negative_int, help="seed of the evaluation episodes")
    width: float = setting(1.0, check=positive_number, help="width of the smooth gate in the fits")
    starts: int = setting(2, check=positive_int, help="starts of each fit")
    stallion_seeds: int = setting(5, quick=at_most(2), check=positive_int,
                                  help="synthetic harems for the stallion's recovery")
    bc_demos: int = setting(30, quick=at_most(3), check=positive_int,
                            help="demonstration episodes (25 sheep) of the BC policy")
    bc_epochs: int | None = setting(None, quick=3, check=optional(positive_int),
                                    help="training epochs of the BC policy (dogsim.bc's default)")
    max_steps: int = setting(500, check=positive_int, help="steps per episode (the thesis's 500)")
    stallion_instances: int | None = setting(None, check=optional(positive_int),
                                             help="instances of each synthetic harem (its default 12)")


# -- the dog ---------------------------------------------------------------------------------------


#: the two libraries every herder is fitted with: the preset (with the herder's inertia), and its
#: steering terms alone (without inertia; see the module docstring)
LIBRARIES = ("full", "steering")


def dog_library(config: HerderConfig, n_sheep: int, task: HerdingConfig, kind: str) -> Any:
    """The dog's herder library: collect/drive on the spread, behind relative to the goal."""
    library = herder(goal=task.goal, width=config.width, threshold=collecting_threshold(n_sheep, task.flock.r_a),
                     arrive=ARRIVE_START)
    return library if kind == "full" else library.without("inertia")


def record_dog(config: HerderConfig, n_sheep: int, task: HerdingConfig) -> tuple[Any, TrajectorySet]:
    """The heuristic's episodes at ``n_sheep`` that the models are fitted to, and their tracks."""
    result = run_episodes("heuristic", n_sheep, config.fit_episodes, config.seed, config=task,
                          max_steps=task.max_steps, record=True)
    assert result.recording is not None
    return result.recording, recording_to_trajectories(result.recording, result.episode_ids)


def fit_dog(config: HerderConfig, n_sheep: int, task: HerdingConfig, kind: str,
            recorded: tuple[Any, TrajectorySet]) -> dict[str, Any]:
    """Fit one herder library to the heuristic's tracks at ``n_sheep``, compare with the truth."""
    recording, data = recorded
    r_a = task.flock.r_a
    library = dog_library(config, n_sheep, task, kind)
    fit = fit_herder(
        data, library, starts=config.starts, seed=config.seed,
        bounds={"collect_offset": OFFSET_BOUNDS, "drive_offset": OFFSET_BOUNDS, "arrive": OFFSET_BOUNDS},
        **DOG_OPTIONS,
    )
    phases = herder_phases(data, fit.predictive_library, **DOG_OPTIONS)
    # the simulator's phase of the state of each frame (frames 1 .. n - 2 of every episode)
    truth = np.concatenate(
        [recording.collecting[1 : int(s), e] for e, s in enumerate(recording.steps)]
    )
    fitted = phases["on_collect"].to_numpy(dtype=bool)
    expected = collecting_threshold(n_sheep, r_a)
    first = phases[phases["instance"] == phases["instance"].iloc[0]]
    coefficients = dict(zip(fit.coefficients["term"], fit.coefficients["value"].astype(float), strict=True))
    return {
        "n_sheep": n_sheep,
        "library": kind,
        "threshold": fit.parameters["threshold"],
        "threshold_expected": expected,
        "threshold_error": fit.parameters["threshold"] / expected - 1.0,
        "phase_agreement": float(np.mean(fitted == truth)),
        "collect_offset": fit.parameters["collect_offset"],
        "collect_offset_expected": r_a,
        "drive_offset": fit.parameters["drive_offset"],
        "drive_offset_expected": r_a * math.sqrt(n_sheep),
        "arrive": fit.parameters["arrive"],
        "coefficients": coefficients,
        "n_rows": int(phases["fitted"].sum()),
        "status": fit.radii_fit.status,
        "episode": {
            "frame": first["frame"].tolist(),
            "spread": first["spread"].tolist(),
            "simulator_collecting": truth[: len(first)].tolist(),
        },
        "_library": fit.predictive_library,
    }


def success_rate(config: HerderConfig, n_sheep: int, task: HerdingConfig, dog: Any) -> float:
    """Success of a dog on the evaluation episodes (the same for every dog)."""
    return evaluate(dog, n_sheep, n_episodes=config.eval_episodes, seed=config.eval_seed,
                    max_steps=task.max_steps, config=task).success_rate


# -- the stallion ----------------------------------------------------------------------------------


def stallion_data(seed: int, push_known: bool, n_instances: int | None = None) -> Any:
    """A synthetic harem; with ``push_known`` each instance rotated so that its push points +x.

    The push direction is the synthetic truth (:attr:`forcefit.synthetic.HaremTruth.push_direction`);
    rotating an instance (a rigid motion: every force turns with it) makes one goal far along +x
    stand for "behind relative to the known direction" in every instance.
    """
    sizes = {} if n_instances is None else {"n_instances": n_instances}
    data, truth = synthetic_harem(seed=seed, **sizes)
    if not push_known:
        return data
    rotated = []
    for traj in data:
        d = truth.push_direction[traj.instance]
        rotation = np.array([[d[0], d[1]], [-d[1], d[0]]])
        rotated.append(traj.replace(positions=traj.positions @ rotation.T))
    return TrajectorySet(rotated)


#: a goal far along +x: the forward direction of a rotated instance
FAR_GOAL = (1.0e6, 0.0)


def fit_stallion(config: HerderConfig, seed: int, kind: str, *, push_known: bool = True) -> dict[str, Any]:
    """One stallion library (``"full"`` or ``"steering"``) fitted to one synthetic harem."""
    data = stallion_data(seed, push_known, config.stallion_instances)
    library = herder(switch="rear_distance", width=config.width, threshold=10.0, drive_offset=3.0,
                     collect_offset=3.0, goal=FAR_GOAL if push_known else None)
    if kind != "full":
        library = library.without("inertia")
    fit = fit_herder(data, library, starts=config.starts, seed=config.seed,
                     bounds={"drive_offset": (0.25, 10.0)})
    chase, behind = fit.parameters["threshold"], fit.parameters["drive_offset"]
    return {
        "seed": seed,
        "library": kind,
        "push_known": push_known,
        "chase_distance": chase,
        "chase_distance_true": STALLION_TRUTH["chase_distance"],
        "behind": behind,
        "behind_true": STALLION_TRUTH["behind"],
        "chase_error": chase / STALLION_TRUTH["chase_distance"] - 1.0,
        "behind_error": behind / STALLION_TRUTH["behind"] - 1.0,
        "coefficients": dict(zip(fit.coefficients["term"], fit.coefficients["value"].astype(float), strict=True)),
    }


STRATEGIES = pd.DataFrame(
    [
        ("switch reads", "the furthest sheep's distance from the centre (f_N = r_a N^(2/3))",
         "its own distance from the rearmost mare (chase distance)"),
        ("group dispersed", "collects: heads r_a beyond the furthest sheep", "depends on where it is: "
         "far from the rear it heads behind the centre, close to it it chases the laggard"),
        ("group tight", "drives: heads r_a sqrt(N) behind the centre, away from the goal",
         "chases the rearmost mare from behind once it is close to her"),
        ("behind relative to", "the goal (known)", "the harem's own direction of motion (no goal)"),
        ("where they differ", "the dog's switch reads the group's shape",
         "the stallion's switch reads its own position relative to the group"),
    ],
    columns=["", "heuristic dog (Strömbom)", "synthetic stallion"],
)


# -- figures ---------------------------------------------------------------------------------------


def threshold_figure(dog: pd.DataFrame, slope: float, intercept: float) -> Figure:
    figure = Figure(figsize=(5.5, 4.2))
    ax = figure.subplots()
    n = dog["n_sheep"].to_numpy(dtype=float)
    ax.loglog(n, dog["threshold"], "o", label="fitted threshold")
    grid = np.geomspace(n.min() * 0.8, n.max() * 1.25, 50)
    r_a = float(dog["collect_offset_expected"].iloc[0])
    ax.loglog(grid, r_a * grid ** (2 / 3), "-", color="0.4", label=r"$r_a N^{2/3}$ (the dog's)")
    ax.loglog(grid, np.exp(intercept) * grid**slope, "--", label=f"fitted slope {slope:.3f}")
    ax.set_xlabel("number of sheep N")
    ax.set_ylabel("switch threshold (m)")
    ax.legend(loc="best")
    ax.set_title("The dog's collect/drive switch")
    figure.tight_layout()
    return figure


def phase_figure(row: dict[str, Any]) -> Figure:
    figure = Figure(figsize=(7, 3.6))
    ax = figure.subplots()
    episode = row["episode"]
    frame = np.asarray(episode["frame"])
    ax.plot(frame, episode["spread"], color="C0", label="furthest sheep's distance from the centre")
    ax.axhline(row["threshold"], color="C1", ls="--", label=f"fitted threshold {row['threshold']:.2f}")
    ax.axhline(row["threshold_expected"], color="0.4", ls=":", label=f"f_N {row['threshold_expected']:.2f}")
    collecting = np.asarray(episode["simulator_collecting"], dtype=bool)
    ax.fill_between(frame, 0, 1, where=collecting, transform=ax.get_xaxis_transform(), color="C2",
                    alpha=0.15, label="simulator: collecting")
    ax.set_xlabel("step")
    ax.set_ylabel("m")
    ax.set_title(f"One episode, N={row['n_sheep']}: phase agreement {row['phase_agreement']:.3f} (all episodes)")
    ax.legend(loc="upper right", fontsize=7)
    figure.tight_layout()
    return figure


def success_figure(table: pd.DataFrame) -> Figure:
    figure = Figure(figsize=(5.5, 4.0))
    ax = figure.subplots()
    for column, label in (("heuristic_success", "heuristic"), ("fitted_dog_success", "fitted model (full)"),
                          ("fitted_dog_success_steering", "fitted model (steering)"),
                          ("bc_success", "BC policy (trained on 25 sheep)")):
        ax.plot(table["n_sheep"], table[column], "o-", label=label)
    ax.set_xlabel("number of sheep N")
    ax.set_ylabel("success rate within 500 steps")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(loc="best")
    figure.tight_layout()
    return figure


# -- the run ---------------------------------------------------------------------------------------


def _public(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if k not in ("coefficients", "episode", "_library")}


def run(config: HerderConfig | None = None) -> Result:
    """Run the study (see the module docstring) and write its files."""
    config, out, clock = start(HerderConfig, config)
    progress = Progress("herder", config.verbose, stream="stderr")
    task = HerdingConfig(max_steps=config.max_steps)
    with progress.step("BC policy (25 sheep)"):
        demos = collect_demonstrations(25, config.bc_demos, config.seed, config=task)
        bc = BCPolicy(max_iter=config.bc_epochs, random_state=config.seed).fit(demos)
    dog_rows: list[dict[str, Any]] = []
    for n in config.flock_sizes:
        with progress.step(f"dog N={n}: fits and closed loop"):
            heuristic = success_rate(config, int(n), task, "heuristic")
            cloned = success_rate(config, int(n), task, bc)
            recorded = record_dog(config, int(n), task)
            for kind in LIBRARIES:
                row = fit_dog(config, int(n), task, kind, recorded)
                row["fitted_dog_success"] = success_rate(
                    config, int(n), task, FittedDog(row["_library"], row["coefficients"])
                )
                row["heuristic_success"] = heuristic
                row["bc_success"] = cloned
                dog_rows.append(row)
                progress.say(
                    f"N={n} {kind}: threshold {row['threshold']:.3f} (f_N {row['threshold_expected']:.3f}), "
                    f"phase agreement {row['phase_agreement']:.4f}, offsets {row['collect_offset']:.3f} / "
                    f"{row['drive_offset']:.3f}, success fitted {row['fitted_dog_success']:.3f} / heuristic "
                    f"{heuristic:.3f} / BC {cloned:.3f}"
                )
    dog = pd.DataFrame([_public(r) for r in dog_rows])
    dog.to_csv(out / "dog.csv", index=False)
    full = dog[dog["library"] == "full"].reset_index(drop=True)
    steering = dog[dog["library"] == "steering"].reset_index(drop=True)
    exponents = {}
    for kind, table in (("full", full), ("steering", steering)):
        exponents[kind] = threshold_exponent(table["n_sheep"], table["threshold"]) if len(table) >= 2 else (
            float("nan"), float("nan"))
    slope, intercept = exponents["full"]

    stallion_rows = []
    for seed in range(config.stallion_seeds):
        with progress.step(f"stallion seed {seed}"):
            for kind in LIBRARIES:
                stallion_rows.append(fit_stallion(config, seed, kind))
    with progress.step("stallion seed 0 without a goal"):
        no_goal = fit_stallion(config, 0, "steering", push_known=False)
    stallion = pd.DataFrame([_public(r) for r in [*stallion_rows, no_goal]])
    stallion.to_csv(out / "stallion.csv", index=False)
    success = full[["n_sheep", "heuristic_success", "fitted_dog_success", "bc_success"]].copy()
    success.insert(3, "fitted_dog_success_steering", steering["fitted_dog_success"].to_numpy())
    success.to_csv(out / "success.csv", index=False)

    figures = {}
    if len(full) >= 2:
        figures["threshold"] = out / "threshold.png"
        threshold_figure(full, slope, intercept).savefig(figures["threshold"], dpi=120)
    full_rows = [r for r in dog_rows if r["library"] == "full"]
    figures["phase"] = out / "phase.png"
    phase_figure(full_rows[len(full_rows) // 2]).savefig(figures["phase"], dpi=120)
    figures["success"] = out / "success.png"
    success_figure(success).savefig(figures["success"], dpi=120)

    delays = delays_section.run(out, config.quick, config.n_jobs, progress)
    main_stallion = [r for r in stallion_rows if r["library"] == "steering"]
    full_stallion = [r for r in stallion_rows if r["library"] == "full"]
    default = main_stallion[0]

    def errors(rows: list[dict[str, Any]]) -> dict[str, float]:
        return {"max_chase_error": max(abs(r["chase_error"]) for r in rows),
                "max_behind_error": max(abs(r["behind_error"]) for r in rows)}

    keys = ("threshold", "threshold_expected", "phase_agreement", "fitted_dog_success", "heuristic_success",
            "bc_success", "collect_offset", "collect_offset_expected", "drive_offset", "drive_offset_expected",
            "arrive", "coefficients")
    summary: dict[str, Any] = {
        "config": config.record(),
        "libraries": {
            "full": "forcefit.library.herder(): inertia, the two gated points, heading for the centre",
            "steering": "the same without inertia",
            "dog": "per N keys: the full library (the preset); 'steering' beside them",
            "stallion": "the steering library; 'full' beside it",
        },
        **{
            str(r["n_sheep"]): {
                **{key: r[key] for key in keys},
                "steering": {key: s[key] for key in keys if key not in ("heuristic_success", "bc_success")},
            }
            for r, s in zip([r for r in dog_rows if r["library"] == "full"],
                            [r for r in dog_rows if r["library"] == "steering"], strict=True)
        },
        "threshold_exponent": slope,
        "threshold_prefactor": math.exp(intercept) if math.isfinite(intercept) else float("nan"),
        "threshold_exponent_steering": exponents["steering"][0],
        "stallion": {
            "chase_distance": default["chase_distance"],
            "chase_distance_true": default["chase_distance_true"],
            "behind": default["behind"],
            "behind_true": default["behind_true"],
            "seeds": [_public(r) for r in main_stallion],
            **errors(main_stallion),
            "full": {"seeds": [_public(r) for r in full_stallion], **errors(full_stallion)},
            "no_goal": _public(no_goal),
        },
        "delays": delays["summary"],
        "bc_policy": (
            f"BCPolicy (256-256-64, thesis encoding) trained in this run on {config.bc_demos} heuristic "
            f"demonstration episodes with 25 sheep (seed {config.seed}), "
            f"{'default' if config.bc_epochs is None else config.bc_epochs} epochs"
        ),
    }
    report = _markdown(config, dog, exponents, stallion, success, figures, summary, delays["markdown"])
    seconds = clock()
    tables = {"dog": dog, "stallion": stallion, "success": success}
    return finish(Result(config, out, tables, figures, seconds=seconds), summary, report,
                  shown=[success.to_string(index=False, float_format=lambda v: f"{v:.3f}")])


def _markdown(config: HerderConfig, dog: pd.DataFrame, exponents: dict[str, tuple[float, float]],
              stallion: pd.DataFrame, success: pd.DataFrame, figures: dict[str, Path], summary: dict[str, Any],
              delays: str) -> str:
    shown = dog[["n_sheep", "library", "threshold", "threshold_expected", "threshold_error", "phase_agreement",
                 "collect_offset", "collect_offset_expected", "drive_offset", "drive_offset_expected", "arrive"]]
    lines = [
        "# The herder's own rules fitted from tracks",
        "",
        f"## The heuristic dog ({config.fit_episodes} episodes per N fitted, 500 steps, seed {config.seed})",
        "",
        "Two libraries: *full*, the preset forcefit.library.herder() (inertia, collect gated on the furthest "
        "sheep's distance from the centre above the threshold, drive below it with behind relative to the "
        "goal, heading for the centre), and *steering*, the same without inertia. Both fitted by "
        f"forcefit.nonlinear.fit_herder with a smooth gate of width {config.width} m, the threshold's range "
        "the spread's own range in the data. Phase agreement: the fitted hard gate's collect/drive label "
        "against the simulator's phase at every recorded step.",
        "",
        markdown_table(shown),
        "",
        f"Exponent of the fitted thresholds against N: **{exponents['full'][0]:.4f}** (full), "
        f"{exponents['steering'][0]:.4f} (steering); the dog's: 2/3 = 0.6667.",
        "",
    ]
    if "threshold" in figures:
        lines += [f"![threshold against N]({figures['threshold'].name})", ""]
    lines += [
        f"![phase over an episode]({figures['phase'].name})",
        "",
        f"## Closing the loop ({config.eval_episodes} held-out episodes per N, seed {config.eval_seed}, 500 steps)",
        "",
        "Each fitted model with hard gates drives the dog (dogsim.fitted.FittedDog; no stop rule: the models "
        "have none). The dog's headings slow down at their point (the fitted arrival distance `arrive`, a "
        "smooth form of the heuristic's min(speed, distance to the point)); "
        f"{summary['bc_policy']}, evaluated on the same episodes.",
        "",
        markdown_table(success),
        "",
        f"![success]({figures['success'].name})",
        "",
        "## The synthetic stallion",
        "",
        "Library with the switch on the stallion's distance from the rearmost mare (drive behind the "
        "centre when far, chase the laggard when close). Behind relative to the push direction, known in "
        "the synthetic truth (each instance rotated so that it points along +x, the goal far along +x); "
        "the last row: behind relative to the harem's own direction of motion instead (no goal). Truth: "
        "chase distance 12 BL, behind 2 BL.",
        "",
        markdown_table(stallion),
        "",
        markdown_table(STRATEGIES),
        "",
    ]
    lines += ["## Reaction delays", "", delays, ""]
    return "\n".join(lines)


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """Rows of the combined report: thresholds, exponent, phase agreement, success, stallion."""
    sizes = sorted(int(k) for k in summary if k.isdigit())
    rows = [
        ("herder: dog's fitted switch threshold / f_N", "f_N = r_a N^(2/3) (§2.2)",
         ", ".join(f"N={n}: {summary[str(n)]['threshold'] / summary[str(n)]['threshold_expected']:.3f}"
                   for n in sizes)),
        ("herder: exponent of the fitted thresholds", "2/3", f"{summary['threshold_exponent']:.3f}"),
        ("herder: gate agrees with the simulator's phase", "—",
         ", ".join(f"N={n}: {summary[str(n)]['phase_agreement']:.3f}" for n in sizes)),
        ("herder: success fitted dog (full) / heuristic / BC", "—",
         ", ".join(f"N={n}: {summary[str(n)]['fitted_dog_success']:.2f}/{summary[str(n)]['heuristic_success']:.2f}/"
                   f"{summary[str(n)]['bc_success']:.2f}" for n in sizes)),
        ("herder: stallion chase distance, behind (true 12, 2 BL)", "—",
         f"{summary['stallion']['chase_distance']:.2f}, {summary['stallion']['behind']:.2f}"),
    ]
    return rows


#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    HerderConfig, run, headline_rows,
    description="The herder's rules (collect/drive switch, offsets) fitted to the heuristic dog and the "
    "synthetic stallion, and the fitted dog in the simulator.",
)
main = STUDY.main
reproduce = STUDY.reproduce

__all__ = ["LIBRARIES", "STUDY", "HerderConfig", "fit_dog", "fit_stallion", "headline_rows", "main", "reproduce",
           "run"]
