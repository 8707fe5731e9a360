"""The fit-temperature report: one figure per channel, an overview of every channel's
drift, and the tables of what to build."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np

from .figures import LOAD_COLOR, LOO_COLOR, RESIDUAL_COLOR, FigureRef, draw_figures, _literal, _new_figure, _safe_filename, save_figure
from .page import ReportDoc, Table, render_report


def channel_title(result) -> str:
    """The title of a channel's figure: what is compensated and how; for an infeasible
    channel, what the figure shows instead (saying once that the objective is infeasible)."""
    head = f"{result.sensor} / {result.channel}: compensate {result.compensated_gauge} ({result.spec.topology}"
    if result.feasible:
        return f"{head}, objective {result.spec.objective})"
    if "infeasible" in result.built:  # "drift objective (match is infeasible)"
        return f"{head}); shown: {result.built}"
    return f"{head}); objective {result.spec.objective} infeasible, shown: {result.built}"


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
    figure.suptitle(_literal(channel_title(result)))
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
    figures = draw_figures([partial(thermal_overview_figure, results, parameters.get("max_residual_drift_uv_per_v"), out_dir),
                            *[partial(thermal_channel_figure, result, out_dir) for result in results]])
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
              ["channel", "compensated gauge", "feasible", "built", "Rs [ohm]", "Rp [ohm]", "Rs part [ohm]",
               "Rp part [ohm]", "drift before [uV/V/C]", "drift after [uV/V/C]", "drift parts [uV/V/C]",
               "p95 tolerance [uV/V/C]", "p-p before [uV/V]",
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
