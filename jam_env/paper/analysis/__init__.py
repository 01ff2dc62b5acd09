"""Analysis of drag-model runs: observables, spectra, power-law fits, sweep executors.

Submodules:

* ``observables`` - estimates with errors, sawtooth periods, log-log slopes,
  nucleation depths (Fig. 2a-d, 3a inset);
* ``spectrum`` - Welch power spectrum, peak and tail exponent (Fig. 2e);
* ``powerlaw_fit`` - ML avalanche exponents with KS-chosen ``xmin`` and the
  likelihood ratio against the exponential (Fig. 3a, 3b);
* ``executors`` - serial, local-process and Dask executors for sweeps.

Needs the ``paper`` extra (scipy, powerlaw, tqdm): ``pip install '.[paper]'`` in a clone.
"""

from ..._extras import needs_extra

with needs_extra("paper", "jam_env.paper.analysis", ("scipy", "powerlaw", "tqdm")):
    from .executors import DaskExecutor, ProcessExecutor, SerialExecutor, make_executor
    from .observables import (
        Estimate,
        drop_times,
        loglog_slope,
        mean_estimate,
        nucleation_depth_histogram,
        periods_from_events,
        ramp_fits,
        sawtooth_period,
        spanning_steps,
    )
    from .powerlaw_fit import PowerLawFit, fit_power_law, likelihood_ratio_profile, log_binned_pdf
    from .spectrum import peak_frequency, power_spectrum, tail_exponent

__all__ = [
    "DaskExecutor", "Estimate", "PowerLawFit", "ProcessExecutor", "SerialExecutor", "drop_times",
    "fit_power_law", "likelihood_ratio_profile", "log_binned_pdf", "loglog_slope", "make_executor",
    "mean_estimate", "nucleation_depth_histogram", "peak_frequency", "periods_from_events",
    "power_spectrum", "ramp_fits", "sawtooth_period", "spanning_steps", "tail_exponent",
]
