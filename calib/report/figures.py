"""The figure helpers every report shares: the PNG writer (same input, same bytes), fixed
margins, bars as one collection, tick and case labels, literal user text, the colours.
With the report modules, the only code importing matplotlib (inside functions, so that
importing this module costs nothing of it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure as MplFigure

from .. import progress
from ..files import write_bytes
from ..terminal import escaped


def _literal(text: object) -> str:
    """User text (case, sensor, gauge, payload, joint names) as matplotlib draws it literally:
    every "$" escaped, so a case named "$\\frac{a}$" is shown, never parsed as mathtext
    (which would crash the report), and every character that is not printable (a form
    feed, a tab, a newline) shown as its escape ``\\x0c``: no font has a glyph for it
    (matplotlib would warn "Glyph 12 missing") and a newline would break the label."""
    return escaped(text, keep="").replace("$", r"\$")

DPI = 110
PNG_COMPRESS_LEVEL = 3
LOAD_COLOR = "#9aa5b1"
RESIDUAL_COLOR = "#d1495b"
LOO_COLOR = "#1f6f8b"


@dataclass(frozen=True)
class FigureRef:
    """A PNG written in the output folder, with its title and caption."""

    filename: str
    title: str
    caption: str


def save_figure(figure: MplFigure, out_dir: Path, filename: str, title: str, caption: str) -> FigureRef:
    """Write the figure as PNG atomically and return its reference. The pixels are what
    ``savefig(dpi=DPI)`` draws; they are encoded as RGB when every pixel is opaque (the
    figures' white background: a quarter less to compress than RGBA), at zlib level
    PNG_COMPRESS_LEVEL (the default 6 costs about twice the time for a few per cent of
    size). No text chunk (no version string): same input, same bytes."""
    import io as _io

    from PIL import Image

    figure.set_dpi(DPI)
    figure.canvas.draw()
    rgba = np.asarray(figure.canvas.buffer_rgba())
    opaque = bool((rgba[..., 3] == 255).all())
    image = Image.fromarray(np.ascontiguousarray(rgba[..., :3]) if opaque else np.ascontiguousarray(rgba))
    buffer = _io.BytesIO()
    image.save(buffer, format="png", dpi=(DPI, DPI), compress_level=PNG_COMPRESS_LEVEL)
    write_bytes(Path(out_dir) / filename, buffer.getvalue())
    return FigureRef(filename=filename, title=title, caption=caption)


def draw_figures(figures: Sequence[Callable[[], FigureRef]]) -> list[FigureRef]:
    """Draw the figures of one report, in order, as one progress step: each item is one
    figure function with its arguments bound (``functools.partial``), which writes one PNG."""
    refs = []
    with progress.step("Drawing the figures", total=len(figures)):
        for draw in figures:
            refs.append(draw())
            progress.advance()
    return refs


def _new_figure(width: float, height: float, **adjust: float) -> MplFigure:
    """A figure on its own Agg canvas (no pyplot, no global figure state), with fixed
    margins (automatic layout engines cost about 2x the drawing)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure as MplFigure

    figure = MplFigure(figsize=(width, height))
    FigureCanvasAgg(figure)
    margins = {"left": 0.09, "right": 0.98, "bottom": 0.12, "top": 0.9, "hspace": 0.35, "wspace": 0.25}
    margins.update(adjust)
    figure.subplots_adjust(**margins)
    return figure


def _bars(ax, x: np.ndarray, height: np.ndarray, *, bottom: np.ndarray | float = 0.0, width: float = 0.8,
          color: str, label: str | None = None):
    """Bars as one PolyCollection: what `ax.bar` draws, without one Rectangle artist per bar
    (a 6-panel figure of 24 cases x 2 series costs 0.15 s less to build and draw). The
    caller sets the axis limits."""
    from matplotlib.collections import PolyCollection

    x = np.asarray(x, dtype=float)
    base = np.broadcast_to(np.asarray(bottom, dtype=float), x.shape)
    top = base + np.asarray(height, dtype=float)
    left, right = x - width / 2, x + width / 2
    corners = np.stack([np.c_[left, base], np.c_[left, top], np.c_[right, top], np.c_[right, base]], axis=1)
    bars = PolyCollection(corners, facecolors=color, edgecolors="none", linewidths=0, label=label)
    ax.add_collection(bars)
    ax.set_xlim(x.min() - 0.6 if x.size else -0.6, x.max() + 0.6 if x.size else 0.6)
    return bars


def _filled_steps(ax, counts: np.ndarray, edges: np.ndarray, *, color: str, alpha: float, label: str | None = None):
    """A histogram (counts per bin between `edges`) as one filled step outline from zero:
    what ``ax.stairs(counts, edges, fill=True)`` draws (the same pixels, the y axis
    starting at zero), as a PolyCollection, whose limits matplotlib takes from
    the vertices (a patch's go through one Bezier segment per vertex: 0.02 s per panel)."""
    from matplotlib.collections import PolyCollection

    counts, edges = np.asarray(counts, dtype=float), np.asarray(edges, dtype=float)
    x = np.concatenate([edges[:1], np.repeat(edges, 2)[1:-1], edges[-1:]])
    y = np.concatenate([[0.0], np.repeat(counts, 2), [0.0]])
    steps = PolyCollection([np.c_[x, y]], facecolors=color, edgecolors="none", linewidths=0, alpha=alpha,
                           label=label)
    steps.sticky_edges.y.append(0.0)
    ax.add_collection(steps)
    return steps


def _few_ticks(ax, *, x: bool = False) -> None:
    """At most about five value ticks on the y axis (and on the x axis if `x`, as many as
    matplotlib's default): each tick costs about a millisecond to make and draw, and a
    6-panel figure has dozens."""
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(_in_view(MaxNLocator(nbins=4)))
    if x:
        ax.xaxis.set_major_locator(_in_view(MaxNLocator(nbins="auto", steps=[1, 2, 2.5, 5, 10])))  # AutoLocator's


def _in_view(locator):
    """`locator` returning only the ticks within its axis's view. Matplotlib makes a tick
    artist (two lines, a grid line, two texts: about a millisecond) for every location a
    locator returns, and draws only those in view; MaxNLocator returns one past each end,
    a log axis's minor locator a decade or two: the same ticks are drawn, fewer made."""
    from matplotlib.ticker import Locator

    class InView(Locator):
        def __call__(self):
            low, high = sorted(self.axis.get_view_interval())
            slack = (high - low) * 1e-10
            return [t for t in locator() if low - slack <= t <= high + slack]

        def set_axis(self, axis):
            super().set_axis(axis)
            locator.set_axis(axis)

        def tick_values(self, vmin, vmax):
            return locator.tick_values(vmin, vmax)

        def nonsingular(self, vmin, vmax):
            return locator.nonsingular(vmin, vmax)

        def view_limits(self, vmin, vmax):
            return locator.view_limits(vmin, vmax)

    return InView()


def _case_ticks(axes: np.ndarray, cases: Sequence[str]) -> None:
    """Label the cases on the bottom row of a grid of panels sharing the case axis; the
    rows above draw no case axis (24 ticks per panel are most of such a figure's cost)."""
    for ax in axes[:-1].ravel():
        ax.xaxis.set_visible(False)
    for ax in axes[-1]:
        _label_cases(ax, cases)


CASE_LABEL_CHARS = 10  # a longer case name is cut with "…" on the axis (the tables give it whole)


def _label_cases(ax, cases: Sequence[str]) -> None:
    """The case names under the panel, upright, each at most CASE_LABEL_CHARS characters
    so that the bottom margin holds them."""
    x = np.arange(len(cases))
    step = max(1, len(cases) // 24)
    names = [str(cases[i]) for i in x[::step]]
    names = [name if len(name) <= CASE_LABEL_CHARS else name[:CASE_LABEL_CHARS - 1] + "…" for name in names]
    ax.set_xticks(x[::step], [_literal(name) for name in names], rotation=90, fontsize=7)
    ax.set_xlabel("load case")


def _safe_filename(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)
