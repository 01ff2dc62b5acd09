"""Robustness, fourth pass (issue 30, items 1-3): an interrupted step cannot corrupt the physics, saved states
cannot contradict themselves, and every state and pickle the envs make loads again."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import SHORT

import jam_env
from jam_env.engine import batch, decision, simulator
from jam_env.task.env import JamDragEnv
from jam_env.task.vector import JamDragVectorEnv

#: ``JamDrag-v0`` (virtual anchor, hidden medium) on the short scene, with no workspace so that no episode ends.
HIDDEN = {**jam_env.TASK_IDS["JamDrag-v0"], **SHORT, "workspace": None}


# ------------------------------------------------------- item 1: an interrupted step
def holder_gap(info, e=None) -> float:
    """``cylinder_position - stop_position - F/K``: constant over an episode (the holder's spring is the only link
    between the stop and the cylinder), whatever the decisions."""
    pick = (lambda key: info.get(key, 0.0)) if e is None else (lambda key: info[key][e] if key in info else 0.0)
    return pick("cylinder_position") - pick("stop_position") - pick("force") / pick("K")  # home: both at 0


@pytest.fixture
def interrupting(monkeypatch):
    """A work budget of a few resets per kernel call (every decision is split into many calls) and a switch that
    raises ``KeyboardInterrupt`` right after the next kernel call, as Ctrl-C landing between two calls does."""
    kernel = batch.batch_step_serial
    armed = []

    def call(*args):
        kernel(*args)
        if armed:
            armed.clear()
            raise KeyboardInterrupt

    monkeypatch.setattr(simulator, "WORK_PER_CALL", 20.0)
    monkeypatch.setattr(batch, "batch_step_serial", call)
    return armed


@pytest.mark.parametrize("vector", [False, True])
def test_an_interrupted_step_is_never_continued_with_broken_physics(vector, interrupting):
    """Issue 30, item 1: after a step cut short between two kernel calls the env either refuses to step until
    ``reset()`` or keeps the holder's invariant; before, it stepped on and the invariant was off by a sawtooth."""
    if vector:
        env = JamDragVectorEnv(2, parallel=False, **HIDDEN)
        actions = [np.full((2, 1), a) for a in (1.0, -1.0, 0.5, 1.0, -0.5, 0.0)]
    else:
        env = JamDragEnv(**HIDDEN)
        actions = [np.array([a]) for a in (1.0, -1.0, 0.5, 1.0, -0.5, 0.0)]
    envs = [0, 1] if vector else [None]

    def reset():
        _, info = env.reset(seed=3, options={"medium": {"k0": 10.0}})
        return [holder_gap(info, e) for e in envs]

    home = reset()
    env.step(actions[0])
    interrupting.append(True)
    with pytest.raises(KeyboardInterrupt):
        env.step(actions[1])
    assert np.any(env.unwrapped._batch.stages != decision.STAGE_DONE)  # a decision was cut short
    refused = 0
    for a in actions[2:]:
        try:
            _, _, _, _, info = env.step(a)
        except RuntimeError as err:
            assert "call reset() first" in str(err) and "interrupted" in str(err)
            refused += 1
            home = reset()
            continue
        for i, e in enumerate(envs):
            assert holder_gap(info, e) == pytest.approx(home[i], abs=1e-8)
    assert refused == 1  # the first step after the interrupt, then never again


def test_a_refused_action_leaves_the_env_stepping():
    env = JamDragEnv(**SHORT)
    env.reset(seed=0)
    with pytest.raises(jam_env.InvalidArgumentError):
        env.step(np.array([np.nan]))
    env.step(np.zeros(1))
