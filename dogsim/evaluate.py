"""How well a dog herds: success rates with confidence intervals, steps to the goal, pictures.

An episode succeeds when the flock's centre of mass comes closer than ``goal_radius`` (10) to the
goal within ``max_steps`` steps (the thesis's 500; section 3.4). :func:`evaluate` runs a batch of
seeded episodes under one policy with one policy call per step for all episodes
(:func:`dogsim.runner.run`) and reports the success rate with a 95 % Wilson score interval and
the median number of steps of the successful episodes.

The pictures are :mod:`dogsim.render`'s (:func:`~dogsim.render.plot_episode` and
:func:`~dogsim.render.draw_state` are importable from here too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from dogsim._typing import BoolArray, IntArray
from dogsim.env import HerdingConfig
from dogsim.render import draw_state, plot_episode
from dogsim.runner import run
from forcefit.validation import integer, positive_int

#: the normal quantile of a two-sided 95 % interval
_Z95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = _Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for the default ``z``).

    Unlike the normal (Wald) interval it stays inside [0, 1] and is not degenerate at 0 or
    ``trials`` successes (Wilson 1927; Brown, Cai and DasGupta 2001).

    Parameters
    ----------
    successes : int
    trials : int
        Must be positive, and ``0 <= successes <= trials``.

    Returns
    -------
    (low, high) : tuple of float

    Examples
    --------
    >>> low, high = wilson_interval(106, 125)
    >>> round(low, 3), round(high, 3)
    (0.775, 0.9)
    >>> wilson_interval(8, 8)[1], round(wilson_interval(0, 10)[1], 3)  # ends stay in [0, 1]
    (1.0, 0.278)
    """
    trials = positive_int(trials, "trials")
    integer(0, trials, kind=f"an integer in [0, trials={trials}]")(successes, "successes")
    p = successes / trials
    z2 = z * z
    denominator = 1.0 + z2 / trials
    centre = (p + z2 / (2 * trials)) / denominator
    half = z / denominator * math.sqrt(p * (1.0 - p) / trials + z2 / (4.0 * trials * trials))
    # at 0 or ``trials`` successes the end is exactly 0 or 1 (rounding would leave 1 - 1e-16)
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def paired_difference(
    success: ArrayLike, reference: ArrayLike, z: float = _Z95
) -> tuple[float, float, float]:
    """Mean difference of two dogs' successes on the same episodes, with a normal interval.

    Parameters
    ----------
    success, reference : array_like of bool, shape (n_episodes,)
        Which episodes each dog won, episode by episode (the same seeded episodes).
    z : float, default the 95 % normal quantile

    Returns
    -------
    (difference, low, high) : tuple of float
        ``mean(success - reference)`` and ``difference -/+ z sd / sqrt(n_episodes)`` (sd of the
        paired differences); the bounds are NaN for a single episode.

    Examples
    --------
    >>> paired_difference([True, True, False, True], [True, False, False, True])[0]
    0.25
    """
    success, reference = np.asarray(success), np.asarray(reference)
    if success.ndim != 1 or success.size == 0:
        raise ValueError(f"success must have shape (n_episodes,) with n_episodes >= 1, got {success.shape}")
    if reference.shape != success.shape:
        raise ValueError(f"reference must have the shape of success {success.shape}, got {reference.shape}")
    difference = success.astype(float) - reference.astype(float)
    mean = float(difference.mean())
    half = z * float(difference.std(ddof=1)) / math.sqrt(difference.size) if difference.size > 1 else math.nan
    return mean, mean - half, mean + half


@dataclass(frozen=True)
class EvaluationResult:
    """Outcome of :func:`evaluate`.

    Attributes
    ----------
    success : ndarray of bool, shape (n_episodes,)
    steps : ndarray of int, shape (n_episodes,)
        Steps to success, or ``max_steps`` for a failed episode.
    n_sheep, seed, max_steps : int
    policy : str
        Description of the policy.
    seconds : float
        Wall-clock time of the evaluation.
    config : HerdingConfig
    """

    success: BoolArray
    steps: IntArray
    n_sheep: int
    seed: int
    max_steps: int
    policy: str
    seconds: float
    config: HerdingConfig = field(default_factory=HerdingConfig)

    @property
    def n_episodes(self) -> int:
        return int(self.success.shape[0])

    @property
    def n_success(self) -> int:
        return int(self.success.sum())

    @property
    def success_rate(self) -> float:
        """Fraction of the episodes that succeeded."""
        return self.n_success / self.n_episodes

    @property
    def ci95(self) -> tuple[float, float]:
        """95 % Wilson score interval of the success rate."""
        return wilson_interval(self.n_success, self.n_episodes)

    @property
    def median_steps(self) -> float:
        """Median steps to the goal over the successful episodes (NaN when none succeeded)."""
        if self.n_success == 0:
            return math.nan
        return float(np.median(self.steps[self.success]))

    def success_within(self, steps: int) -> BoolArray:
        """Which episodes succeeded within ``steps`` steps (``steps <= max_steps``)."""
        steps = positive_int(steps, "steps")
        if steps > self.max_steps:
            raise ValueError(f"steps must be at most max_steps={self.max_steps}, got {steps}")
        return self.success & (self.steps <= steps)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (NaN becomes None)."""
        low, high = self.ci95
        median = self.median_steps
        return {
            "policy": self.policy,
            "n_sheep": self.n_sheep,
            "n_episodes": self.n_episodes,
            "seed": self.seed,
            "max_steps": self.max_steps,
            "success_rate": self.success_rate,
            "n_success": self.n_success,
            "ci95": [low, high],
            "ci_method": "wilson",
            "median_steps": None if math.isnan(median) else median,
            "steps": [int(s) for s in self.steps],
            "success": [bool(s) for s in self.success],
            "seconds": self.seconds,
            "config": self.config.to_dict(),
        }

    def summary(self) -> str:
        """A few readable lines."""
        low, high = self.ci95
        median = self.median_steps
        median_text = "n/a (no success)" if math.isnan(median) else f"{median:g}"
        return (
            f"policy {self.policy}: {self.n_sheep} sheep, {self.n_episodes} episodes, seed {self.seed}, "
            f"at most {self.max_steps} steps\n"
            f"success rate  {self.success_rate:.3f}  (95% Wilson interval {low:.3f}-{high:.3f}; "
            f"{self.n_success}/{self.n_episodes})\n"
            f"median steps to goal  {median_text}  (successful episodes)\n"
            f"time  {self.seconds:.1f} s"
        )


def evaluate(
    policy: Any,
    n_sheep: int,
    n_episodes: int = 125,
    seed: int = 0,
    max_steps: int | None = None,
    config: HerdingConfig | None = None,
    progress: Any = None,
) -> EvaluationResult:
    """Success rate and steps to goal of ``policy`` on seeded episodes.

    Parameters
    ----------
    policy : controller, observation policy, or str
        ``"heuristic"``, a controller (``command(state)``) or an observation policy
        (``act(observations)`` or a callable); see :mod:`dogsim.runner`. A saved policy is read
        with :func:`dogsim.policies.load_policy` first.
    n_sheep : int
    n_episodes : int, default 125
        Episodes 0..n_episodes-1 of ``seed``.
    seed : int, default 0
    max_steps : int, optional
        The time limit in simulator steps (replaces ``config.max_steps``; default the
        configuration's, 500 for the thesis's chapter 2 task).
    config : HerdingConfig, optional
    progress : callable, optional
        ``progress(steps_done, n_running)`` after every step.

    Returns
    -------
    EvaluationResult
    """
    n_sheep = positive_int(n_sheep, "n_sheep")
    n_episodes = positive_int(n_episodes, "n_episodes")
    config = HerdingConfig() if config is None else config
    if max_steps is not None:
        config = config.replace(max_steps=positive_int(max_steps, "max_steps"))
    max_steps = config.max_steps
    result = run(policy, n_sheep, n_episodes, seed, config=config, progress=progress)
    name = policy if isinstance(policy, str) else repr(policy)
    return EvaluationResult(
        success=result.success,
        steps=result.steps,
        n_sheep=n_sheep,
        seed=result.seed,
        max_steps=max_steps,
        policy=name,
        seconds=result.seconds,
        config=config,
    )


__all__ = ["EvaluationResult", "draw_state", "evaluate", "paired_difference", "plot_episode", "wilson_interval"]
