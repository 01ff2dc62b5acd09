"""``jam_env/validation.py``: values back as numbers, messages naming the argument and its range."""

from __future__ import annotations

import math

import pytest

from jam_env.validation import check_int, check_range, check_real


def test_check_real():
    assert check_real("x", 2, 0.0, 3.0, low_open=True) == 2.0
    with pytest.raises(ValueError, match=r"^x must be a finite real number in \(0, 3\]; got 0\.0$"):
        check_real("x", 0.0, 0.0, 3.0, low_open=True)
    with pytest.raises(ValueError, match=r"in \[0, 3\]; got inf$"):
        check_real("x", math.inf, 0.0, 3.0, low_open=False)
    with pytest.raises(ValueError, match=r"got True of type bool$"):
        check_real("x", True, 0.0, 3.0, low_open=False)


def test_check_int():
    assert check_int("n", 4, 1, 4) == 4
    with pytest.raises(ValueError, match=r"^n must be an integer in \[1, 4\]; got 5$"):
        check_int("n", 5, 1, 4)
    with pytest.raises(ValueError, match=r"got 2\.0 of type float$"):
        check_int("n", 2.0, 1, 4)


def test_check_range():
    assert check_range("r", [1, 2], 0.0, 10.0, open_low=True) == (1.0, 2.0)
    with pytest.raises(ValueError, match=r"^r must be a pair \(low, high\) of real numbers; got \(1,\)$"):
        check_range("r", (1,), 0.0, 10.0, open_low=True)
    with pytest.raises(ValueError, match=r"^r must satisfy low <= high; got \(2, 1\)$"):
        check_range("r", (2, 1), 0.0, 10.0, open_low=True)
    with pytest.raises(ValueError, match=r"^r\[0\] must be a finite real number in \(0, 10\]"):
        check_range("r", (0, 1), 0.0, 10.0, open_low=True)


def test_a_number_too_large_for_a_float_is_refused_by_name_not_with_overflow_error():
    with pytest.raises(ValueError, match=r"^x must be a finite real number in \[0, 3\]; got an integer of 401 digits$"):
        check_real("x", 10**400, 0.0, 3.0, low_open=False)
    with pytest.raises(ValueError, match=r"got a negative integer of 401 digits$"):
        check_real("x", -(10**400), 0.0, 3.0, low_open=False)
    # Past Python's limit on int -> str conversions its repr would raise ValueError itself.
    with pytest.raises(ValueError, match=r"^n must be an integer in \[1, 4\]; got an integer of 5001 digits$"):
        check_int("n", 10**5000, 1, 4)
    with pytest.raises(ValueError, match=r"^r\[1\] must be a finite real number"):
        check_range("r", (1, 10**400), 0.0, 10.0, open_low=True)
    assert check_real("x", 10**20, 0.0, 1e21, low_open=False) == 1e20
