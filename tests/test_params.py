"""DragParams validation and derived constants."""

from __future__ import annotations

import math

import pytest

from jam_env import DragParams


def test_paper_defaults():
    p = DragParams.paper()
    assert (p.d, p.H, p.f0, p.g0, p.g1, p.K, p.k0, p.v, p.dt, p.exact) == (1, 1000, 0.5, 0.5, 0.7, 1.0, 1.0,
                                                                           1.0, 1.0, True)
    assert p.k_t == 1000 * 1001 / 2
    assert DragParams.paper(d=5, H=10).k_t == 5 * 10 * 11 / 2


def test_compression_per_step_eqs_1_to_3():
    p = DragParams.paper(H=10, K=2.0, v=3.0, dt=0.5)
    assert p.compression_per_step() == pytest.approx(2.0 * 3.0 * 0.5 / (55 + 2.0))
    assert p.replace(exact=False).compression_per_step() == pytest.approx(2.0 * 3.0 * 0.5 / 55)
    assert p.period_estimate() == pytest.approx(0.2 / (2.0 * 3.0 / 57))
    assert math.isinf(p.replace(v=0.0).period_estimate())


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("d", 0, "d must be an integer in [1,"),
        ("H", 2.5, "H must be an integer"),
        ("H", True, "H must be an integer"),
        ("K", 0.0, "K must be a finite real number in (0,"),
        ("K", float("nan"), "K must be a finite real number"),
        ("k0", -1.0, "k0 must be"),
        ("v", -0.1, "v must be a finite real number in [0,"),
        ("v", float("inf"), "v must be"),
        ("dt", 0.0, "dt must be"),
        ("f0", -1.0, "f0 must be"),
        ("g0", 0.4, "g0 must be a finite real number in [0.5,"),
        ("g1", 0.45, "g1 must be a finite real number in [0.5,"),
        ("exact", 1, "exact must be a bool"),
        ("K", "1", "K must be a finite real number"),
    ],
)
def test_invalid_values_name_field_and_range(field, value, fragment):
    with pytest.raises(ValueError) as err:
        DragParams.paper(**{field: value})
    assert fragment in str(err.value)


def test_g1_must_exceed_f0_and_unknown_fields():
    with pytest.raises(ValueError, match="g1 must be greater than f0"):
        DragParams(f0=0.5, g0=0.5, g1=0.5)
    with pytest.raises(ValueError, match="unknown DragParams field"):
        DragParams.paper(height=3)
    with pytest.raises(ValueError, match="d\\*H"):
        DragParams(d=10_000, H=10_000)
    p = DragParams(f0=0.5, g0=0.6, g1=0.6)  # deterministic thresholds are allowed
    assert p.theta_span == 0.0 and p.theta_low == pytest.approx(0.1)


def test_frozen():
    p = DragParams.paper()
    with pytest.raises(AttributeError):
        p.K = 2.0
