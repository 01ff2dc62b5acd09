"""Chunking, pickling and saved states continue a run bit for bit."""

from __future__ import annotations

import copy
import pickle
import tracemalloc

import numpy as np
import pytest

from jam_env import ENGINES, DragParams, Simulator, simulate


def same(a, b):
    np.testing.assert_array_equal(a.force, b.force)
    np.testing.assert_array_equal(a.avalanches, b.avalanches)


@pytest.mark.parametrize("engine", ENGINES)
def test_split_calls_equal_one_call(engine):
    params = DragParams.paper(H=150)
    whole = simulate(params, 60_000, seed=8, engine=engine, force_every=3)
    sim = Simulator(params, seed=8, engine=engine)
    parts = [sim.advance(n, force_every=3) for n in (1, 999, 20_000, 7, 38_993)]
    np.testing.assert_array_equal(np.concatenate([p.force for p in parts]), whole.force)
    np.testing.assert_array_equal(np.concatenate([p.avalanches for p in parts]), whole.avalanches)
    assert sim.step_count == 60_000


@pytest.mark.parametrize("engine", ENGINES)
def test_pickle_and_state_roundtrip_continue_identically(engine):
    params = DragParams.paper(d=2, H=80)
    sim = Simulator(params, seed=21, engine=engine)
    sim.advance(33_333, K=2.0, v=0.7)
    clones = [pickle.loads(pickle.dumps(sim)), copy.deepcopy(sim), Simulator.from_state(sim.get_state())]
    reference = sim.advance(50_000, force_every=1)
    for clone in clones:
        assert (clone.K, clone.v, clone.dt) == (2.0, 0.7, 1.0)
        same(clone.advance(50_000, force_every=1), reference)
        assert clone.force == sim.force


def test_corrupt_state_is_rejected_and_source_untouched():
    sim = Simulator(DragParams.paper(H=50), seed=1)
    sim.advance(5000)
    good = sim.get_state()
    bad_version = dict(good, version=99)
    with pytest.raises(ValueError, match="version"):
        Simulator.from_state(bad_version)
    shape = copy.deepcopy(good)
    shape["arrays"]["R"] = shape["arrays"]["R"][:-1]
    with pytest.raises(ValueError, match="'R'.*shape"):
        Simulator.from_state(shape)
    positions = copy.deepcopy(good)
    positions["arrays"]["P"] = positions["arrays"]["P"][::-1].copy()
    with pytest.raises(ValueError, match="P must equal R \\+ theta"):
        Simulator.from_state(positions)
    nan = copy.deepcopy(good)
    nan["arrays"]["theta"][3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        Simulator.from_state(nan)
    params = copy.deepcopy(good)
    params["params"]["K"] = -1
    with pytest.raises(ValueError, match="K must be"):
        Simulator.from_state(params)
    with pytest.raises(ValueError, match="format"):
        Simulator.from_state({"version": 1})
    before = sim.force
    sim.advance(10)  # the source simulator is still usable
    assert sim.force_exact() == pytest.approx(sim.force, rel=1e-9) and sim.step_count == 5010
    assert before > 0


def test_memory_does_not_grow_with_steps_when_nothing_is_recorded():
    params = DragParams.paper()
    sim = Simulator(params, seed=0)
    sim.advance(10_000, force_every=0, record_avalanches=False)  # compile and warm up
    tracemalloc.start()
    out = sim.advance(10**9, force_every=0, record_avalanches=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert out.stats["steps"] == 10**9
    assert out.stats["spanning"] > 1000  # thousands of sawtooth cycles were simulated
    assert peak < 200_000
    assert sim.force == pytest.approx(sim.force_exact(), rel=1e-9)


def test_advance_validates_controls_and_keeps_state():
    sim = Simulator(DragParams.paper(H=20), seed=0)
    sim.advance(100)
    for kwargs, fragment in (({"K": 0.0}, "K must be"), ({"v": float("nan")}, "v must be"),
                             ({"dt": -1.0}, "dt must be"), ({"force_every": -1}, "force_every must be"),
                             ({"n_steps": 1.5}, "n_steps must be")):
        args = {"n_steps": 10, **kwargs}
        with pytest.raises(ValueError, match=fragment):
            sim.advance(**args)
    assert sim.step_count == 100 and (sim.K, sim.v) == (1.0, 1.0)
    with pytest.raises(ValueError, match="engine must be one of"):
        Simulator(DragParams.paper(H=20), engine="gpu")
    with pytest.raises(ValueError, match="seed must be"):
        Simulator(DragParams.paper(H=20), seed=-1)
