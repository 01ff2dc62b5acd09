"""Headless rendering: a force trace with avalanches marked, and the spring field.

Frames are drawn with numpy alone (no display, no matplotlib), so
``rgb_array`` works on any machine; ``human`` shows the frame with matplotlib
if a display is available.  Nothing here runs unless a render mode was chosen.
"""

from __future__ import annotations

import numpy as np

from ..engine import batch
from ..engine.kernels_common import STAT_AVALANCHES, STAT_RESETS, STAT_SLIP_MAX, STAT_SPANNING
from ..engine.observation import Channel

WIDTH, HEIGHT = 480, 320
TRACE_HEIGHT = 200
HISTORY = 240  # decisions shown in the trace
NON_INTERACTIVE_BACKENDS = {"agg", "pdf", "ps", "svg", "cairo", "template", "pgf"}


class Renderer:
    def __init__(self, config) -> None:
        self.config = config
        self.forces: list[float] = []
        self.spanning: list[bool] = []
        self._figure = None

    def reset(self, b: batch.DragBatch, e: int) -> None:
        self.forces = list(b.hist[e, Channel.force])
        self.spanning = [False] * len(self.forces)

    def record(self, b: batch.DragBatch, e: int) -> None:
        self.forces.append(float(b.hist[e, Channel.force, -1]))
        self.spanning.append(bool(b.out["stats"][e, STAT_SPANNING] > 0))
        del self.forces[:-HISTORY], self.spanning[:-HISTORY]

    def frame(self, b: batch.DragBatch, e: int) -> np.ndarray:
        img = np.full((HEIGHT, WIDTH, 3), 255, dtype=np.uint8)
        top = max(self.config.max_normalised_force, 1e-12)
        # Force trace (top panel): one column per decision, newest on the right.
        n = len(self.forces)
        if n:
            xs = np.linspace(0, WIDTH - 1, HISTORY).astype(int)[-n:]
            ys = (TRACE_HEIGHT - 1 - np.clip(np.array(self.forces) / top, 0, 1) * (TRACE_HEIGHT - 1)).astype(int)
            for i in range(n):
                if self.spanning[i]:
                    img[:TRACE_HEIGHT, xs[i]] = (255, 200, 200)  # avalanche marker
            for i in range(1, n):
                lo, hi = sorted((ys[i - 1], ys[i]))
                img[lo:hi + 1, xs[i]] = (20, 60, 200)
            img[ys[0], xs[0]] = (20, 60, 200)
        img[TRACE_HEIGHT, :] = 0
        # Spring field (bottom panel): compression / failure compression, depth downwards.
        field = b.compression(e) / np.maximum(b.failure_compression(e), 1e-300)
        field = np.clip(field, 0.0, 1.0)
        rows = np.linspace(0, field.shape[0] - 1, HEIGHT - TRACE_HEIGHT - 1).astype(int)
        cols = np.linspace(0, field.shape[1] - 1, WIDTH).astype(int)
        heat = field[np.ix_(rows, cols)]
        img[TRACE_HEIGHT + 1:, :, 0] = (255 * heat).astype(np.uint8)
        img[TRACE_HEIGHT + 1:, :, 1] = (80 * (1 - heat)).astype(np.uint8)
        img[TRACE_HEIGHT + 1:, :, 2] = (255 * (1 - heat)).astype(np.uint8)
        return img

    def text(self, b: batch.DragBatch, e: int) -> str:
        out = b.out[e]
        stats = out["stats"]
        return (f"F={out['force']:.6g} (norm {b.hist[e, Channel.force, -1]:.3f}) K={out['K']:.4g} "
                f"v={out['v']:.4g} avalanches={int(stats[STAT_AVALANCHES])} resets={int(stats[STAT_RESETS])} "
                f"spanning={int(stats[STAT_SPANNING])} max_slip={stats[STAT_SLIP_MAX]:.4g}")

    def show(self, frame: np.ndarray) -> None:
        """Display ``frame`` in a window; a no-op where matplotlib has no interactive backend."""
        import matplotlib.pyplot as plt

        if plt.get_backend().lower() in NON_INTERACTIVE_BACKENDS:
            return
        if self._figure is None:
            plt.ion()
            self._figure, ax = plt.subplots()
            ax.axis("off")
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        self._figure.canvas.draw_idle()
        plt.pause(0.001)

    def close(self) -> None:
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None
