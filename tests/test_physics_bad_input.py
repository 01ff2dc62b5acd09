"""Bad input to the physics API: a clear ValueError/TypeError naming the parameter, nothing changed.

Covers NaN, inf, wrong types and out-of-range values for every parameter and
control, unknown keyword arguments, and corrupt or incompatible saved states.
After each rejected call the object must behave exactly like an untouched twin.
"""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pytest

from jam_env import ENGINES, DragParams, Simulator, simulate
from jam_env.engine.params import MAX_SPRINGS
from jam_env.engine.simulator import STATE_VERSION

NAN, INF = float("nan"), float("inf")
FLOAT_FIELDS = ("f0", "g0", "g1", "K", "k0", "v", "dt")


def small(**overrides):
    return DragParams(**{"H": 30, **overrides})


def assert_same_future(sim: Simulator, twin: Simulator, n: int = 3000) -> None:
    """``sim`` continues exactly like ``twin`` (bitwise forces and records)."""
    assert (sim.K, sim.v, sim.dt, sim.step_count) == (twin.K, twin.v, twin.dt, twin.step_count)
    a, b = sim.advance(n), twin.advance(n)
    np.testing.assert_array_equal(a.force, b.force)
    np.testing.assert_array_equal(a.avalanches, b.avalanches)
    assert a.avalanches.size > 0


# ------------------------------------------------------------------ DragParams
@pytest.mark.parametrize("field", FLOAT_FIELDS)
@pytest.mark.parametrize("value", [NAN, INF, -INF, "0.5", None, 1 + 2j, True, np.array([1.0])])
def test_params_non_finite_or_non_real_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"^{field} must be a finite real number"):
        DragParams(**{field: value})


@pytest.mark.parametrize(
    ("field", "value"),
    [("d", 0), ("d", -1), ("H", 0), ("d", 1.0), ("H", 2.5), ("H", "10"), ("H", None), ("d", True),
     ("H", NAN), ("H", MAX_SPRINGS + 1),
     ("f0", -1e-300), ("f0", 1e13), ("K", 0.0), ("K", -1.0), ("K", 1e16), ("k0", 0.0), ("k0", -1e-9),
     ("v", -1e-300), ("v", 1e16), ("dt", 0.0), ("dt", -1.0), ("g0", 0.4999999), ("g1", 0.49)],
)
def test_params_out_of_range_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"^{field} must be"):
        DragParams(**{field: value})


def test_params_decided_edge_values():
    # g0 < f0 is rejected (a reset spring could sit above its threshold) ...
    with pytest.raises(ValueError, match="^g0 must be"):
        DragParams(f0=0.6, g0=0.5, g1=0.7)
    # ... g1 == g0 is allowed when g0 > f0, but not when g0 == f0 (springs would have no strength).
    assert DragParams(f0=0.5, g0=0.6, g1=0.6).theta_span == 0.0
    with pytest.raises(ValueError, match="g1 must be greater than f0"):
        DragParams(f0=0.5, g0=0.5, g1=0.5)
    # v = 0 is allowed; K, k0 and dt must be > 0, and small enough values are refused through the
    # derived scales they would overflow or underflow (slip per step, failure compression, dU).
    assert DragParams(v=0.0).compression_per_step() == 0.0
    for field, fragment in (("K", "largest slip per step"), ("k0", "largest failure compression"),
                            ("dt", "compression per step")):
        with pytest.raises(ValueError, match=fragment):
            DragParams(**{field: 5e-324})
        assert getattr(DragParams(**{field: 1e-30}), field) == 1e-30
    with pytest.raises(ValueError, match=r"^d\*H"):
        DragParams(d=MAX_SPRINGS, H=2)
    with pytest.raises(ValueError, match="^exact must be a bool"):
        DragParams(exact=1)


def test_params_numpy_scalars_are_accepted_and_normalised():
    p = DragParams(d=np.int64(2), H=np.int32(10), K=np.float32(2.0), v=np.float64(0.5))
    assert type(p.d) is int and type(p.H) is int and type(p.K) is float and type(p.v) is float
    assert (p.d, p.H, p.K, p.v) == (2, 10, 2.0, 0.5)


def test_params_unknown_keywords_name_the_keyword():
    with pytest.raises(TypeError, match="depth"):
        DragParams(depth=3)
    for method in (DragParams.paper, DragParams().replace):
        with pytest.raises(ValueError, match="depth"):
            method(depth=3)
    base = DragParams()
    with pytest.raises(ValueError, match="^K must be"):
        base.replace(K=NAN)
    assert base.K == 1.0  # frozen and unchanged
    with pytest.raises(dataclasses.FrozenInstanceError):
        base.K = 2.0


# ------------------------------------------------------------------ Simulator
@pytest.mark.parametrize("seed", [-1, 2**64, 1.5, "3", None, True, NAN])
def test_bad_seed_is_named(seed):
    with pytest.raises(ValueError, match="^seed must be an integer"):
        Simulator(small(), seed=seed)


@pytest.mark.parametrize("engine", ["gpu", "", None, "FAST", 0])
def test_bad_engine_is_named(engine):
    with pytest.raises(ValueError, match="^engine must be one of"):
        Simulator(small(), engine=engine)


@pytest.mark.parametrize("params", [None, {"H": 30}, DragParams.as_dict(small()), "paper"])
def test_params_must_be_dragparams(params):
    with pytest.raises(ValueError, match="^params must be a DragParams"):
        Simulator(params)


def test_unknown_keywords_are_type_errors_naming_the_keyword():
    sim = Simulator(small(), seed=4)
    sim.advance(100)
    twin = copy.deepcopy(sim)
    calls = [lambda: Simulator(small(), seed=1, engin="fast"),
             lambda: sim.advance(10, Kappa=2.0),
             lambda: sim.set_controls(Kappa=2.0),
             lambda: simulate(small(), 10, Kappa=2.0)]
    for call in calls:
        with pytest.raises(TypeError, match="Kappa|engin"):
            call()
    with pytest.raises(TypeError):
        sim.set_controls(2.0)  # controls are keyword-only
    assert_same_future(sim, twin)


BAD_ADVANCE = [
    ({"K": NAN}, "^K must be"), ({"K": INF}, "^K must be"), ({"K": 0.0}, "^K must be"),
    ({"K": -1.0}, "^K must be"), ({"K": "1"}, "^K must be"), ({"K": np.array([1.0, 2.0])}, "^K must be"),
    ({"K": 1e16}, "^K must be"), ({"v": NAN}, "^v must be"), ({"v": -INF}, "^v must be"),
    ({"v": -1e-12}, "^v must be"), ({"dt": 0.0}, "^dt must be"), ({"dt": INF}, "^dt must be"),
    ({"n_steps": -1}, "^n_steps must be"), ({"n_steps": 1.0}, "^n_steps must be"),
    ({"n_steps": NAN}, "^n_steps must be"), ({"n_steps": True}, "^n_steps must be"),
    ({"n_steps": "10"}, "^n_steps must be"), ({"n_steps": 2**62 + 1}, "^n_steps must be"),
    ({"force_every": -1}, "^force_every must be"), ({"force_every": 0.5}, "^force_every must be"),
    ({"record_avalanches": 1}, "^record_avalanches must be"),
    ({"record_avalanches": "yes"}, "^record_avalanches must be"),
    # a valid control with an invalid argument later: nothing is applied
    ({"K": 3.0, "v": 2.0, "force_every": -1}, "^force_every must be"),
    ({"K": 3.0, "v": NAN}, "^v must be"), ({"K": 3.0, "v": 2.0, "dt": -1.0}, "^dt must be"),
]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize(("kwargs", "pattern"), BAD_ADVANCE)
def test_bad_advance_arguments_are_named_and_leave_the_run_untouched(engine, kwargs, pattern):
    sim = Simulator(small(), seed=6, engine=engine)
    sim.advance(777)  # mid-run, part-way through a quiet stretch
    twin = copy.deepcopy(sim)
    with pytest.raises(ValueError, match=pattern):
        sim.advance(**{"n_steps": 10, **kwargs})
    assert_same_future(sim, twin)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [({"K": NAN}, "^K must be"), ({"v": INF}, "^v must be"), ({"dt": -0.0}, "^dt must be"),
     ({"K": 2.0, "v": -1.0}, "^v must be"), ({"K": 2.0, "v": 3.0, "dt": NAN}, "^dt must be"),
     ({"v": "fast"}, "^v must be")],
)
def test_bad_controls_are_all_or_nothing(kwargs, pattern):
    sim = Simulator(small(), seed=6)
    sim.advance(500)
    twin = copy.deepcopy(sim)
    with pytest.raises(ValueError, match=pattern):
        sim.set_controls(**kwargs)
    assert_same_future(sim, twin)


def test_step_count_cannot_overflow_int64():
    sim = Simulator(small(), seed=1)
    sim.advance(2**62, v=0.0, force_every=0)
    sim.advance(2**62 - 100, force_every=0)
    with pytest.raises(ValueError, match="^n_steps"):
        sim.advance(200, force_every=0)
    with pytest.raises(ValueError, match="^n_steps"):
        sim.advance(1, force_every=2**61)
    assert sim.step_count == 2**63 - 100
    assert sim.advance(99, force_every=0).n_steps == 99  # still usable up to the limit
    assert sim.step_count == 2**63 - 1


# ---------------------------------------------------------------- saved states
def _state(engine: str) -> tuple[Simulator, dict]:
    sim = Simulator(small(d=2), seed=11, engine=engine)
    sim.advance(4321, K=1.5)
    return sim, sim.get_state()


def _fast_corruptions():
    def arrays(name, fn):
        def mutate(st):
            st["arrays"][name] = fn(st["arrays"][name])
        return mutate

    def setitem(name, index, fn):
        def mutate(st):
            st["arrays"][name][index] = fn(st["arrays"][name][index])
        return mutate

    def top_index(st):
        return int(np.argmin(st["arrays"]["P"]))

    def shift_R_of_top(st):
        st["arrays"]["R"][top_index(st)] -= 1e-6

    def lower_theta_in_range(st):
        st["arrays"]["theta"][top_index(st)] *= 0.999

    return {
        "R shifted (failure positions inconsistent)": arrays("R", lambda a: a + 1e-3),
        "one R shifted": shift_R_of_top,
        "kept force off": setitem("fstate", 1, lambda x: x * (1 + 1e-4)),
        "P_max below a failure position": setitem("fstate", 2, lambda x: 0.0),
        "theta edited within range": lower_theta_in_range,
        "reset count edited": setitem("rcount", 5, lambda x: x + 1),
        "one failure position moved": setitem("P", 0, lambda x: x + 1e-3),
        "failure positions reversed": arrays("P", lambda a: a[::-1].copy()),
        "failure position at or below U": setitem("P", 0, lambda x: -1.0),
        "negative step": setitem("istate", 0, lambda x: -1),
        "negative reset count": setitem("rcount", 0, lambda x: -1),
        "negative load steps": setitem("istate", 2, lambda x: -3),
        "loaded past a threshold": setitem("istate", 2, lambda x: 10**9),
        "NaN in R": setitem("R", 2, lambda x: NAN),
        "inf in theta": setitem("theta", 2, lambda x: INF),
        "theta out of range": setitem("theta", 2, lambda x: 5.0),
        "float32 R": arrays("R", lambda a: a.astype(np.float32)),
        "int32 rcount": arrays("rcount", lambda a: a.astype(np.int32)),
        "R too short": arrays("R", lambda a: a[:-1]),
        "R 2-D": arrays("R", lambda a: a.reshape(-1, 1)),
        "R ragged list": arrays("R", lambda a: [[1.0, 2.0], [3.0]]),
        "R a string": arrays("R", lambda a: "R"),
        "R object array": arrays("R", lambda a: np.array([object()] * a.size)),
    }


def _any_corruptions():
    def drop(key):
        return lambda st: st.pop(key)

    def put(key, value):
        return lambda st: st.__setitem__(key, value)

    def params(key, value):
        return lambda st: st["params"].__setitem__(key, value)

    return {
        "format": put("format", "something.else"), "newer version": put("version", STATE_VERSION + 1),
        "older version": put("version", 1), "version as str": put("version", str(STATE_VERSION)),
        "no arrays": drop("arrays"), "no params": drop("params"), "no controls": drop("controls"),
        "no seed": drop("seed"), "no engine": drop("engine"),
        "unknown engine": put("engine", "gpu"), "bad seed": put("seed", -5),
        "other seed": put("seed", 12), "params not a dict": put("params", [1, 2]),
        "params missing a field": lambda st: st["params"].pop("g1"),
        "params unknown field": params("height", 3), "params NaN": params("K", NAN),
        "params g0 < f0": params("g0", 0.1), "params of another scene": params("H", 31),
        "controls NaN": lambda st: st["controls"].__setitem__("v", NAN),
        "controls missing": lambda st: st["controls"].pop("dt"),
        "controls extra": lambda st: st["controls"].__setitem__("x", 1.0),
        "arrays not a dict": put("arrays", [1, 2, 3]),
        "arrays missing": lambda st: st["arrays"].popitem(),
        "arrays extra": lambda st: st["arrays"].__setitem__("extra", np.zeros(3)),
    }


def _reference_corruptions():
    def setitem(name, index, value):
        def mutate(st):
            st["arrays"][name][index] = value
        return mutate

    def above(st):
        st["arrays"]["f"][3] = st["arrays"]["g"][3]

    def below_ambient(st):
        st["arrays"]["f"][3] = 0.0

    def g_edited(st):
        st["arrays"]["g"][4] *= 1.0001

    return {"f at threshold": above, "f below ambient": below_ambient, "g edited": g_edited,
            "reset count edited": setitem("rcount", 4, 99), "NaN in f": setitem("f", 0, NAN),
            "negative step": setitem("istate", 0, -2)}


def _cases():
    for engine in ENGINES:
        for name, mutate in _any_corruptions().items():
            yield pytest.param(engine, mutate, id=f"{engine}-{name}")
    for name, mutate in _fast_corruptions().items():
        yield pytest.param("fast", mutate, id=f"fast-{name}")
    for name, mutate in _reference_corruptions().items():
        yield pytest.param("reference", mutate, id=f"reference-{name}")


@pytest.mark.parametrize(("engine", "mutate"), list(_cases()))
def test_corrupt_or_incompatible_state_is_rejected(engine, mutate):
    sim, good = _state(engine)
    twin = copy.deepcopy(sim)
    bad = copy.deepcopy(good)
    mutate(bad)
    with pytest.raises(ValueError) as err:
        Simulator.from_state(bad)
    message = str(err.value)
    assert "state" in message or "must be" in message  # says what is wrong
    # unpickling goes through the same validation
    target = Simulator.__new__(Simulator)
    with pytest.raises(ValueError):
        target.__setstate__(bad)
    # the source simulator and its saved state are untouched
    for name, array in good["arrays"].items():
        np.testing.assert_array_equal(array, sim.get_state()["arrays"][name])
    assert_same_future(sim, twin)


@pytest.mark.parametrize("bad", [None, [], "state", 3, pickle.dumps(1)])
def test_state_that_is_not_a_mapping(bad):
    with pytest.raises(ValueError, match="^state must be a dict"):
        Simulator.from_state(bad)


@pytest.mark.parametrize("engine", ENGINES)
def test_every_named_array_is_reported_by_name(engine):
    sim, good = _state(engine)
    sim = Simulator(small(d=2), seed=11, engine=engine, layers=[(3.0, 2.0), (8.0, 0.5)])  # bed arrays not empty
    sim.advance(4321, K=1.5)
    good = sim.get_state()
    for name in good["arrays"]:
        bad = copy.deepcopy(good)
        bad["arrays"][name] = np.concatenate([bad["arrays"][name]] * 2)
        with pytest.raises(ValueError, match=rf"\['{name}'\]"):
            Simulator.from_state(bad)


@pytest.mark.parametrize("engine", ENGINES)
def test_healthy_states_from_awkward_runs_load(engine):
    """The validation must not reject real states: after rebases, spanning avalanches, v=0, tiny span."""
    scenes = [small(), small(f0=0.0, g0=0.0, g1=1.0), small(g1=0.5 + 1e-12), small(g0=0.6, g1=0.6),
              small(H=1), small(K=1e-9, k0=1e9), small(K=1e9, k0=1e-9), small(exact=False, K=50.0)]
    for params in scenes:
        sim = Simulator(params, seed=3, engine=engine)
        for n, v in ((1, None), (37, None), (2000, None), (5, 0.0), (30_000, 1.0), (3, 1e6)):
            sim.advance(n, v=v)
            clone = Simulator.from_state(sim.get_state())
            assert clone.force == sim.force and clone.step_count == sim.step_count
