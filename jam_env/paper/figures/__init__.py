"""The figures of the reproduction, one module each, named after the PNG it saves.

* ``fig2abc_sawtooth`` - Fig. 2a-c: straight ramps of slope ``K``;
* ``fig2d_mean_force`` - Fig. 2d: ``F/d ~ H^2`` (the (d, K, H) sweep);
* ``fig2e_inset_period`` - Fig. 2e inset: ``TK/d ~ H^2`` from the same sweep's cycles;
* ``fig2e_power_spectrum`` - Fig. 2e: ``f^-2`` tail, peak at ``1/T``;
* ``fig3a_avalanche_sizes`` - Fig. 3a: ``tau = 2.4`` on five parameter sets; inset: nucleation depth;
* ``fig3b_soft_grains`` - Fig. 3b: soft grains, exponential ``P(s)``;
* ``tau_vs_load_step`` - not in the paper: ``tau`` against the loading per step.

Each defines one ``jam_env.paper.experiment.Figure`` with the claims it checks;
``FIGURES`` is the order in which ``jam_env.paper.reproduce`` analyses and saves them.
"""

from ..._extras import needs_extra

with needs_extra("paper", "jam_env.paper.figures"):
    from ..experiment import Figure
    from .fig2abc_sawtooth import Sawtooth
    from .fig2d_mean_force import MeanForce
    from .fig2e_inset_period import Period
    from .fig2e_power_spectrum import PowerSpectrum
    from .fig3a_avalanche_sizes import FIG3A_SETS, AvalancheSizes
    from .fig3b_soft_grains import SoftGrains
    from .tau_vs_load_step import LoadStep

#: The figures of a reproduction, in the order they are analysed and saved (a later one may read
#: what an earlier one found: the period reads the mean-force sweep, the load step the Fig. 3a fit).
FIGURES: tuple[Figure, ...] = (Sawtooth(), MeanForce(), Period(), PowerSpectrum(), AvalancheSizes(), SoftGrains(),
                               LoadStep())

__all__ = ["FIG3A_SETS", "FIGURES", "AvalancheSizes", "LoadStep", "MeanForce", "Period", "PowerSpectrum",
           "Sawtooth", "SoftGrains"]
