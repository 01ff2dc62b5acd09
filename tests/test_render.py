"""``jam_env/task/render.py``: headless frames and the text line."""

from __future__ import annotations

import numpy as np

from jam_env.engine.kernels_common import STAT_AVALANCHES, STAT_RESETS, STAT_SLIP_MAX, STAT_SPANNING
from jam_env.task import render
from jam_env.task.env import JamDragEnv


def test_rgb_frame_shape_and_trace_length():
    env = JamDragEnv(render_mode="rgb_array")
    env.reset(seed=1)
    for _ in range(3):
        env.step(env.action_space.sample())
    frame = env.render()
    assert frame.shape == (render.HEIGHT, render.WIDTH, 3) and frame.dtype == np.uint8
    assert np.all(frame[render.TRACE_HEIGHT] == 0)  # the separator line
    renderer = env._renderer
    assert len(renderer.forces) == env.config.history_length + 3 == len(renderer.spanning)


def test_text_names_the_decision_statistics():
    env = JamDragEnv(render_mode="ansi")
    env.reset(seed=2)
    env.step(env.action_space.sample())
    text = env.render()
    stats = env._batch.out[0]["stats"]
    assert f"avalanches={int(stats[STAT_AVALANCHES])} " in text
    assert f"resets={int(stats[STAT_RESETS])} " in text
    assert f"spanning={int(stats[STAT_SPANNING])} " in text
    assert text.endswith(f"max_slip={stats[STAT_SLIP_MAX]:.4g}")
