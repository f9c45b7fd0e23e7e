"""Policies by name or file: the heuristic by name, a pickled policy, clear errors for the rest.

Saved BCPolicy files (format tag and version) are checked in ``test_bc.py``, beside the policy
they are written from.
"""

import joblib
import numpy as np
import pytest

from dogsim.policies import is_saved_policy, load_policy
from dogsim.runner import run
from dogsim.shepherd import HeuristicDog


class ConstantPolicy:
    """An observation policy that always takes one action (picklable: defined at module level)."""

    def __init__(self, action):
        self.action = action

    def act(self, observations):
        return np.full(observations.shape[0], self.action)


def test_names_and_objects():
    assert isinstance(load_policy("heuristic"), HeuristicDog)
    dog = HeuristicDog(driving_speed=0.6)
    assert load_policy(dog) is dog


def test_a_pickled_policy_is_loaded_and_runs(tmp_path):
    path = tmp_path / "policy.joblib"
    joblib.dump(ConstantPolicy(6), path)
    loaded = load_policy(str(path))
    assert isinstance(loaded, ConstantPolicy) and loaded.action == 6
    assert load_policy(path).action == 6  # a Path as well as a str
    result = run(loaded, 4, n_episodes=2, seed=0, max_steps=3, record=True)
    np.testing.assert_allclose(result.recording.dog[1] - result.recording.dog[0], [[0.0, -1.5], [0.0, -1.5]], atol=1e-12)


def test_is_saved_policy_reads_the_format_tag():
    assert is_saved_policy({"format": "dogsim.bc.BCPolicy", "format_version": 1})
    assert not is_saved_policy({"format": "something else"})
    assert not is_saved_policy(ConstantPolicy(0))


def test_bad_specs_are_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match=r"unknown policy 'foo': expected 'heuristic', 'naive', 'cooperative', 'clusters' or a path to a saved policy \(\.joblib\)"):
        load_policy("foo")
    with pytest.raises(FileNotFoundError, match="no saved policy at"):
        load_policy(str(tmp_path / "missing.joblib"))
    joblib.dump({"not": "a policy"}, tmp_path / "dict.joblib")
    with pytest.raises(ValueError, match="does not hold a policy: a policy must have act"):
        load_policy(str(tmp_path / "dict.joblib"))
