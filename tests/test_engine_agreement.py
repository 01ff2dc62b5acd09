"""The fast engine against the paper transcription, with the same counter-based draws.

Both engines must reset the same springs in the same steps (step, size and depth
equal) and agree on forces and slips to 1e-9 relative, over 10^6 steps each.
"""

from __future__ import annotations

import numpy as np
import pytest

from jam_env import DragParams, Simulator, simulate

N_STEPS = 1_000_000

SCENES = {
    "paper_d1_H1000": DragParams.paper(),
    "d3_H300": DragParams.paper(d=3, H=300),
    "eq3_approximation": DragParams.paper(H=400, exact=False, K=5.0),
    "soft_grains_k0_1e-6": DragParams.paper(H=1000, k0=1e-6),
}


def assert_same_run(ref, fast, force_rtol=1e-9):
    a, b = ref.avalanches, fast.avalanches
    assert len(a) == len(b)
    assert len(a) > 0
    for field in ("step", "size", "depth"):
        np.testing.assert_array_equal(a[field], b[field], err_msg=field)
    np.testing.assert_allclose(b["slip"], a["slip"], rtol=1e-9, atol=0)
    np.testing.assert_allclose(b["force_drop"], a["force_drop"], rtol=1e-9, atol=0)
    assert ref.force.shape == fast.force.shape
    np.testing.assert_allclose(fast.force, ref.force, rtol=force_rtol, atol=0)


@pytest.mark.parametrize("name", sorted(SCENES))
def test_engines_agree_step_for_step(name):
    params = SCENES[name]
    ref = simulate(params, N_STEPS, seed=11, engine="reference", force_every=10)
    fast = simulate(params, N_STEPS, seed=11, engine="fast", force_every=10)
    assert_same_run(ref, fast)
    if name != "soft_grains_k0_1e-6":
        # The sawtooth scenes must actually contain system-spanning avalanches.
        assert fast.stats["spanning"] >= 3
    else:
        # Soft grains (k_t << K): no sawtooth, only small avalanches.
        assert fast.stats["spanning"] == 0


def test_engines_agree_when_controls_change_between_calls():
    params = DragParams.paper(H=300, d=2)
    schedule = [(40_000, 1.0, 1.0), (25_000, 5.0, 1.0), (30_000, 0.3, 2.5), (5_000, 20.0, 0.1),
                (50_000, 1.0, 0.0), (100_000, 2.0, 1.0)] * 4
    runs = {}
    for engine in ("reference", "fast"):
        sim = Simulator(params, seed=5, engine=engine)
        parts = [sim.advance(n, K=K, v=v, force_every=7) for n, K, v in schedule]
        runs[engine] = parts
        assert sim.step_count == sum(n for n, _, _ in schedule)
    assert sum(n for n, _, _ in schedule) >= 1_000_000
    total = 0
    for ref, fast in zip(runs["reference"], runs["fast"]):
        if len(ref.avalanches) or len(fast.avalanches):
            assert_same_run(ref, fast)
        np.testing.assert_allclose(fast.force, ref.force, rtol=1e-9, atol=0)
        total += len(fast.avalanches)
    assert total > 1000


def test_agreement_over_many_short_calls():
    """Chunked advance calls (as an environment makes them) agree too."""
    params = DragParams.paper(H=120)
    sims = {e: Simulator(params, seed=3, engine=e) for e in ("reference", "fast")}
    for _ in range(400):
        out = {e: s.advance(137, force_every=1) for e, s in sims.items()}
        if len(out["reference"].avalanches) or len(out["fast"].avalanches):
            assert_same_run(out["reference"], out["fast"])
        np.testing.assert_allclose(out["fast"].force, out["reference"].force, rtol=1e-9)
    assert sims["fast"].force == pytest.approx(sims["reference"].force_exact(), rel=1e-9)
