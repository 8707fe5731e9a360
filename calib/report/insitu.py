"""The ft-insitu report: expected against calibrated wrench over the log, error
histograms, the force space covered, the choice of lambda."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Sequence

import numpy as np

from .. import AXES, AXIS_UNITS
from .figures import (LOAD_COLOR, LOO_COLOR, RESIDUAL_COLOR, FigureRef, draw_figures, _few_ticks, _filled_steps,
                      _in_view, _literal, _new_figure, save_figure)
from .page import ReportDoc, Table, render_report


MAX_PLOTTED_POINTS = 4000


def _decimation(n: int) -> np.ndarray:
    return np.arange(0, n, max(1, n // MAX_PLOTTED_POINTS))


PLOT_COLUMNS = 600  # about the pixel columns of a time-series panel (11 in at 110 dpi, two panels a row)


def _envelope(x: np.ndarray, values: np.ndarray, columns: int = PLOT_COLUMNS) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per column of `values` (n x m), the (x, value) pairs a line is drawn through: in
    each of `columns` runs of consecutive rows, the run's lowest and highest sample, in
    time order (every sample of a shorter log). Such a line covers every value the log
    takes within each pixel column, a short spike included, which a regular subsample of
    the rows would miss; and about 2 x columns points cost the rasteriser far less than
    thousands that zigzag within one pixel column."""
    values = np.asarray(values, dtype=float)
    n, m = values.shape
    if n <= 2 * columns:
        return [(x, values[:, k]) for k in range(m)]
    size = n // columns
    starts = np.arange(columns) * size
    tail = size * columns
    out = []
    for k in range(m):
        column = np.ascontiguousarray(values[:, k])  # a run is a contiguous stretch of one axis
        missing = np.isnan(column)
        if missing.any():  # a NaN sample is never a run's extreme
            low_values, high_values = np.where(missing, np.inf, column), np.where(missing, -np.inf, column)
        else:
            low_values = high_values = column
        low = np.argmin(low_values[:tail].reshape(columns, size), axis=1) + starts
        high = np.argmax(high_values[:tail].reshape(columns, size), axis=1) + starts
        rest = [tail + np.argmin(low_values[tail:]), tail + np.argmax(high_values[tail:])] if tail < n else []
        rows = np.unique(np.concatenate([low, high, np.asarray(rest, dtype=np.int64)]))
        out.append((x[rows], values[rows, k]))
    return out


MAX_SHADED = 200


def _runs(mask: np.ndarray, x: np.ndarray) -> list[tuple[float, float]]:
    """(first x, last x) of each run of consecutive rows of `mask`."""
    change = np.flatnonzero(np.diff(np.concatenate([[False], mask, [False]]).astype(np.int8)))
    return [(float(x[a]), float(x[b - 1])) for a, b in zip(change[::2], change[1::2])]


def _no_ticks():
    from matplotlib.ticker import NullLocator

    return NullLocator()


def _plain_log_labels(axis) -> None:
    """Log-axis tick labels as plain text ("10", "2", "1e+05"): the default labels are
    mathtext ($10^{1}$), whose parser costs about 0.3 s to build in a fresh process."""
    from matplotlib.ticker import LogFormatter

    axis.set_major_formatter(LogFormatter())
    axis.set_minor_formatter(LogFormatter(labelOnlyBase=False))
SHADE_COLORS = {"excluded": "#c8c8c8", "suspect": "#f4b6a6", "held out": "#f2e6b3"}


SHADE_LABELS = {"held out": "held out (--validate-window)", "excluded": "excluded (not fitted)",
                "suspect": "suspect: residual shifted"}
SHADE_ALPHA = {"held out": 0.5, "excluded": 0.6, "suspect": 0.6}


def _shade(ax, stretches: Sequence[tuple[float, float, str]]) -> None:
    """Shade each (start, end, kind) stretch over the panel's full height: what one
    ``axvspan`` per stretch draws, as one PolyCollection per kind (x in data, y in axes
    units), in the order the kinds first come; up to 2 x MAX_SHADED Rectangle patches a
    panel cost a few milliseconds each to make and draw."""
    from matplotlib.collections import PolyCollection

    for kind in dict.fromkeys(kind for _, _, kind in stretches):
        boxes = [[(a, 0.0), (a, 1.0), (b, 1.0), (b, 0.0)] for a, b, k in stretches if k == kind]
        ax.add_collection(PolyCollection(boxes, facecolors=SHADE_COLORS[kind], edgecolors="none", linewidths=0,
                                         alpha=SHADE_ALPHA[kind], label=SHADE_LABELS[kind],
                                         transform=ax.get_xaxis_transform()), autolim=False)


def insitu_timeseries_figure(out_dir: Path, x_label: str, curves: dict[str, Sequence[tuple[np.ndarray, np.ndarray]]],
                             held: Sequence[tuple[float, float]],
                             shaded: Sequence[tuple[float, float, str]] = ()) -> FigureRef:
    """Expected and calibrated wrench over the log: `curves` maps "expected" and the
    models shown to six (x, value) pairs, one per axis (:func:`_envelope`); the
    --validate-window stretches `held` (start, end in x's unit) and the stretches left
    out of the fit shaded by kind (every stretch drawn, however short, up to MAX_SHADED)."""
    from ..insitu import MODEL_TITLES as titles

    figure = _new_figure(11, 8, top=0.9, bottom=0.12, hspace=0.35, wspace=0.25, right=0.98)
    axes = figure.subplots(3, 2, sharex=True)
    for k, ax in enumerate(axes.T.ravel()):
        ax.plot(*curves["expected"][k], "-", color="black", linewidth=0.8, label="expected (model)")
        for name in ("prior_offset", "new"):
            if name in curves:
                ax.plot(*curves[name][k], "-", color=INSITU_COLORS[name], linewidth=0.6, alpha=0.8,
                        label=titles[name])
        _shade(ax, [(start, end, "held out") for start, end in held[:MAX_SHADED]] + list(shaded[:MAX_SHADED]))
        ax.set_ylabel(f"{AXES[k]} [{AXIS_UNITS[k]}]")
        _few_ticks(ax, x=True)
    for ax in axes[-1]:
        ax.set_xlabel(x_label)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)  # outside the data
    figure.suptitle("Sensor wrench: expected from the model against the calibrated readings")
    return save_figure(
        figure, out_dir, "insitu_timeseries.png", "Expected and measured wrench over the log",
        "Black: the wrench the model says the sensor must feel (the weight of its free side plus payloads). "
        "Blue: the prior matrix with its offset refitted; red: the new fit. Shaded grey: samples left out of the "
        "fit (joints past their URDF limits, --exclude); salmon: suspect stretches, where the residual shifted and "
        "stayed shifted (a contact, a cable, a hard stop); yellow: the --validate-window rows. Look for curves that "
        "leave the black line outside the shaded stretches: there the model or the matrix is wrong.",
    )


def insitu_errors_figure(out_dir: Path, histograms: dict[str, list[tuple[np.ndarray, np.ndarray]]],
                         rms: dict[str, Sequence[float]], on_held_out: bool,
                         rms_label: str = "cross-validated") -> FigureRef:
    """Histograms (counts, bin edges per component) of calibrated minus expected wrench."""
    from ..insitu import MODEL_TITLES as titles

    figure = _new_figure(11, 7, top=0.88, bottom=0.14, hspace=0.5, wspace=0.32)
    axes = figure.subplots(2, 3)
    for k, ax in enumerate(axes.ravel()):
        for name, per_axis in histograms.items():
            counts, edges = per_axis[k]
            _filled_steps(ax, counts, edges, color=INSITU_COLORS[name], alpha=0.6, label=titles[name])
        ax.set_xlabel(f"{AXES[k]} error [{AXIS_UNITS[k]}]")
        ax.set_ylabel("rows [count]")
        _few_ticks(ax, x=True)
        ax.set_title("RMS " + ", ".join(f"{rms[name][k]:.3g}" for name in histograms) + f" {AXIS_UNITS[k]}",
                     fontsize=8, y=1.0, pad=4)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)  # outside the data
    figure.suptitle("Error distribution on the " + ("--validate-window rows" if on_held_out else "fitted rows")
                    + f" (each panel's title: the {rms_label} RMS of "
                    + " and ".join(titles[name] for name in histograms) + ")")
    return save_figure(
        figure, out_dir, "insitu_errors.png", "Error histograms",
        "Distribution of calibrated minus expected wrench per component. A narrow peak at zero is a good matrix; "
        "an offset peak is a bias (offset or temperature); a wide or double peak, a matrix or model error.",
    )


def insitu_force_space_figure(out_dir: Path, expected: np.ndarray, payload: np.ndarray) -> FigureRef:
    """Expected forces of the (decimated) log in three planes, by payload."""
    from matplotlib.ticker import AutoLocator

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
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_locator(_in_view(AutoLocator()))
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


AXIS_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")


def insitu_lambda_figure(out_dir: Path, lambda_curve: Sequence[tuple[float, Sequence[float]]],
                         chosen: dict[str, float | None], lambda_unit: str) -> FigureRef:
    """Per axis, the cross-validated error against lambda (divided by its best), and the
    lambda each axis chose (a kept axis: none, named in the legend). lambda = 0 has no
    place on a log axis: it is drawn one decade left of the smallest positive value, its
    tick labelled 0."""
    figure = _new_figure(8, 4.6, left=0.11, bottom=0.14, top=0.88, right=0.78)
    ax = figure.subplots()
    lams = np.array([point[0] for point in lambda_curve], dtype=float)
    scores = np.array([list(point[1]) for point in lambda_curve], dtype=float)
    positive = lams > 0
    zero_at = float(lams[positive].min()) / 10 if positive.any() else 1.0
    x = np.where(positive, lams, zero_at)
    order = np.argsort(x)
    for k, axis in enumerate(AXES):
        lam = chosen.get(axis)
        label = f"{axis}: kept (prior's row)" if lam is None else f"{axis}: lambda {lam:.3g}"
        ax.semilogx(x[order], scores[order, k], "-", color=AXIS_COLORS[k], linewidth=1, label=label)
        if lam is not None:
            at = zero_at if lam == 0 else lam
            index = int(np.argmin(np.abs(np.log(x) - np.log(at))))
            ax.plot([at], [scores[index, k]], "o", color=AXIS_COLORS[k], markersize=6)
    ax.set_yscale("log")  # ratios from 1 to the prior's tens: each axis's own minimum stays visible
    _plain_log_labels(ax.yaxis)
    ax.yaxis.set_major_locator(_in_view(ax.yaxis.get_major_locator()))
    ax.yaxis.set_minor_locator(_in_view(ax.yaxis.get_minor_locator()))  # of 46 minor ticks, 28 in view
    ticks = [zero_at] + [t for t in ax.get_xticks() if t > zero_at * 5 and t <= float(x.max()) * 1.01]
    ax.set_xticks(ticks, ["0"] + [f"{t:.0e}" for t in ticks[1:]])
    ax.xaxis.set_minor_locator(_no_ticks())  # the decades are ticked: minor ticks would add ten per decade
    ax.set_xlabel(f"lambda [{lambda_unit}] (0 drawn at the left)")
    ax.set_ylabel("cross-validated error / best of the axis (ratio, log scale)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)  # outside the data
    ax.set_title("Choice of the regularisation towards the prior, per axis")
    return save_figure(
        figure, out_dir, "insitu_lambda.png", "Lambda curves per axis",
        "Per axis, the squared error of the fit on samples it has not seen (folds by time and by posture) against "
        "lambda, divided by the axis's smallest value (1 is the best). Small lambda trusts the log, large lambda "
        "returns the prior. A dot marks the lambda the axis chose: by the one-standard-error rule, the largest "
        "lambda (or the prior's row, kept with its offset refitted) whose error is within one standard error of "
        "the best. A curve rising to the right means the prior was off on that axis; a flat curve, that the log "
        "and the prior agree there.",
    )


INSITU_COLORS = {"prior": LOAD_COLOR, "prior_offset": LOO_COLOR, "new": RESIDUAL_COLOR}


@dataclass(frozen=True)
class InsituPage:
    """What the in-situ report shows: the verdict, the inputs and parameters, the log's
    expected wrench and the models' predictions per row (N, N m), each row's use (0 fit,
    1 held out, 2 excluded), its payload and time (s, or None), the fit (an
    :class:`calib.insitu.InsituFit`: lambda, its curve, the RMS of the models shown), the
    identifiability sentence, the stretches to shade (start s, end s, kind), the tables
    and notes of the procedure, the output files, the unit of lambda, and what the figures
    draw of the rows when computed beforehand (:func:`insitu_figure_data` of these rows)."""

    title: str
    passed: bool
    checks: Sequence
    inputs: Sequence
    parameters: dict
    expected: np.ndarray
    predictions: dict
    use: np.ndarray
    payload: np.ndarray
    time_s: np.ndarray | None
    fit: object
    identifiability: str
    shaded: Sequence[tuple[float, float, str]] = ()
    tables: Sequence[Table] = ()
    notes: Sequence[str] = ()
    outputs: Sequence[str] = ()
    lambda_unit: str = "counts²"
    hide_prior: bool = False  # the prior as given removes no offset: its RMS says little (see the notes)
    figure_data: InsituFigureData | None = None  # insitu_figure_data of these rows; None: computed when drawn


def _error_histograms(predicted: np.ndarray, expected: np.ndarray, rows: np.ndarray, bins: int = 50) -> list:
    """Per axis, np.histogram (counts, edges) of predicted - expected (n x 6) on the
    `rows` (a mask), column by column: no (n x 6) copies, no row index when every row counts."""
    every = bool(rows.all())
    found = []
    for k in range(predicted.shape[1]):
        error = np.subtract(predicted[:, k], expected[:, k])
        found.append(np.histogram(error if every else error[rows], bins=bins))
    return found


@dataclass(frozen=True)
class InsituFigureData:
    """What the in-situ figures draw of the log's rows, reduced so that a million-row log
    costs no more to draw than a small one: the time series as envelopes of PLOT_COLUMNS
    runs (:func:`_envelope`; `curves` maps "expected" and each model shown to six (x,
    value) pairs, x in s or rows as `x_label` says), the --validate-window stretches
    `held` (first and last x), the error histograms of each model shown (six (counts,
    edges), N or N m) on the held-out rows when there are (`on_held_out`), else on the
    fitted rows, and the expected forces (N) and payload labels of the force space,
    decimated to MAX_PLOTTED_POINTS rows."""

    x_label: str
    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]]
    held: list[tuple[float, float]]
    histograms: dict[str, list[tuple[np.ndarray, np.ndarray]]]
    on_held_out: bool
    force_space_n: np.ndarray
    force_space_payload: np.ndarray


def insitu_figure_data(expected: np.ndarray, predictions: dict, use: np.ndarray, payload: np.ndarray,
                       time_s: np.ndarray | None) -> InsituFigureData:
    """The figures' data (:class:`InsituFigureData`) of the rows of an :class:`InsituPage`:
    the expected wrench and the models' predictions (n x 6, N and N m), each row's use
    (0 fit, 1 held out, 2 excluded), payload and time (s, or None: the row number). A
    pure function of numpy passes over every row (no matplotlib): ft-insitu computes it
    on a second thread while the checks run (:func:`calib.background.in_background`)."""
    n = len(expected)
    keep = _decimation(n)
    x_all = time_s if time_s is not None else np.arange(n, dtype=float)
    shown_models = [name for name in ("prior_offset", "new") if name in predictions]
    use = np.asarray(use)
    held = use == 1
    rows = held if held.any() else use == 0
    return InsituFigureData(
        x_label="time [s]" if time_s is not None else "row",
        curves={"expected": _envelope(x_all, expected), **{name: _envelope(x_all, predictions[name])
                                                            for name in shown_models}},
        held=_runs(held, x_all),
        histograms={name: _error_histograms(predictions[name], expected, rows) for name in shown_models},
        on_held_out=bool(held.any()),
        force_space_n=expected[keep],
        force_space_payload=np.asarray([str(label) for label in np.asarray(payload)[keep]], dtype=object))


def insitu_report(page: InsituPage, out_dir: Path) -> Path:
    """The in-situ report. The figures draw the page's :class:`InsituFigureData` (computed
    here when the page has none)."""
    from ..insitu import MODEL_TITLES as titles
    data = page.figure_data if page.figure_data is not None else insitu_figure_data(
        page.expected, page.predictions, page.use, page.payload, page.time_s)
    fit, shaded, lambda_unit, rms_label = page.fit, page.shaded, page.lambda_unit, page.fit.judged_on
    lambda_curve, lam, rms = fit.lambda_curve, fit.lam, {name: fit.rms[name] for name in fit.shown
                                                          if not (page.hide_prior and name == "prior")}
    jobs = [partial(insitu_timeseries_figure, out_dir, data.x_label, data.curves, data.held,
                    [(float(a), float(b), kind) for a, b, kind in shaded]),
            partial(insitu_errors_figure, out_dir, data.histograms,
                    {name: list(map(float, rms[name])) for name in data.histograms}, data.on_held_out, rms_label),
            partial(insitu_force_space_figure, out_dir, data.force_space_n, data.force_space_payload)]
    if lambda_curve:
        jobs.append(partial(insitu_lambda_figure, out_dir, [(float(a), list(map(float, b))) for a, b in lambda_curve],
                            dict(lam), lambda_unit))
    figures = draw_figures(jobs)

    models = [name for name in ("prior", "prior_offset", "new") if name in rms]
    rows_table = [[f"{axis} [{AXIS_UNITS[k]}]", *[rms[name][k] for name in models]] for k, axis in enumerate(AXES)]
    tables = [Table("RMS error per component", ["component", *[titles[name] for name in models]],
                    rows_table, f"{rms_label[0].upper() + rms_label[1:]} over the fitted rows: each block of the log "
                    "judged by a fit to the others" + (" (the prior as given: over the fitted rows)." if "prior" in rms
                                                       else ".")),
              *page.tables]
    doc = ReportDoc(
        title=page.title, command="calib ft-insitu", passed=page.passed, inputs=page.inputs,
        parameters=page.parameters, checks=page.checks, tables=tables, figures=figures,
        notes=[*page.notes, f"Identifiability: {page.identifiability}"
               + ("" if page.identifiability.endswith(".") else ".")],
        outputs=[*page.outputs, *[f.filename for f in figures], "report.html"],
    )
    return render_report(doc, out_dir)
