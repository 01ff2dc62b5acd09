"""Determinism: the same seed gives bitwise-identical trajectories.

Across two fresh interpreter processes (with different hash seeds), before and
after pickling (every protocol, at awkward moments of a run), and however a run
is split into calls.  A different seed must give a different trajectory, so
the fingerprints below do depend on the physics.
"""

from __future__ import annotations

import copy
import hashlib
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jam_env import ENGINES, DragParams, Simulator

ROOT = Path(__file__).resolve().parents[1]

#: A run with control changes, including an extreme one, on a scene with rebases and spanning avalanches.
DECISIONS = [(5000, 1.0, 1.0), (1, 1e3, 2.0), (777, 0.3, 1.0), (3000, 1e-3, 1e3), (2500, 1.0, 0.0),
             (4000, 2.0, 0.7)]


def run_fingerprint(engine: str, seed: int) -> str:
    """SHA-256 over forces, avalanche records, stats and the final saved state of a fixed run."""
    sim = Simulator(DragParams(d=2, H=40), seed=seed, engine=engine)
    digest = hashlib.sha256()
    for n, K, v in DECISIONS:
        out = sim.advance(n, K=K, v=v, force_every=1)
        digest.update(out.force.tobytes())
        digest.update(out.avalanches.tobytes())
        digest.update(np.array(list(out.stats.values())).tobytes())
        digest.update(np.float64(sim.force).tobytes())
    for name, array in sorted(sim.get_state()["arrays"].items()):
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from test_physics_determinism import run_fingerprint
for engine in ("fast", "reference"):
    print(engine, run_fingerprint(engine, 2024))
"""


def fingerprints_in_fresh_process(hash_seed: str) -> dict[str, str]:
    env = dict(os.environ, PYTHONHASHSEED=hash_seed)
    out = subprocess.run([sys.executable, "-c", SCRIPT.format(tests=str(ROOT / "tests"))], env=env,
                         cwd=ROOT, capture_output=True, text=True, timeout=300, check=True)
    return dict(line.split() for line in out.stdout.strip().splitlines())


def test_same_seed_same_bits_across_fresh_processes():
    first = fingerprints_in_fresh_process("1")
    second = fingerprints_in_fresh_process("98765")
    assert first == second
    assert first == {engine: run_fingerprint(engine, 2024) for engine in ENGINES}  # and in this one
    # The fingerprint is not blind: another seed changes it, and the engines differ in state layout.
    assert run_fingerprint("fast", 2025) != first["fast"]
    assert first["fast"] != first["reference"]


def same_run(a, b) -> None:
    np.testing.assert_array_equal(a.force, b.force)
    np.testing.assert_array_equal(a.avalanches, b.avalanches)
    assert a.stats == b.stats


def bitwise_equal_states(a: Simulator, b: Simulator) -> None:
    sa, sb = a.get_state(), b.get_state()
    assert {k: v for k, v in sa.items() if k != "arrays"} == {k: v for k, v in sb.items() if k != "arrays"}
    for name in sa["arrays"]:
        np.testing.assert_array_equal(sa["arrays"][name], sb["arrays"][name])
        assert sa["arrays"][name].dtype == sb["arrays"][name].dtype


@pytest.mark.parametrize("engine", ENGINES)
def test_pickle_at_awkward_moments_continues_bit_for_bit(engine):
    """Pickled mid-quiet-stretch, right after a spanning avalanche, and after a control change
    that has not been applied to a step yet (the pending load is folded on the next call)."""
    params = DragParams(d=1, H=60)
    sim = Simulator(params, seed=77, engine=engine)
    moments = []
    sim.advance(1234)
    moments.append("mid-run")
    while True:  # stop just after a spanning avalanche
        out = sim.advance(1)
        if out.avalanches.size and out.avalanches["size"][0] == params.n_springs:
            break
    moments.append("after spanning")
    for moment in moments + ["controls changed, no step yet"]:
        if moment.startswith("controls"):
            sim.set_controls(K=1e4, v=3.0)
        for protocol in range(pickle.HIGHEST_PROTOCOL + 1):
            clone = pickle.loads(pickle.dumps(sim, protocol=protocol))
            bitwise_equal_states(clone, sim)
            assert clone.force == sim.force and (clone.K, clone.v, clone.dt) == (sim.K, sim.v, sim.dt)
        twin = copy.deepcopy(sim)
        for n, K, v in DECISIONS[:3]:
            same_run(clone.advance(n, K=K, v=v), twin.advance(n, K=K, v=v))
        bitwise_equal_states(clone, twin)


def test_pickle_payload_is_the_plain_versioned_state():
    sim = Simulator(DragParams(H=20), seed=5)
    sim.advance(100)
    state = sim.__getstate__()
    assert state["format"] == "jam_env.Simulator" and isinstance(state["version"], int)
    plain = (str, int, float, bool, type(None))

    def check(value):
        if isinstance(value, dict):
            assert all(isinstance(k, str) for k in value)
            for item in value.values():
                check(item)
        else:
            assert isinstance(value, plain) or type(value) is np.ndarray

    check(state)
    # Only the class, numpy's array rebuilder and builtins are referenced by the pickle.
    payload = pickle.dumps(sim)
    assert b"_FastEngine" not in payload and b"jam_env.engine.fast" not in payload


@settings(max_examples=25, deadline=None)
@given(cuts=st.lists(st.integers(0, 20_000), min_size=1, max_size=6),
       force_every=st.sampled_from([0, 1, 3, 1000]), seed=st.integers(0, 2**64 - 1),
       engine=st.sampled_from(ENGINES))
def test_splitting_a_run_does_not_change_a_bit(cuts, force_every, seed, engine):
    params = DragParams(H=25, K=0.7)
    total = 20_000
    whole_sim = Simulator(params, seed=seed, engine=engine)
    whole = whole_sim.advance(total, force_every=force_every)
    sim = Simulator(params, seed=seed, engine=engine)
    points = sorted(set(cuts) | {total})
    parts, done = [], 0
    for point in points:
        parts.append(sim.advance(point - done, force_every=force_every))
        done = point
    np.testing.assert_array_equal(np.concatenate([p.force for p in parts]), whole.force)
    np.testing.assert_array_equal(np.concatenate([p.avalanches for p in parts]), whole.avalanches)
    bitwise_equal_states(sim, whole_sim)
    assert whole.avalanches.size > 0


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**64 - 1), engine=st.sampled_from(ENGINES))
def test_two_fresh_simulators_with_one_seed_agree_and_other_seeds_differ(seed, engine):
    params = DragParams(H=30)
    a = Simulator(params, seed=seed, engine=engine).advance(3000)
    b = Simulator(params, seed=seed, engine=engine).advance(3000)
    same_run(a, b)
    c = Simulator(params, seed=(seed + 1) % 2**64, engine=engine).advance(3000)
    assert not np.array_equal(a.force, c.force)
