"""Policies by name or by file: what ``dogsim evaluate --policy`` and :func:`dogsim.load_policy` accept.

:func:`load_policy` turns a name (``"heuristic"``, :data:`dogsim.runner.POLICIES`) or the path
of a saved policy into a dog that :func:`dogsim.runner.run` and :func:`dogsim.evaluate.evaluate`
take. A file written by :meth:`dogsim.bc.BCPolicy.save` is checked (its format tag and version,
:func:`is_saved_policy`); any other ``.joblib`` file must hold a controller or an observation
policy.

This module sits above :mod:`dogsim.bc`: the runner and the evaluation take dogs, not files, so
that nothing below the cloned dog needs to know how it is saved. scikit-learn is imported only
when a saved policy is read.
"""

from __future__ import annotations

import os
from typing import Any

from dogsim.runner import POLICIES, as_controller


def is_saved_policy(payload: Any) -> bool:
    """Whether ``payload`` (a loaded joblib file) is what :meth:`dogsim.bc.BCPolicy.save` writes."""
    from dogsim.bc import SAVE_FORMAT  # scikit-learn, imported only for saved policies

    return isinstance(payload, dict) and payload.get("format") == SAVE_FORMAT


def load_policy(spec: Any) -> Any:
    """Resolve a policy from its name or the path of a saved policy.

    Parameters
    ----------
    spec : str or path or policy object
        A name in :data:`dogsim.runner.POLICIES` (``"heuristic"``), a path to a policy saved
        with ``joblib.dump`` (``.joblib``), or a policy/controller object (returned as it is).
        A file written by :meth:`dogsim.bc.BCPolicy.save` is checked (format tag and version)
        and its :class:`~dogsim.bc.BCPolicy` returned.

    Returns
    -------
    object
        A controller or an observation policy (see :func:`dogsim.runner.as_controller`).

    Raises
    ------
    FileNotFoundError
        No file at a ``.joblib`` path.
    ValueError
        An unknown name, a file that joblib cannot read, or one that holds no policy.
    """
    if not isinstance(spec, str | os.PathLike):
        return spec
    text = os.fspath(spec)
    if text in POLICIES:
        return POLICIES[text]()
    if text.endswith(".joblib"):
        if not os.path.isfile(text):
            raise FileNotFoundError(f"no saved policy at {text!r}")
        import joblib

        try:
            policy = joblib.load(text)
        except Exception as error:  # pickle raises many kinds of errors on a foreign file
            raise ValueError(f"{text!r} does not hold a policy: joblib could not read it ({error})") from None
        if is_saved_policy(policy):  # written by BCPolicy.save: format and version checked
            from dogsim.bc import BCPolicy

            return BCPolicy.from_payload(policy, text)
        try:
            as_controller(policy)
        except TypeError as error:
            raise ValueError(f"{text!r} does not hold a policy: {error}") from None
        return policy
    names = ", ".join(repr(n) for n in POLICIES)
    raise ValueError(f"unknown policy {text!r}: expected {names} or a path to a saved policy (.joblib)")


__all__ = ["is_saved_policy", "load_policy"]
