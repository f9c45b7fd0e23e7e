"""forcefit.validation: each checker's accepted values, refused values with their message, bools
and non-finite numbers."""

from __future__ import annotations

import argparse
import math
import re
from fractions import Fraction

import numpy as np
import pytest

from forcefit.validation import (
    Check,
    argument_type,
    finite_number,
    integer,
    is_integer,
    is_number,
    items_of,
    non_negative_int,
    non_negative_number,
    nonzero_int,
    number,
    one_of,
    optional,
    positive_int,
    positive_number,
    probability,
    random_generator,
    sequence_of,
    shown,
)

NAN, INF = float("nan"), float("inf")


def refused(check, value, message):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        check(value, "x")


# -- predicates and display ---------------------------------------------------------------------


def test_predicates_refuse_bools_and_strings():
    assert is_integer(3) and is_integer(np.int8(3)) and is_integer(np.array(3))
    assert not any(is_integer(v) for v in (True, np.bool_(True), 3.0, "3", None, np.array([3])))
    assert is_number(2.5) and is_number(np.float32(2.5)) and is_number(Fraction(1, 3))
    assert not any(is_number(v) for v in (False, np.bool_(False), "2.5", None, 1j, [1.0]))
    assert not is_number(INF) and is_number(INF, allow_inf=True)
    assert not is_number(NAN) and not is_number(NAN, allow_inf=True) and is_number(NAN, allow_nan=True)


def test_values_are_shown_as_python_numbers():
    assert shown(np.float64(-1.5)) == "-1.5"
    assert shown(np.array(3)) == "3"
    assert shown("a") == "'a'" and shown((1, 2)) == "(1, 2)"


# -- integers ------------------------------------------------------------------------------------


def test_positive_int():
    assert positive_int(1, "x") == 1
    value = positive_int(np.int64(7), "x")
    assert value == 7 and type(value) is int
    for bad in (0, -3, 2.0, "2", None):
        refused(positive_int, bad, f"x must be a positive integer, got {bad!r}")
    refused(positive_int, True, "x must be a positive integer, got True")
    refused(positive_int, np.bool_(True), "x must be a positive integer, got True")
    refused(positive_int, NAN, "x must be a positive integer, got nan")
    refused(positive_int, INF, "x must be a positive integer, got inf")


def test_non_negative_and_nonzero_int():
    assert non_negative_int(0, "x") == 0
    refused(non_negative_int, -1, "x must be a non-negative integer, got -1")
    refused(non_negative_int, False, "x must be a non-negative integer, got False")
    assert nonzero_int(-1, "x") == -1 and nonzero_int(4, "x") == 4
    refused(nonzero_int, 0, "x must be a non-zero integer, got 0")
    refused(nonzero_int, True, "x must be a non-zero integer, got True")


def test_integer_ranges_are_worded_by_their_bounds():
    assert integer(2)(2, "x") == 2
    refused(integer(2), 1, "x must be an integer >= 2, got 1")
    refused(integer(2), True, "x must be an integer >= 2, got True")
    assert integer(0, 9)(9, "x") == 9
    refused(integer(0, 9), 10, "x must be an integer in [0, 9], got 10")
    refused(integer(maximum=3), 4, "x must be an integer <= 3, got 4")
    refused(integer(), 1.5, "x must be an integer, got 1.5")
    assert integer(1)(3, "x") == positive_int(3, "x")
    refused(integer(1), 0, "x must be a positive integer, got 0")
    named = integer(1, 3, kind="an integer in [1, n_agents - 1 = 3]")
    refused(named, 4, "x must be an integer in [1, n_agents - 1 = 3], got 4")


# -- numbers -------------------------------------------------------------------------------------


def test_finite_number():
    value = finite_number(np.float32(0.5), "x")
    assert value == 0.5 and type(value) is float
    assert finite_number(-3, "x") == -3.0 and type(finite_number(-3, "x")) is float
    for bad in (NAN, INF, -INF):
        refused(finite_number, bad, f"x must be a finite number, got {bad!r}")
    refused(finite_number, True, "x must be a finite number, got True")
    refused(finite_number, "1.5", "x must be a finite number, got '1.5'")
    refused(finite_number, np.array([1.0]), "x must be a finite number, got array([1.])")
    assert finite_number(np.array(2.5), "x") == 2.5


def test_positive_and_non_negative_numbers():
    assert positive_number(1e-9, "x") == 1e-9
    for bad in (0, -1.0, INF, NAN, True):
        refused(positive_number, bad, f"x must be a positive finite number, got {bad!r}")
    assert non_negative_number(0, "x") == 0.0
    for bad in (-0.5, INF, NAN, False):
        refused(non_negative_number, bad, f"x must be a non-negative finite number, got {bad!r}")


def test_numbers_may_be_allowed_infinity_or_nan():
    radius = number(0, low_open=True, allow_inf=True)
    assert radius(INF, "x") == INF
    refused(radius, 0, "x must be a positive number, got 0")
    refused(radius, NAN, "x must be a positive number, got nan")
    anything = number(allow_inf=True, allow_nan=True)
    assert math.isnan(anything(NAN, "x")) and anything(-INF, "x") == -INF
    refused(anything, True, "x must be a number or NaN, got True")
    refused(number(allow_nan=True), INF, "x must be a finite number or NaN, got inf")


def test_number_ranges_are_worded_by_their_bounds():
    unit_open = number(0, 1, low_open=True, high_open=True)
    assert unit_open(0.5, "x") == 0.5
    for bad in (0, 1, 1.5, NAN, INF):
        refused(unit_open, bad, f"x must be a number in (0, 1), got {bad!r}")
    refused(number(0, 1, high_open=True), 1, "x must be a number in [0, 1), got 1")
    assert number(0, 1, high_open=True)(0, "x") == 0.0
    refused(number(2), 1.5, "x must be a finite number >= 2, got 1.5")
    refused(number(2, low_open=True), 2, "x must be a finite number > 2, got 2")
    refused(number(high=5), 6, "x must be a finite number <= 5, got 6")
    refused(number(high=5, high_open=True), 5, "x must be a finite number < 5, got 5")
    refused(number(2, allow_inf=True), 1, "x must be a number >= 2, got 1")
    assert number(2, allow_inf=True)(INF, "x") == INF
    refused(number(1e-12, 1), 0, "x must be a number in [1e-12, 1], got 0")


def test_probability():
    assert probability(0, "p") == 0.0 and probability(1, "p") == 1.0
    for bad in (-0.1, 1.5, NAN, INF, True):
        with pytest.raises(ValueError, match=f"^p must be a probability in \\[0, 1\\], got {re.escape(repr(bad))}$"):
            probability(bad, "p")


# -- choices, sequences, None --------------------------------------------------------------------


def test_one_of():
    method = one_of(("auto", "exact"))
    assert method("exact", "method") == "exact"
    with pytest.raises(ValueError, match=r"^method must be one of \['auto', 'exact'\], got 'fast'$"):
        method("fast", "method")
    refused(one_of((0, 1)), True, "x must be one of [0, 1], got True")
    assert one_of((True, False))(True, "x") is True
    refused(one_of(("a",)), np.array(["a", "a"]), "x must be one of ['a'], got array(['a', 'a'], dtype='<U1')")


def test_sequence_of():
    assert sequence_of(positive_int)([1, np.int64(2)], "x") == (1, 2)
    assert sequence_of(positive_number)(np.array([0.5, 2.0]), "x") == (0.5, 2.0)
    for bad in ((), (1, 0), (1, True), "12", 3, None):
        refused(sequence_of(positive_int), bad, f"x must be a non-empty sequence of positive integers, got {bad!r}")
    assert sequence_of(non_negative_int, empty=True)((), "x") == ()
    refused(sequence_of(non_negative_int, empty=True), (-1,), "x must be a sequence of non-negative integers, got (-1,)")
    refused(sequence_of(probability), (2.0,), "x must be a non-empty sequence of probabilities in [0, 1], got (2.0,)")
    refused(sequence_of(number(0, 1)), (NAN,), "x must be a non-empty sequence of numbers in [0, 1], got (nan,)")
    refused(sequence_of(finite_number), (1.0, INF), "x must be a non-empty sequence of finite numbers, got (1.0, inf)")


def test_items_of():
    assert items_of(("a", "b"))(["b", "a"], "x") == ("b", "a")
    refused(items_of(("a", "b")), ("c",), "x must be a non-empty sequence of values among ['a', 'b'], got ('c',)")
    refused(items_of(("a", "b")), (), "x must be a non-empty sequence of values among ['a', 'b'], got ()")
    assert items_of(("a",), empty=True)((), "x") == ()


def test_optional():
    rate = optional(positive_number)
    assert rate(None, "rate") is None and rate(2, "rate") == 2.0
    refused(rate, -1, "x must be None or a positive finite number, got -1")
    refused(rate, True, "x must be None or a positive finite number, got True")
    refused(optional(positive_int), INF, "x must be None or a positive integer, got inf")
    refused(sequence_of(optional(positive_int)), (0,), "x must be a non-empty sequence of Nones or positive integers, got (0,)")


def test_check_of_its_own_kind():
    even = Check("an even integer", lambda v: is_integer(v) and v % 2 == 0, int)
    assert even(np.int64(4), "n") == 4 and repr(even) == "Check('an even integer')"
    refused(even, 3, "x must be an even integer, got 3")
    refused(sequence_of(even), (2, 3), "x must be a non-empty sequence of even integers, got (2, 3)")


# -- seeds ---------------------------------------------------------------------------------------


def test_random_generator():
    rng = np.random.default_rng(5)
    assert random_generator(rng) is rng
    assert random_generator(7).random() == np.random.default_rng(7).random()
    assert random_generator(np.int64(7)).random() == np.random.default_rng(7).random()
    sequence = np.random.SeedSequence(3)
    assert random_generator(sequence).random() == np.random.default_rng(np.random.SeedSequence(3)).random()
    assert isinstance(random_generator(None), np.random.Generator)
    for bad in (-1, True, 1.0, "0", NAN):
        with pytest.raises(ValueError, match=rf"^seed must be a non-negative integer, a numpy Generator or None, got {re.escape(repr(bad))}$"):
            random_generator(bad)
    with pytest.raises(ValueError, match="^state must be"):
        random_generator(-1, "state")


# -- command lines -------------------------------------------------------------------------------


def test_argument_type():
    parser = argparse.ArgumentParser(exit_on_error=False)
    parser.add_argument("--sheep", type=argument_type(positive_int, int))
    parser.add_argument("--radius", type=argument_type(positive_number))
    arguments = parser.parse_args(["--sheep", "25", "--radius", "2.5"])
    assert (arguments.sheep, arguments.radius) == (25, 2.5)
    for argv, message in (
        (["--sheep", "0"], "argument --sheep: expected a positive integer, got 0"),
        (["--sheep", "x"], "argument --sheep: expected a positive integer, got 'x'"),
        (["--radius", "nan"], "argument --radius: expected a positive finite number, got nan"),
        (["--radius", "-1"], "argument --radius: expected a positive finite number, got -1.0"),
    ):
        with pytest.raises(argparse.ArgumentError, match=f"^{re.escape(message)}$"):
            parser.parse_args(argv)
