"""The figures of the ft-matrix report (its page is assembled by the procedure)."""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure as MplFigure

from .. import AXES, AXIS_UNITS, CHANNELS
from .figures import LOAD_COLOR, LOO_COLOR, RESIDUAL_COLOR, FigureRef, draw_figures, _bars, _case_ticks, _few_ticks, _new_figure, save_figure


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
    """Pooled noise per channel (counts) with its effective bits; when the noise could not
    be estimated (NaN: one sample per case), the panel says so instead of empty axes."""
    figure = _new_figure(7, 4, left=0.12, top=0.9, bottom=0.14)
    ax = figure.subplots()
    if not np.isfinite(np.asarray(noise_counts, dtype=float)).all():
        return _noise_not_estimable(figure, ax, out_dir)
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


def _noise_not_estimable(figure, ax, out_dir: Path) -> FigureRef:
    from ..ft import NOT_ESTIMABLE

    ax.set_axis_off()
    ax.text(0.5, 0.5, f"Noise {NOT_ESTIMABLE}:\nno scatter about the case means to measure,\n"
            "so no effective resolution", ha="center", va="center", fontsize=12, transform=ax.transAxes)
    ax.set_title("Sample noise per channel (pooled within cases)")
    return save_figure(
        figure, out_dir, "noise.png", "Channel noise (not estimable)",
        "No bars: every case (and the tare) has one sample, so the samples' scatter about their case mean, "
        "and with it the noise RMS and the effective resolution of each channel, cannot be measured; the "
        "effective-resolution checks fail for that reason. Record at least 2 samples per case.",
    )


def ft_prior_figure(out_dir: Path, matrix: np.ndarray, prior_matrix: np.ndarray) -> FigureRef:
    scale = np.abs(prior_matrix).max(axis=1, keepdims=True)
    scale = np.where(scale > 0, scale, 1.0)
    change = (matrix - prior_matrix) / scale * 100
    figure = _matrix_figure(change, [[f"{change[i, j]:.2g}" for j in range(6)] for i in range(6)],
                            float(np.abs(change).max()) or 1.0,
                            [f"{a} [% of row]" for a in AXES],  # the cells are %, not the matrix's units
                            "(new - prior) / max_j |prior_ij| [%]",
                            "Change of the matrix from the prior, % of each row's largest prior entry", top=0.9)
    return save_figure(
        figure, out_dir, "matrix_vs_prior.png", "New matrix against the prior",
        "Each cell is the change of C_ij from the prior file, in % of that row's largest prior entry. A sensor "
        "recalibrated on the bench typically moves by a few %; one cell or one row far from the rest points at "
        "a damaged gauge, swapped channels, or a prior of another sensor.",
    )


def ft_figures(fit, noise_counts: np.ndarray, out_dir: Path, prior_matrix: np.ndarray | None = None) -> list[FigureRef]:
    """The figures of an FT calibration report of `fit` (a :class:`calib.ft.FTFit`: its
    cases, loads, residuals, leave-one-out residuals and C; thesis figures 5.6 and 5.7),
    the noise per channel (counts), and the change from the prior matrix when there is one."""
    cases = [str(case) for case in fit.cases]
    jobs = [partial(ft_loads_residuals_figure, out_dir, cases, fit.loads, fit.residual),
            partial(ft_residual_squared_figure, out_dir, cases, fit.residual, fit.loo_residual),
            partial(ft_matrix_figure, out_dir, fit.matrix)]
    if prior_matrix is not None:
        jobs.append(partial(ft_prior_figure, out_dir, fit.matrix, prior_matrix))
    jobs.append(partial(ft_noise_figure, out_dir, noise_counts))
    return draw_figures(jobs)
