"""Tiny studies for the tests of ``python -m studies reproduce`` (a few seconds each).

``REGISTRY`` replaces :data:`studies.reproduce.STUDIES` in the tests. With the environment
variable ``TINY_KILL_AFTER=k`` the process kills itself (SIGKILL, as ``kill -9`` would) right after
writing its k-th cell, which is an interruption at a known point.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

from studies import heuristic as heuristic_study
from studies import time_varying as time_varying_study
from studies.heuristic import HeuristicConfig
from studies.reproduce import Study
from studies.time_varying import TimeVaryingConfig

REGISTRY = {
    "heuristic": Study("tests.studies.tiny:heuristic", "a tiny heuristic sweep"),
    "time_varying": Study("tests.studies.tiny:time_varying", "a tiny change point"),
}


def _arm_kill() -> None:
    after = int(os.environ.get("TINY_KILL_AFTER", "0"))
    if after <= 0:
        return
    from studies import _common

    original = _common.write_json_atomically
    written = [0]

    def write_then_maybe_die(path, record, indent=None):
        original(path, record, indent)
        if Path(path).parent.name in ("cells", "cache"):
            written[0] += 1
            if written[0] >= after:
                os.kill(os.getpid(), signal.SIGKILL)

    from studies._common import cells  # the heuristic's cells are written by episodes_cell

    for module in (cells, heuristic_study, time_varying_study):
        if hasattr(module, "write_json_atomically"):
            module.write_json_atomically = write_then_maybe_die


_arm_kill()


def heuristic(out: Path, quick: bool, n_jobs: int, verbose: bool):
    return heuristic_study.run(
        HeuristicConfig(out=Path(out) / "heuristic", flock_sizes=(3, 4, 5, 6), n_episodes=4,
                        time_limits=(60, 120), n_jobs=n_jobs, verbose=verbose)
    )


def time_varying(out: Path, quick: bool, n_jobs: int, verbose: bool):
    return time_varying_study.run(
        TimeVaryingConfig(out=Path(out) / "time_varying", seeds=(0, 1), duration=6.0, change_at=3.0,
                          fps=15.0, n_jobs=n_jobs, verbose=verbose)
    )
