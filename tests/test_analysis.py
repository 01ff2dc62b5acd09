"""Analysis functions on synthetic data with known answers."""

import numpy as np
import pytest
from scipy import stats

from jam_env.paper.analysis import (
    SerialExecutor,
    drop_times,
    fit_power_law,
    loglog_slope,
    make_executor,
    mean_estimate,
    nucleation_depth_histogram,
    peak_frequency,
    power_spectrum,
    ramp_fits,
    sawtooth_period,
    tail_exponent,
)
from jam_env.paper.analysis.powerlaw_fit import exponential_xmin, log_binned_pdf, sizes_from_histogram


def sawtooth(period: int, n_periods: int, slope: float = 2.0, base: float = 10.0) -> np.ndarray:
    t = np.arange(period * n_periods)
    return base + slope * (t % period)


@pytest.mark.parametrize("tau", [2.0, 2.5, 3.0])
def test_power_law_exponent_recovered(tau):
    rng = np.random.default_rng(7)
    sizes = stats.zipf.rvs(tau, size=40_000, random_state=rng)
    fit = fit_power_law(sizes)
    assert abs(fit.tau - tau) < 4 * fit.stderr + 0.01
    assert fit.R > 0 and fit.p < 1e-3  # a power law beats the exponential
    assert fit.n_tail <= fit.n == sizes.size


def test_power_law_fixed_xmin_and_exponent_near_three_not_clipped():
    rng = np.random.default_rng(1)
    sizes = stats.zipf.rvs(3.4, size=60_000, random_state=rng)
    fit = fit_power_law(sizes, xmin=1)
    assert fit.xmin == 1
    assert abs(fit.tau - 3.4) < 4 * fit.stderr + 0.01  # powerlaw's default range would cap it at 3


def test_exponential_sample_favours_exponential():
    rng = np.random.default_rng(3)
    sizes = rng.geometric(0.3, size=30_000)  # P(s) ~ exp(-lambda s), lambda = -log(0.7)
    best = exponential_xmin(sizes, range(1, 8))
    assert abs(best["exp_rate"] - (-np.log(0.7))) < 0.03
    fit = fit_power_law(sizes, xmin=best["xmin"])
    assert fit.R < 0 and fit.p < 1e-3


def test_too_few_sizes_rejected():
    with pytest.raises(ValueError, match="at least 10"):
        fit_power_law([1, 2, 3])


def test_histogram_round_trip_and_binned_pdf():
    sizes = np.array([1, 1, 2, 5, 5, 5, 9])
    np.testing.assert_array_equal(sizes_from_histogram(np.bincount(sizes)), np.sort(sizes))
    x, p = log_binned_pdf(np.random.default_rng(0).integers(1, 100, 5000))
    assert np.all(np.diff(x) > 0) and np.all(p > 0)


def test_sawtooth_period_and_ramps():
    f = sawtooth(97, 30)
    est = sawtooth_period(f, sample_interval=1.0)
    assert est.value == pytest.approx(97.0)
    assert est.n == 28 and est.stderr == pytest.approx(0.0)
    drops = drop_times(f)
    ramps = ramp_fits(np.arange(f.size), f, drops)
    np.testing.assert_allclose(ramps[:, 0], 2.0)
    np.testing.assert_allclose(ramps[:, 1], 1.0)
    assert sawtooth_period(f, sample_interval=0.5).value == pytest.approx(48.5)


def test_sawtooth_spectrum_peak_and_tail():
    period = 200
    f = sawtooth(period, 400)
    freq, psd = power_spectrum(f, 1.0, nperseg=period * 64)
    assert peak_frequency(freq, psd) * period == pytest.approx(1.0, abs=0.01)


def test_jittered_sawtooth_tail_is_f_minus_2():
    # Ramps of random length (mean 200, as in the model): the harmonics merge into an f^-2 continuum.
    rng = np.random.default_rng(4)
    f = np.concatenate([2.0 * np.arange(n) for n in rng.integers(150, 250, 400)])
    freq, psd = power_spectrum(f, 1.0, nperseg=2**14)
    tail = tail_exponent(freq, psd, 5.0 / 200, 0.1)
    assert tail.value == pytest.approx(-2.0, abs=0.1)


def test_white_noise_spectrum_is_flat():
    x = np.random.default_rng(2).normal(size=2**16)
    freq, psd = power_spectrum(x, 1.0, nperseg=2**10)
    assert abs(tail_exponent(freq, psd, 0.01, 0.4).value) < 0.1


def test_loglog_slope_and_mean():
    H = np.array([100, 200, 400, 800, 1600.0])
    y = 0.27 * H**2 * (1 + 0.001 * np.array([1, -1, 1, -1, 1]))
    s = loglog_slope(H, y, 0.001 * y)
    assert abs(s.value - 2.0) < 5 * s.stderr + 1e-3 and s.n == 5
    m = mean_estimate([1.0, 2.0, 3.0, 4.0])
    assert m.value == 2.5 and m.stderr == pytest.approx(np.std([1, 2, 3, 4], ddof=1) / 2) and m.n == 4
    with pytest.raises(ValueError):
        loglog_slope([1, 2], [1, 4])


def test_nucleation_histogram_uniform_and_deep():
    rng = np.random.default_rng(5)
    uni = nucleation_depth_histogram(rng.integers(1, 1001, 5000), 1000, bin_width=25)
    assert len(uni["counts"]) == 40 and sum(uni["counts"]) == 5000
    assert abs(uni["mean_normalised_depth"] - 0.5) < 4 * uni["stderr"]
    deep = nucleation_depth_histogram(np.ceil(1000 * np.sqrt(rng.random(5000))).astype(int), 1000)
    assert deep["mean_normalised_depth"] - 0.5 > 10 * deep["stderr"] and deep["ks_uniform_p"] < 1e-6


def _square(x):
    return x * x


def test_executors_keep_task_order():
    tasks = list(range(12))
    assert SerialExecutor(progress=False).map(_square, tasks) == [x * x for x in tasks]
    assert make_executor("process", workers=2, progress=False).map(_square, tasks) == [x * x for x in tasks]
    with pytest.raises(ValueError, match="executor must be one of"):
        make_executor("mpi")
    with pytest.raises(ValueError, match="workers"):
        make_executor("process", workers=0)


def test_dask_executor_on_local_cluster():
    distributed = pytest.importorskip("distributed")
    from jam_env.paper.analysis import DaskExecutor

    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                       dashboard_address=None)
    try:
        with distributed.Client(cluster) as client:
            out = DaskExecutor(client, progress=False).map(_square, list(range(8)))
        assert out == [x * x for x in range(8)]
    finally:
        cluster.close()
