"""The checkers of the studies' settings: each names the setting, what it must be and what came.

A checker is called as ``check(name, value)`` and raises ``ValueError("<name> must be <kind>,
got <value>")``; :func:`studies._common.setting` takes one as ``check=``. ``sequence_of`` and
``optional`` build the checkers of tuples and of settings that may be None from those of single
values.

>>> positive_int("starts", 0)
Traceback (most recent call last):
...
ValueError: starts must be a positive integer, got 0
>>> sequence_of(non_negative_int)("seeds", (-1,))
Traceback (most recent call last):
...
ValueError: seeds must be a non-empty sequence of non-negative integers, got (-1,)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def is_integer(value: Any) -> bool:
    """An int or numpy integer, not a bool."""
    return not isinstance(value, bool) and isinstance(value, int | np.integer)


def is_number(value: Any) -> bool:
    """A finite int or float (numpy's too), not a bool."""
    return (
        not isinstance(value, bool)
        and isinstance(value, int | float | np.integer | np.floating)
        and math.isfinite(value)
    )


class Check:
    """A checker: ``Check(kind, accepts)(name, value)`` raises unless ``accepts(value)``.

    Parameters
    ----------
    kind : str
        What the value must be, as it reads after "must be" ("a positive integer").
    accepts : callable
        ``accepts(value) -> bool``.
    plural : str, optional
        The kind of many values, as :func:`sequence_of` says it (default: the kind without its
        article, with an "s").
    """

    def __init__(self, kind: str, accepts: Callable[[Any], bool], plural: str | None = None) -> None:
        self.kind = kind
        self.accepts = accepts
        self.plural = plural

    def __call__(self, name: str, value: Any) -> None:
        if not self.accepts(value):
            raise ValueError(f"{name} must be {self.kind}, got {value!r}")

    def __repr__(self) -> str:
        return f"Check({self.kind!r})"


positive_int = Check("a positive integer", lambda v: is_integer(v) and v >= 1)
non_negative_int = Check("a non-negative integer", lambda v: is_integer(v) and v >= 0)
#: the joblib convention: a count of workers, or -1 for all of them (-2 all but one, ...)
nonzero_int = Check("a non-zero integer", lambda v: is_integer(v) and v != 0)
positive_number = Check("a positive number", lambda v: is_number(v) and v > 0)
non_negative_number = Check("a non-negative number", lambda v: is_number(v) and v >= 0)


def _plural(check: Check) -> str:
    if check.plural is not None:
        return check.plural
    words = check.kind.removeprefix("a ").removeprefix("an ")
    return words if words.endswith("s") else words + "s"


def _sequence(value: Any) -> bool:
    return isinstance(value, Sequence | np.ndarray) and not isinstance(value, str | bytes)


def sequence_of(check: Check, empty: bool = False) -> Check:
    """A checker of sequences whose every item passes ``check`` (non-empty unless ``empty``)."""
    kind = f"a {'' if empty else 'non-empty '}sequence of {_plural(check)}"
    return Check(kind, lambda v: _sequence(v) and (empty or len(v) > 0) and all(check.accepts(x) for x in v))


def optional(check: Check) -> Check:
    """``check``, or None."""
    return Check(f"None or {check.kind}", lambda v: v is None or check.accepts(v))


def integer_at_least(minimum: int) -> Check:
    """An integer (not a bool) of at least ``minimum``: :func:`forcefit.validation.integer` as a checker here.

    Worded as it words it (``"<name> must be an integer >= 2, got 1"``).
    """
    from forcefit.validation import integer

    check = integer(minimum)
    return Check(check.kind, check.accepts, plural=check.plural)


def one_of(choices: Sequence[Any]) -> Check:
    """A value among ``choices``."""
    return Check(f"one of {list(choices)}", lambda v: v in tuple(choices))


def items_of(choices: Sequence[Any], empty: bool = False) -> Check:
    """A sequence of values among ``choices`` (non-empty unless ``empty``)."""
    kind = f"a {'' if empty else 'non-empty '}sequence of values among {list(choices)}"
    return Check(kind, lambda v: _sequence(v) and (empty or len(v) > 0) and all(x in tuple(choices) for x in v))


positive_ints = sequence_of(positive_int)
non_negative_ints = sequence_of(non_negative_int)
positive_numbers = sequence_of(positive_number)
non_negative_numbers = sequence_of(non_negative_number)
