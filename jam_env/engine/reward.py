"""The reward terms: one table row and one formula each (the kernels, the spaces, the docs read this table).

A decision's reward is ``sum_i w_i * term_i``.  ``REWARD_TERMS`` declares every term: its name
(the key ``info["reward_<name>"]`` and of ``reward_weights``), its default weight and what it
measures.  ``Term`` numbers them in that order.  ``reward_terms`` writes every term of one
decision.  Adding a term is one row here plus one line in ``reward_terms`` (docs/extending.md,
"A reward term", shows the diff).

Lengths are counted in units of ``ell = v_ref*decision_time`` (the medium's advance per
decision at the scene's velocity), forces as ``(F - F0)/F_unit`` (``observation.normalised_force``).
"""

from __future__ import annotations

from collections import namedtuple
from typing import NamedTuple

from numba import njit

from .jit import INLINE_KERNEL
from .kernels_common import STAT_SIZE_SQ_SUM, STAT_SLIP_SQ_SUM
from .observation import normalised_force


class RewardTerm(NamedTuple):
    name: str
    weight: float  #: default weight
    doc: str  #: what the term is, for the docstrings and tables


REWARD_TERMS: tuple[RewardTerm, ...] = (
    RewardTerm("force", 0.0, "minus the time-averaged normalised force of the decision, -(mean F - F0)/F_unit"),
    RewardTerm("slip", 25.0, "minus sum over the decision's avalanches of (K_scene*D/F_unit)**2, D the slip "
                             "of the cylinder (cells)"),
    RewardTerm("size", 0.0, "minus sum over the decision's avalanches of (s/N)**2, s the avalanche size"),
    RewardTerm("progress", 1.0, "the medium's advance relative to the cylinder over ell (progress='relative'), "
                                "or the medium's own advance v/v_ref (progress='medium')"),
    RewardTerm("work", 1.0, "minus the excess drag work integral (F - F0) dx over F_unit*ell, x the "
                            "relative advance"),
)
#: The terms' indices in ``terms`` arrays and weight vectors, in table order (``Term.slip``, ...): a namedtuple
#: of ints, which numba reads as compile-time constants (it cannot index with an ``IntEnum`` before 0.60).
Term = namedtuple("Term", [t.name for t in REWARD_TERMS])(*range(len(REWARD_TERMS)))
TERM_NAMES: tuple[str, ...] = tuple(t.name for t in REWARD_TERMS)
N_TERMS = len(REWARD_TERMS)
DEFAULT_WEIGHTS: tuple[float, ...] = tuple(t.weight for t in REWARD_TERMS)


@njit(**INLINE_KERNEL)
def excess_work(work, advance, force_offset):
    """Drag work above the ambient force, ``integral (F - F0) dx = work - F0*x`` (force x cells)."""
    return work - force_offset * advance


@njit(**INLINE_KERNEL)
def reward_terms(d, task, terms):
    """Write every term of one decision into ``terms`` and return the weighted sum.

    ``d`` is the decision's ``Decision`` summary (``decision.py``), ``task`` the task record.
    """
    ell = task.unit_length
    terms[Term.force] = -normalised_force(d.mean_force, task.force_offset, task.force_unit)
    terms[Term.slip] = -d.stats[STAT_SLIP_SQ_SUM] * task.slip_unit ** 2
    terms[Term.size] = -d.stats[STAT_SIZE_SQ_SUM] / (d.n_springs * d.n_springs)
    terms[Term.progress] = d.advance / ell if task.progress_relative else d.v / task.v_ref
    terms[Term.work] = -excess_work(d.work, d.advance, task.force_offset) / (task.force_unit * ell)
    reward = 0.0
    for i in range(terms.shape[0]):
        reward += task.weights[i] * terms[i]
    return reward
