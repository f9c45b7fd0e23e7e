"""Shepherding beyond the thesis (section 5.2): large flocks, several dogs, limited vision.

::

    python -m studies.large_flocks [--out DIR] [--quick] [--sizes 25 100 200 500 1000 2000]
                                   [--episodes 16] [--seed 0] [--start-density 0.04]
                                   [--dogs 1 2 3 4 6 8] [--radii 10 20 40 80]
                                   [--vision-sizes 25 100] [--quiet]

Three questions the thesis leaves open (section 5.2), answered on the same seeded episodes
(seed 0, episodes 0..n-1 of :func:`dogsim.runner.run`):

1. **Large flocks and several dogs.** For every flock size N the episodes run under six
   strategies: one heuristic dog (:class:`dogsim.shepherd.HeuristicDog`), one dog that gathers
   the flock cluster by cluster (:class:`dogsim.shepherd.ClusterDog`, the thesis's reference
   [19] for N > 200), and k = 2 and 4 dogs each running the heuristic on its own (``naive_k``)
   or cooperating (:class:`dogsim.shepherd.CooperativeDogs`, ``cooperative_k``). The start
   square grows with N (``--start-density``: at most 0.04 sheep per square metre, so 225 sheep
   or fewer start in the thesis's 75 m square and 2000 in a 224 m one). An episode runs for 500
   steps, or 2000 for N >= 500; its success (the flock's centre within 10 m of the goal) and
   steps are counted within that limit and within 500.
2. **Dogs needed.** The smallest number of cooperative dogs (of ``--dogs``; one cooperative dog
   is the heuristic dog) that succeeds in at least 90 % of the episodes at each N.
3. **Limited vision.** One heuristic dog that sees only the sheep within a vision radius
   (``--radii``, and unlimited) at N = 25 and 100 (``--vision-sizes``): it herds what it sees and
   searches when it sees nothing (:func:`dogsim.shepherd.search_targets`).

Files in ``--out`` (default ``results/large_flocks``):

=========================  ===============================================================
``strategies.csv``         one row per (strategy, N): success within the limit and within
                           500 steps, Wilson interval, median steps
``dogs_needed.csv``        success of 1..k cooperative dogs per N, and the smallest k >= 90 %
``vision.csv``             success per vision radius and N
``strategies.png``         success and median steps against N per strategy
``dogs_needed.png``        the dogs needed against N
``vision.png``             success against the vision radius
``<strategy>.gif``         one episode of each strategy (N = ``--animate-size``)
``summary.json``           ``success`` and ``median_steps`` per strategy and N, ``dogs_needed``,
                           ``vision``
``report.md``              the tables, the figures and the animations
``cells/``                 one (strategy, dogs, N, vision) per file, reused by a rerun
=========================  ===============================================================
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dogsim.env import HerdingConfig
from dogsim.evaluate import wilson_interval
from dogsim.flock import FlockParams
from dogsim.render import animate_episode
from dogsim.runner import run as run_episodes
from dogsim.shepherd import ClusterDog, CooperativeDogs, HeuristicDog
from studies._common import (
    Result,
    StudyConfig,
    StudyDefinition,
    at_most,
    episodes_cell,
    finish,
    non_negative_int,
    positive_int,
    positive_ints,
    positive_number,
    positive_numbers,
    run_cells,
    setting,
    start,
)

#: the strategies of the study: name -> (controller factory, number of dogs)
STRATEGIES: dict[str, tuple[Any, int]] = {
    "heuristic": (HeuristicDog, 1),
    "clusters": (ClusterDog, 1),
    "naive_2": (HeuristicDog, 2),
    "naive_4": (HeuristicDog, 4),
    "cooperative_2": (CooperativeDogs, 2),
    "cooperative_4": (CooperativeDogs, 4),
}
#: the success rate that counts as "enough dogs"
ENOUGH = 0.9


@dataclass(frozen=True)
class LargeFlocksConfig(StudyConfig):
    """Settings of the large-flocks study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    flock_sizes : tuple of int, default (25, 100, 200, 500, 1000, 2000)
        Numbers of sheep N; quick mode runs (25, 200).
    n_episodes : int, default 16
        Seeded episodes per cell; quick mode at most 4.
    seed : int, default 0
    start_density : float, default 0.04
        The start square grows with N to hold the flock at most this dense (sheep per m^2).
    short_limit, long_limit, long_from : int, default 500, 2000, 500
        Episodes run ``short_limit`` steps, or ``long_limit`` for N >= ``long_from``.
    dog_counts : tuple of int, default (1, 2, 3, 4, 6, 8)
        Numbers of cooperative dogs tried for the dogs needed; quick mode (1, 2, 4).
    vision_radii : tuple of float, default (10, 20, 40, 80)
        Vision radii of the limited-vision dog (beside unlimited vision).
    vision_sizes : tuple of int, default (25, 100)
        Flock sizes of the vision sweep; quick mode (25,).
    animate_size : int, default 100
        Flock size of the one animated episode per strategy (0: none).
    out, quick, n_jobs, verbose
        As in :class:`~studies._common.StudyConfig` (``out`` default ``results/large_flocks``).
    """

    study: ClassVar[str] = "large_flocks"

    flock_sizes: tuple[int, ...] = setting(
        (25, 100, 200, 500, 1000, 2000), option="--sizes", metavar="N", check=positive_ints, quick=(25, 200),
        help="flock sizes N",
    )
    n_episodes: int = setting(16, option="--episodes", quick=at_most(4), check=positive_int,
                              help="seeded episodes per cell")
    seed: int = setting(0, check=non_negative_int, help="root seed of the episodes")
    start_density: float = setting(0.04, check=positive_number,
                                   help="the start square grows with N to hold at most this many sheep per m^2")
    short_limit: int = setting(500, check=positive_int, help="time limit of an episode (steps)")
    long_limit: int = setting(2000, check=positive_int, help="time limit for N >= --long-from")
    long_from: int = setting(500, check=positive_int, help="flock size from which episodes get --long-limit")
    dog_counts: tuple[int, ...] = setting(
        (1, 2, 3, 4, 6, 8), option="--dogs", metavar="K", check=positive_ints, quick=(1, 2, 4),
        help="numbers of cooperative dogs tried for the dogs needed",
    )
    vision_radii: tuple[float, ...] = setting(
        (10.0, 20.0, 40.0, 80.0), option="--radii", metavar="R", check=positive_numbers,
        help="vision radii of the limited-vision dog (unlimited vision is added)",
    )
    vision_sizes: tuple[int, ...] = setting(
        (25, 100), metavar="N", check=positive_ints, quick=(25,), help="flock sizes of the vision sweep"
    )
    animate_size: int = setting(100, check=non_negative_int, quick=25,
                                help="flock size of the animated episode per strategy (0: none)")

    def limit(self, n_sheep: int) -> int:
        """The time limit of an episode of ``n_sheep`` sheep."""
        return self.long_limit if n_sheep >= self.long_from else self.short_limit

    def task(self, n_dogs: int = 1, vision: float | None = None, n_sheep: int = 25) -> HerdingConfig:
        """The herding task of a cell."""
        return HerdingConfig(
            flock=FlockParams(start_density=self.start_density), n_dogs=n_dogs, vision_radius=vision,
            max_steps=self.limit(n_sheep),
        )


def _controller(name: str) -> Any:
    return STRATEGIES[name][0]() if name in STRATEGIES else CooperativeDogs()


def _cell(config: LargeFlocksConfig, name: str, n_dogs: int, n_sheep: int, vision: float | None,
          cells: Path) -> dict[str, Any]:
    """One strategy's episodes at one flock size (and vision radius): from the cache, or run."""
    task = config.task(n_dogs, vision, n_sheep)
    controller = _controller(name)
    key = {
        "strategy": name, "controller": repr(controller), "n_dogs": n_dogs, "n_sheep": n_sheep,
        "vision_radius": vision, "n_episodes": config.n_episodes, "seed": config.seed, "task": task.to_dict(),
    }
    sight = "all" if vision is None else f"{vision:g}"
    path = cells / f"{name}_k{n_dogs}_n{n_sheep}_v{sight}_e{config.n_episodes}_s{config.seed}_t{task.max_steps}.json"
    return episodes_cell(path, key, controller, n_sheep, config.n_episodes, config.seed, task, config.log,
                         f"{name} N={n_sheep}")


def _rate(cell: dict[str, Any], limit: int) -> tuple[int, int, float, float]:
    success = np.asarray(cell["success"], bool) & (np.asarray(cell["steps"]) <= limit)
    steps = np.asarray(cell["steps"])[success]
    k = int(success.sum())
    return k, success.size, k / success.size, float(np.median(steps)) if k else math.nan


def strategy_table(cells: dict[tuple[str, int], dict[str, Any]], config: LargeFlocksConfig) -> pd.DataFrame:
    """One row per (strategy, N): success within the cell's limit and within ``short_limit``."""
    rows = []
    for (name, n_sheep), cell in cells.items():
        limit = config.limit(n_sheep)
        k, n, rate, median = _rate(cell, limit)
        low, high = wilson_interval(k, n)
        _, _, short_rate, short_median = _rate(cell, config.short_limit)
        rows.append({
            "strategy": name, "n_dogs": STRATEGIES[name][1], "n_sheep": n_sheep, "time_limit": limit,
            "successes": k, "n_episodes": n, "success_rate": rate, "ci95_low": low, "ci95_high": high,
            "median_steps": median, f"success_within_{config.short_limit}": short_rate,
            f"median_steps_within_{config.short_limit}": short_median,
        })
    return pd.DataFrame(rows)


def dogs_table(cells: dict[tuple[int, int], dict[str, Any]], config: LargeFlocksConfig) -> pd.DataFrame:
    """Success of k cooperative dogs per N (one cooperative dog is the heuristic dog)."""
    rows = []
    for (k, n_sheep), cell in sorted(cells.items(), key=lambda item: (item[0][1], item[0][0])):
        hits, n, rate, median = _rate(cell, config.limit(n_sheep))
        rows.append({"n_sheep": n_sheep, "n_dogs": k, "successes": hits, "n_episodes": n, "success_rate": rate,
                     "median_steps": median})
    return pd.DataFrame(rows)


def dogs_needed(table: pd.DataFrame) -> dict[str, int | None]:
    """The smallest number of dogs with success >= 90 % at each N (None if none tried reaches it)."""
    needed: dict[str, int | None] = {}
    for n_sheep, rows in table.groupby("n_sheep"):
        enough = rows[rows["success_rate"] >= ENOUGH]
        needed[str(int(n_sheep))] = int(enough["n_dogs"].min()) if len(enough) else None
    return needed


def vision_table(cells: dict[tuple[float | None, int], dict[str, Any]], config: LargeFlocksConfig) -> pd.DataFrame:
    """Success of the limited-vision dog per radius (None: unlimited) and N."""
    rows = []
    for (radius, n_sheep), cell in cells.items():
        hits, n, rate, median = _rate(cell, config.limit(n_sheep))
        rows.append({"vision_radius": "unlimited" if radius is None else radius, "n_sheep": n_sheep,
                     "successes": hits, "n_episodes": n, "success_rate": rate, "median_steps": median})
    return pd.DataFrame(rows)


def _nan_none(value: float) -> float | None:
    return None if math.isnan(value) else value


def figures(strategies: pd.DataFrame, dogs: pd.DataFrame, needed: dict[str, int | None],
            vision: pd.DataFrame) -> dict[str, Figure]:
    """The study's three figures: strategies, dogs needed, vision."""
    out = {}
    figure = Figure(figsize=(11, 4))
    left, right = figure.subplots(1, 2)
    for name, rows in strategies.groupby("strategy", sort=False):
        rows = rows.sort_values("n_sheep")
        left.plot(rows["n_sheep"], rows["success_rate"], marker="o", label=name)
        right.plot(rows["n_sheep"], rows["median_steps"], marker="s", label=name)
    for ax in (left, right):
        ax.set_xscale("log")
        ax.set_xlabel("number of sheep N")
    left.set_ylabel("success rate")
    left.set_ylim(-0.02, 1.02)
    left.set_title("success within the limit (500; 2000 for large N)")
    right.set_ylabel("median steps (successful episodes)")
    right.set_title("steps to the goal")
    left.legend(fontsize=8)
    figure.tight_layout()
    out["strategies"] = figure

    figure = Figure(figsize=(10, 4))
    left, right = figure.subplots(1, 2)
    for k, rows in dogs.groupby("n_dogs"):
        rows = rows.sort_values("n_sheep")
        left.plot(rows["n_sheep"], rows["success_rate"], marker="o", label=f"{k} dog{'s' if k > 1 else ''}")
    left.axhline(ENOUGH, color="grey", lw=0.8, ls="--")
    left.set_xscale("log")
    left.set_xlabel("number of sheep N")
    left.set_ylabel("success rate (cooperative dogs)")
    left.legend(fontsize=8)
    sizes = [int(n) for n in needed]
    values = [np.nan if needed[str(n)] is None else needed[str(n)] for n in sizes]
    right.plot(sizes, values, marker="o")
    right.set_xscale("log")
    right.set_xlabel("number of sheep N")
    right.set_ylabel(f"dogs needed for {ENOUGH:.0%} success")
    right.set_title("missing point: no number of dogs tried was enough")
    figure.tight_layout()
    out["dogs_needed"] = figure

    figure = Figure(figsize=(5, 4))
    ax = figure.subplots()
    for n_sheep, rows in vision.groupby("n_sheep"):
        labels = [str(r) for r in rows["vision_radius"]]
        ax.plot(labels, rows["success_rate"], marker="o", label=f"N = {n_sheep}")
    ax.set_xlabel("vision radius (m)")
    ax.set_ylabel("success rate (one heuristic dog)")
    ax.set_ylim(-0.02, 1.02)
    ax.legend()
    figure.tight_layout()
    out["vision"] = figure
    return out


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _markdown(config: LargeFlocksConfig, strategies: pd.DataFrame, dogs: pd.DataFrame,
              needed: dict[str, int | None], vision: pd.DataFrame, gifs: dict[str, str]) -> str:
    short = config.short_limit
    lines = [
        "# Large flocks, several dogs, limited vision",
        "",
        f"{config.n_episodes} seeded episodes per cell (seed {config.seed}); the start square grows with N to "
        f"hold at most {config.start_density:g} sheep per square metre; episodes run {short} steps, or "
        f"{config.long_limit} for N >= {config.long_from}. Success: the flock's centre of mass within 10 m of the "
        "goal. Median steps over the successful episodes.",
        "",
        "## Strategies",
        "",
        f"| strategy | N | limit | success | 95 % interval | median steps | success within {short} |",
        "|---|---:|---:|---:|---|---:|---:|",
    ]
    for row in strategies.itertuples(index=False):
        r = row._asdict()
        lines.append(
            f"| {r['strategy']} | {r['n_sheep']} | {r['time_limit']} | {r['successes']}/{r['n_episodes']} | "
            f"{r['ci95_low']:.2f}-{r['ci95_high']:.2f} | {_fmt(r['median_steps'], 0)} | "
            f"{_fmt(r[f'success_within_{short}'])} |"
        )
    lines += ["", "![strategies](strategies.png)", "", "## Dogs needed", "",
              f"The smallest number of cooperative dogs (of {list(config.dog_counts)}) with at least "
              f"{ENOUGH:.0%} success; one cooperative dog is the heuristic dog.", "",
              "| N | " + " | ".join(f"{k} dogs" for k in config.dog_counts) + " | dogs needed |",
              "|---:|" + "---:|" * (len(config.dog_counts) + 1)]
    for n_sheep, rows in dogs.groupby("n_sheep"):
        rates = {int(r.n_dogs): r.success_rate for r in rows.itertuples()}
        lines.append(f"| {n_sheep} | " + " | ".join(_fmt(rates.get(k)) for k in config.dog_counts)
                     + f" | {_fmt(needed[str(int(n_sheep))])} |")
    lines += ["", "![dogs needed](dogs_needed.png)", "", "## Limited vision", "",
              "One heuristic dog that sees only the sheep within the vision radius; it searches round the "
              "centre of the start square when it sees none.", "",
              "| vision radius | " + " | ".join(f"N = {n}" for n in config.vision_sizes) + " |",
              "|---:|" + "---:|" * len(config.vision_sizes)]
    for radius, rows in vision.groupby("vision_radius", sort=False):
        rates = {int(r.n_sheep): r.success_rate for r in rows.itertuples()}
        lines.append(f"| {radius} | " + " | ".join(_fmt(rates.get(n)) for n in config.vision_sizes) + " |")
    lines += ["", "![vision](vision.png)", ""]
    if gifs:
        lines += ["## One episode of each strategy", ""]
        for name, file in gifs.items():
            lines += [f"**{name}** (N = {config.animate_size})", "", f"![{name}]({file})", ""]
    return "\n".join(lines)


def _animate(config: LargeFlocksConfig, out: Path) -> dict[str, str]:
    """One episode (episode 0) of every strategy at ``animate_size`` sheep, as a GIF."""
    gifs: dict[str, str] = {}
    if config.animate_size == 0:
        return gifs
    n = config.animate_size
    for name, (factory, n_dogs) in STRATEGIES.items():
        path = out / f"{name}.gif"
        task = config.task(n_dogs, None, n)
        result = run_episodes(factory(), n, 1, config.seed, config=task, record=True)
        recording = result.recording
        recording.dog = recording.dogs[:, :, 0] if n_dogs == 1 else recording.dogs
        animate_episode(recording, path, 0, task, every=10, title=name)
        gifs[name] = path.name
    return gifs


def run(config: LargeFlocksConfig | None = None) -> Result:
    """Run the study (see the module docstring) and write its files.

    Returns
    -------
    Result
        Tables ``"strategies"``, ``"dogs_needed"``, ``"vision"``; their figures.
    """
    config, out, clock = start(LargeFlocksConfig, config)
    cells_dir = out / "cells"
    sizes = [int(n) for n in config.flock_sizes]
    config.log(f"flock sizes {sizes}, {config.n_episodes} episodes, seed {config.seed}")
    jobs: dict[tuple[str, int, int, float | None], tuple[Any, ...]] = {}
    for name, (_, k) in STRATEGIES.items():
        for n in sizes:
            jobs[(name, k, n, None)] = (config, name, k, n, None, cells_dir)
    for k in config.dog_counts:
        for n in sizes:
            name = "heuristic" if k == 1 else f"cooperative_{k}"
            jobs.setdefault((name, k, n, None), (config, name, k, n, None, cells_dir))
    for radius in (*config.vision_radii, None):
        for n in config.vision_sizes:
            jobs.setdefault(("heuristic", 1, int(n), radius), (config, "heuristic", 1, int(n), radius, cells_dir))
    # the largest flocks first, so that the workers finish together
    order = sorted(jobs, key=lambda key: -key[2] * key[1])
    records = run_cells(
        "large_flocks", _cell, [jobs[key] for key in order], config.n_jobs, config.verbose, "cells",
        lambda cell: f"{cell['key']['strategy']} N={cell['key']['n_sheep']} vision={cell['key']['vision_radius']}: "
        f"{sum(cell['success'])}/{len(cell['success'])}",
    )
    done = dict(zip(order, records, strict=True))
    strategies = strategy_table({(name, n): done[(name, k, n, None)] for name, (_, k) in STRATEGIES.items()
                                 for n in sizes}, config)
    dogs = dogs_table({(k, n): done[("heuristic" if k == 1 else f"cooperative_{k}", k, n, None)]
                       for k in config.dog_counts for n in sizes}, config)
    needed = dogs_needed(dogs)
    vision = vision_table({(radius, int(n)): done[("heuristic", 1, int(n), radius)]
                           for radius in (*config.vision_radii, None) for n in config.vision_sizes}, config)
    strategies.to_csv(out / "strategies.csv", index=False)
    dogs.to_csv(out / "dogs_needed.csv", index=False)
    vision.to_csv(out / "vision.csv", index=False)
    paths = {}
    for name, figure in figures(strategies, dogs, needed, vision).items():
        paths[name] = out / f"{name}.png"
        figure.savefig(paths[name], dpi=110)
    gifs = _animate(config, out)
    seconds = clock()
    summary = {
        "config": config.record(),
        "task": config.task().to_dict(),
        "strategies": {name: {"controller": repr(_controller(name)), "n_dogs": k} for name, (_, k) in STRATEGIES.items()},
        "success": {name: {str(r.n_sheep): r.success_rate for r in rows.itertuples()}
                    for name, rows in strategies.groupby("strategy", sort=False)},
        "median_steps": {name: {str(r.n_sheep): _nan_none(r.median_steps) for r in rows.itertuples()}
                         for name, rows in strategies.groupby("strategy", sort=False)},
        f"success_within_{config.short_limit}": {
            name: {str(r.n_sheep): getattr(r, f"success_within_{config.short_limit}") for r in rows.itertuples()}
            for name, rows in strategies.groupby("strategy", sort=False)
        },
        "time_limit": {str(n): config.limit(n) for n in sizes},
        "dogs_success": {str(k): {str(r.n_sheep): r.success_rate for r in rows.itertuples()}
                         for k, rows in dogs.groupby("n_dogs")},
        "dogs_needed": needed,
        "vision": {str(radius): {str(r.n_sheep): r.success_rate for r in rows.itertuples()}
                   for radius, rows in vision.groupby("vision_radius", sort=False)},
        "seconds": seconds,
    }
    report = _markdown(config, strategies, dogs, needed, vision, gifs)
    return finish(
        Result(config, out, {"strategies": strategies, "dogs_needed": dogs, "vision": vision}, paths, seconds=seconds),
        summary, report, shown=[strategies.to_string(index=False, float_format=lambda v: f"{v:.3f}")],
    )


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's rows: the strategies at the largest N, the dogs needed, vision 20."""
    sizes = sorted(summary["success"]["heuristic"], key=int)
    largest = sizes[-1]
    strategies = ", ".join(
        f"{name} {summary['success'][name][largest]:.2f}" for name in summary["success"]
    )
    needed = ", ".join(f"N={n}: {k if k is not None else '>max'}" for n, k in summary["dogs_needed"].items())
    vision = summary["vision"]
    seen = ", ".join(f"r={radius}: " + ", ".join(f"N={n} {v:.2f}" for n, v in rates.items())
                     for radius, rates in vision.items() if radius in ("20.0", "unlimited"))
    return [
        (f"success at N={largest} by strategy", "one dog breaks for N > 200 (§5.2)", strategies),
        ("cooperative dogs needed for 90 % success", "not studied (§5.2)", needed),
        ("one dog with limited vision (radius 20 m)", "not studied (§5.2)", seen),
    ]


#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    LargeFlocksConfig, run, headline_rows,
    description="Large flocks, several dogs (naive and cooperative) and limited vision.",
)
main = STUDY.main
reproduce = STUDY.reproduce

__all__ = [
    "STRATEGIES",
    "STUDY",
    "LargeFlocksConfig",
    "dogs_needed",
    "dogs_table",
    "headline_rows",
    "main",
    "reproduce",
    "run",
    "strategy_table",
    "vision_table",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
