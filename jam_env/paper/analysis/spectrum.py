"""Power spectrum of the drag force (Fig. 2e) with ``scipy.signal``.

Frequencies are in cycles per unit of ``sample_interval`` (cycles per step when
the force is sampled every step), so ``peak_frequency * T`` is dimensionless.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from .observables import Estimate, loglog_slope


def power_spectrum(force: np.ndarray, sample_interval: float = 1.0,
                   nperseg: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Welch estimate (Hann window, half overlap, mean removed) of the PSD of ``force``.

    ``nperseg`` defaults to the whole signal rounded down to a power of two, at
    most ``len(force)``.  Returns ``(frequency, psd)`` without the zero frequency.
    """
    f = np.asarray(force, dtype=float)
    if f.size < 16:
        raise ValueError(f"a spectrum needs at least 16 samples; got {f.size}")
    if nperseg is None:
        nperseg = 1 << int(math.floor(math.log2(f.size)))
    nperseg = int(min(nperseg, f.size))
    freq, psd = signal.welch(f, fs=1.0 / sample_interval, window="hann", nperseg=nperseg,
                             detrend="constant", scaling="density")
    return freq[1:], psd[1:]


def peak_frequency(freq: np.ndarray, psd: np.ndarray, fmin: float = 0.0) -> float:
    """Frequency of the largest spectral peak above ``fmin``.

    Peaks are found with ``scipy.signal.find_peaks`` on ``log psd``; the
    position is refined by a parabola through the peak bin and its neighbours
    in ``log psd`` (sub-bin accuracy for a line much narrower than the window).
    """
    sel = freq > fmin
    f, p = freq[sel], np.log(psd[sel])
    peaks, _ = signal.find_peaks(p)
    if peaks.size == 0:
        return float(f[int(np.argmax(p))])
    k = int(peaks[np.argmax(p[peaks])])
    if 0 < k < f.size - 1:
        y0, y1, y2 = p[k - 1], p[k], p[k + 1]
        denom = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom != 0 else 0.0
        return float(f[k] + shift * (f[k + 1] - f[k]))
    return float(f[k])


def tail_exponent(freq: np.ndarray, psd: np.ndarray, fmin: float, fmax: float,
                  n_bins: int = 30) -> Estimate:
    """Log-log slope of the PSD between ``fmin`` and ``fmax`` (the paper: ``~f^-2``).

    The spectrum is first averaged in ``n_bins`` logarithmic frequency bins so
    that each decade weighs the same; the slope error comes from the scatter
    about the fitted line.
    """
    sel = (freq >= fmin) & (freq <= fmax)
    if np.count_nonzero(sel) < 3:
        raise ValueError(f"need at least 3 spectral points in [{fmin:g}, {fmax:g}]")
    f, p = freq[sel], psd[sel]
    edges = np.geomspace(f[0], f[-1] * (1 + 1e-12), n_bins + 1)
    which = np.digitize(f, edges) - 1
    fx, py = [], []
    for b in range(n_bins):
        m = which == b
        if np.any(m):
            fx.append(np.exp(np.mean(np.log(f[m]))))
            py.append(np.mean(p[m]))
    return loglog_slope(fx, py)
