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

from dogsim.env import HerdingConfig
from dogsim.evaluate import wilson_interval
from dogsim.runner import run as run_episodes
from dogsim.shepherd import HeuristicDog
from studies._common import log, read_cell, run_cells, write_json_atomically, write_summary

#: the flock sizes of the thesis's generalisation experiments (section 3.4.1)
THESIS_SIZES = (5, 25, 50, 100, 150)


@dataclass(frozen=True)
class HeuristicConfig:
    """Settings of the heuristic study.

    Parameters
    ----------
    out : str or Path, default "results/heuristic"
        Directory for the table, figure and summary (created).
    flock_sizes : tuple of int, default (5, 25, 50, 100, 150)
    n_episodes : int, default 125
    seed : int, default 0
    time_limits : tuple of int, default (500, 1500)
        Success is counted within each; the episodes run to the longest.
    quick : bool, default False
        At most 25 episodes per flock size, for tests and demonstrations.
    n_jobs : int, default 1
        joblib workers over the flock sizes (the results do not depend on it).
    verbose : bool, default True
        Print progress.
    """

    out: str | Path = "results/heuristic"
    flock_sizes: tuple[int, ...] = THESIS_SIZES
    n_episodes: int = 125
    seed: int = 0
    time_limits: tuple[int, ...] = (500, 1500)
    quick: bool = False
    n_jobs: int = 1
    verbose: bool = True

    def effective(self) -> HeuristicConfig:
        """The settings actually run (``quick`` applied), checked."""
        self.validate()
        if not self.quick:
            return self
        return replace(self, n_episodes=min(self.n_episodes, 25), quick=False)

    def validate(self) -> None:
        """Raise ValueError naming the setting that is out of range."""
        for name, values in (("flock_sizes", self.flock_sizes), ("time_limits", self.time_limits)):
            if not values or any(isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1 for v in values):
                raise ValueError(f"{name} must be a non-empty sequence of positive integers, got {values!r}")
        if isinstance(self.n_episodes, bool) or not isinstance(self.n_episodes, int) or self.n_episodes < 1:
            raise ValueError(f"n_episodes must be a positive integer, got {self.n_episodes!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if isinstance(self.n_jobs, bool) or not isinstance(self.n_jobs, int) or self.n_jobs == 0:
            raise ValueError(f"n_jobs must be a non-zero integer, got {self.n_jobs!r}")


@dataclass
class HeuristicResult:
    """What :func:`run` produced.

    Attributes
    ----------
    config : HeuristicConfig
        The settings run (``quick`` applied).
    out : Path
    tables : dict of str to DataFrame
        ``"success"``: one row per (n_sheep, time_limit).
    figures : dict of str to Path
    summary : dict
        The content of ``summary.json``.
    seconds : float
    """

    config: HeuristicConfig
    out: Path
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Path] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0


def _log(config: HeuristicConfig, message: str) -> None:
    log("heuristic", config.verbose, message)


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
    stored = read_cell(path, key)
    if stored is not None:
        return {**stored, "cached": True}
    started = time.perf_counter()
    last = [started]

    def progress(step: int, running: int) -> None:
        now = time.perf_counter()
        if now - last[0] > 5.0:
            last[0] = now
            _log(config, f"N={n_sheep}: step {step}/{horizon}, {running} episodes still running")

    result = run_episodes(HeuristicDog(), n_sheep, config.n_episodes, config.seed, config=task, progress=progress)
    cell = {
        "key": key,
        "success": [bool(s) for s in result.success],
        "steps": [int(s) for s in result.steps],
        "seconds": time.perf_counter() - started,
    }
    write_json_atomically(path, cell)
    return {**cell, "cached": False}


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


def run(config: HeuristicConfig | None = None) -> HeuristicResult:
    """Run the study (see the module docstring) and write its files.

    Returns
    -------
    HeuristicResult
    """
    started = time.perf_counter()
    config = (HeuristicConfig() if config is None else config).effective()
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    _log(config, f"flock sizes {list(config.flock_sizes)}, {config.n_episodes} episodes, seed {config.seed}")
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
    seconds = time.perf_counter() - started
    summary = {
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(config).items()},
        "task": HerdingConfig(max_steps=max(config.time_limits)).to_dict(),
        "interval": "95% Wilson score",
        "median_steps": "over the successful episodes",
        "rows": json.loads(table.to_json(orient="records")),
        "seconds": seconds,
        "episode_seconds": {str(n): cells[n]["seconds"] for n in cells},
    }
    write_summary(out, summary)
    (out / "report.md").write_text(_markdown(table, figure_path.name, config))
    if config.verbose:
        print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    _log(config, f"done in {seconds:.1f} s; files in {out}")
    return HeuristicResult(config, out, {"success": table}, {"success": figure_path}, summary, seconds)


def reproduce(out: Path, quick: bool = False, n_jobs: int = 1, verbose: bool = True) -> HeuristicResult:
    """The study as ``python -m studies reproduce`` runs it, into ``out / "heuristic"``."""
    return run(HeuristicConfig(out=Path(out) / "heuristic", quick=quick, n_jobs=n_jobs, verbose=verbose))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m studies.heuristic",
        description="Success rate and steps to goal of the heuristic dog across flock sizes.",
    )
    parser.add_argument("--out", default="results/heuristic", metavar="DIR")
    parser.add_argument("--quick", action="store_true", help="at most 25 episodes per flock size")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(THESIS_SIZES), metavar="N")
    parser.add_argument("--episodes", type=int, default=125)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--limits", type=int, nargs="+", default=[500, 1500], metavar="STEPS")
    parser.add_argument("--n-jobs", type=int, default=1, help="joblib workers over the flock sizes (1)")
    parser.add_argument("--quiet", action="store_true", help="do not print progress")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 on refused input)."""
    args = build_parser().parse_args(argv)
    config = HeuristicConfig(
        out=args.out,
        flock_sizes=tuple(args.sizes),
        n_episodes=args.episodes,
        seed=args.seed,
        time_limits=tuple(args.limits),
        quick=args.quick,
        n_jobs=args.n_jobs,
        verbose=not args.quiet,
    )
    try:
        run(config)
    except ValueError as error:
        print(f"studies.heuristic: error: {error}", file=sys.stderr)
        return 2
    return 0


__all__ = [
    "THESIS_SIZES",
    "HeuristicConfig",
    "HeuristicResult",
    "build_parser",
    "main",
    "reproduce",
    "run",
    "success_figure",
    "success_table",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
