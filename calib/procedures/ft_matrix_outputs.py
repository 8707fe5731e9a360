"""The outputs of `calib ft-matrix`: calibration_matrix.csv, residuals.csv, the firmware
files and result.json, the printed summary, and report.html with its tables (the
figures are drawn by calib/report/ft_matrix.py)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from .. import AXES, AXIS_UNITS, CHANNELS
from ..checks import verdict_line
from ..io import write_csv, write_json, write_text

if TYPE_CHECKING:
    from .ft_matrix import Calibration, FirmwareContext, FTRun


def write_outputs(out_dir: Path, calibration: Calibration, grouped: bool, result: dict) -> None:
    """calibration_matrix.csv, residuals.csv, the firmware files and result.json."""
    fit = calibration.fit
    matrix_frame = pd.DataFrame(fit.matrix, columns=list(CHANNELS))
    matrix_frame.insert(0, "component", list(AXES))
    write_csv(out_dir / "calibration_matrix.csv", matrix_frame)
    residual_frame = pd.DataFrame({"case": list(fit.cases)})
    if grouped:
        residual_frame["group"] = calibration.case_groups
    for prefix, values in (("applied", fit.loads), ("residual", fit.residual), ("loo_residual", fit.loo_residual)):
        for k, axis in enumerate(AXES):
            residual_frame[f"{prefix}_{axis}"] = values[:, k]
    residual_frame["leverage"] = fit.leverage
    write_csv(out_dir / "residuals.csv", residual_frame)
    for name, (text, newline) in calibration.firmware_files.files.items():
        write_text(out_dir / name, text, newline=newline)
    write_json(out_dir / "result.json", result)


FT_FIGURES = ("loads_residuals.png", "residual_squared.png", "matrix_heatmap.png", "noise.png")
PRIOR_FIGURE = "matrix_vs_prior.png"


def summary_lines(calibration: Calibration, context: FirmwareContext, prior_summary: dict | None) -> list[str]:
    fit, firmware, quantization_rms = calibration.fit, calibration.firmware, calibration.quantization_rms
    lines = [
        f"{len(fit.cases)} load cases, offset '{fit.offset_mode}', rank(F) = {fit.rank_loads}, "
        f"cond(V) = {fit.condition_number:.3g}, {'weighted' if np.any(fit.weights != 1) else 'unweighted'} least squares",
        f"{'axis':<4} {'residual RMS':>14} {'max |res|':>12} {'% range':>8} {'LOO RMS':>12} {'quant. RMS':>12} {'FS':>6}",
    ]
    pct = fit.percent_of_range(fit.residual_rms)
    for k, axis in enumerate(AXES):
        unit = AXIS_UNITS[k]
        lines.append(
            f"{axis:<4} {fit.residual_rms[k]:>10.4g} {unit:<3} {fit.residual_max_abs[k]:>12.4g} {pct[k]:>8.3g} "
            f"{fit.loo_rms[k]:>12.4g} {quantization_rms[k]:>12.3g} {firmware.full_scale[k]:>6d}"
        )
    if prior_summary:
        diff = prior_summary["prediction_difference_rms"]
        lines.append("prior vs new, RMS prediction difference: "
                     + ", ".join(f"{a} {diff[a]:.4g} {u}" for a, u in zip(AXES, AXIS_UNITS)))
    if context.prior_serial_warning:
        lines.append(f"warning: {context.prior_serial_warning}")
    if calibration.noise_note:
        lines.append(f"note: {calibration.noise_note}")
    lines.append(verdict_line(calibration.checks))
    if context.serial_note:
        lines.append(f"note: {context.serial_note}")
    lines.extend(f"note: {text}" for text in calibration.firmware_files.withheld)
    return lines


def write_report(run: FTRun, out_dir: Path, output_names: list[str]) -> Path:
    """report.html with its figures: the summary tables, then the per-case tables."""
    from ..report import ReportDoc, ft_figures, render_report

    calibration, prior_summary = run.calibration, run.prior_summary
    fit, means = calibration.fit, calibration.means
    figures = ft_figures(fit, means.pooled_noise_counts, out_dir,
                         prior_matrix=None if prior_summary is None else np.array(prior_summary["matrix"]))
    notes = [f"Model f = C (v - o) solved by the weighted Moore-Penrose pseudoinverse over {len(fit.cases)} load cases; "
             "wrench in the sensor frame, forces in N, torques in N m about the frame origin."]
    notes += [f"Firmware: {text}" for text in calibration.firmware_files.withheld]
    if run.context.prior_serial_warning:
        notes.append(f"Prior of another sensor: {run.context.prior_serial_warning}.")
    if calibration.noise_note:
        notes.append(f"{calibration.noise_note[0].upper()}{calibration.noise_note[1:]}.")
    doc = ReportDoc(
        title=f"FT sensor calibration matrix, serial {run.context.serial}",
        command="calib ft-matrix",
        passed=calibration.exit_code == 0,
        inputs=run.input_files,
        parameters=run.parameters,
        checks=calibration.checks,
        tables=[*_summary_tables(calibration), *_case_tables(calibration, run.source.kind, prior_summary)],
        figures=figures,
        notes=notes,
        outputs=output_names,
    )
    return render_report(doc, out_dir)


def _summary_tables(calibration: Calibration) -> list:
    """Accuracy per component, C and its standard error, the firmware integers, the offsets and noise."""
    from ..report import Table

    fit, means, firmware, quantization_rms = (calibration.fit, calibration.means, calibration.firmware,
                                              calibration.quantization_rms)
    pct = fit.percent_of_range(fit.residual_rms)
    loo_pct = fit.percent_of_range(fit.loo_rms)
    axis_rows = [[f"{axis} [{AXIS_UNITS[k]}]", fit.axis_range[k], fit.residual_rms[k], fit.residual_max_abs[k],
                  pct[k], fit.loo_rms[k], loo_pct[k], quantization_rms[k], int(firmware.full_scale[k]),
                  firmware.resolution[k]] for k, axis in enumerate(AXES)]
    verdicts = firmware.verdicts
    tables = [
        Table("Accuracy per component",
              ["component", "range", "residual RMS", "max |residual|", "RMS % range", "LOO RMS", "LOO % range",
               "quantisation RMS", "full scale", "output LSB"],
              axis_rows,
              "Residuals are C v - F over the calibration cases. LOO: each case predicted by the matrix fitted "
              "without it (cross-validated error). Quantisation RMS: extra error of the Q1.15 matrix in the "
              "firmware files against C. Output LSB: one count of the board's 16-bit output, FS / 32768."),
        Table("Calibration matrix C (per count)", ["component", *CHANNELS],
              [[f"{axis} [{AXIS_UNITS[k]}]", *fit.matrix[k]] for k, axis in enumerate(AXES)]),
        Table("Standard error of C (per count)", ["component", *CHANNELS],
              [[f"{axis} [{AXIS_UNITS[k]}]", *fit.matrix_std_error[k]] for k, axis in enumerate(AXES)],
              "HC3: the root of the sum, over the cases, of each entry's squared change when the case is left out, so "
              "that the cases whose loads err most (the heavy ones) weigh as much as they err; the errors of different "
              f"cases are taken as independent. C +- t x std error is a 95 % interval, t the 97.5 % quantile of Student's "
              f"t with {fit.dof} degrees of freedom (docs/procedures.md, uncertainty of the matrix)."),
        Table("Firmware matrix (Q1.15 integers) and full scales", ["component", *CHANNELS, "sum |q|", "FS", "overflow"],
              [[axis, *[int(v) for v in firmware.q[k]], int(firmware.row_abs_sum[k]), int(firmware.full_scale[k]),
                verdicts[k]] for k, axis in enumerate(AXES)],
              "Every row of a matrix calib writes has sum |q| <= 32767: its output cannot overflow for any input."),
    ]
    if fit.offset_counts.ndim == 1:
        tables.append(Table("Offset and noise per channel",
                            ["channel", "offset [counts]", "noise RMS [counts]", "noise bits", "effective bits"],
                            [[ch, fit.offset_counts[k], means.pooled_noise_counts[k], means.noise_bits[k],
                              16 - means.noise_bits[k]] for k, ch in enumerate(CHANNELS)]))
    else:
        tables.append(Table("Noise per channel", ["channel", "noise RMS [counts]", "noise bits", "effective bits"],
                            [[ch, means.pooled_noise_counts[k], means.noise_bits[k], 16 - means.noise_bits[k]]
                             for k, ch in enumerate(CHANNELS)]))
    return tables


def _case_tables(calibration: Calibration, kind: str, prior_summary: dict | None) -> list:
    """The tares of each file or group, the residual and the samples of each case, the prior."""
    from ..report import Table

    fit, means, case_groups = calibration.fit, calibration.means, calibration.case_groups
    grouped = means.grouped
    case_rows = [means.cases.index(case) for case in fit.cases]
    effective = means.effective_bits()
    tables = []
    if grouped:
        shift = 32768 if kind == "workbench" else 0
        unit = "raw counts, unsigned" if kind == "workbench" else "counts"
        tables.append(Table(
            "Tare of each file" if kind == "workbench" else "Tare of each group",
            ["file" if kind == "workbench" else "group", "cases", "samples",
             *[f"{ch} mean [{unit}]" for ch in CHANNELS], "largest std [counts]"],
            [[t.group, ", ".join(c for c, g in zip(fit.cases, case_groups) if g == t.group), t.n_samples,
              *(t.mean_counts + shift), float(np.nanmax(t.std_counts)) if np.isfinite(t.std_counts).any() else None]
             for t in means.tares],
            "Each case is tared by the unloaded first block of its own file: the cross loads the sensor differently "
            "in each mounting, so the tares differ between files; one global tare would bias every orientation."))
    group_column = ["file" if kind == "workbench" else "group"] if grouped else []
    tables += [
        Table("Residual per case", ["case", *group_column, *[f"{a} [{u}]" for a, u in zip(AXES, AXIS_UNITS)],
                                    "weight", "leverage"],
              [[case, *([case_groups[i]] if grouped else []), *fit.residual[i], fit.weights[i], fit.leverage[i]]
               for i, case in enumerate(fit.cases)],
              "Weight: the case's least-squares weight (it multiplies its squared error)."),
        Table("Residual per case, % of each component's range", ["case", *[f"{a} [%]" for a in AXES]],
              [[case, *fit.percent_of_range(fit.residual[i])] for i, case in enumerate(fit.cases)],
              "The residual of each case as a share of the component's applied range (the pass limits are on "
              "the RMS of these)."),
        Table("Samples per case: noise and effective resolution",
              ["case", "samples", *[f"{ch} std [counts]" for ch in CHANNELS], "worst effective bits"],
              [[case, int(means.n_samples[k]), *means.std_counts[k], float(np.nanmin(effective[k])) if np.isfinite(effective[k]).any() else None]
               for case, k in zip(fit.cases, case_rows)],
              "Standard deviation of the samples of each case and channel; effective resolution 16 - log2(std)."),
    ]
    if prior_summary:
        other = f" (serial {prior_summary['serial']}: another sensor)" if prior_summary["serial_warning"] else ""
        tables.append(Table(
            f"Comparison with the prior matrix {prior_summary['file']}{other}",
            ["component", "RMS prediction difference", "prior residual RMS"],
            [[f"{a} [{u}]", prior_summary["prediction_difference_rms"][a], prior_summary["prior_residual_rms"][a]]
             for a, u in zip(AXES, AXIS_UNITS)],
            "RMS over these cases of (prior - new) predictions, and of the prior's own residual against the loads, "
            "in the row's unit (N for forces, N m for torques)."))
    return tables
