"""The heuristic dog (Strömbom et al. 2014; thesis section 2.2) across flock sizes.

::

    python -m studies.heuristic [--out DIR] [--quick] [--sizes 5 25 50 100 150] [--episodes 125]
                                [--seed 0] [--limits 500 1500] [--quiet]

For every flock size N the study runs the same seeded episodes (125, seed 0: episodes 0..124 of
:func:`dogsim.runner.run`) once under :class:`dogsim.shepherd.HeuristicDog`, up to the longest
time limit, and reports the success rate within each limit (the thesis's 500 steps, and 1500)
with 95 % Wilson intervals, and the median steps of the successful episodes. An episode that
succeeds within 1500 steps passes through exactly the same states in its first 500 steps as
when it is stopped at 500, so one run gives every limit.

Files in ``--out`` (default ``results/heuristic``):

=========================  ===============================================================
``success.csv``            one row per (N, time limit): successes, rate, Wilson interval,
                           median and quartiles of steps to the goal
``success.png``            success rate vs N with 95 % Wilson intervals; median steps vs N
``summary.json``           the configuration, the rows, and the run time
``report.md``              the table and the figure
``cells/``                 one finished flock size per file; a rerun with the same settings
                           reuses them (delete the directory to recompute)
=========================  ===============================================================

Reference: Strömbom et al. report that with attraction to the global centre the heuristic
always succeeds given enough time; the thesis (section 3.4.1, Fig. 3.4) compares its learned dog
with the phenomenological model for 5 to 150 sheep within 500 steps, without printing the
model's own rates.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dogsim.env import HerdingConfig
from dogsim.evaluate import wilson_interval
from dogsim.shepherd import HeuristicDog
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
    run_cells,
    setting,
    start,
)

#: the flock sizes of the thesis's generalisation experiments (section 3.4.1)
THESIS_SIZES = (5, 25, 50, 100, 150)


@dataclass(frozen=True)
class HeuristicConfig(StudyConfig):
    """Settings of the heuristic study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    flock_sizes : tuple of int, default (5, 25, 50, 100, 150)
        Numbers of sheep N, one cell each (``--sizes``).
    n_episodes : int, default 125
        Seeded episodes per flock size; quick mode runs at most 25 (``--episodes``).
    seed : int, default 0
        Root seed of the episodes.
    time_limits : tuple of int, default (500, 1500)
        Success is counted within each; the episodes run to the longest (``--limits``).
    out, quick, n_jobs, verbose
        As in :class:`~studies._common.StudyConfig` (``out`` default ``results/heuristic``);
        the ``n_jobs`` workers run the flock sizes.
    """

    study: ClassVar[str] = "heuristic"

    flock_sizes: tuple[int, ...] = setting(
        THESIS_SIZES, option="--sizes", metavar="N", check=positive_ints, help="flock sizes N, one cell each"
    )
    n_episodes: int = setting(
        125, option="--episodes", quick=at_most(25), check=positive_int, help="seeded episodes per flock size"
    )
    seed: int = setting(0, check=non_negative_int, help="root seed of the episodes")
    time_limits: tuple[int, ...] = setting(
        (500, 1500), option="--limits", metavar="STEPS", check=positive_ints,
        help="success is counted within each time limit; the episodes run to the longest",
    )


def _cell(config: HeuristicConfig, n_sheep: int, cells: Path) -> dict[str, Any]:
    """The episodes of one flock size: from the cache, or run and cached."""
    horizon = max(config.time_limits)
    task = HerdingConfig(max_steps=horizon)
    key = {
        "n_sheep": n_sheep,
        "n_episodes": config.n_episodes,
        "seed": config.seed,
        "max_steps": horizon,
        "policy": repr(HeuristicDog()),
        "task": task.to_dict(),
    }
    path = cells / f"n{n_sheep}_e{config.n_episodes}_s{config.seed}_t{horizon}.json"
    return episodes_cell(path, key, HeuristicDog(), n_sheep, config.n_episodes, config.seed, task, config.log,
                         f"N={n_sheep}")


def success_table(cells: dict[int, dict[str, Any]], time_limits: Sequence[int]) -> pd.DataFrame:
    """One row per (n_sheep, time_limit) from the cells' success flags and steps."""
    rows = []
    for n_sheep, cell in sorted(cells.items()):
        success = np.asarray(cell["success"], dtype=bool)
        steps = np.asarray(cell["steps"])
        for limit in sorted(time_limits):
            within = success & (steps <= limit)
            k = int(within.sum())
            low, high = wilson_interval(k, within.size)
            done = steps[within]
            rows.append(
                {
                    "n_sheep": n_sheep,
                    "time_limit": limit,
                    "n_episodes": int(within.size),
                    "successes": k,
                    "success_rate": k / within.size,
                    "ci95_low": low,
                    "ci95_high": high,
                    "median_steps": float(np.median(done)) if k else math.nan,
                    "steps_q25": float(np.percentile(done, 25)) if k else math.nan,
                    "steps_q75": float(np.percentile(done, 75)) if k else math.nan,
                }
            )
    return pd.DataFrame(rows)


def success_figure(table: pd.DataFrame) -> Figure:
    """Success rate vs N with Wilson intervals (left) and median steps to the goal (right)."""
    figure = Figure(figsize=(10, 4))
    left, right = figure.subplots(1, 2)
    for k, (limit, rows) in enumerate(table.groupby("time_limit")):
        shift = (k - 0.5) * 0.8
        x = rows["n_sheep"].to_numpy() + shift
        rate = rows["success_rate"].to_numpy()
        error = np.clip(np.stack([rate - rows["ci95_low"].to_numpy(), rows["ci95_high"].to_numpy() - rate]), 0, None)
        left.errorbar(x, rate, yerr=error, marker="o", capsize=3, label=f"within {limit} steps")
        right.errorbar(
            rows["n_sheep"].to_numpy() + shift,
            rows["median_steps"].to_numpy(),
            yerr=np.stack(
                [
                    rows["median_steps"].to_numpy() - rows["steps_q25"].to_numpy(),
                    rows["steps_q75"].to_numpy() - rows["median_steps"].to_numpy(),
                ]
            ),
            marker="s",
            capsize=3,
            label=f"successes within {limit} steps",
        )
    left.set_xlabel("number of sheep N")
    left.set_ylabel("success rate (95% Wilson interval)")
    left.set_ylim(-0.02, 1.02)
    left.set_title("Heuristic dog: success rate")
    left.legend(loc="lower left")
    right.set_xlabel("number of sheep N")
    right.set_ylabel("steps to goal (median, quartiles)")
    right.set_title("Heuristic dog: steps to the goal")
    right.legend(loc="best")
    figure.tight_layout()
    return figure


def _markdown(table: pd.DataFrame, figure: str, config: HeuristicConfig) -> str:
    lines = [
        "# Heuristic dog across flock sizes",
        "",
        f"{config.n_episodes} episodes per flock size (seed {config.seed}), Strömbom sheep with the "
        "parameters of Strömbom et al. (2014), heuristic dog at speed 1.5. Success: the flock's centre of mass comes "
        "within 10 m of the goal (0, 0). Intervals: 95 % Wilson score. Steps: successful episodes only.",
        "",
        "| N | limit | successes | success rate | 95 % interval | median steps |",
        "|---:|---:|---:|---:|---|---:|",
    ]
    for row in table.itertuples():
        median = "n/a" if math.isnan(row.median_steps) else f"{row.median_steps:g}"
        lines.append(
            f"| {row.n_sheep} | {row.time_limit} | {row.successes}/{row.n_episodes} | "
            f"{row.success_rate:.3f} | {row.ci95_low:.3f}-{row.ci95_high:.3f} | {median} |"
        )
    longest = table[table["time_limit"] == table["time_limit"].max()]
    lines += [
        "",
        "Reference: Strömbom et al. (2014) report that with attraction to the global centre the "
        "heuristic always succeeds, given time; here the lowest success rate within "
        f"{int(longest['time_limit'].iloc[0])} steps over these flock sizes is "
        f"{longest['success_rate'].min():.3f}. The thesis (section 3.4.1, Fig. 3.4) compares its "
        "learned dog with the phenomenological model for 5 to 150 sheep within 500 steps, without "
        "printing the model's own rates.",
        "",
        f"![success rate and steps]({figure})",
        "",
    ]
    return "\n".join(lines)


def run(config: HeuristicConfig | None = None) -> Result:
    """Run the study (see the module docstring) and write its files.

    Returns
    -------
    Result
        Tables ``"success"`` (one row per flock size and time limit); figures ``"success"``.
    """
    config, out, clock = start(HeuristicConfig, config)
    config.log(f"flock sizes {list(config.flock_sizes)}, {config.n_episodes} episodes, seed {config.seed}")
    records = run_cells(
        "heuristic", _cell, [(config, int(n), out / "cells") for n in config.flock_sizes], config.n_jobs,
        config.verbose, "episodes per flock size",
        lambda cell: f"N={cell['key']['n_sheep']}: {sum(cell['success'])}/{len(cell['success'])} succeeded "
        f"within {cell['key']['max_steps']} steps",
    )
    cells = {int(n): cell for n, cell in zip(config.flock_sizes, records, strict=True)}
    table = success_table(cells, config.time_limits)
    table.to_csv(out / "success.csv", index=False)
    figure = success_figure(table)
    figure_path = out / "success.png"
    figure.savefig(figure_path, dpi=120)
    seconds = clock()
    summary = {
        "config": config.record(),
        "task": HerdingConfig(max_steps=max(config.time_limits)).to_dict(),
        "interval": "95% Wilson score",
        "median_steps": "over the successful episodes",
        "rows": json.loads(table.to_json(orient="records")),
        "seconds": seconds,
        "episode_seconds": {str(n): cells[n]["seconds"] for n in cells},
    }
    return finish(Result(config, out, {"success": table}, {"success": figure_path}, seconds=seconds), summary,
                  _markdown(table, figure_path.name, config),
                  shown=[table.to_string(index=False, float_format=lambda v: f"{v:.3f}")])


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's row: the success rates within the thesis's 500 steps (when run)."""
    limits = {r["time_limit"] for r in summary["rows"]}
    limit = 500 if 500 in limits else min(limits)
    rows = [r for r in summary["rows"] if r["time_limit"] == limit]
    ours = ", ".join(f"N={r['n_sheep']}: {r['success_rate']:.2f}" for r in rows)
    return [(f"heuristic dog, success within {limit} steps", "succeeds (Strömbom et al. 2014)", ours)]


#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    HeuristicConfig, run, headline_rows,
    description="Success rate and steps to goal of the heuristic dog across flock sizes.",
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = [
    "STUDY",
    "THESIS_SIZES",
    "HeuristicConfig",
    "headline_rows",
    "main",
    "reproduce",
    "run",
    "success_figure",
    "success_table",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
