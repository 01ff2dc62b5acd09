"""``jam_env/task/config.py``: the typed records the kernels read and the derived task settings."""

from __future__ import annotations

import numpy as np
import pytest

from jam_env.engine import decision, medium
from jam_env.engine.failure_queue import bucket_count, queue_parameters
from jam_env.engine.simulator import Simulator
from jam_env.task import CONTROLS, TaskConfig
from jam_env.task import config as task


def test_task_record_fills_every_field_with_its_type():
    config = TaskConfig.from_kwargs(control="both", stop_stroke=None, workspace=1500.0, sensor_noise=0.01)
    rec = config.task_record()
    assert rec.dtype == decision.TASK_DTYPE and rec.shape == (1,)
    assert [f[0] for f in decision.TASK_FIELDS] == list(rec.dtype.names)
    r = rec[0]
    assert rec.dtype["control"] == np.int64 and rec.dtype["max_substeps"] == np.int64
    assert rec.dtype["progress_relative"] == np.bool_ and rec.dtype["terminate_on_spanning"] == np.bool_
    assert r["control"] == CONTROLS.index("both") == decision.CONTROL_BOTH
    assert r["stop_stroke"] == np.inf and r["workspace"] == 1500.0 and r["sensor_noise"] == 0.01
    assert list(r["weights"]) == list(config.reward_weights)
    assert r["force_unit"] == config.force_unit and r["force_ceiling"] == config.max_normalised_force
    for name in rec.dtype.names:
        assert np.all(np.isfinite(r[name])) or name in ("stop_stroke", "workspace"), name


@pytest.mark.parametrize("control", CONTROLS)
def test_control_codes(control):
    code = {"stiffness": decision.CONTROL_STIFFNESS, "velocity": decision.CONTROL_VELOCITY,
            "both": decision.CONTROL_BOTH}[control]
    assert TaskConfig.from_kwargs(control=control).task_record()[0]["control"] == code == CONTROLS.index(control)


@pytest.mark.parametrize("params", [None, {"g0": 0.7, "g1": 0.7}])
def test_the_queue_and_rebase_settings_have_one_source(params):
    """The medium record (``engine/medium.py``) is what both the batch and the ``Simulator`` run on."""
    config = TaskConfig.from_kwargs(params=params)
    p = config.params
    rec = medium.medium_record(p)[0]
    buckets, n_buckets, inv_w = queue_parameters(p.theta_low, p.theta_span, p.n_springs)
    assert (rec["buckets"], rec["n_buckets"], rec["inv_w"]) == (buckets, n_buckets, inv_w)
    assert n_buckets == (bucket_count(p.n_springs) if buckets else 0)
    assert rec["rebase_at"] == medium.rebase_point(p.theta_low, p.theta_span)
    assert rec["k_t"] == p.k_t and rec["depth_sum"] == p.depth_sum and rec["ambient_force"] == p.ambient_force
    engine = Simulator(p)._state
    assert engine.medium.tobytes() == medium.medium_record(p).tobytes()
    assert engine.queue.head.shape[0] == n_buckets
    from jam_env.engine.batch import DragBatch

    assert DragBatch(config, 3).media.tobytes() == np.repeat(medium.medium_record(p), 3).tobytes()


def test_loading_per_decision_matches_the_engine():
    for exact in (True, False):
        config = TaskConfig.from_kwargs(params={"exact": exact})
        p = config.params
        assert task.loading_per_decision(config, p, 20.0, 1.5) == p.compression_per_step(20.0, 1.5,
                                                                                         config.decision_time)


def test_kwargs_round_trip_and_validation_messages():
    config = TaskConfig.from_kwargs(control="both", K_range=(2.0, 20.0), reward_weights={"work": 0.5},
                                    medium_prior={"k0": (0.5, 2.0)}, workspace=1600.0, sensor_noise=0.02,
                                    start_action=(-1.0, 0.5), stop_stroke=None)
    assert TaskConfig.from_kwargs(**config.to_kwargs()) == config
    with pytest.raises(ValueError, match=r"K_range must be a pair \(low, high\) of real numbers"):
        TaskConfig.from_kwargs(K_range=(1.0,))
    with pytest.raises(ValueError, match=r"K_range must satisfy low <= high"):
        TaskConfig.from_kwargs(K_range=(5.0, 1.0))
    with pytest.raises(ValueError, match=r"history_length must be an integer in \[1, 4096\]"):
        TaskConfig.from_kwargs(history_length=0)
    with pytest.raises(ValueError, match=r"decision_time must be a finite real number in \(0, 1e\+12\]"):
        TaskConfig.from_kwargs(decision_time=0.0)


@pytest.mark.parametrize("prior, message", [
    ({"k0": (0.0, 1.0)}, r"medium_prior\['k0'\]\[0\] must be a finite real number in \(0"),
    ({"k0": (-1.0, 1.0)}, r"medium_prior\['k0'\]\[0\]"),
    ({"k0": (2.0, 1.0)}, r"medium_prior\['k0'\] must satisfy low <= high"),
    ({"k0": (1e-3, 1e4)}, r"medium_prior\['k0'\] spans 1e\+07x"),
    ({"g1": (0.6, 0.8)}, r"medium_prior has unknown fields \['g1'\]"),
    ({}, r"medium_prior must be None or a non-empty dict"),
    ([0.1, 10], r"medium_prior must be None or a non-empty dict"),
])
def test_bad_priors_name_the_field_and_the_range(prior, message):
    with pytest.raises(ValueError, match=message):
        TaskConfig.from_kwargs(medium_prior=prior)


def test_media_inside_and_outside_the_prior():
    config = TaskConfig.from_kwargs(medium_prior={"k0": (0.1, 10.0)})
    assert config.medium_params([1.0]) is config.params  # the scene itself, bit for bit
    assert config.medium_params([0.1]).k0 == 0.1 and config.medium_params([10.0]).k_t == pytest.approx(50500.0)
    with pytest.raises(ValueError, match=r"medium k0=20.0 lies outside the medium prior: \[0.1, 10\]"):
        config.medium_params([20.0])
    fixed = TaskConfig.from_kwargs()
    with pytest.raises(ValueError, match=r"medium k0=2.0 lies outside the scene \(no medium_prior\)"):
        fixed.medium_params([2.0])
    rng = np.random.default_rng(0)
    draws = np.array([config.draw_medium(rng)[0] for _ in range(4000)])
    assert draws.min() >= 0.1 and draws.max() <= 10.0
    # log-uniform: a quarter of the draws in each quarter-decade band of log k0, within sampling error
    counts = np.histogram(np.log10(draws), bins=4, range=(-1, 1))[0]
    assert np.all(np.abs(counts - 1000) < 4 * np.sqrt(1000))
    assert fixed.draw_medium(rng) is None  # nothing drawn without a prior


def test_the_checks_run_at_every_corner_of_the_prior():
    """A setting that is fine for the soft end of the prior but too costly for the stiff end is refused."""
    kwargs = dict(K_range=(1.0, 1e5), decision_time=5000.0, stop_stroke=None)
    TaskConfig.from_kwargs(**kwargs, medium_prior={"k0": (0.01, 0.02)})
    with pytest.raises(ValueError, match=r"k0=10"):
        TaskConfig.from_kwargs(**kwargs, medium_prior={"k0": (0.01, 10.0)})


def test_a_workspace_must_hold_the_scene_s_stick_slip():
    config = TaskConfig.from_kwargs(K_range=(10.0, 1e4), stop_stroke=None, workspace=101.0)
    assert config.workspace == 101.0
    with pytest.raises(ValueError, match=r"workspace=100.0 cells cannot hold .* 101 cells at K_min=10.0"):
        TaskConfig.from_kwargs(K_range=(10.0, 1e4), stop_stroke=None, workspace=100.0)
    with pytest.raises(ValueError, match=r"workspace must be a finite real number in \(0"):
        TaskConfig.from_kwargs(workspace=0.0)
