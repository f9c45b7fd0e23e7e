"""dogsim: the Strömbom shepherding simulator, batched, with a gymnasium environment and
behavioural cloning of the dog.

=========================  ==============================================================
:mod:`dogsim.flock`        the Strömbom sheep (:class:`FlockParams`, :class:`StrombomFlock`)
:mod:`dogsim.shepherd`     the heuristic dog (:class:`HeuristicDog`, :class:`DogCommand`)
:mod:`dogsim.fused`        the sheep step and the heuristic dog compiled as one numba kernel
:mod:`dogsim.env`          task, batched state and simulator, observations, the gymnasium env
:mod:`dogsim.vector`       the native batched gymnasium ``VectorEnv`` (:class:`HerdingVectorEnv`)
:mod:`dogsim.parallel`     several dogs as a PettingZoo ``ParallelEnv`` (optional extra)
:mod:`dogsim.runner`       many episodes at once under a controller or a policy (:func:`run`)
:mod:`dogsim.evaluate`     success rates with Wilson intervals, steps to goal
:mod:`dogsim.render`       pictures: a frame as an RGB array, a recorded episode as a plot or GIF
:mod:`dogsim.demos`        expert demonstrations (:func:`collect_demonstrations`), DAgger labels
:mod:`dogsim.encodings`    what a learned dog observes: the thesis's ten values, or relative
:mod:`dogsim.bc`           the cloned dog (:class:`BCPolicy`, scikit-learn) and :func:`dagger`
:mod:`dogsim.policies`     a dog by name or from a saved file (:func:`load_policy`)
:mod:`dogsim.datasets`     simulated herding as forcefit trajectories
:mod:`dogsim.fitted`       a dog moved by a fitted herder model (:class:`FittedDog`)
:mod:`dogsim.cli`          the ``dogsim`` command (evaluate, simulate, train)
=========================  ==============================================================

>>> import dogsim
>>> result = dogsim.evaluate("heuristic", n_sheep=10, n_episodes=8, seed=0)
>>> print(result.summary())
policy heuristic: 10 sheep, 8 episodes, seed 0, at most 500 steps
success rate  1.000  (95% Wilson interval 0.676-1.000; 8/8)
median steps to goal  397  (successful episodes)
time  ... s

The modules import one way only, each from those before it: ``flock -> shepherd -> fitted, render,
fused -> env -> vector, runner -> evaluate, encodings, datasets -> demos -> bc -> policies -> cli``. The sheep
and the dog's rules take arrays, drawing takes arrays, and policy loading sits above the cloned
dog, so that no module needs one that is built on it.

:mod:`dogsim.bc`, :mod:`dogsim.demos` and :mod:`dogsim.encodings` are imported on their own
(``from dogsim.bc import BCPolicy``), so that ``import dogsim`` does not load scikit-learn
(:func:`load_policy` imports it only to read a saved policy).
"""

from dogsim.env import (
    ACTION_NAMES,
    ACTION_VECTORS,
    ENV_ID,
    OBSERVATION_NAMES,
    HerdingConfig,
    HerdingEnv,
    HerdingSimulation,
    HerdingState,
    observe,
    snap_to_action,
)
from dogsim.evaluate import EvaluationResult, evaluate, wilson_interval
from dogsim.fitted import FittedDog
from dogsim.flock import FlockParams, StrombomFlock
from dogsim.policies import load_policy
from dogsim.runner import (
    LabelledStates,
    PolicyController,
    Recording,
    RunResult,
    as_controller,
    run,
)
from dogsim.shepherd import DogCommand, HeuristicDog
from dogsim.vector import HerdingVectorEnv

__version__ = "0.1.0"

__all__ = [
    "ACTION_NAMES",
    "ACTION_VECTORS",
    "ENV_ID",
    "OBSERVATION_NAMES",
    "DogCommand",
    "EvaluationResult",
    "FittedDog",
    "FlockParams",
    "HerdingConfig",
    "HerdingEnv",
    "HerdingVectorEnv",
    "HerdingSimulation",
    "HerdingState",
    "HeuristicDog",
    "LabelledStates",
    "PolicyController",
    "Recording",
    "RunResult",
    "StrombomFlock",
    "as_controller",
    "evaluate",
    "load_policy",
    "observe",
    "run",
    "snap_to_action",
    "wilson_interval",
]
