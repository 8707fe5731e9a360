"""`calib ft-matrix`, `calib truss-loads`, `calib simulate ft`, `calib firmware show`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .. import AXES, AXIS_UNITS, CHANNELS, __version__
from ..checks import exit_code
from ..errors import DataError, InputFileError, OptionError
from ..firmware import (
    DEFAULT_SERIAL,
    FirmwareMatrix,
    check_serial,
    format_calibration_dat,
    format_matrix_txt,
    quantize,
    read_firmware_file,
)
from ..ft import (
    ADC_MAX,
    ADC_MIN,
    OFFSET_MODES,
    CaseMeans,
    FTFit,
    FTLimits,
    assess,
    find_saturated,
    fit_ft_matrix,
    reduce_samples,
)
from ..io import (
    prepare_output_dir,
    prepare_output_file,
    describe_input,
    numeric_columns,
    read_table,
    row_label,
    write_csv_atomic,
    write_json_atomic,
    write_text_atomic,
)
from ..truss import load_truss
from . import Outcome

SCHEMA = "calib.ft-matrix/1"


@dataclass(frozen=True)
class LoadTable:
    cases: tuple[str, ...]
    wrench: np.ndarray
    weights: np.ndarray | None


def read_loads(path: Path) -> LoadTable:
    """Loads file: `case, fx, fy, fz, tx, ty, tz` (N, N m), optional positive `weight`."""
    frame = read_table(path, "loads", ["case", *AXES], text_columns=["case"])
    wrench = numeric_columns(frame, path, "loads", AXES)
    cases = [str(case) for case in frame["case"]]
    seen: dict[str, int] = {}
    for index, case in enumerate(cases):
        if case.lower() == "tare":
            raise InputFileError(f"loads file {path}, {row_label(path, index)}: case 'tare' is reserved for the unloaded rows of the raw file")
        if case in seen:
            raise InputFileError(
                f"loads file {path}: case '{case}' appears twice ({row_label(path, seen[case])} and "
                f"{row_label(path, index)}); each case needs exactly one load"
            )
        seen[case] = index
    weights = None
    if "weight" in frame.columns:
        weights = numeric_columns(frame, path, "loads", ["weight"])[:, 0]
        bad = np.flatnonzero(weights <= 0)
        if bad.size:
            raise InputFileError(f"loads file {path}, {row_label(path, int(bad[0]))}, column weight: weights must be positive")
    return LoadTable(cases=tuple(cases), wrench=wrench, weights=weights)


def read_raw(path: Path, allow_saturated: bool) -> CaseMeans:
    """Raw file: `case, ch0..ch5`, one row per ADC sample; reduced to case means."""
    frame = read_table(path, "raw", ["case", *CHANNELS], text_columns=["case"])
    counts = numeric_columns(frame, path, "raw", CHANNELS)
    outside = (counts < ADC_MIN) | (counts > ADC_MAX)
    if outside.any():
        row, col = (int(v[0]) for v in np.nonzero(outside))
        raise InputFileError(
            f"raw file {path}, {row_label(path, row)}, column {CHANNELS[col]}: {counts[row, col]:g} is not a "
            f"signed 16-bit ADC count ({ADC_MIN}..{ADC_MAX}); the raw file must hold counts, not physical units"
        )
    labels = frame["case"]
    del frame
    if not allow_saturated:
        saturated = find_saturated(labels, counts)
        if saturated:
            listed = ", ".join(f"case {case} {channel} ({n} samples)" for case, channel, n in saturated[:6])
            more = f" and {len(saturated) - 6} more" if len(saturated) > 6 else ""
            raise DataError(
                f"raw file {path}: saturated samples at {ADC_MIN} or {ADC_MAX}: {listed}{more}; "
                "reduce the load or the amplifier gain, or pass --allow-saturated to use them anyway"
            )
    return reduce_samples(labels, counts)


def _match_cases(loads: LoadTable, means: CaseMeans, loads_path: Path, raw_path: Path) -> np.ndarray:
    """Row of `means` for each load case; refuses cases present in only one file."""
    index = {case: k for k, case in enumerate(means.cases)}
    only_loads = [case for case in loads.cases if case not in index]
    only_raw = [case for case in means.cases if case not in set(loads.cases)]
    problems = []
    if only_loads:
        problems.append(f"case(s) {', '.join(only_loads)} are in {loads_path} but not in {raw_path}")
    if only_raw:
        problems.append(f"case(s) {', '.join(only_raw)} are in {raw_path} but not in {loads_path}")
    if problems:
        raise DataError("; ".join(problems) + "; every load case needs raw samples and vice versa")
    return np.array([index[case] for case in loads.cases])


def _per_axis(values: np.ndarray) -> dict[str, float]:
    return {axis: float(v) for axis, v in zip(AXES, values)}


def _rms(values: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.asarray(values) ** 2, axis=0))


def run_ft_matrix(
    loads_path: Path,
    raw_path: Path,
    *,
    offset: str | None = None,
    serial: str | None = None,
    prior_path: Path | None = None,
    out_dir: Path = Path("reports/ft-matrix"),
    allow_saturated: bool = False,
    limits: FTLimits = FTLimits(),
    write_report: bool = True,
) -> Outcome:
    """Compute, validate and write an FT calibration from a loads and a raw file."""
    loads_path, raw_path, out_dir = Path(loads_path), Path(raw_path), Path(out_dir)
    serial = check_serial(serial) if serial else None
    file_serial = serial or DEFAULT_SERIAL
    if offset is not None and offset not in OFFSET_MODES:
        raise OptionError(f"--offset must be one of {', '.join(OFFSET_MODES)}, not '{offset}'")
    for name, value in (("max-residual-pct", limits.max_residual_pct), ("max-loo-pct", limits.max_loo_pct)):
        if not value > 0:
            raise OptionError(f"--{name} must be positive")
    matrix_name, dat_name = f"matrix_{file_serial}.txt", f"calibrationData{file_serial}.dat"
    output_names = ["result.json", "calibration_matrix.csv", "residuals.csv", matrix_name, dat_name]
    if write_report:
        output_names += ["report.html", "loads_residuals.png", "residual_squared.png", "matrix_heatmap.png", "noise.png"]
    inputs = [loads_path, raw_path] + ([Path(prior_path)] if prior_path else [])
    prepare_output_dir(out_dir, inputs, output_names)

    loads = read_loads(loads_path)
    means = read_raw(raw_path, allow_saturated)
    prior = read_firmware_file(Path(prior_path)) if prior_path else None
    order = _match_cases(loads, means, loads_path, raw_path)
    mean_counts = means.mean_counts[order]
    if offset is None:
        offset = "tare" if means.tare_mean_counts is not None else "fit"
    tare_se = None
    if means.tare_std_counts is not None and means.n_tare > 1:
        tare_se = means.tare_std_counts / np.sqrt(means.n_tare)
    fit = fit_ft_matrix(
        loads.cases, loads.wrench, mean_counts,
        offset_mode=offset, tare_counts=means.tare_mean_counts, tare_std_error_counts=tare_se,
        weights=loads.weights,
    )
    firmware = quantize(fit.matrix, serial=file_serial)
    quantization_rms = _rms(fit.counts @ (firmware.matrix - fit.matrix).T)
    checks = assess(fit, means, limits)
    code = exit_code(checks)

    prior_summary = None
    if prior is not None:
        prior_prediction = fit.counts @ prior.matrix.T
        prior_summary = {
            "file": Path(prior_path).name,
            "serial": prior.serial,
            "prediction_difference_rms": _per_axis(_rms(prior_prediction - fit.predict(fit.counts))),
            "prior_residual_rms": _per_axis(_rms(prior_prediction - fit.loads)),
        }

    input_files = [describe_input(p) for p in inputs]
    parameters = {
        "offset": offset,
        "serial": file_serial,
        "weighted": loads.weights is not None,
        "allow_saturated": allow_saturated,
        "max_residual_pct": limits.max_residual_pct,
        "max_loo_pct": limits.max_loo_pct,
        "min_effective_bits": limits.min_effective_bits,
        "full_scale_convention": "C_ij = q_ij * FS_i / 32768^2 (driver convention)",
    }
    fit_summary = fit.summary()
    result = {
        "schema": SCHEMA,
        "version": __version__,
        "inputs": [item.summary() for item in input_files],
        "parameters": parameters,
        "pass": code == 0,
        "n_cases": len(fit.cases),
        "cases": list(fit.cases),
        "rank_loads": fit.rank_loads,
        "condition_number": fit.condition_number,
        "matrix": fit_summary["matrix"],
        "matrix_std_error": fit_summary["matrix_std_error"],
        "offset": fit.offset_counts.tolist(),
        "offset_std": fit_summary["offset_std"],
        "full_scale": firmware.full_scale.tolist(),
        "q15": firmware.q.tolist(),
        "residual_rms": fit_summary["residual_rms"],
        "residual_max_abs": fit_summary["residual_max_abs"],
        "residual_rms_pct_range": fit_summary["residual_rms_pct_range"],
        "loo_rms": fit_summary["loo_rms"],
        "loo_rms_pct_range": fit_summary["loo_rms_pct_range"],
        "quantization_rms": _per_axis(quantization_rms),
        "output_resolution": _per_axis(firmware.resolution),
        "axis_range": fit_summary["axis_range"],
        "noise_counts": means.pooled_noise_counts.tolist(),
        "noise_bits": means.noise_bits.tolist(),
        "samples_per_case": means.n_samples[order].tolist(),
        "case_std_counts": means.std_counts[order].tolist(),
        "case_effective_bits": means.effective_bits()[order].tolist(),
        "n_tare_samples": means.n_tare,
        "dof": fit.dof,
        "prior": prior_summary,
        "checks": [check.summary() for check in checks],
    }

    matrix_frame = pd.DataFrame(fit.matrix, columns=list(CHANNELS))
    matrix_frame.insert(0, "component", list(AXES))
    write_csv_atomic(out_dir / "calibration_matrix.csv", matrix_frame)
    residual_frame = pd.DataFrame({"case": list(fit.cases)})
    for k, axis in enumerate(AXES):
        residual_frame[f"applied_{axis}"] = fit.loads[:, k]
    for k, axis in enumerate(AXES):
        residual_frame[f"residual_{axis}"] = fit.residual[:, k]
    for k, axis in enumerate(AXES):
        residual_frame[f"loo_residual_{axis}"] = fit.loo_residual[:, k]
    residual_frame["leverage"] = fit.leverage
    write_csv_atomic(out_dir / "residuals.csv", residual_frame)
    write_text_atomic(out_dir / matrix_name, format_matrix_txt(firmware), newline="\r\n")
    write_text_atomic(out_dir / dat_name, format_calibration_dat(firmware, file_serial))
    write_json_atomic(out_dir / "result.json", result)
    report_path = None
    if write_report:
        report_path = _write_report(fit, means, firmware, checks, quantization_rms, prior_summary,
                                    input_files, parameters, out_dir, output_names, code)
    lines = _summary_lines(fit, firmware, quantization_rms, checks, out_dir, matrix_name, dat_name, prior_summary,
                           report_path)
    worst = max(fit.percent_of_range(fit.residual_rms))
    return Outcome(
        exit_code=code, lines=tuple(lines), out_dir=out_dir, report=report_path,
        title="FT calibration matrix",
        summary=f"{len(fit.cases)} cases, worst residual RMS {worst:.3g} % of range, condition number {fit.condition_number:.3g}",
        outputs=tuple(output_names),
    )


def _summary_lines(fit: FTFit, firmware: FirmwareMatrix, quantization_rms, checks, out_dir, matrix_name, dat_name,
                   prior_summary, report_path):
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
        lines.append("prior vs new, RMS prediction difference: " + ", ".join(f"{a} {v:.4g}" for a, v in diff.items()))
    failed = [check for check in checks if not check.passed]
    if failed:
        lines.append("FAIL: " + "; ".join(f"{c.name} = {c.value if c.value is None else round(c.value, 4)} {c.unit} (limit {c.comparison} {c.limit})" for c in failed))
    else:
        lines.append(f"PASS: all {len(checks)} checks")
    lines.append(f"wrote {out_dir / matrix_name}, {out_dir / dat_name}, {out_dir / 'result.json'}"
                 + (f", {report_path}" if report_path else ""))
    return lines


def _write_report(fit, means, firmware, checks, quantization_rms, prior_summary, input_files, parameters, out_dir,
                  output_names, code):
    from ..report import ReportDoc, Table, ft_figures, render_report

    case_rows = [means.cases.index(case) for case in fit.cases]
    effective = means.effective_bits()

    figures = ft_figures(fit.cases, fit.loads, fit.residual, fit.loo_residual, fit.matrix,
                         means.pooled_noise_counts, out_dir)
    axis_rows = []
    pct = fit.percent_of_range(fit.residual_rms)
    loo_pct = fit.percent_of_range(fit.loo_rms)
    for k, axis in enumerate(AXES):
        axis_rows.append([f"{axis} [{AXIS_UNITS[k]}]", fit.axis_range[k], fit.residual_rms[k], fit.residual_max_abs[k],
                          pct[k], fit.loo_rms[k], loo_pct[k], quantization_rms[k], int(firmware.full_scale[k]),
                          firmware.resolution[k]])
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
              f"From the residual variance with {fit.dof} degrees of freedom, assuming exact loads, "
              "independent errors between cases and noise-free averaged counts."),
        Table("Firmware matrix (Q1.15 integers) and full scales", ["component", *CHANNELS, "sum |q|", "FS"],
              [[axis, *[int(v) for v in firmware.q[k]], int(firmware.row_abs_sum[k]), int(firmware.full_scale[k])]
               for k, axis in enumerate(AXES)],
              "No row can overflow: every sum |q| is at most 32767."),
        Table("Offset and noise per channel", ["channel", "offset [counts]", "noise RMS [counts]", "noise bits", "effective bits"],
              [[ch, fit.offset_counts[k], means.pooled_noise_counts[k], means.noise_bits[k], 16 - means.noise_bits[k]]
               for k, ch in enumerate(CHANNELS)]),
        Table("Residual per case", ["case", *[f"{a} [{u}]" for a, u in zip(AXES, AXIS_UNITS)], "leverage"],
              [[case, *fit.residual[i], fit.leverage[i]] for i, case in enumerate(fit.cases)]),
        Table("Samples per case: noise and effective resolution",
              ["case", "samples", *[f"{ch} std [counts]" for ch in CHANNELS], "worst effective bits"],
              [[case, int(means.n_samples[k]), *means.std_counts[k], float(np.nanmin(effective[k])) if np.isfinite(effective[k]).any() else None]
               for case, k in zip(fit.cases, case_rows)],
              "Standard deviation of the samples of each case and channel; effective resolution 16 - log2(std)."),
    ]
    if prior_summary:
        tables.append(Table(
            f"Comparison with the prior matrix {prior_summary['file']}",
            ["component", "RMS prediction difference", "prior residual RMS"],
            [[a, prior_summary["prediction_difference_rms"][a], prior_summary["prior_residual_rms"][a]] for a in AXES],
            "RMS over these cases of (prior - new) predictions, and of the prior's own residual against the loads."))
    doc = ReportDoc(
        title="FT sensor calibration matrix",
        command="calib ft-matrix",
        passed=code == 0,
        inputs=input_files,
        parameters=parameters,
        checks=checks,
        tables=tables,
        figures=figures,
        notes=[f"Model f = C (v - o) solved by the Moore-Penrose pseudoinverse over {len(fit.cases)} load cases; "
               "wrench in the sensor frame, forces in N, torques in N m about the frame origin."],
        outputs=output_names,
    )
    return render_report(doc, out_dir)


def run_truss_loads(truss_path: Path, out_path: Path | None) -> Outcome:
    """Loads CSV of a truss file: written to `out_path` when given, else printed."""
    truss_path = Path(truss_path)
    if out_path is not None:
        prepare_output_file(Path(out_path), [truss_path])
    frame = load_truss(truss_path).to_frame()
    text = frame.to_csv(index=False, lineterminator="\n")
    if out_path is not None:
        write_text_atomic(Path(out_path), text)
        return Outcome(exit_code=0, lines=(f"wrote {out_path}",))
    return Outcome(exit_code=0, lines=(text.rstrip("\n"),))


def run_simulate_ft(
    out_dir: Path,
    *,
    seed: int = 0,
    samples_per_case: int = 1000,
    noise_lsb: float = 4.0,
    truss_path: Path | None = None,
) -> Outcome:
    """Write loads.csv, raw.csv and truth.json generated from a known matrix and offset."""
    from ..synth import simulate_ft_samples

    if samples_per_case < 1:
        raise OptionError("--samples-per-case must be at least 1")
    if not noise_lsb >= 0:
        raise OptionError("--noise-lsb must be zero or positive")
    truss_path = Path(truss_path) if truss_path else default_truss_path()
    truss = load_truss(truss_path)
    synthetic = simulate_ft_samples(truss.cases, truss.wrench, samples_per_case=samples_per_case,
                                    noise_lsb=noise_lsb, seed=seed)
    out_dir = Path(out_dir)
    write_text_atomic(out_dir / "loads.csv", truss.to_frame().to_csv(index=False, lineterminator="\n"))
    raw = pd.DataFrame(synthetic.counts, columns=list(CHANNELS))
    raw.insert(0, "case", synthetic.cases)
    write_text_atomic(out_dir / "raw.csv", raw.to_csv(index=False, lineterminator="\n"))
    truth = {
        "schema": "calib.simulate-ft/1",
        "version": __version__,
        "seed": seed,
        "samples_per_case": samples_per_case,
        "noise_lsb": noise_lsb,
        "truss": describe_input(truss_path).summary(),
        "matrix": synthetic.true_matrix.tolist(),
        "offset": synthetic.true_offset_counts.tolist(),
    }
    write_json_atomic(out_dir / "truth.json", truth)
    lines = (f"wrote {out_dir / 'loads.csv'}, {out_dir / 'raw.csv'} ({len(raw)} samples), {out_dir / 'truth.json'}",)
    return Outcome(exit_code=0, lines=lines, out_dir=out_dir)


def default_truss_path() -> Path:
    from .demo import datasets_dir

    return datasets_dir() / "ft" / "truss_icub_v3.yaml"


def show_firmware(path: Path, as_json: bool = False) -> Outcome:
    """Read a firmware file and describe it: physical matrix, full scales, overflow.

    Exit code 1 when some row can overflow the board's accumulator.
    """
    from ..io import dumps_json

    firmware = read_firmware_file(Path(path))
    code = 1 if firmware.overflow_rows.size else 0
    if as_json:
        return Outcome(exit_code=code, lines=(dumps_json(firmware.summary()).rstrip("\n"),))
    lines = [
        f"{Path(path).name}: serial {firmware.serial or 'unknown'}"
        + (f", file version {firmware.file_version}" if firmware.file_version else "")
        + (f", board {firmware.board_type}" if firmware.board_type else "")
        + f", matrix gain {firmware.gain}",
        "physical matrix C (N or N m per count), rows fx..tz, columns ch0..ch5:",
    ]
    for k, axis in enumerate(AXES):
        lines.append(f"  {axis}  " + " ".join(f"{v:>12.5e}" for v in firmware.matrix[k])
                     + f"   FS {int(firmware.full_scale[k]):>5d} {AXIS_UNITS[k]:<3}  sum|q| {int(firmware.row_abs_sum[k])}")
    overflow = firmware.overflow_rows
    if overflow.size:
        lines.append("OVERFLOW possible in row(s): " + ", ".join(AXES[i] for i in overflow) + " (sum |q| > 32767)")
    else:
        lines.append("no row can overflow (every sum |q| <= 32767)")
    return Outcome(exit_code=code, lines=tuple(lines))
