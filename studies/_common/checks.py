"""The checkers of the studies' settings: :mod:`forcefit.validation`'s, under the studies' names.

A checker is called as ``check(value, name)`` and raises ``ValueError("<name> must be <kind>,
got <value>")``; :func:`studies._common.setting` takes one as ``check=`` and
:meth:`~studies._common.StudyConfig.validate` calls it with the setting's value and name.
``sequence_of`` and ``optional`` build the checkers of tuples and of settings that may be None
from those of single values; :class:`~forcefit.validation.Check` makes one of any other kind.
The four sequence checkers below are the ones the studies' tuples of settings use.

>>> positive_int(0, "starts")
Traceback (most recent call last):
...
ValueError: starts must be a positive integer, got 0
>>> non_negative_ints((-1,), "seeds")
Traceback (most recent call last):
...
ValueError: seeds must be a non-empty sequence of non-negative integers, got (-1,)
"""

from __future__ import annotations

from forcefit.validation import (
    Check,
    is_integer,
    is_number,
    items_of,
    non_negative_int,
    non_negative_number,
    nonzero_int,
    one_of,
    optional,
    positive_int,
    positive_number,
    sequence_of,
)
from forcefit.validation import integer as integer_at_least

positive_ints = sequence_of(positive_int)
non_negative_ints = sequence_of(non_negative_int)
positive_numbers = sequence_of(positive_number)
non_negative_numbers = sequence_of(non_negative_number)

__all__ = [
    "Check",
    "integer_at_least",
    "is_integer",
    "is_number",
    "items_of",
    "non_negative_int",
    "non_negative_ints",
    "non_negative_number",
    "non_negative_numbers",
    "nonzero_int",
    "one_of",
    "optional",
    "positive_int",
    "positive_ints",
    "positive_number",
    "positive_numbers",
    "sequence_of",
]
