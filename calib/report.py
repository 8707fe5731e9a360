"""Figures (PNG) and self-contained HTML reports. The only module importing matplotlib.

Every figure has a title, axes labelled with units and a caption telling the reader what
to look for. Reports embed their figures (base64), escape every string through Jinja2's
autoescaping (case names and file names come from users' files), and show the inputs'
names and checksums, the parameters and the tool's version.
"""

from __future__ import annotations

import base64
import contextvars
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure as MplFigure

    from .io import InputFile

from . import AXES, AXIS_UNITS, CHANNELS, __version__, progress
from .checks import Check
from .drawing import draw_figures, job
from .files import write_bytes_atomic, write_text_atomic



def _literal(text: object) -> str:
    """User text (case, sensor, gauge, payload names) as matplotlib draws it literally:
    every "$" escaped, so a case named "$\\frac{a}$" is shown, never parsed as mathtext
    (which would crash the report)."""
    return str(text).replace("$", r"\$")

DPI = 110
PNG_METADATA = {"Software": None}  # no version string: same input, same bytes
LOAD_COLOR = "#9aa5b1"
RESIDUAL_COLOR = "#d1495b"
LOO_COLOR = "#1f6f8b"


@dataclass(frozen=True)
class FigureRef:
    """A PNG written in the output folder, with its title and caption."""

    filename: str
    title: str
    caption: str


@dataclass(frozen=True)
class Table:
    title: str
    columns: Sequence[str]
    rows: Sequence[Sequence[Any]]
    caption: str = ""


@dataclass
class ReportDoc:
    """Everything a report shows; rendered by :func:`render_report`."""

    title: str
    command: str
    passed: bool
    inputs: Sequence[InputFile]
    parameters: dict[str, Any]
    checks: Sequence[Check] = ()
    tables: Sequence[Table] = ()
    figures: Sequence[FigureRef] = ()
    notes: Sequence[str] = ()
    outputs: Sequence[str] = ()
    version: str = field(default=__version__)


def save_figure(figure: MplFigure, out_dir: Path, filename: str, title: str, caption: str) -> FigureRef:
    """Write the figure as PNG atomically and return its reference."""
    import io as _io

    buffer = _io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI, metadata=PNG_METADATA)
    write_bytes_atomic(Path(out_dir) / filename, buffer.getvalue())
    return FigureRef(filename=filename, title=title, caption=caption)


def warm_up() -> None:
    """Import matplotlib and draw one small figure with what the reports use (bars,
    rotated tick labels, a heat map with a colour bar, texts at 7-9 pt, a legend), so that fonts, glyphs and code paths are loaded: the figure server does it
    while the command reads, and the drawing workers it forks inherit it warm."""
    import io as _io

    figure = _new_figure(4, 3)
    left, right = figure.subplots(1, 2)
    _bars(left, np.arange(3), np.ones(3), color=LOAD_COLOR, label="load")
    left.set_title("warm-up", fontsize=9, y=1.0, pad=6)
    left.set_ylabel("fx [N]")
    _label_cases(left, ["1", "2", "3"])
    left.plot([0, 1], [0, 1], "_", color="black", label="residual")
    _few_ticks(left)
    image = right.imshow(np.eye(2), cmap="RdBu_r", vmin=-1, vmax=1)
    right.text(0, 0, "1", ha="center", va="center", fontsize=8)
    figure.colorbar(image, ax=right, label="C")
    figure.legend(loc="lower center", fontsize=8, frameon=False)
    figure.suptitle("warm-up")
    figure.savefig(_io.BytesIO(), format="png", dpi=DPI, metadata=PNG_METADATA)


def _new_figure(width: float, height: float, **adjust: float) -> MplFigure:
    """A figure with fixed margins (automatic layout engines cost about 2x the drawing)."""
    from matplotlib.figure import Figure as MplFigure

    figure = MplFigure(figsize=(width, height))
    margins = {"left": 0.09, "right": 0.98, "bottom": 0.12, "top": 0.9, "hspace": 0.35, "wspace": 0.25}
    margins.update(adjust)
    figure.subplots_adjust(**margins)
    return figure


def _format_cell(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (float, np.floating)):
        if not np.isfinite(value):
            return "–"
        if 1e4 <= abs(value) < 1e9:  # counts, ohms: every digit of the integer part, not 3.428e+04
            return f"{value:.1f}".removesuffix(".0")
        return f"{value:.4g}"
    return str(value)


# Set by `calib demo` while it runs: each report then links back to the index.
INDEX_LINK: contextvars.ContextVar[str | None] = contextvars.ContextVar("calib_index_link", default=None)


def render_report(doc: ReportDoc, out_dir: Path, filename: str = "report.html") -> Path:
    """Render `doc` as one self-contained HTML file in `out_dir`."""
    with progress.step(f"Writing {filename}"):
        return _render_report(doc, out_dir, filename)


def _render_report(doc: ReportDoc, out_dir: Path, filename: str) -> Path:
    from jinja2 import Environment, PackageLoader

    environment = Environment(loader=PackageLoader("calib", "templates"), autoescape=True)
    environment.filters["cell"] = _format_cell
    images = {}
    for figure in doc.figures:
        data = (Path(out_dir) / figure.filename).read_bytes()
        images[figure.filename] = base64.b64encode(data).decode("ascii")
    html = environment.get_template("report.html.j2").render(doc=doc, images=images, index_link=INDEX_LINK.get())
    return write_text_atomic(Path(out_dir) / filename, html)


@dataclass(frozen=True)
class IndexEntry:
    title: str
    href: str
    passed: bool | None
    summary: str
    note: str = ""  # why a failure is expected (the demo's data fail on purpose)


def render_index(entries: Sequence[IndexEntry], path: Path) -> Path:
    from jinja2 import Environment, PackageLoader

    environment = Environment(loader=PackageLoader("calib", "templates"), autoescape=True)
    html = environment.get_template("index.html.j2").render(entries=entries, version=__version__)
    return write_text_atomic(path, html)


# --------------------------------------------------------------------------------------
# ft-matrix figures


def _matrix_figure(values: np.ndarray, text: list[list[str]], bound: float, row_labels: list[str],
                   colour_label: str, title: str, top: float) -> MplFigure:
    """A 6x6 heat map (rows fx..tz, columns ch0..ch5) with each cell's text, coloured
    symmetrically within +-bound; the cells over 60 % of it get white text."""
    figure = _new_figure(8, 5.5, left=0.2, right=0.95, bottom=0.12, top=top)
    ax = figure.subplots()
    image = ax.imshow(values, cmap="RdBu_r", vmin=-bound, vmax=bound)
    for i in range(6):
        for j in range(6):
            ax.text(j, i, text[i][j], ha="center", va="center", fontsize=8,
                    color="white" if abs(values[i, j]) > 0.6 * bound else "black")
    ax.set_xticks(range(6), CHANNELS)
    ax.set_yticks(range(6), row_labels)
    ax.set_xlabel("raw ADC channel")
    ax.set_ylabel("wrench component")
    figure.colorbar(image, ax=ax, label=colour_label)
    ax.set_title(title)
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


def _few_ticks(ax) -> None:
    """At most about five value ticks: each tick costs about a millisecond to draw, and a
    6-panel figure has dozens."""
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(nbins=4))


def _case_ticks(axes: np.ndarray, cases: Sequence[str]) -> None:
    """Label the cases on the bottom row of a grid of panels sharing the case axis; the
    rows above draw no case axis (24 ticks per panel are most of such a figure's cost)."""
    for ax in axes[:-1].ravel():
        ax.xaxis.set_visible(False)
    for ax in axes[-1]:
        _label_cases(ax, cases)


def _label_cases(ax, cases: Sequence[str]) -> None:
    x = np.arange(len(cases))
    step = max(1, len(cases) // 24)
    ax.set_xticks(x[::step], [_literal(cases[i]) for i in x[::step]], rotation=90, fontsize=7)
    ax.set_xlabel("load case")


def ft_loads_residuals_figure(out_dir: Path, cases: Sequence[str], loads: np.ndarray,
                              residual: np.ndarray) -> FigureRef:
    """Applied load per case with the residual stacked on it (thesis figure 5.6)."""
    x = np.arange(len(cases))
    figure = _new_figure(11, 8, right=0.98, wspace=0.25, bottom=0.14, top=0.91)
    axes = figure.subplots(3, 2, sharex=True)
    for k, ax in enumerate(axes.T.ravel()):
        largest_load = float(np.abs(loads[:, k]).max()) or 1.0
        largest_residual = float(np.abs(residual[:, k]).max())
        # the residual is stacked magnified by a power of ten (its largest at about 10 % of the
        # largest load) so that the segment is visible; the factor is in the title
        factor = 10.0 ** max(0, np.floor(np.log10(0.1 * largest_load / largest_residual))) if largest_residual else 1.0
        _bars(ax, x, loads[:, k], color=LOAD_COLOR, label="applied load")
        _bars(ax, x, residual[:, k] * factor, bottom=loads[:, k], color=RESIDUAL_COLOR,
              label="residual, magnified (stacked)")
        ax.set_ylabel(f"{AXES[k]} [{AXIS_UNITS[k]}]")
        # a fixed title position: matplotlib's automatic one measures every tick again
        ax.set_title(f"{AXES[k]}: max |residual| {largest_residual:.3g} {AXIS_UNITS[k]} (red: residual x{factor:.0e})",
                     fontsize=9, y=1.0, pad=6)
        ax.axhline(0, color="black", linewidth=0.5)
        ax.set_ylim(-1.25 * largest_load, 1.25 * largest_load)
        _few_ticks(ax)
    _case_ticks(axes, cases)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, frameon=False)
    figure.suptitle("Applied load per case and component, with the fit residual stacked on it")
    return save_figure(
        figure, out_dir, "loads_residuals.png", "Applied loads and residuals",
        "Grey bars are the applied loads, red segments the residual C v - F stacked on top (as in the "
        "thesis's figure 5.6), magnified by the power of ten in each panel's title so that they show (the "
        "residuals at their true scale are in the tables 'Residual per case'). One case whose segment stands far "
        "from the others points at a wrong weight or lever arm, or a slipped hook.",
    )


def ft_residual_squared_figure(out_dir: Path, cases: Sequence[str], residual: np.ndarray,
                               loo_residual: np.ndarray) -> FigureRef:
    """In-sample and left-out squared residual per case (thesis figure 5.7)."""
    x = np.arange(len(cases))
    figure = _new_figure(11, 8, bottom=0.14, top=0.91)
    axes = figure.subplots(3, 2, sharex=True)
    width = 0.4
    for k, ax in enumerate(axes.T.ravel()):
        in_sample = residual[:, k] ** 2
        left_out = np.nan_to_num(loo_residual[:, k] ** 2)
        _bars(ax, x - width / 2, in_sample, width=width, color=RESIDUAL_COLOR, label="in-sample")
        _bars(ax, x + width / 2, left_out, width=width, color=LOO_COLOR, label="left out")
        ax.set_xlim(-0.6, len(cases) - 0.4)
        ax.set_ylim(0, 1.05 * max(float(in_sample.max(initial=0)), float(left_out.max(initial=0))) or 1.0)
        _few_ticks(ax)
        unit = AXIS_UNITS[k]
        ax.set_ylabel(f"{AXES[k]} residual² [{unit}²]" if unit == "N" else f"{AXES[k]} residual² [(N m)²]")
    _case_ticks(axes, cases)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, frameon=False)  # outside the data
    figure.suptitle("Residual quadratic error per case and component")
    return save_figure(
        figure, out_dir, "residual_squared.png", "Residual quadratic error",
        "Squared residual of each case (red; the thesis's figure 5.7) beside the squared error when that case "
        "is left out of the fit (blue). A case whose blue bar towers over the others is one the matrix "
        "cannot predict from the rest: the calibration leans on it, so re-check or repeat it.",
    )


def ft_matrix_figure(out_dir: Path, matrix: np.ndarray) -> FigureRef:
    row_scale = np.abs(matrix).max(axis=1, keepdims=True)
    normalised = matrix / np.where(row_scale > 0, row_scale, 1.0)
    figure = _matrix_figure(normalised, [[f"{matrix[i, j] * 1e3:.3g}" for j in range(6)] for i in range(6)], 1.0,
                            [f"{a} [m{u}/count]" for a, u in zip(AXES, AXIS_UNITS)],
                            "C_ij / max_j |C_ij| (row-normalised, 1)",
                            "Calibration matrix C (values in mN or mN m per count)", top=0.92)
    return save_figure(
        figure, out_dir, "matrix_heatmap.png", "Calibration matrix",
        "Each cell is C_ij, coloured relative to its row's largest entry. A three-spoke sensor shows two "
        "groups of three channels (in-plane bending: fx, fy, tz; out-of-plane: fz, tx, ty); large entries "
        "outside that pattern mean cross-coupling or swapped channels.",
    )


def ft_noise_figure(out_dir: Path, noise_counts: np.ndarray) -> FigureRef:
    figure = _new_figure(7, 4, left=0.12, top=0.9, bottom=0.14)
    ax = figure.subplots()
    finite = np.nan_to_num(np.asarray(noise_counts, dtype=float))
    _bars(ax, np.arange(6), finite, color=LOO_COLOR)
    ax.set_ylim(0, 1.15 * float(finite.max()) or 1.0)
    for k, sigma in enumerate(noise_counts):
        if np.isfinite(sigma):
            bits = 16 - max(0.0, float(np.log2(sigma))) if sigma > 0 else 16.0
            ax.text(k, sigma, f"{bits:.1f} bits", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(6), CHANNELS)
    ax.set_xlabel("raw ADC channel")
    ax.set_ylabel("noise RMS [counts]")
    ax.set_title("Sample noise per channel (pooled within cases)")
    return save_figure(
        figure, out_dir, "noise.png", "Channel noise",
        "RMS noise of the samples about their case mean, with the effective resolution it leaves of the "
        "16-bit ADC (16 - log2 of the noise). The thesis saw 2-3 noise bits (about 13 effective bits); one "
        "channel far noisier than the rest points at a loose connector or a damaged gauge.",
    )


def ft_prior_figure(out_dir: Path, matrix: np.ndarray, prior_matrix: np.ndarray) -> FigureRef:
    scale = np.abs(prior_matrix).max(axis=1, keepdims=True)
    scale = np.where(scale > 0, scale, 1.0)
    change = (matrix - prior_matrix) / scale * 100
    figure = _matrix_figure(change, [[f"{change[i, j]:.2g}" for j in range(6)] for i in range(6)],
                            float(np.abs(change).max()) or 1.0,
                            [f"{a} [{u}/count]" for a, u in zip(AXES, AXIS_UNITS)],
                            "(new - prior) / max_j |prior_ij| [%]",
                            "Change of the matrix from the prior, % of each row's largest prior entry", top=0.9)
    return save_figure(
        figure, out_dir, "matrix_vs_prior.png", "New matrix against the prior",
        "Each cell is the change of C_ij from the prior file, in % of that row's largest prior entry. A sensor "
        "recalibrated on the bench typically moves by a few %; one cell or one row far from the rest points at "
        "a damaged gauge, swapped channels, or a prior of another sensor.",
    )


def ft_figures(
    cases: Sequence[str],
    loads: np.ndarray,
    residual: np.ndarray,
    loo_residual: np.ndarray,
    matrix: np.ndarray,
    noise_counts: np.ndarray,
    out_dir: Path,
    prior_matrix: np.ndarray | None = None,
) -> list[FigureRef]:
    """The figures of an FT calibration report (thesis figures 5.6 and 5.7, C, noise,
    and the change from the prior matrix when there is one)."""
    cases = [str(case) for case in cases]
    jobs = [job(ft_loads_residuals_figure, out_dir, cases, loads, residual),
            job(ft_residual_squared_figure, out_dir, cases, residual, loo_residual),
            job(ft_matrix_figure, out_dir, matrix)]
    if prior_matrix is not None:
        jobs.append(job(ft_prior_figure, out_dir, matrix, prior_matrix))
    jobs.append(job(ft_noise_figure, out_dir, noise_counts))  # largest first: the two workers end together
    return draw_figures(jobs)


# --------------------------------------------------------------------------------------
# fit-temperature figures and report


def _safe_filename(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)


def thermal_channel_figure(result, out_dir: Path) -> FigureRef:
    """Four panels for one channel: R(T) of both gauges, bridge output before, after, tolerance."""
    figure = _new_figure(11, 7.5, top=0.9, bottom=0.08, hspace=0.4, wspace=0.28)
    (ax_r, ax_before), (ax_after, ax_mc) = figure.subplots(2, 2)
    grid = np.linspace(result.temperature_c.min(), result.temperature_c.max(), 50)
    for gauge, color in zip(result.gauges, (LOO_COLOR, RESIDUAL_COLOR)):
        up = gauge.leg == "up"
        ax_r.plot(gauge.temperature_c[up], gauge.resistance_ohm[up], "^", color=color, label=_literal(f"{gauge.name} up"))
        ax_r.plot(gauge.temperature_c[~up], gauge.resistance_ohm[~up], "v", color=color, mfc="none",
                  label=_literal(f"{gauge.name} down"))
        ax_r.plot(grid, gauge.resistance_at(grid), "-", color=color, linewidth=0.8,
                  label=_literal(f"{gauge.name} fit, alpha {gauge.alpha_per_c * 100:.3g} %/C"))
    ax_r.set_xlabel("temperature [C]")
    ax_r.set_ylabel("gauge resistance [ohm]")
    ax_r.set_title("Gauges: measured (up/down legs) and linear fits", fontsize=9)
    ax_r.legend(fontsize=7)
    ax_before.plot(result.temperature_c, result.output_before * 1e6, "o-", color=LOAD_COLOR, markersize=4)
    ax_before.set_xlabel("temperature [C]")
    ax_before.set_ylabel("bridge output [uV/V]")
    ax_before.set_title(f"Uncompensated: drift {result.drift_before:.4g} uV/V/C", fontsize=9)
    ax_after.plot(result.temperature_c, result.output_after * 1e6, "o-", color=LOO_COLOR, markersize=4,
                  label=f"fitted resistors ({result.drift_after:.3g} uV/V/C)")
    ax_after.plot(result.temperature_c, result.output_series * 1e6, "s--", color=RESIDUAL_COLOR, markersize=4,
                  label=f"{result.spec.series} parts ({result.drift_after_series:.3g} uV/V/C)")
    ax_after.set_xlabel("temperature [C]")
    ax_after.set_ylabel("bridge output [uV/V]")
    ax_after.set_title("Compensated: bridge output against temperature", fontsize=9)
    ax_after.legend(fontsize=7)
    ax_mc.hist(result.monte_carlo_drift, bins=40, color=LOO_COLOR)
    ax_mc.axvline(result.drift_p95_tolerance, color=RESIDUAL_COLOR, linestyle="--",
                  label=f"|drift| p95 {result.drift_p95_tolerance:.3g}")
    ax_mc.axvline(-result.drift_p95_tolerance, color=RESIDUAL_COLOR, linestyle="--")
    ax_mc.set_xlabel("drift with toleranced parts [uV/V/C]")
    ax_mc.set_ylabel("Monte-Carlo draws [count]")
    ax_mc.set_title(f"{len(result.monte_carlo_drift)} draws within +-{result.spec.tolerance_pct:g} %", fontsize=9)
    ax_mc.legend(fontsize=7)
    verdict = "" if result.feasible else f" (requested objective infeasible; shown: {result.built})"
    figure.suptitle(_literal(f"{result.sensor} / {result.channel}: compensate {result.compensated_gauge} "
                             f"({result.spec.topology}, objective {result.spec.objective}){verdict}"))
    name = f"thermal_{_safe_filename(result.sensor)}_{_safe_filename(result.channel)}.png"
    return save_figure(
        figure, out_dir, name, f"{result.sensor} / {result.channel}",
        "Top left: both gauges' resistance with up (filled) and down (open) legs and their linear fits; up and "
        "down markers apart at one temperature mean hysteresis. Top right: the uncompensated half-bridge output. "
        "Bottom left: the output with the fitted resistors and with the standard parts: a flat line is zero drift "
        "(a curve is the shunt's curvature, a gap between legs the gauges' hysteresis). Bottom right: drift "
        "over random parts within tolerance; its 95th percentile is what to expect from a built board.",
    )


def thermal_overview_figure(results, limit_uv_per_v: float | None, out_dir: Path) -> FigureRef:
    """Every channel's peak-to-peak bridge output over the sweep, before and after."""
    figure = _new_figure(10, 4.8, left=0.09, right=0.98, bottom=0.3, top=0.88)
    ax = figure.subplots()
    x = np.arange(len(results))
    width = 0.27
    series = [("uncompensated", [r.peak_to_peak_before for r in results], LOAD_COLOR),
              ("fitted resistors", [r.peak_to_peak_after for r in results], LOO_COLOR),
              ("standard parts (what to build)", [r.peak_to_peak_after_series for r in results], RESIDUAL_COLOR)]
    for k, (label, values, color) in enumerate(series):
        ax.bar(x + (k - 1) * width, values, width=width, color=color, label=label)
    if limit_uv_per_v:
        ax.axhline(limit_uv_per_v, color="black", linestyle="--", linewidth=0.8,
                   label=f"limit {limit_uv_per_v:g} uV/V (standard parts)")
    ax.set_yscale("log")
    ax.set_xticks(x, [_literal(f"{r.sensor}/{r.channel}") for r in results], rotation=35, ha="right", fontsize=8)
    ax.set_xlabel("sensor/channel")
    ax.set_ylabel("peak-to-peak output over the sweep [uV/V]")
    ax.set_title("Peak-to-peak drift of every channel before and after compensation")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.42), ncol=4, frameon=False)
    return save_figure(
        figure, out_dir, "thermal_overview.png", "Drift of every channel",
        "Peak-to-peak of each half bridge's output over the swept temperatures (log scale): grey uncompensated, "
        "blue with the fitted resistors, red with the standard parts to build. A red bar above the dashed limit "
        "is a channel whose compensation leaves too much drift, whatever its slope says; a red bar as tall as the "
        "grey one is a channel left uncompensated.",
    )


def thermal_report(results, checks, inputs, parameters, out_dir: Path, passed: bool) -> Path:
    figures = draw_figures([job(thermal_overview_figure, results, parameters.get("max_residual_drift_uv_per_v"), out_dir),
                            *[job(thermal_channel_figure, result, out_dir) for result in results]])
    channel_rows, gauge_rows, step_rows = [], [], []
    for r in results:
        channel_rows.append([f"{r.sensor}/{r.channel}", r.compensated_gauge, r.feasible, r.built, r.rs_ohm, r.rp_ohm,
                             r.rs_series_ohm, r.rp_series_ohm, r.drift_before, r.drift_after, r.drift_after_series,
                             r.drift_p95_tolerance, r.peak_to_peak_before, r.peak_to_peak_after_series,
                             r.offset_after_series_uv_per_v, r.span_factor,
                             r.power_rs_w, r.power_rp_w, r.adc_counts_per_c_after, r.load_drift_per_c])
        for g in r.gauges:
            gauge_rows.append([f"{r.sensor}/{r.channel} {g.name}", g.r0_ohm, g.alpha_per_c * 100, g.linearity_max_c,
                               g.hysteresis_max_c, g.ok])
            for s in g.steps:
                step_rows.append([f"{r.sensor}/{r.channel} {g.name}", s.leg, s.temperature_c, s.n_samples,
                                  s.duration_s, s.tau_s, s.settled, s.resistance_ohm])
    tables = [
        Table("Compensation per channel",
              ["channel", "compensated gauge", "feasible", "built", "Rs [ohm]", "Rp [ohm]", "Rs part", "Rp part",
               "drift before", "drift after", "drift parts", "p95 tolerance", "p-p before [uV/V]",
               "p-p parts [uV/V]", "offset parts [uV/V]", "span factor",
               "P(Rs) [W]", "P(Rp) [W]", "ADC counts/C", "load drift [unit/C]"],
              channel_rows,
              "What to build per channel: the requested objective's parts, or for an infeasible channel the "
              "recommended alternative ('built'); never a compensation that drifts more than the bare bridge. "
              "p-p: peak-to-peak of the bridge output over the swept range, which a slope can hide. "
              "Drifts in uV/V per C (least-squares slope of the half-bridge output over every measured point). "
              "Offset: output at T0 with the parts, for the DAC to trim. Span factor: sensitivity kept, (1 + k^2)/2. "
              "Power: largest over the sweep at the excitation voltage. Rp 'none': no shunt."),
        Table("Gauges", ["gauge", "R0 [ohm]", "alpha [%/C]", "linearity [C]", "hysteresis [C]", "ok"], gauge_rows,
              "Linearity: largest residual of the linear fit, hysteresis: largest up/down difference at one set "
              "point, both expressed as the temperature error they equal (residual / (alpha R0))."),
    ]
    notes = []
    for r in results:
        if not r.feasible:
            notes.append(f"{r.sensor}/{r.channel} cannot be compensated as asked: {r.reason}. Built instead: "
                         f"{r.built}. Alternative: {r.alternative}.")
    if step_rows:
        tables.append(Table("Temperature steps (first-order settling)",
                            ["gauge", "leg", "set point [C]", "samples", "duration [s]", "tau [s]", "settled",
                             "value used [ohm]"], step_rows,
                            "A step has settled once it lasted 5 time constants; its value is the mean after 5 tau "
                            "(otherwise the fitted asymptote, flagged)."))
    doc = ReportDoc(
        title="Strain-gauge temperature compensation", command="calib fit-temperature", passed=passed,
        inputs=inputs, parameters=parameters, checks=checks, tables=tables, figures=figures,
        notes=[f"Half bridge convention: {parameters['bridge_convention']}. Resistors are assumed "
               "temperature-independent.", *notes],
        outputs=["result.json", "resistors.csv", *[f.filename for f in figures], "report.html"],
    )
    return render_report(doc, out_dir)


# --------------------------------------------------------------------------------------
# check-joints figures and report


def joint_figure(result, out_dir: Path) -> FigureRef:
    """Measured and expected torque against the joint angle, error below (thesis figure 5.8)."""
    figure = _new_figure(8, 6.5, left=0.12, top=0.9, bottom=0.1, hspace=0.1)
    top, bottom = figure.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    order = np.argsort(result.angle_deg, kind="stable")
    angle = result.angle_deg
    if result.direction is not None:
        for sign, marker, label in ((1, "^", "moving +"), (-1, "v", "moving -")):
            rows = result.direction == sign
            top.plot(angle[rows], result.measured_nm[rows], marker, color=RESIDUAL_COLOR, mfc="none" if sign < 0 else None,
                     markersize=5, label=f"measured ({label})")
            bottom.plot(angle[rows], result.error_nm[rows], marker, color=RESIDUAL_COLOR, markersize=4,
                        mfc="none" if sign < 0 else None)
    else:
        top.plot(angle, result.measured_nm, "o", color=RESIDUAL_COLOR, markersize=4, label="measured")
        bottom.plot(angle, result.error_nm, "o", color=RESIDUAL_COLOR, markersize=4)
    top.plot(angle[order], result.expected_nm[order], "-", color=LOO_COLOR, label="model gravity torque")
    corrected = result.gain * result.expected_nm[order] + result.offset_nm
    top.plot(angle[order], corrected, ":", color="black", linewidth=1.0,
             label=f"model x {result.gain:.3f} + {result.offset_nm:.3f} N m (fitted gain, offset)")
    top.set_ylabel("torque [N m]")
    top.legend(fontsize=7, loc="best", framealpha=0.8)
    top.set_title(f"RMS error {result.rms_error_nm:.3f} N m (limit: RMS <= {result.tolerance_nm:g} N m; shaded below: "
                  f"+-RMS), gain {result.gain:.3f}, offset {result.offset_nm:.3f} N m", fontsize=9)
    bottom.axhline(0, color="black", linewidth=0.5)
    # The limit is on the RMS of these errors, not on each point: show the RMS itself.
    bottom.axhspan(-result.rms_error_nm, result.rms_error_nm, color=RESIDUAL_COLOR if not result.passed else LOO_COLOR,
                   alpha=0.12, linewidth=0)
    bottom.set_xlabel(f"{result.name} angle [deg]")
    bottom.set_ylabel("measured - model [N m]")
    figure.suptitle(f"{result.name}: sensor against the model (RMS {'within' if result.passed else 'ABOVE'} its limit)")
    return save_figure(
        figure, out_dir, f"joint_{_safe_filename(result.name)}.png", f"{result.name}",
        "Top: the sensor's reading and the gravity torque the model predicts at each static posture (as the "
        "thesis's figure 5.8), and the model corrected by the fitted gain and offset (dotted). Bottom: their "
        "difference; the shaded band is +-the RMS error, which the pass limit judges (an RMS limit, not a bound "
        "on every point). A constant gap is an "
        "offset, a gap growing with the torque a gain error; up (filled) and down (open) readings apart by a band "
        "is stiction; a smooth residual shaped like the torque itself points at the model (an unmodelled mass).",
    )


def joints_report(results, checks, inputs, parameters, out_dir: Path, passed: bool,
                  held_postures: dict[str, dict[str, tuple[float, float]]] | None = None) -> Path:
    figures = draw_figures([job(joint_figure, result, out_dir) for result in results])
    rows = [[r.name, r.n, r.rms_error_nm, r.max_abs_error_nm, r.r2, r.gain, r.gain_std, r.offset_nm, r.offset_std_nm,
             r.rms_after_correction_nm, r.hysteresis_nm, "pass" if r.passed else "FAIL"] for r in results]
    tables = [Table("Joints", ["joint", "samples", "RMS error [N m]", "max |error| [N m]", "R²", "gain", "gain std",
                               "offset [N m]", "offset std [N m]", "RMS after gain/offset [N m]", "hysteresis [N m]",
                               "RMS check"], rows,
                    "Error = measured - model. Gain and offset: least squares of measured = gain x model + offset, "
                    "standard errors from the residual scatter. Hysteresis: mean (moving +) - (moving -) reading at "
                    "postures reached both ways, a stiction estimate. Shoulder yaw is read by the FT sensor's tau_z.")]
    if held_postures:
        columns = list(next(iter(held_postures.values())))
        tables.append(Table(
            "Posture of the other joints during each sweep", ["swept joint", *[f"{j} [deg]" for j in columns]],
            [[joint, *["swept" if other == joint else (f"{lo:.4g}" if abs(hi - lo) < 1e-9 else f"{lo:.4g} .. {hi:.4g}")
                       for other, (lo, hi) in values.items()]]
             for joint, values in held_postures.items()],
            "The range of every other joint's angle over the swept joint's rows (one value: held still). The "
            "gravity torque of a joint depends on the posture of the joints beyond it."))
    doc = ReportDoc(
        title="Joint torque sensors against gravity", command="calib check-joints", passed=passed, inputs=inputs,
        parameters=parameters, checks=checks, tables=tables, figures=figures,
        notes=["Expected torques: the generalized gravity G(q) of the arm model (Pinocchio, fixed base, other joints at 0)."],
        outputs=["result.json", *[f.filename for f in figures], "report.html"],
    )
    return render_report(doc, out_dir)


# --------------------------------------------------------------------------------------
# ft-insitu figures and report

MAX_PLOTTED_POINTS = 4000


def _decimation(n: int) -> np.ndarray:
    return np.arange(0, n, max(1, n // MAX_PLOTTED_POINTS))


def insitu_timeseries_figure(out_dir: Path, x: np.ndarray, x_label: str, expected: np.ndarray,
                             predictions: dict[str, np.ndarray], held: np.ndarray) -> FigureRef:
    """Expected and calibrated wrench over the (decimated) log."""
    from .insitu import MODEL_TITLES as titles

    figure = _new_figure(11, 8, top=0.9, bottom=0.12, hspace=0.35, wspace=0.25, right=0.98)
    axes = figure.subplots(3, 2, sharex=True)
    for k, ax in enumerate(axes.T.ravel()):
        ax.plot(x, expected[:, k], "-", color="black", linewidth=0.8, label="expected (model)")
        for name in ("prior_offset", "new"):
            if name in predictions:
                ax.plot(x, predictions[name][:, k], "-", color=INSITU_COLORS[name], linewidth=0.6, alpha=0.8,
                        label=titles[name])
        if held.any():
            ax.fill_between(x, 0, 1, where=held, transform=ax.get_xaxis_transform(), color="#f2e6b3",
                            alpha=0.5, linewidth=0, label="held out")
        ax.set_ylabel(f"{AXES[k]} [{AXIS_UNITS[k]}]")
    for ax in axes[-1]:
        ax.set_xlabel(x_label)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)  # outside the data
    figure.suptitle("Sensor wrench: expected from the model against the calibrated readings")
    return save_figure(
        figure, out_dir, "insitu_timeseries.png", "Expected and measured wrench over the log",
        "Black: the wrench the model says the sensor must feel (the weight of its free side plus payloads). "
        "Blue: the prior matrix with its offset re-estimated; red: the new fit; shaded: held-out rows, not used in "
        "the fit. Curves that leave the black line on the held-out part mean a matrix that does not generalise.",
    )


def insitu_errors_figure(out_dir: Path, histograms: dict[str, list[tuple[np.ndarray, np.ndarray]]],
                         rms: dict[str, Sequence[float]], on_held_out: bool) -> FigureRef:
    """Histograms (counts, bin edges per component) of calibrated minus expected wrench."""
    from .insitu import MODEL_TITLES as titles

    figure = _new_figure(11, 7, top=0.88, bottom=0.14, hspace=0.5, wspace=0.25)
    axes = figure.subplots(2, 3)
    for k, ax in enumerate(axes.ravel()):
        for name, per_axis in histograms.items():
            counts, edges = per_axis[k]
            ax.stairs(counts, edges, fill=True, color=INSITU_COLORS[name], alpha=0.6, label=titles[name])
        ax.set_xlabel(f"{AXES[k]} error [{AXIS_UNITS[k]}]")
        ax.set_ylabel("rows [count]")
        ax.set_title("RMS " + ", ".join(f"{rms[name][k]:.3g}" for name in histograms) + f" {AXIS_UNITS[k]}",
                     fontsize=8, y=1.0, pad=4)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)  # outside the data
    figure.suptitle("Error distribution on the " + ("held-out rows" if on_held_out else "log")
                    + " (each panel's title: the RMS of " + " and ".join(titles[name] for name in histograms) + ")")
    return save_figure(
        figure, out_dir, "insitu_errors.png", "Error histograms",
        "Distribution of calibrated minus expected wrench per component. A narrow peak at zero is a good matrix; "
        "an offset peak is a bias (offset or temperature); a wide or double peak, a matrix or model error.",
    )


def insitu_force_space_figure(out_dir: Path, expected: np.ndarray, payload: np.ndarray) -> FigureRef:
    """Expected forces of the (decimated) log in three planes, by payload."""
    figure = _new_figure(11, 4.4, top=0.86, bottom=0.24, wspace=0.3)
    axes = figure.subplots(1, 3)
    labels = list(dict.fromkeys(payload.tolist()))
    palette = [LOO_COLOR, RESIDUAL_COLOR, "#2da44e", "#8250df", "#bf8700", LOAD_COLOR]
    for ax, (a, b) in zip(axes, ((0, 1), (0, 2), (1, 2))):
        for index, label in enumerate(labels):
            rows = payload == label
            ax.plot(expected[rows, a], expected[rows, b], ".", markersize=2,
                    color=palette[index % len(palette)], label=_literal(label))
        ax.set_xlabel(f"{AXES[a]} [N]")
        ax.set_ylabel(f"{AXES[b]} [N]")
        ax.set_aspect("equal", adjustable="datalim")
    handles, names = axes[0].get_legend_handles_labels()
    figure.legend(handles, names, loc="lower center", ncol=min(len(names), 6), fontsize=8, markerscale=4,
                  frameon=False, title="payload", title_fontsize=8)  # outside the data
    figure.suptitle("Force space covered by the log (expected forces, by payload)")
    return save_figure(
        figure, out_dir, "insitu_force_space.png", "Force space of the log",
        "Each payload's weight traces a sphere of constant radius in force space; the log identifies the matrix "
        "only along the directions it covers. Arcs instead of spheres, or one radius only, mean directions the "
        "fit must take from the prior.",
    )


def insitu_lambda_figure(out_dir: Path, lambda_curve: Sequence[tuple[float, float]], lam: float | None,
                         lambda_unit: str) -> FigureRef:
    figure = _new_figure(7, 4, left=0.12, bottom=0.15, top=0.88)
    ax = figure.subplots()
    values = np.array(lambda_curve)
    positive = values[:, 0] > 0
    ax.semilogx(values[positive, 0], values[positive, 1], "o-", color=LOO_COLOR, markersize=4)
    if (~positive).any():
        ax.axhline(values[~positive, 1][0], color=LOAD_COLOR, linestyle="--", label="lambda = 0")
    if lam:
        ax.axvline(lam, color=RESIDUAL_COLOR, linestyle=":", label=f"chosen {lam:.3g}")
    ax.set_xlabel(f"lambda [{lambda_unit}]")
    ax.set_ylabel("held-out error / prior-with-offset error [1]")
    ax.legend(fontsize=8)
    ax.set_title("Choice of the regularisation towards the prior")
    return save_figure(
        figure, out_dir, "insitu_lambda.png", "Lambda curve",
        "Held-out squared error of the fit relative to the prior with its offset re-estimated, against lambda. "
        "Small lambda trusts the log, large lambda returns the prior; the chosen value is the minimum. A flat "
        "curve means the log and the prior agree; a minimum far below 1, that the prior was off.",
    )


INSITU_COLORS = {"prior": LOAD_COLOR, "prior_offset": LOO_COLOR, "new": RESIDUAL_COLOR}


def insitu_report(expected, predictions, held, payload, time_s, lambda_curve, lam, checks, inputs, parameters,
                  identifiability, rms, out_dir: Path, passed: bool, *, title: str, extra_tables: Sequence[Table] = (),
                  notes: Sequence[str] = (), outputs: Sequence[str] = (), lambda_unit: str = "counts²") -> Path:
    """The in-situ report. The figures get the log decimated to MAX_PLOTTED_POINTS rows and
    the error histograms as counts, so that a million-row log costs no more to draw than a
    small one (and little to hand to a figure worker)."""
    from .insitu import MODEL_TITLES as titles
    n = len(expected)
    keep = _decimation(n)
    x = time_s[keep] if time_s is not None else keep.astype(float)
    x_label = "time [s]" if time_s is not None else "row"
    shown_models = [name for name in ("prior_offset", "new") if name in predictions]
    rows = held if held.any() else np.ones(n, bool)
    histograms = {}
    for name in shown_models:
        error = predictions[name][rows] - expected[rows]
        histograms[name] = [np.histogram(error[:, k], bins=50) for k in range(6)]
    payload_kept = np.asarray([str(label) for label in np.asarray(payload)[keep]], dtype=object)
    jobs = [job(insitu_timeseries_figure, out_dir, x, x_label, expected[keep],
                {name: predictions[name][keep] for name in shown_models}, held[keep]),
            job(insitu_errors_figure, out_dir, histograms, {name: list(map(float, rms[name])) for name in shown_models},
                bool(held.any())),
            job(insitu_force_space_figure, out_dir, expected[keep], payload_kept)]
    if lambda_curve:
        jobs.append(job(insitu_lambda_figure, out_dir, [tuple(map(float, point)) for point in lambda_curve], lam,
                        lambda_unit))
    figures = draw_figures(jobs)

    rows_table = [[f"{axis} [{AXIS_UNITS[k]}]", *[rms[name][k] if name in rms else None for name in ("prior", "prior_offset", "new")]]
                  for k, axis in enumerate(AXES)]
    tables = [Table("RMS error per component", ["component", titles["prior"], titles["prior_offset"], titles["new"]],
                    rows_table, "On the held-out rows (the last part of each recording) when there are any."),
              *extra_tables]
    doc = ReportDoc(
        title=title, command="calib ft-insitu", passed=passed, inputs=inputs,
        parameters=parameters, checks=checks, tables=tables, figures=figures,
        notes=[*notes, identifiability],
        outputs=[*outputs, *[f.filename for f in figures], "report.html"],
    )
    return render_report(doc, out_dir)
