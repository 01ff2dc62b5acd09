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


def test_rgb_frame_has_axes_labels_and_scales():
    """Both panels are labelled, the trace has its axes with the force scale's values, the field its
    colour scale; every character of the labels is one the built-in font draws."""
    env = JamDragEnv(render_mode="rgb_array")
    env.reset(seed=3)
    for _ in range(5):
        env.step(env.action_space.sample())
    frame = env.render()
    for text in (render.TRACE_TITLE, render.FIELD_TITLE, render.TIME_CAPTION):
        assert set(text.upper()) <= set(render.FONT), text
    ink = np.all(frame == render.INK, axis=-1)
    assert ink[render.TRACE_TOP:render.TRACE_BOTTOM + 1, render.PLOT_LEFT - 1].all()  # the force axis
    assert ink[render.TRACE_BOTTOM + 1, render.PLOT_LEFT:render.WIDTH - 4].all()  # the time axis

    def drawn(text, x, y):
        """Whether ``text`` appears in the frame exactly as the font draws it at (x, y)."""
        blank = np.full_like(frame, 255)
        render.draw_text(blank, text, x, y)
        glyph = np.all(blank == render.INK, axis=-1)
        assert glyph.any()
        return bool(np.array_equal(ink[glyph], np.ones(glyph.sum(), bool)))

    assert drawn(render.TRACE_TITLE, 2, 2) and drawn(render.FIELD_TITLE, 2, render.TRACE_HEIGHT + 3)
    top = render._label(env.config.max_normalised_force)  # the force scale runs from 0 to the task's ceiling
    assert drawn(top, render.PLOT_LEFT - 6 - render.text_width(top), render.TRACE_TOP - 3)
    assert drawn("0", render.PLOT_LEFT - 6 - render.text_width("0"), render.TRACE_BOTTOM - 3)
    assert drawn(f"H={env.config.params.H}", render.PLOT_LEFT - 3 - render.text_width(f"H={env.config.params.H}"),
                 render.HEIGHT - render.GLYPH_HEIGHT)
    bar = frame[render.FIELD_TOP:, render.SCALE_LEFT]  # the field's colour scale: 1 at the top, 0 at the bottom
    assert np.array_equal(bar[0], render.heat_colour(np.array(1.0)))
    assert np.array_equal(bar[-1], render.heat_colour(np.array(0.0)))
