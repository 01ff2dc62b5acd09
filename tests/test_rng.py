"""Counter-based randomness: purity, agreement with the pure-Python twin, quality."""

from __future__ import annotations

import numpy as np
from scipy import stats

from jam_env.engine.rng import (
    counter_uniform,
    counter_uniform_array,
    counter_uniform_py,
    seed_key,
    seed_key_py,
)


def key_of(seed):
    return np.uint64(seed_key(np.uint64(seed)))


def test_matches_pure_python_twin():
    for seed in (0, 1, 12345, 2**63 + 7, 2**64 - 1):
        assert int(key_of(seed)) == seed_key_py(seed)
        for n, r in ((0, 0), (5, 3), (999_999, 2**40), (2**31, 17)):
            assert counter_uniform(key_of(seed), n, r) == counter_uniform_py(seed, n, r)


def test_pure_function_and_open_interval():
    key = key_of(3)
    n = np.arange(200_000, dtype=np.int64) % 1000
    r = np.arange(200_000, dtype=np.int64) // 1000
    a = counter_uniform_array(key, n, r)
    b = counter_uniform_array(key, n[::-1].copy(), r[::-1].copy())[::-1]
    np.testing.assert_array_equal(a, b)  # order of evaluation does not matter
    assert a.min() > 0.0 and a.max() < 1.0
    assert not np.array_equal(a, counter_uniform_array(key_of(4), n, r))


def test_uniformity_across_springs_and_resets():
    key = key_of(7)
    count = np.arange(100_000, dtype=np.int64)
    across_springs = counter_uniform_array(key, count, np.zeros_like(count))
    along_resets = counter_uniform_array(key, np.full_like(count, 17), count)
    for sample in (across_springs, along_resets):
        assert stats.kstest(sample, "uniform").pvalue > 1e-3
        counts, _ = np.histogram(sample, bins=100, range=(0, 1))
        assert stats.chisquare(counts).pvalue > 1e-3


def test_independence_between_neighbouring_springs_and_resets():
    key = key_of(11)
    n = np.arange(50_000, dtype=np.int64)
    r = np.full(50_000, 3, dtype=np.int64)
    u = counter_uniform_array(key, n, r)
    u_next_spring = counter_uniform_array(key, n + 1, r)
    u_next_reset = counter_uniform_array(key, n, r + 1)
    for other in (u_next_spring, u_next_reset):
        corr = np.corrcoef(u, other)[0, 1]
        assert abs(corr) < 4.0 / np.sqrt(u.size)
        joint, _, _ = np.histogram2d(u, other, bins=10, range=[[0, 1], [0, 1]])
        assert stats.chisquare(joint.ravel()).pvalue > 1e-3
