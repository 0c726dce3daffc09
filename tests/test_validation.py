import datetime

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from planners.validation import (
    check_array,
    check_bool,
    check_choice,
    check_float,
    check_int,
    check_points,
    check_seed,
    is_number,
)


@pytest.mark.parametrize("value", [True, False, np.True_, "1", "1.0", None, 1 + 0j, [1.0]])
def test_a_bool_or_string_is_not_a_number(value):
    assert not is_number(value)
    with pytest.raises(ValueError, match="radius must be a finite number"):
        check_float(value, "radius")


@pytest.mark.parametrize("value", [1, 1.5, np.float32(2.5), np.int64(3)])
def test_numbers_are_numbers(value):
    assert check_float(value, "x") == float(value)
    assert type(check_float(value, "x")) is float


def test_float_bounds_name_the_field_and_value():
    assert check_float(0.0, "gap", low=0.0) == 0.0
    with pytest.raises(ValueError, match=r"gap must be a finite number > 0; got 0.0"):
        check_float(0.0, "gap", low=0.0, low_open=True)
    with pytest.raises(ValueError, match=r"<= 1; got 1.5"):
        check_float(1.5, "p", low=0.0, high=1.0)
    with pytest.raises(ValueError, match="got nan"):
        check_float(float("nan"), "p")
    with pytest.raises(ValueError, match="got inf"):
        check_float(float("inf"), "p")
    assert check_float(float("inf"), "p", allow_inf=True) == float("inf")


@pytest.mark.parametrize("value", [True, 2.0, "2", None, np.bool_(True)])
def test_int_refuses_what_is_not_an_integer(value):
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        check_int(value, "n", low=1)


def test_int_range():
    assert check_int(np.int32(4), "n", low=1) == 4
    with pytest.raises(ValueError, match=r"n must be an integer >= 1 and <= 3; got 4"):
        check_int(4, "n", low=1, high=3)


def test_bool_and_choice_and_seed():
    assert check_bool(np.True_, "flag") is True
    for bad in (0, 1, "false", None):
        with pytest.raises(ValueError, match="flag must be True or False"):
            check_bool(bad, "flag")
    assert check_choice("em", "solver", ("lbfgs", "em")) == "em"
    for bad in ("EM", {}, [], True):
        with pytest.raises(ValueError, match="solver must be one of"):
            check_choice(bad, "solver", ("lbfgs", "em"))
    assert check_seed(None) is None
    assert check_seed(3) == 3
    with pytest.raises(ValueError, match="seed must be an integer >= 0; got -1"):
        check_seed(-1)
    with pytest.raises(ValueError, match="seed"):
        check_seed(None, allow_none=False)


@pytest.mark.parametrize(
    ("value", "what"),
    [
        ([True, False], "element 0 is a bool"),
        ([1 + 2j, 3], "element 0 is a complex"),
        (["1", "2"], "element 0 is a str"),
        (np.array([True]), "booleans"),
        (np.array([1j]), "complex numbers"),
        (np.array(["1"]), "strings"),
        (np.array(["2026-01-01"], dtype="datetime64[D]"), "datetimes"),
        ([datetime.datetime(2026, 1, 1)], "element 0"),
        ([1.0, None], "element 1"),
        ([1.0, True], "element 1"),
    ],
)
def test_array_refuses_what_is_not_real(value, what):
    with pytest.raises(ValueError, match=what):
        check_array(value, "means")


def test_array_shape_and_finiteness():
    out = check_array([[1, 2], [3, 4]], "means", shape=(None, 2))
    assert out.dtype == np.float64 and out.shape == (2, 2)
    with pytest.raises(ValueError, match=r"means must have shape \(n, 2\); got shape \(2, 3\)"):
        check_array(np.zeros((2, 3)), "means", shape=(None, 2))
    with pytest.raises(ValueError, match=r"non-finite value at index \(1, 0\)"):
        check_array([[1, 2], [np.nan, 4]], "means")
    assert np.isnan(check_array([np.nan], "x", finite=False)).all()
    with pytest.raises(ValueError, match="at least 1 rows"):
        check_array(np.zeros((0, 2)), "X", min_rows=1)


def test_array_is_a_copy():
    a = np.zeros(3)
    check_array(a, "a")[0] = 1.0
    assert a[0] == 0.0


def test_points():
    assert check_points([1, 2]).shape == (1, 2)
    with pytest.raises(ValueError, match=r"holds 1 non-finite row\(s\)"):
        check_points([[0, 0], [np.inf, 0]], "positions")
    with pytest.raises(ValueError, match="positions must have shape"):
        check_points(np.zeros((3, 3)), "positions")


@given(
    st.one_of(st.none(), st.booleans(), st.text(), st.floats(), st.integers(), st.complex_numbers())
)
def test_check_float_contract(value):
    """Any input: a finite float equal to the input, or a ValueError naming the field."""
    try:
        out = check_float(value, "field")
    except ValueError as exc:
        assert str(exc).startswith("field must be")
    else:
        assert is_number(value) and np.isfinite(out) and out == float(value)


def test_numbers_beyond_the_float_range_are_a_value_error_not_an_overflow():
    with pytest.raises(ValueError, match="x must be a finite number; got an integer of 401 digits"):
        check_float(10**400, "x")
    with pytest.raises(ValueError, match="x must hold real numbers"):
        check_array([1.0, 10**400], "x")
    assert check_int(10**400, "n") == 10**400  # an int is an int, however large


@pytest.mark.parametrize(
    "value",
    [
        np.arange(30.0).astype("timedelta64[s]").reshape(15, 2),
        np.array([["a", "b"]] * 20),
        np.arange(40.0).reshape(20, 2) + 1j,
        [[1.0, 2.0]] * 200 + [["x", 1.0]],
    ],
)
def test_errors_are_one_short_line(value):
    with pytest.raises(ValueError) as info:
        check_array(value, "X")
    assert "\n" not in str(info.value) and len(str(info.value)) < 200
