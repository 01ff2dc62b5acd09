"""Headless rendering: a force trace with avalanches marked, and the spring field, with axes and labels.

Frames are drawn with numpy alone (no display, no matplotlib; the labels use
a built-in 5 x 7 pixel font), so ``rgb_array`` works on any machine; ``human``
shows the frame with matplotlib if a display is available.  Nothing here runs
unless a render mode was chosen.  What a frame shows: :class:`Renderer`.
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

#: Where the panels' data go, in pixels: the force trace in rows TRACE_TOP..TRACE_BOTTOM, the spring field in
#: rows FIELD_TOP..HEIGHT-1, both from column PLOT_LEFT; the field's colour scale in columns SCALE_LEFT..+7.
PLOT_LEFT, TRACE_TOP, TRACE_BOTTOM, FIELD_TOP = 44, 12, 186, 212
SCALE_LEFT = WIDTH - 30
FIELD_RIGHT = SCALE_LEFT - 8
INK, TRACE_COLOUR, SPANNING_COLOUR = (0, 0, 0), (20, 60, 200), (255, 200, 200)
#: The panels' titles and the time axis' caption.
TRACE_TITLE = "force (F-F0)/F_unit at each decision, red: spanning avalanche"
FIELD_TITLE = "springs: compression / failure compression, depth down"
TIME_CAPTION = "decisions before the latest"

#: A 5 x 7 pixel font, one entry per character: five columns, bit 0 at the top.  Lower-case text is drawn
#: in capitals; characters outside the table are drawn as blanks.
FONT = {
    " ": (0, 0, 0, 0, 0), "0": (0x3E, 0x51, 0x49, 0x45, 0x3E), "1": (0x00, 0x42, 0x7F, 0x40, 0x00),
    "2": (0x42, 0x61, 0x51, 0x49, 0x46), "3": (0x21, 0x41, 0x45, 0x4B, 0x31), "4": (0x18, 0x14, 0x12, 0x7F, 0x10),
    "5": (0x27, 0x45, 0x45, 0x45, 0x39), "6": (0x3C, 0x4A, 0x49, 0x49, 0x30), "7": (0x01, 0x71, 0x09, 0x05, 0x03),
    "8": (0x36, 0x49, 0x49, 0x49, 0x36), "9": (0x06, 0x49, 0x49, 0x29, 0x1E), "A": (0x7E, 0x11, 0x11, 0x11, 0x7E),
    "B": (0x7F, 0x49, 0x49, 0x49, 0x36), "C": (0x3E, 0x41, 0x41, 0x41, 0x22), "D": (0x7F, 0x41, 0x41, 0x22, 0x1C),
    "E": (0x7F, 0x49, 0x49, 0x49, 0x41), "F": (0x7F, 0x09, 0x09, 0x09, 0x01), "G": (0x3E, 0x41, 0x49, 0x49, 0x7A),
    "H": (0x7F, 0x08, 0x08, 0x08, 0x7F), "I": (0x00, 0x41, 0x7F, 0x41, 0x00), "J": (0x20, 0x40, 0x41, 0x3F, 0x01),
    "K": (0x7F, 0x08, 0x14, 0x22, 0x41), "L": (0x7F, 0x40, 0x40, 0x40, 0x40), "M": (0x7F, 0x02, 0x0C, 0x02, 0x7F),
    "N": (0x7F, 0x04, 0x08, 0x10, 0x7F), "O": (0x3E, 0x41, 0x41, 0x41, 0x3E), "P": (0x7F, 0x09, 0x09, 0x09, 0x06),
    "Q": (0x3E, 0x41, 0x51, 0x21, 0x5E), "R": (0x7F, 0x09, 0x19, 0x29, 0x46), "S": (0x46, 0x49, 0x49, 0x49, 0x31),
    "T": (0x01, 0x01, 0x7F, 0x01, 0x01), "U": (0x3F, 0x40, 0x40, 0x40, 0x3F), "V": (0x1F, 0x20, 0x40, 0x20, 0x1F),
    "W": (0x3F, 0x40, 0x38, 0x40, 0x3F), "X": (0x63, 0x14, 0x08, 0x14, 0x63), "Y": (0x07, 0x08, 0x70, 0x08, 0x07),
    "Z": (0x61, 0x51, 0x49, 0x45, 0x43), ".": (0x00, 0x60, 0x60, 0x00, 0x00), ",": (0x00, 0x50, 0x30, 0x00, 0x00),
    "-": (0x08, 0x08, 0x08, 0x08, 0x08), "+": (0x08, 0x08, 0x3E, 0x08, 0x08), "/": (0x20, 0x10, 0x08, 0x04, 0x02),
    "(": (0x00, 0x1C, 0x22, 0x41, 0x00), ")": (0x00, 0x41, 0x22, 0x1C, 0x00), ":": (0x00, 0x36, 0x36, 0x00, 0x00),
    "=": (0x14, 0x14, 0x14, 0x14, 0x14), "_": (0x40, 0x40, 0x40, 0x40, 0x40),
}
GLYPH_WIDTH, GLYPH_HEIGHT = 6, 7  # a character's advance (5 columns and a space) and height, in pixels


def text_width(text: str) -> int:
    """Pixels that :func:`draw_text` covers for ``text`` (the last character's trailing space excluded)."""
    return max(GLYPH_WIDTH * len(text) - 1, 0)


def draw_text(img: np.ndarray, text: str, x: int, y: int, colour=INK) -> None:
    """Draw ``text`` with its top-left corner at column ``x``, row ``y``; what falls outside ``img`` is cut."""
    for i, char in enumerate(text.upper()):
        for col, bits in enumerate(FONT.get(char, FONT[" "])):
            for row in range(GLYPH_HEIGHT):
                px, py = x + GLYPH_WIDTH * i + col, y + row
                if bits >> row & 1 and 0 <= py < img.shape[0] and 0 <= px < img.shape[1]:
                    img[py, px] = colour


def _label(value: float) -> str:
    return f"{value:.3g}"


def heat_colour(heat: np.ndarray) -> np.ndarray:
    """The spring field's colours: blue for a relaxed spring (0), red for one at its threshold (1)."""
    heat = np.clip(heat, 0.0, 1.0)
    return np.stack([255 * heat, 80 * (1 - heat), 255 * (1 - heat)], axis=-1).astype(np.uint8)


class Renderer:
    """Draws an ``rgb_array`` frame of ``WIDTH x HEIGHT`` pixels in two panels, with axes and labels.

    Top: the normalised drag force ``(F-F0)/F_unit`` at the end of each of the last ``HISTORY`` decisions
    (the observation's force channel, sensor noise included), newest on the right, on a vertical scale
    from 0 to the task's ceiling (every spring at its largest threshold); a pale red column marks a
    decision with a system-spanning avalanche.  Bottom: every spring's compression over its failure
    compression (0 relaxed, 1 about to fail), depth ``0..H`` downwards and the ``d`` columns across, with
    its colour scale on the right.
    """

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
        right = WIDTH - 4
        # Force trace (top panel): one column per decision, newest on the right.
        draw_text(img, TRACE_TITLE, 2, 2)
        n = len(self.forces)
        if n:
            xs = np.linspace(PLOT_LEFT, right, HISTORY).astype(int)[-n:]
            span = TRACE_BOTTOM - TRACE_TOP
            ys = (TRACE_BOTTOM - np.clip(np.array(self.forces) / top, 0, 1) * span).astype(int)
            for i in range(n):
                if self.spanning[i]:
                    img[TRACE_TOP:TRACE_BOTTOM + 1, xs[i]] = SPANNING_COLOUR
            for i in range(1, n):
                lo, hi = sorted((ys[i - 1], ys[i]))
                img[lo:hi + 1, xs[i]] = TRACE_COLOUR
            img[ys[0], xs[0]] = TRACE_COLOUR
        img[TRACE_TOP:TRACE_BOTTOM + 1, PLOT_LEFT - 1] = INK  # y axis, ticks and their values
        for value, y in ((top, TRACE_TOP), (top / 2, (TRACE_TOP + TRACE_BOTTOM) // 2), (0.0, TRACE_BOTTOM)):
            img[y, PLOT_LEFT - 4:PLOT_LEFT - 1] = INK
            draw_text(img, _label(value), PLOT_LEFT - 6 - text_width(_label(value)), y - 3)
        img[TRACE_BOTTOM + 1, PLOT_LEFT - 1:right + 1] = INK  # x axis: decisions before the latest
        for label, x in ((f"-{HISTORY - 1}", PLOT_LEFT), ("0", right)):
            img[TRACE_BOTTOM + 2:TRACE_BOTTOM + 4, x] = INK
            draw_text(img, label, min(max(x - text_width(label) // 2, 0), WIDTH - text_width(label)),
                      TRACE_BOTTOM + 5)
        draw_text(img, TIME_CAPTION, (PLOT_LEFT + right - text_width(TIME_CAPTION)) // 2, TRACE_BOTTOM + 5)
        img[TRACE_HEIGHT, :] = INK
        # Spring field (bottom panel): compression / failure compression, depth downwards.
        draw_text(img, FIELD_TITLE, 2, TRACE_HEIGHT + 3)
        field = b.compression(e) / np.maximum(b.failure_compression(e), 1e-300)
        rows = np.linspace(0, field.shape[0] - 1, HEIGHT - FIELD_TOP).astype(int)
        cols = np.linspace(0, field.shape[1] - 1, FIELD_RIGHT - PLOT_LEFT).astype(int)
        img[FIELD_TOP:, PLOT_LEFT:FIELD_RIGHT] = heat_colour(field[np.ix_(rows, cols)])
        img[FIELD_TOP:, PLOT_LEFT - 1] = INK
        for label, y in (("0", FIELD_TOP), (f"H={field.shape[0]}", HEIGHT - GLYPH_HEIGHT)):
            draw_text(img, label, PLOT_LEFT - 3 - text_width(label), y)
        scale = np.linspace(1.0, 0.0, HEIGHT - FIELD_TOP)[:, None].repeat(8, axis=1)  # 1 at the top
        img[FIELD_TOP:, SCALE_LEFT:SCALE_LEFT + 8] = heat_colour(scale)
        draw_text(img, "1", SCALE_LEFT + 11, FIELD_TOP)
        draw_text(img, "0", SCALE_LEFT + 11, HEIGHT - GLYPH_HEIGHT)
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
