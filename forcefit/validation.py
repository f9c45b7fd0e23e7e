"""Checkers of arguments: each names the argument, what it must be and what came.

A checker is called as ``check(value, name)``. It returns the value converted (an ``int`` for
the integer checkers, a ``float`` for the number checkers, the value itself for a choice, a
tuple for a sequence) and otherwise raises ``ValueError("<name> must be <kind>, got <value>")``.
The rules every checker follows:

- booleans are never numbers (``True`` is refused where an integer or a number is expected);
- NaN and infinity are refused unless a checker is asked for them (``allow_inf=``,
  ``allow_nan=``);
- strings are not numbers either (a command line parses its text first);
- numpy scalars and 0-d arrays count as the numbers they hold, and messages show them as such.

The module is public (no underscore): forcefit's modules, dogsim, the studies and users writing
their own terms (:func:`forcefit.terms.force_term`) check their arguments with it, and it
imports nothing of the toolkit's, so that everything can use it.

================================  =================================================================
checker                           accepts
================================  =================================================================
``positive_int``                  an integer >= 1 (``"a positive integer"``)
``non_negative_int``              an integer >= 0; also a seed of ``np.random.default_rng``
``nonzero_int``                   an integer other than 0 (joblib's ``n_jobs``: -1 is all cores)
``integer(minimum, maximum)``     an integer in a closed range
``finite_number``                 any finite number
``positive_number``               a finite number > 0
``non_negative_number``           a finite number >= 0
``number(low, high, ...)``        a number in a range, open or closed at either end
``probability``                   a number in [0, 1]
``one_of(choices)``               one of the given values
``sequence_of(check)``            a non-empty sequence whose every item passes ``check``
``items_of(choices)``             a non-empty sequence of values among ``choices``
``optional(check)``               None, or what ``check`` accepts
``random_generator(seed)``        a seed or a Generator, made into a ``np.random.Generator``
================================  =================================================================

:class:`Check` makes a checker of any other kind; :func:`argument_type` turns a checker into the
``type=`` of an ``argparse`` option.

Examples
--------
>>> from forcefit.validation import number, one_of, positive_int, sequence_of
>>> positive_int(3, "n_episodes")
3
>>> positive_int(0, "n_episodes")
Traceback (most recent call last):
...
ValueError: n_episodes must be a positive integer, got 0
>>> number(0, 1, low_open=True, high_open=True)(1.5, "confidence")
Traceback (most recent call last):
...
ValueError: confidence must be a number in (0, 1), got 1.5
>>> one_of(("auto", "exact"))("fast", "method")
Traceback (most recent call last):
...
ValueError: method must be one of ['auto', 'exact'], got 'fast'
>>> sequence_of(positive_int)([10, 25], "flock_sizes")
(10, 25)
"""

from __future__ import annotations

import argparse
import math
import numbers
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def _scalar(value: Any) -> Any:
    """The number a 0-d numpy array holds; anything else unchanged."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value[()]
    return value


def shown(value: Any) -> str:
    """How a message shows a value that came: its ``repr``, numpy scalars as Python numbers."""
    value = _scalar(value)
    if isinstance(value, np.generic):
        value = value.item()
    return repr(value)


def is_integer(value: Any) -> bool:
    """Whether ``value`` is an integer: an int or a numpy integer, not a bool."""
    value = _scalar(value)
    return isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)


def is_number(value: Any, *, allow_inf: bool = False, allow_nan: bool = False) -> bool:
    """Whether ``value`` is a real number (int, float, numpy's too; not a bool, not a string),
    finite unless ``allow_inf`` / ``allow_nan``."""
    value = _scalar(value)
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        return False
    number = float(value)
    if math.isnan(number):
        return allow_nan
    return allow_inf or not math.isinf(number)


def _identity(value: Any) -> Any:
    return value


class Check:
    """A checker: ``Check(kind, accepts)(value, name)`` returns ``convert(value)`` if
    ``accepts(value)``, and raises ``ValueError("<name> must be <kind>, got <value>")`` if not.

    Parameters
    ----------
    kind : str
        What the value must be, as it reads after "must be" (``"a positive integer"``).
    accepts : callable
        ``accepts(value) -> bool``.
    convert : callable, optional
        ``convert(value)``, the value returned for an accepted one (default: the value itself).
    plural : str, optional
        The kind in the plural without the article, for the messages of :func:`sequence_of`
        (default: ``kind`` without its article, with an "s").

    Examples
    --------
    >>> even = Check("an even integer", lambda v: is_integer(v) and v % 2 == 0, int)
    >>> even(4, "n_cells")
    4
    >>> even(3, "n_cells")
    Traceback (most recent call last):
    ...
    ValueError: n_cells must be an even integer, got 3
    """

    def __init__(
        self,
        kind: str,
        accepts: Callable[[Any], bool],
        convert: Callable[[Any], Any] | None = None,
        plural: str | None = None,
    ) -> None:
        self.kind = kind
        self.accepts = accepts
        self.convert = _identity if convert is None else convert
        if plural is None:
            words = kind.removeprefix("a ").removeprefix("an ")
            plural = words if words.endswith("s") else words + "s"
        self.plural = plural

    def __call__(self, value: Any, name: str) -> Any:
        if not self.accepts(value):
            raise ValueError(f"{name} must be {self.kind}, got {shown(value)}")
        return self.convert(value)

    def __repr__(self) -> str:
        return f"Check({self.kind!r})"


def _to_int(value: Any) -> int:
    return int(_scalar(value))


def _to_float(value: Any) -> float:
    return float(_scalar(value))


def _article(words: str) -> str:
    return ("an " if words[0] in "aeiou" else "a ") + words


def integer(
    minimum: int | None = None,
    maximum: int | None = None,
    *,
    kind: str | None = None,
    plural: str | None = None,
) -> Check:
    """The checker of integers in ``[minimum, maximum]`` (either bound may be None).

    Worded ``"a positive integer"`` for ``minimum=1``, ``"a non-negative integer"`` for 0,
    ``"an integer >= 2"``, ``"an integer in [0, 9]"``; ``kind`` words it otherwise (to say where a
    bound comes from, say), with ``plural`` for :func:`sequence_of`.

    Examples
    --------
    >>> integer(2)(1, "n_mares")
    Traceback (most recent call last):
    ...
    ValueError: n_mares must be an integer >= 2, got 1
    >>> integer(0, 9)(np.int64(9), "digit")
    9
    """
    if minimum is not None and maximum is not None:
        words = f"integer in [{minimum}, {maximum}]"
        many = f"integers in [{minimum}, {maximum}]"
    elif minimum in (0, 1):
        adjective = "positive" if minimum == 1 else "non-negative"
        words, many = f"{adjective} integer", f"{adjective} integers"
    elif minimum is not None:
        words, many = f"integer >= {minimum}", f"integers >= {minimum}"
    elif maximum is not None:
        words, many = f"integer <= {maximum}", f"integers <= {maximum}"
    else:
        words, many = "integer", "integers"

    def accepts(value: Any) -> bool:
        return (
            is_integer(value)
            and (minimum is None or value >= minimum)
            and (maximum is None or value <= maximum)
        )

    if kind is not None:
        return Check(kind, accepts, _to_int, plural)
    return Check(_article(words), accepts, _to_int, plural or many)


positive_int = integer(1)
non_negative_int = integer(0)
#: the joblib convention: a count of workers, or -1 for all of them (-2 all but one, ...)
nonzero_int = Check("a non-zero integer", lambda v: is_integer(v) and v != 0, _to_int)


def number(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    allow_inf: bool = False,
    allow_nan: bool = False,
    kind: str | None = None,
    plural: str | None = None,
) -> Check:
    """The checker of real numbers from ``low`` to ``high`` (either bound may be None).

    ``low_open`` / ``high_open`` leave a bound out of the range. Infinity is refused unless
    ``allow_inf`` (then a bound may be reached at infinity: ``number(0, low_open=True,
    allow_inf=True)`` accepts ``inf``), NaN unless ``allow_nan``. Worded ``"a positive finite
    number"``, ``"a non-negative finite number"``, ``"a number in (0, 1]"``, ``"a finite number
    >= 2"``; without "finite" when ``allow_inf``; ``kind`` words it otherwise, with ``plural``
    for :func:`sequence_of`.

    Examples
    --------
    >>> number(0, low_open=True)(float("inf"), "fps")
    Traceback (most recent call last):
    ...
    ValueError: fps must be a positive finite number, got inf
    >>> number(0, low_open=True, allow_inf=True)(float("inf"), "radius")
    inf
    >>> number(0, 1, high_open=True)(1, "resting_probability")
    Traceback (most recent call last):
    ...
    ValueError: resting_probability must be a number in [0, 1), got 1
    """
    finite = "" if allow_inf else "finite "
    if low is not None and high is not None:
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        words, many = f"number in {interval}", f"numbers in {interval}"
    elif low == 0:
        adjective = "positive" if low_open else "non-negative"
        words, many = f"{adjective} {finite}number", f"{adjective} {finite}numbers"
    elif low is not None or high is not None:
        bound = f"{'>' if low_open else '>='} {low:g}" if low is not None else (
            f"{'<' if high_open else '<='} {high:g}"
        )
        words, many = f"{finite}number {bound}", f"{finite}numbers {bound}"
    else:
        words, many = f"{finite}number", f"{finite}numbers"
    if allow_nan:
        words, many = f"{words} or NaN", f"{many} or NaN"

    def accepts(value: Any) -> bool:
        if not is_number(value, allow_inf=allow_inf, allow_nan=allow_nan):
            return False
        x = _to_float(value)
        if math.isnan(x):
            return True
        above = low is None or (x > low if low_open else x >= low)
        below = high is None or (x < high if high_open else x <= high)
        return above and below

    if kind is not None:
        return Check(kind, accepts, _to_float, plural)
    return Check(_article(words), accepts, _to_float, plural or many)


finite_number = number()
positive_number = number(0, low_open=True)
non_negative_number = number(0)
probability = number(0, 1, kind="a probability in [0, 1]", plural="probabilities in [0, 1]")


def _among(value: Any, choices: tuple[Any, ...]) -> bool:
    for choice in choices:
        if isinstance(value, bool) != isinstance(choice, bool):
            continue
        try:
            if value == choice:
                return True
        except (TypeError, ValueError):  # an array compared with a choice
            continue
    return False


def one_of(choices: Sequence[Any]) -> Check:
    """The checker of a value among ``choices`` (``True`` is not 1 here).

    Examples
    --------
    >>> one_of(("dense", "tree"))("tree", "method")
    'tree'
    """
    options = tuple(choices)
    return Check(
        f"one of {list(options)}", lambda v: _among(v, options), plural=f"values among {list(options)}"
    )


def _is_sequence(value: Any) -> bool:
    return isinstance(value, Sequence | np.ndarray) and not isinstance(value, str | bytes)


def sequence_of(check: Check, empty: bool = False) -> Check:
    """The checker of sequences (not strings) whose every item passes ``check``, non-empty unless
    ``empty``; it returns the converted items as a tuple.

    Examples
    --------
    >>> sequence_of(non_negative_int)((-1,), "seeds")
    Traceback (most recent call last):
    ...
    ValueError: seeds must be a non-empty sequence of non-negative integers, got (-1,)
    """
    kind = f"a {'' if empty else 'non-empty '}sequence of {check.plural}"

    def accepts(value: Any) -> bool:
        return (
            _is_sequence(value)
            and getattr(value, "ndim", 1) == 1
            and (empty or len(value) > 0)
            and all(check.accepts(x) for x in value)
        )

    return Check(kind, accepts, lambda v: tuple(check.convert(x) for x in v), f"sequences of {check.plural}")


def items_of(choices: Sequence[Any], empty: bool = False) -> Check:
    """The checker of sequences of values among ``choices`` (non-empty unless ``empty``)."""
    return sequence_of(one_of(choices), empty=empty)


def optional(check: Check) -> Check:
    """``check``, or None (returned as it is).

    Examples
    --------
    >>> optional(positive_number)(-1, "rate")
    Traceback (most recent call last):
    ...
    ValueError: rate must be None or a positive finite number, got -1
    """
    return Check(
        f"None or {check.kind}",
        lambda v: v is None or check.accepts(v),
        lambda v: None if v is None else check.convert(v),
        f"Nones or {check.plural}",
    )


def random_generator(seed: Any, name: str = "seed") -> np.random.Generator:
    """A ``np.random.Generator`` from a seed: a Generator as it is; a non-negative integer, a
    ``SeedSequence``, a bit generator or None through ``np.random.default_rng``.

    Examples
    --------
    >>> int(random_generator(0).integers(10)) == int(np.random.default_rng(0).integers(10))
    True
    >>> random_generator(-1)
    Traceback (most recent call last):
    ...
    ValueError: seed must be a non-negative integer, a numpy Generator or None, got -1
    """
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or isinstance(seed, np.random.SeedSequence | np.random.BitGenerator):
        return np.random.default_rng(seed)
    if non_negative_int.accepts(seed):
        return np.random.default_rng(_to_int(seed))
    raise ValueError(f"{name} must be a non-negative integer, a numpy Generator or None, got {shown(seed)}")


def argument_type(check: Check, parse: Callable[[str], Any] = float) -> Callable[[str], Any]:
    """The ``type=`` of an ``argparse`` option: ``parse(text)``, then ``check``.

    argparse then refuses a bad value as ``argument --sheep: expected a positive integer, got 0``.

    Examples
    --------
    >>> parser = argparse.ArgumentParser()
    >>> _ = parser.add_argument("--sheep", type=argument_type(positive_int, int))
    >>> parser.parse_args(["--sheep", "25"]).sheep
    25
    """

    def parse_and_check(text: str) -> Any:
        try:
            value = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {check.kind}, got {text!r}") from None
        if not check.accepts(value):
            raise argparse.ArgumentTypeError(f"expected {check.kind}, got {shown(value)}")
        return check.convert(value)

    parse_and_check.__name__ = check.kind
    return parse_and_check


__all__ = [
    "Check",
    "argument_type",
    "finite_number",
    "integer",
    "is_integer",
    "is_number",
    "items_of",
    "non_negative_int",
    "non_negative_number",
    "nonzero_int",
    "number",
    "one_of",
    "optional",
    "positive_int",
    "positive_number",
    "probability",
    "random_generator",
    "sequence_of",
    "shown",
]
