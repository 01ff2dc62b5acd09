"""Replaying an env's decision on a ``Simulator``: the independent recomputation several tests share.

The env's engine row becomes a ``Simulator`` (same thresholds to come, same springs); the decision
is replayed with the ``K``, ``v`` and sub-step count the env reports, recording the force after
every step and every avalanche, and what the decision moved is rebuilt from that trace alone (no
kernel helper of the env is called).
"""

from __future__ import annotations

import numpy as np
from gymnasium.utils import seeding

from jam_env.engine.simulator import STATE_FORMAT, STATE_VERSION, Simulator


def engine_seed(reset_seed: int) -> int:
    """The engine seed of an env reset with ``reset_seed``: its generator's first draw (``JamDragEnv.reset``)."""
    generator, _ = seeding.np_random(reset_seed)
    return int(generator.integers(0, 2**63))


def simulator_at(env, seed: int) -> Simulator:
    """A fast-engine ``Simulator`` holding the (single) env's current engine state."""
    b = env._batch
    p = b.medium(0)  # the episode's medium (the scene itself without a prior)
    arrays = {name: part.copy() for name, part in b.engine_state(0).items()}
    # The task's media are uniform beds: the bed's own arrays are a fresh simulator's of the same scene.
    fresh = Simulator(p, seed=seed).get_state()["arrays"]
    arrays.update({name: fresh[name] for name in ("layer", "bstate", "layer_start", "layer_k0")})
    state = {"format": STATE_FORMAT, "version": STATE_VERSION, "engine": "fast", "seed": seed,
             "params": p.as_dict(), "controls": {"K": p.K, "v": p.v, "dt": p.dt}, "arrays": arrays}
    return Simulator.from_state(state)


def replay_decision(sim: Simulator, K: float, v: float, dt: float, n_sub: int) -> dict:
    """Advance ``sim`` by ``n_sub`` steps and return the decision's trace and what it moved.

    ``forces`` are the forces after each step, ``slips`` and ``sizes`` the avalanches' (in step
    order), ``F_after`` the force right after each avalanche; ``advance`` is the relative advance
    ``n_sub*dU + sum D`` and ``work`` the drag work ``sum dU*(F_before + k_t*dU/2) + sum D*(F_after + K*D/2)``.
    """
    p = sim.params
    k_t = p.k0 * p.d * p.H * (p.H + 1) / 2
    dU = K * v * dt / ((k_t + K) if p.exact else k_t)
    force_start, start = sim.force, sim.step_count
    run = sim.advance(n_sub, K=K, v=v, dt=dt, force_every=1, record_avalanches=True)
    forces = run.force
    assert forces.shape == (n_sub,)
    av = run.avalanches
    slips = av["slip"]
    F_after = forces[av["step"] - start - 1]
    F_before = np.concatenate([[force_start], forces[:-1]])
    work = np.sum(dU * (F_before + k_t * dU / 2)) + np.sum(slips * (F_after + K * slips / 2))
    return {"forces": forces, "slips": slips, "sizes": av["size"].astype(float), "F_after": F_after,
            "advance": n_sub * dU + slips.sum(), "work": work}
