"""The layered bed (``jam_env/engine/bed.py``; docs/model.md, "A layered bed") in both engines.

Oracles: a plain-Python transcription of the paper's algorithm with per-spring stiffnesses (below),
the reference engine against the fast one, and the uniform medium's own code path for a bed whose
layers all have the scene's ``k0``.
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from jam_env import DragParams, InvalidArgumentError, LayeredBed, Simulator
from jam_env.engine.bed import MAX_LAYERS
from jam_env.engine.rng import counter_uniform_py


def python_bed_run(params: DragParams, layers, seed: int, K: float, v: float, dt: float, n_steps: int):
    """The paper's algorithm on a layered bed, written out in plain Python floats.

    Spring ``n`` has stiffness ``k0(layer_n)*j``; a step loads every spring by ``k_n*dU`` with
    ``dU = K*v*dt/(k_t + K)``, ``k_t = sum_n k_n`` at the step's start; parallel sweeps reset every spring
    at or past its threshold and push the others by ``released/(K + sum' k_n)``; the springs reset in the
    step join the layer at the relative advance where it ends.  Returns the events ``(step, size, depth)``,
    the force after every step, the position and the springs' layers.
    """
    d, H, f0, g0, g1 = params.d, params.H, params.f0, params.g0, params.g1
    n_springs = d * H
    depth = [n // d + 1 for n in range(n_springs)]
    starts = [-math.inf] + [x for x, _ in layers]
    k0s = [params.k0] + [k for _, k in layers]
    layer = [0] * n_springs
    rcount = [0] * n_springs
    f = [f0 * j for j in depth]
    g = [g0 * j + (g1 - g0) * j * counter_uniform_py(seed, n, 0) for n, j in enumerate(depth)]
    position, events, forces = 0.0, [], []
    for step in range(1, n_steps + 1):
        k = [k0s[layer[n]] * depth[n] for n in range(n_springs)]
        dU = K * v * dt / (sum(k) + K)
        f = [f[n] + k[n] * dU for n in range(n_springs)]
        reset = [False] * n_springs
        size, slip, first_depth, best = 0, 0.0, 0, -math.inf
        first_sweep = True
        while True:
            failing = [n for n in range(n_springs) if not reset[n] and f[n] >= g[n]]
            if not failing:
                break
            if first_sweep:
                for n in failing:
                    overshoot = (f[n] - g[n]) / k[n]
                    if overshoot > best:
                        best, first_depth = overshoot, depth[n]
                first_sweep = False
            released = 0.0
            for n in failing:
                released += f[n] - f0 * depth[n]
                f[n] = f0 * depth[n]
                rcount[n] += 1
                g[n] = g0 * depth[n] + (g1 - g0) * depth[n] * counter_uniform_py(seed, n, rcount[n])
                reset[n] = True
            size += len(failing)
            back = released / (K + sum(k[n] for n in range(n_springs) if not reset[n]))
            slip += back
            f = [f[n] + (0.0 if reset[n] else k[n] * back) for n in range(n_springs)]
        position += dU + slip
        joined = max(L for L in range(len(starts)) if starts[L] <= position)
        for n in range(n_springs):
            if reset[n]:
                layer[n] = joined
        if size:
            events.append((step, size, first_depth))
        forces.append(sum(f))
    return events, np.array(forces), position, layer


def events_of(run) -> list[tuple[int, int, int]]:
    a = run.avalanches
    return list(zip(a["step"].tolist(), a["size"].tolist(), a["depth"].tolist()))


# Small scenes whose runs cross three boundaries, soft to stiff and back: one in stick-slip (spanning
# avalanches carry most springs over at once), one with a stiff holder (springs cross one by one).
SMALL = DragParams.paper(H=12, K=40.0)
SMALL_LAYERS = [(3.0, 4.0), (6.0, 0.25), (9.0, 1.5)]
PYTHON_SCENES = {
    "stick_slip": (SMALL, SMALL_LAYERS, 0.002),
    "stiff_holder": (DragParams.paper(H=12, K=200.0), [(15.0, 3.0), (30.0, 0.4), (45.0, 1.2)], 0.01),
}


@pytest.mark.parametrize("engine", ["reference", "fast"])
@pytest.mark.parametrize("scene", sorted(PYTHON_SCENES))
def test_engines_match_a_plain_python_transcription_across_boundaries(scene, engine):
    params, layers, dt = PYTHON_SCENES[scene]
    K, v, n_steps = params.K, 1.0, 6000
    events, forces, position, layer = python_bed_run(params, layers, 4, K, v, dt, n_steps)
    sim = Simulator(params, seed=4, engine=engine, layers=layers)
    mixed = 0
    runs = []
    for _ in range(600):  # in pieces: the layers are seen in between, and splitting must change nothing
        runs.append(sim.advance(n_steps // 600, K=K, v=v, dt=dt))
        mixed += len(set(sim.spring_layers().ravel().tolist())) > 1
    print(scene, engine, "pieces with springs of two layers:", mixed)
    assert mixed >= 3, "the run must hold springs of two layers at once (a boundary crossed spring by spring)"
    got_events = [e for r in runs for e in events_of(r)]
    assert got_events == events
    assert len(events) > 100
    np.testing.assert_allclose(np.concatenate([r.force for r in runs]), forces, rtol=1e-9, atol=0)
    assert sim.position == pytest.approx(position, rel=1e-9)
    assert sim.spring_layers().ravel().tolist() == layer
    assert position > layers[-1][0], "the run must reach the last layer"


SCENES = {
    "sawtooth_d1": (DragParams.paper(H=100, K=5.0), [(40.0, 3.0), (95.0, 0.2), (160.0, 1.0)], 0.01, 60_000),
    "d3_eq3": (DragParams.paper(d=3, H=30, K=20.0, exact=False), [(10.0, 0.5), (30.0, 6.0)], 0.01, 60_000),
    "stiff_holder": (DragParams.paper(H=60, K=2000.0, k0=1.0), [(0.5, 0.3), (1.0, 8.0)], 0.002, 40_000),
}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_fast_and_reference_engines_agree_on_a_layered_bed(name):
    params, layers, dt, n_steps = SCENES[name]
    runs, sims = {}, {}
    for engine in ("reference", "fast"):
        sim = Simulator(params, seed=9, engine=engine, layers=layers)
        runs[engine] = [sim.advance(n_steps // 4, K=K, dt=dt, force_every=3)
                        for K in (params.K, 3 * params.K, params.K / 2, params.K)]
        sims[engine] = sim
    for ref, fast in zip(runs["reference"], runs["fast"]):
        assert events_of(ref) == events_of(fast)
        np.testing.assert_allclose(fast.avalanches["slip"], ref.avalanches["slip"], rtol=1e-9, atol=0)
        np.testing.assert_allclose(fast.force, ref.force, rtol=1e-9, atol=0)
    ref, fast = sims["reference"], sims["fast"]
    assert fast.position == pytest.approx(ref.position, rel=1e-9)
    assert fast.position > layers[-1][0], "the run must reach the last layer"
    np.testing.assert_array_equal(fast.spring_layers(), ref.spring_layers())
    assert fast.k_t == ref.k_t == pytest.approx(float(np.sum(
        LayeredBed.from_pairs(layers).layer_k0(params)[fast.spring_layers()] * np.arange(1, params.H + 1)[:, None])))
    assert fast.force_exact() == pytest.approx(fast.force, rel=1e-9)
    assert fast.medium_k0 == ref.medium_k0 == layers[-1][1]


def test_a_bed_of_equal_layers_follows_the_uniform_medium():
    """The layered code path on layers that all have the scene's ``k0`` is the uniform medium's physics."""
    params = DragParams.paper(H=80, K=2.0)
    uniform = Simulator(params, seed=2).advance(200_000, dt=0.5)
    sim = Simulator(params, seed=2, layers=[(30.0, params.k0), (300.0, params.k0)])
    layered = sim.advance(200_000, dt=0.5)
    assert sim.position > 300.0
    assert events_of(layered) == events_of(uniform)
    np.testing.assert_allclose(layered.force, uniform.force, rtol=1e-9, atol=0)


@pytest.mark.parametrize("engine", ["reference", "fast"])
def test_no_layers_is_the_uniform_medium_bit_for_bit(engine):
    params = DragParams.paper(H=50, K=4.0)
    runs = [Simulator(params, seed=1, engine=engine, layers=layers).advance(20_000 if engine == "fast" else 5000)
            for layers in (None, [], LayeredBed())]
    for run in runs[1:]:
        np.testing.assert_array_equal(run.force, runs[0].force)
        np.testing.assert_array_equal(run.avalanches, runs[0].avalanches)
        assert run.stats == runs[0].stats


def test_the_loading_slope_follows_the_springs_layers():
    """Between events the force rises by ``k_t*dU`` per step with the ``k_t`` of the springs' layers."""
    params = DragParams.paper(H=40, K=10.0)
    sim = Simulator(params, seed=6, layers=[(2.0, 5.0)])
    sim.advance(40_000, dt=0.01, record_avalanches=False)
    assert 0 < np.sum(sim.spring_layers() == 1) < params.n_springs or sim.k_t == 5.0 * params.depth_sum
    k_t = sim.k_t
    before = sim.force
    run = sim.advance(1, dt=0.01)
    if len(run.avalanches) == 0:  # a quiet step
        dU = 10.0 * 0.01 / (k_t + 10.0)
        assert sim.force - before == pytest.approx(k_t * dU, rel=1e-9)
    assert sim.compression_per_step == pytest.approx(10.0 * 0.01 / (sim.k_t + 10.0), rel=1e-15)


@pytest.mark.parametrize("engine", ["reference", "fast"])
def test_layered_states_save_load_and_resume_bit_for_bit(engine):
    params, layers = SMALL, SMALL_LAYERS
    sim = Simulator(params, seed=8, engine=engine, layers=layers)
    sim.advance(2500, dt=0.002)
    assert sim.position > layers[0][0]
    state = sim.get_state()
    assert LayeredBed.from_arrays(state["arrays"]).pairs() == layers
    for copy in (Simulator.from_state(state), pickle.loads(pickle.dumps(sim))):
        a, b = sim.get_state(), copy.get_state()
        for name in a["arrays"]:
            np.testing.assert_array_equal(a["arrays"][name], b["arrays"][name], err_msg=name)
    copy = Simulator.from_state(state)
    r1, r2 = sim.advance(3000), copy.advance(3000)
    np.testing.assert_array_equal(r1.force, r2.force)
    np.testing.assert_array_equal(r1.avalanches, r2.avalanches)
    assert sim.position == copy.position


def test_a_tampered_layer_is_refused_by_name():
    sim = Simulator(SMALL, seed=8, layers=SMALL_LAYERS)
    sim.advance(2500, dt=0.002)
    state = sim.get_state()
    bad = dict(state, arrays=dict(state["arrays"]))
    layer = bad["arrays"]["layer"].copy()
    layer[0] = (layer[0] + 1) % len(SMALL_LAYERS)
    bad["arrays"]["layer"] = layer
    with pytest.raises(ValueError, match="layer"):
        Simulator.from_state(bad)
    bad["arrays"]["layer"] = np.full_like(layer, 7)
    with pytest.raises(ValueError, match="layer must lie in"):
        Simulator.from_state(bad)


def test_a_version_2_state_loads_as_a_uniform_bed():
    sim = Simulator(DragParams.paper(H=30), seed=3)
    sim.advance(5000)
    state = sim.get_state()
    old = dict(state, version=2)
    new_arrays = ("layer", "bstate", "layer_start", "layer_k0")
    old["arrays"] = {k: v for k, v in state["arrays"].items() if k not in new_arrays}
    loaded = Simulator.from_state(old)
    np.testing.assert_array_equal(loaded.advance(4000).force, sim.advance(4000).force)


@pytest.mark.parametrize("layers, match", [
    ([(0.0, 2.0)], r"layers: start\[0\] must be a finite real number in \(0, 1e\+12\]"),
    ([("5", 2.0)], r"layers: start\[0\] must be a finite real number in \(0, 1e\+12\]; got '5' of type str"),
    ([(-1.0, 2.0)], r"start\[0\]"),
    ([(5.0, 2.0), (5.0, 3.0)], "strictly increasing"),
    ([(5.0, 2.0), (4.0, 3.0)], "strictly increasing"),
    ([(5.0, 0.0)], r"layers: k0\[0\] must be a finite real number in \(0, 1e\+15\]"),
    ([(5.0, -1.0)], r"k0\[0\]"),
    ([(5.0, float("nan"))], r"k0\[0\]"),
    ([(float("inf"), 1.0)], r"start\[0\]"),
    ([(5.0, 10**400)], r"k0\[0\]"),
    ([(5.0,)], r"layers\[0\] must be a pair"),
    ("abc", "layers must be a sequence"),
    ([(float(i + 1), 1.0) for i in range(MAX_LAYERS)], f"at most {MAX_LAYERS - 1} layers"),
])
def test_bad_layers_are_refused_by_name(layers, match):
    with pytest.raises(InvalidArgumentError, match=match):
        Simulator(SMALL, layers=layers)


def test_a_layer_whose_scales_do_not_fit_the_scene_is_refused():
    with pytest.raises(InvalidArgumentError, match=r"layers: k0\[0\]=1e-300 does not fit the scene"):
        Simulator(SMALL, layers=[(1.0, 1e-300)])


# ------------------------------------------------------------ random beds (hypothesis)
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@st.composite
def random_bed(draw):
    """A small scene, a holder, and a bed of 1-8 layers with contrasts up to 1e4 and lengths from a tenth of a
    failure window to many cycles."""
    params = DragParams.paper(d=draw(st.integers(1, 3)), H=draw(st.integers(2, 30)),
                              K=10.0 ** draw(st.floats(-1.0, 3.0)), exact=draw(st.booleans()))
    n_layers = draw(st.integers(1, 8))
    lengths = [10.0 ** draw(st.floats(-2.0, 1.5)) for _ in range(n_layers)]
    k0 = [10.0 ** draw(st.floats(-2.0, 2.0)) for _ in range(n_layers)]
    starts = np.cumsum(lengths).tolist()
    dt = 10.0 ** draw(st.floats(-3.0, -1.0))
    return params, list(zip(starts, k0)), dt


@settings(deadline=None, max_examples=40, suppress_health_check=[HealthCheck.too_slow])
@given(random_bed(), st.integers(0, 2**32))
def test_random_beds_agree_and_their_states_load(scene, seed):
    params, layers, dt = scene
    sims = {engine: Simulator(params, seed=seed, engine=engine, layers=layers) for engine in ("reference", "fast")}
    for K in (params.K, 7.0 * params.K):
        runs = {engine: sim.advance(1500, K=K, dt=dt, force_every=5) for engine, sim in sims.items()}
        assert events_of(runs["reference"]) == events_of(runs["fast"])
        np.testing.assert_allclose(runs["fast"].force, runs["reference"].force, rtol=1e-8, atol=0)
        for sim in sims.values():  # every state the engines reach is one they accept
            assert sim.force_exact() == pytest.approx(sim.force, rel=1e-9)
            clone = Simulator.from_state(sim.get_state())
            assert clone.force == sim.force and clone.k_t == sim.k_t
    fast, ref = sims["fast"], sims["reference"]
    assert fast.position == pytest.approx(ref.position, rel=1e-8)
    np.testing.assert_array_equal(fast.spring_layers(), ref.spring_layers())


def test_controls_that_a_layer_cannot_take_are_refused_before_anything_changes():
    """The compression per step must not underflow in any layer: a ``dt`` the scene takes but the stiffest layer
    does not is refused by name, and the controls stay as they were."""
    sim = Simulator(SMALL, layers=[(1.0, 1e15)])
    sim.advance(10, dt=1e-280)  # dU 3e-280 in the scene, 5e-296 in the layer
    with pytest.raises(InvalidArgumentError, match=r"layers: k0\[0\]=1000000000000000.0 does not fit the scene: "
                                                   r"the compression per step"):
        sim.set_controls(dt=1e-295)  # the scene's 3e-295 would pass
    assert sim.dt == 1e-280
