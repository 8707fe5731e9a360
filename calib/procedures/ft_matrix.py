"""`calib ft-matrix`, `calib truss-loads`, `calib simulate ft` (ft-matrix's files and report are written by
ft_matrix_outputs.py)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .. import AXES, CHANNELS, __version__
from ..checks import exit_code
from ..errors import DataError, InputFileError, OptionError
from ..firmware import (
    FirmwareFiles,
    FirmwareMatrix,
    SerialOf,
    board_source,
    check_serial,
    choose_serial,
    firmware_files,
    format_calibration_dat,
    quantize,
    read_firmware_file,
    serial_mismatch,
    serial_origin,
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
    noise_note,
    reduce_samples,
    rms,
)
from ..io import (
    csv_text,
    prepare_output_file,
    describe_input,
    numeric_columns,
    read_table,
    row_label,
    shown,
    write_json,
    write_text,
)
from ..files import replaced
from ..resources import datasets_dir
from ..truss import TrussLoads, load_truss
from ..workbench import read_archive, saturation_error
from . import Outcome, command_line, request_paths, writes_output_folder
from . import ft_matrix_outputs as outputs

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
    huge = np.abs(wrench) > 1e9
    if huge.any():
        row, col = (int(v[0]) for v in np.nonzero(huge))
        raise InputFileError(f"loads file {path}, {row_label(path, row)}, column {AXES[col]}: {wrench[row, col]:g} is "
                             "not a load a calibration truss applies (|value| above 1e9 N or N m)")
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
        bad = np.flatnonzero((weights <= 0) | (weights > 1e6))
        if bad.size:
            raise InputFileError(f"loads file {path}, {row_label(path, int(bad[0]))}, column weight: weights must be "
                                 "positive and at most 1e6")
    return LoadTable(cases=tuple(cases), wrench=wrench, weights=weights)


def read_raw(path: Path, allow_saturated: bool) -> CaseMeans:
    """Raw file: `case, ch0..ch5` [, `group`], one row per ADC sample; reduced to case means.

    Without a `group` column the `tare` rows tare every case; with it, each group's `tare`
    rows tare that group's cases (a workbench file per group).
    """
    frame = read_table(path, "raw", ["case", *CHANNELS], text_columns=["case", "group"])
    counts = numeric_columns(frame, path, "raw", CHANNELS)
    outside = (counts < ADC_MIN) | (counts > ADC_MAX)
    if outside.any():
        row, col = (int(v[0]) for v in np.nonzero(outside))
        raise InputFileError(
            f"raw file {path}, {row_label(path, row)}, column {CHANNELS[col]}: {counts[row, col]:g} is not a "
            f"signed 16-bit ADC count ({ADC_MIN}..{ADC_MAX}); the raw file must hold counts, not physical units"
        )
    labels = frame["case"]
    groups = frame["group"] if "group" in frame.columns else None
    del frame
    if not allow_saturated:
        saturated = find_saturated(labels, counts)
        if saturated:
            listed = ", ".join(f"case {shown(case)} {channel} ({n} samples, first {row_label(path, first)})"
                               for case, channel, n, first in saturated[:3])
            more = f" and {len(saturated) - 3} more" if len(saturated) > 3 else ""
            raise DataError(
                f"raw file {path}: saturated samples at {ADC_MIN} or {ADC_MAX}: {listed}{more}; "
                "reduce the load or the amplifier gain, or pass --allow-saturated to use them anyway"
            )
    return reduce_samples(labels, counts, groups)


def read_workbench(directory: Path, truss: TrussLoads, block_samples: int,
                   allow_saturated: bool) -> tuple[CaseMeans, tuple[Path, ...]]:
    """The archive's case means, each case tared by its own file's tare."""
    archive = read_archive(directory, truss, block_samples)
    if not allow_saturated:
        error = saturation_error(archive)
        if error is not None:
            raise error
    return reduce_samples(archive.cases, archive.counts, archive.files), archive.paths


def _match_cases(loads: LoadTable, means: CaseMeans, loads_path: Path, raw_path: Path) -> np.ndarray:
    """Row of `means` for each load case; refuses cases present in only one file."""
    index = {case: k for k, case in enumerate(means.cases)}
    only_loads = [case for case in loads.cases if case not in index]
    only_raw = [case for case in means.cases if case not in set(loads.cases)]
    problems = []
    if only_loads:
        problems.append(f"case(s) {shown(', '.join(only_loads))} are in {loads_path} but not in {raw_path}")
    if only_raw:
        problems.append(f"case(s) {shown(', '.join(only_raw))} are in {raw_path} but not in {loads_path}")
    if problems:
        raise DataError("; ".join(problems) + "; every load case needs raw samples and vice versa")
    return np.array([index[case] for case in loads.cases])


def _per_axis(values: np.ndarray) -> dict[str, float]:
    return {axis: float(v) for axis, v in zip(AXES, values)}


@dataclass(frozen=True)
class FTSource:
    """Where the loads and the samples come from: (loads CSV or truss) + raw file, or a
    workbench archive + truss."""

    loads: LoadTable
    means: CaseMeans
    paths: tuple[Path, ...]  # every input file, for names and checksums
    loads_label: Path
    raw_label: Path
    kind: str  # "raw" or "workbench"


def _loads_from_truss(truss: TrussLoads) -> LoadTable:
    return LoadTable(cases=truss.cases, wrench=truss.wrench, weights=truss.weights)


@dataclass(frozen=True)
class FtMatrixRequest:
    """What `calib ft-matrix` is asked: the loads (a loads file, or a truss YAML) and the
    samples (a raw file, or a workbench archive of `block_samples` samples per block),
    the offset mode, the serial of the file names, the prior and the register file,
    whether saturated samples are used, the pass limits, and whether the firmware files
    are written when a check fails."""

    loads_path: Path | None = None
    raw_path: Path | None = None
    truss_path: Path | None = None
    workbench_dir: Path | None = None
    block_samples: int = 1000
    offset: str | None = None
    serial: str | None = None
    prior_path: Path | None = None
    registers_path: Path | None = None
    allow_saturated: bool = False
    limits: FTLimits = FTLimits()
    write_firmware_on_fail: bool = False

    @property
    def input_paths(self) -> tuple[Path, ...]:
        return request_paths(self)

    def validate(self) -> None:
        """Refuse option values before any work."""
        if self.offset is not None and self.offset not in OFFSET_MODES:
            raise OptionError(f"--offset must be one of {', '.join(OFFSET_MODES)}, not '{shown(self.offset)}'")
        self.limits.validate()
        if self.serial is not None:
            check_serial(self.serial)


def read_source(request: FtMatrixRequest) -> FTSource:
    """Read the loads and samples of one calibration, refusing option combinations that
    do not name exactly one of each."""
    loads_path, raw_path, truss_path = request.loads_path, request.raw_path, request.truss_path
    if request.workbench_dir is not None:
        if raw_path is not None or loads_path is not None:
            raise OptionError("--workbench takes its samples from the archive and its loads and layout from --truss; "
                              "drop --raw and --loads")
        truss_path = Path(truss_path) if truss_path else default_truss_path()
        truss = load_truss(truss_path)
        workbench_dir = Path(request.workbench_dir)
        means, files = read_workbench(workbench_dir, truss, request.block_samples, request.allow_saturated)
        return FTSource(_loads_from_truss(truss), means, (truss_path, *files), truss_path, workbench_dir, "workbench")
    if raw_path is None:
        raise OptionError("give --raw FILE (with --loads or --truss) or --workbench DIR")
    if (loads_path is None) == (truss_path is None):
        raise OptionError("with --raw, give the loads as exactly one of --loads FILE.csv or --truss FILE.yaml")
    if loads_path is not None:
        loads, label = read_loads(Path(loads_path)), Path(loads_path)
    else:
        loads, label = _loads_from_truss(load_truss(Path(truss_path))), Path(truss_path)
    means = read_raw(Path(raw_path), request.allow_saturated)
    return FTSource(loads, means, (label, Path(raw_path)), label, Path(raw_path), "raw")


@dataclass(frozen=True)
class FTRun:
    """One ft-matrix run once fitted: what was read, the firmware files around it, the
    calibration, how the prior predicts it, the input files and result.json's parameters."""

    source: FTSource
    context: FirmwareContext
    calibration: Calibration
    prior_summary: dict | None
    input_files: list
    parameters: dict


@writes_output_folder
def run_ft_matrix(request: FtMatrixRequest, *, out_dir: Path = Path("reports/ft-matrix"),
                  write_report: bool = True) -> Outcome:
    """Compute, validate and write an FT calibration from loads and raw samples.

    Steps: check the options, read the inputs (:func:`read_source`, :func:`_firmware_context`),
    fit and judge (:func:`_calibrate`), then write result.json, the CSVs, the firmware
    files and the report (:mod:`.ft_matrix_outputs`)."""
    out_dir = Path(out_dir)
    request.validate()
    source = read_source(request)
    context = _firmware_context(request.serial, request.prior_path, request.registers_path)
    inputs = [*source.paths] + [Path(p) for p in (request.prior_path, request.registers_path) if p]

    calibration = _calibrate(source, request, context)
    run = FTRun(source, context, calibration, _prior_summary(context, request.prior_path, calibration.fit),
                [describe_input(p) for p in inputs], _parameters(source, calibration, context, request))
    output_names = ["result.json", "calibration_matrix.csv", "residuals.csv", *calibration.firmware_files.names()]
    if write_report:
        prior_figure = [outputs.PRIOR_FIGURE] if context.prior is not None else []
        output_names += ["report.html", *outputs.FT_FIGURES, *prior_figure]
    outputs.write_outputs(out_dir, calibration, source.means.grouped, _result_document(run))
    report_path = outputs.write_report(run, out_dir, output_names) if write_report else None
    fit = calibration.fit
    lines = outputs.summary_lines(calibration, context, run.prior_summary)
    worst = max(fit.percent_of_range(fit.residual_rms))
    return Outcome(
        exit_code=calibration.exit_code, lines=tuple(lines), out_dir=out_dir, report=report_path,
        title="FT calibration matrix",
        summary=f"{len(fit.cases)} cases, worst residual RMS {worst:.3g} % of range, condition number {fit.condition_number:.3g}",
        outputs=tuple(output_names),
    )


@dataclass(frozen=True)
class FirmwareContext:
    """The firmware files around a calibration: the prior, the board file whose registers
    a new .dat keeps, the serial of the file names, where that serial came from, and the
    warning when the prior is of another serial (the comparison is then between two sensors)."""

    prior: FirmwareMatrix | None
    board: FirmwareMatrix | None
    serial: str
    serial_note: str | None
    prior_serial_warning: str | None = None


def _firmware_context(serial: str | None, prior_path: Path | None, registers_path: Path | None) -> FirmwareContext:
    prior = read_firmware_file(Path(prior_path)) if prior_path else None
    board = board_source(prior, registers_path)
    file_serial, note = choose_serial(serial, board, prior)
    warning = None
    if prior is not None:
        origin = ("--serial" if serial is not None else
                  f"from {board.source}" if board is not None and board.serial else "the default")
        warning = serial_mismatch(SerialOf(f"the prior {prior.source}", prior.serial, serial_origin(prior)),
                                  SerialOf("this calibration", file_serial, origin),
                                  "the comparison with the prior is between two sensors, not a recalibration of one")
    return FirmwareContext(prior, board, file_serial, note, warning)


@dataclass(frozen=True)
class Calibration:
    """The fit of one calibration, its firmware quantisation and its verdicts."""

    fit: FTFit
    means: CaseMeans
    firmware: FirmwareMatrix
    quantization_rms: np.ndarray  # extra RMS error of the Q1.15 matrix, per axis (N, N m)
    checks: list
    exit_code: int
    firmware_files: FirmwareFiles
    case_groups: list
    noise_note: str | None  # why the noise is not measured, or what is odd about it (calib.ft.noise_note)


def _calibrate(source: "FTSource", request: FtMatrixRequest, context: FirmwareContext) -> Calibration:
    """Match the cases, fit C (offset from the tares unless told otherwise), quantise it
    for the firmware and run the checks; the firmware files are withheld on a failure."""
    loads, means = source.loads, source.means
    order = _match_cases(loads, means, source.loads_label, source.raw_label)
    mean_counts = means.mean_counts[order]
    case_tare = means.case_tare(order)
    offset = request.offset
    if offset is None:
        offset = "tare" if case_tare is not None else "fit"
    tare_counts, tare_se = case_tare if case_tare is not None else (None, None)
    if offset == "tare" and not means.grouped and tare_counts is not None:
        tare_counts = tare_counts[0]
        tare_se = None if tare_se is None else tare_se[0]
    fit = fit_ft_matrix(
        loads.cases, loads.wrench, mean_counts,
        offset_mode=offset, tare_counts=tare_counts, tare_std_error_counts=tare_se,
        weights=loads.weights,
    )
    firmware = quantize(fit.matrix, serial=context.serial)
    quantization_rms = rms(fit.counts @ (firmware.matrix - fit.matrix).T)
    checks = assess(fit, means, request.limits, quantization_rms)
    code = exit_code(checks)
    withhold = None
    if code != 0 and not request.write_firmware_on_fail:
        withhold = "a validation check failed (pass --write-firmware-on-fail to write them anyway)"
    return Calibration(fit, means, firmware, quantization_rms, checks, code,
                       firmware_files(firmware, context.serial, context.board, withhold),
                       [means.case_groups[k] for k in order], noise_note(means))


def _prior_summary(context: FirmwareContext, prior_path: Path | None, fit: FTFit) -> dict | None:
    """How the prior matrix predicts the calibration's cases, against the new fit and the
    loads, and whether it is of another sensor (`serial_warning`, null when not)."""
    prior = context.prior
    if prior is None:
        return None
    prior_prediction = fit.counts @ prior.matrix.T
    return {
        "file": Path(prior_path).name,
        "serial": prior.serial,
        "serial_warning": context.prior_serial_warning,
        "prediction_difference_rms": _per_axis(rms(prior_prediction - fit.predict(fit.counts))),
        "prior_residual_rms": _per_axis(rms(prior_prediction - fit.loads)),
        "matrix": prior.matrix.tolist(),
    }


def _parameters(source: "FTSource", calibration: Calibration, context: FirmwareContext,
                request: FtMatrixRequest) -> dict:
    limits = request.limits
    parameters = {
        "input": source.kind,
        "offset": calibration.fit.offset_mode,
        "serial": context.serial,
        "weighted": source.loads.weights is not None,
        "weight_meaning": "w_k multiplies case k's squared error (a row factor s of the reference tool is w = s^2)",
        "allow_saturated": request.allow_saturated,
        "max_residual_pct": limits.max_residual_pct,
        "max_loo_pct": limits.max_loo_pct,
        "max_quantization_pct": limits.max_quantization_pct,
        "min_effective_bits": limits.min_effective_bits,
        "write_firmware_on_fail": request.write_firmware_on_fail,
        "full_scale_convention": "C_ij = q_ij * FS_i / 32768^2 (driver convention)",
    }
    if source.kind == "workbench":
        parameters["block_samples"] = request.block_samples
    return parameters


def _result_document(run: FTRun) -> dict:
    """result.json (schema calib.ft-matrix/1)."""
    calibration, context, prior_summary = run.calibration, run.context, run.prior_summary
    fit, means, firmware = calibration.fit, calibration.means, calibration.firmware
    order = [means.cases.index(case) for case in fit.cases]
    tares = [{"group": t.group, "mean_counts": t.mean_counts.tolist(), "std_counts": t.std_counts.tolist(),
              "n_samples": t.n_samples,
              "cases": [c for c, g in zip(fit.cases, calibration.case_groups) if g == t.group]}
             for t in means.tares]
    fit_summary = fit.summary()
    single_offset = fit.offset_counts.ndim == 1
    return {
        "schema": SCHEMA,
        "version": __version__,
        "command_line": command_line(),
        "inputs": [item.summary() for item in run.input_files],
        "parameters": run.parameters,
        "pass": calibration.exit_code == 0,
        "n_cases": len(fit.cases),
        "cases": list(fit.cases),
        "case_group": calibration.case_groups if means.grouped else None,
        "weights": fit.weights.tolist(),
        "rank_loads": fit.rank_loads,
        "condition_number": fit.condition_number,
        "matrix": fit_summary["matrix"],
        "matrix_std_error": fit_summary["matrix_std_error"],
        "offset": fit.offset_counts.tolist() if single_offset else None,
        "offset_std": fit_summary["offset_std"] if single_offset else None,
        "tares": tares,
        "full_scale": firmware.full_scale.tolist(),
        "q15": firmware.q.tolist(),
        "residual_rms": fit_summary["residual_rms"],
        "residual_max_abs": fit_summary["residual_max_abs"],
        "residual_rms_pct_range": fit_summary["residual_rms_pct_range"],
        "loo_rms": fit_summary["loo_rms"],
        "loo_rms_pct_range": fit_summary["loo_rms_pct_range"],
        "quantization_rms": _per_axis(calibration.quantization_rms),
        "output_resolution": _per_axis(firmware.resolution),
        "axis_range": fit_summary["axis_range"],
        "noise_counts": means.pooled_noise_counts.tolist(),
        "noise_bits": means.noise_bits.tolist(),
        "noise_note": calibration.noise_note,
        "samples_per_case": means.n_samples[order].tolist(),
        "case_std_counts": means.std_counts[order].tolist(),
        "case_effective_bits": means.effective_bits()[order].tolist(),
        "n_tare_samples": int(sum(t.n_samples for t in means.tares)),
        "dof": fit.dof,
        "prior": prior_summary,
        "firmware_files": calibration.firmware_files.names(),
        "firmware_withheld": list(calibration.firmware_files.withheld),
        "registers_from": context.board.source if context.board is not None else None,
        "serial_from": context.serial_note,
        "checks": [check.summary() for check in calibration.checks],
    }


def run_truss_loads(truss_path: Path, out_path: Path | None) -> Outcome:
    """Loads CSV of a truss file: written to `out_path` when given, else printed."""
    truss_path = Path(truss_path)
    if out_path is not None:
        prepare_output_file(Path(out_path), [truss_path])
    frame = load_truss(truss_path).to_frame()
    text = csv_text(frame)
    if out_path is not None:
        with replaced(Path(out_path)) as handle:
            handle.write(text.encode("utf-8"))
        return Outcome(exit_code=0, lines=(f"wrote {out_path}",))
    return Outcome(exit_code=0, lines=(text.rstrip("\n"),))


@writes_output_folder
def run_simulate_ft(
    out_dir: Path,
    *,
    seed: int = 0,
    samples_per_case: int = 1000,
    noise_lsb: float = 4.0,
    truss_path: Path | None = None,
    workbench: bool = False,
    force: bool = False,
) -> Outcome:
    """Write synthetic samples from a known matrix and offset, with truth.json: a raw CSV
    with one tare (and loads.csv), or with `workbench` the acquisition archive (one file
    per mounting, each with its own tare from the cross's weight in that orientation)."""
    from ..synth import simulate_ft_samples

    if not 1 <= samples_per_case <= 1_000_000:
        raise OptionError("--samples-per-case must be between 1 and 1000000")
    if not (np.isfinite(noise_lsb) and 0 <= noise_lsb <= 10000):
        raise OptionError("--noise-lsb must be a number between 0 and 10000 (counts)")
    if not 0 <= seed < 2**32:
        raise OptionError("--seed must be a whole number from 0 to 4294967295")
    truss_path = Path(truss_path) if truss_path else default_truss_path()
    truss = load_truss(truss_path)
    out_dir = Path(out_dir)
    truth = {
        "schema": "calib.simulate-ft/1",
        "version": __version__,
        "seed": seed,
        "samples_per_case": samples_per_case,
        "noise_lsb": noise_lsb,
        "truss": describe_input(truss_path).summary(),
    }
    if workbench:
        if truss.layout is None:
            raise InputFileError(f"truss file {truss_path} gives no 'file'/'block' for its cases: no archive layout")
        return _simulate_workbench(out_dir, truss, truth)
    synthetic = simulate_ft_samples(truss.cases, truss.wrench, samples_per_case=samples_per_case,
                                    noise_lsb=noise_lsb, seed=seed)
    write_text(out_dir / "loads.csv", csv_text(truss.to_frame()))
    raw = pd.DataFrame(synthetic.counts, columns=list(CHANNELS))
    raw.insert(0, "case", synthetic.cases)
    write_text(out_dir / "raw.csv", csv_text(raw))
    truth.update({"matrix": synthetic.true_matrix.tolist(), "offset": synthetic.true_offset_counts.tolist()})
    write_json(out_dir / "truth.json", truth)
    lines = (f"raw.csv: {len(raw)} samples of the load cases in loads.csv; the truth in truth.json",)
    return Outcome(exit_code=0, lines=lines, out_dir=out_dir)


def _simulate_workbench(out_dir: Path, truss: TrussLoads, truth: dict) -> Outcome:
    """`calib simulate ft --workbench`: the archive files, the sensor's .dat before
    calibration and truth.json (`truth` holds the seed, samples per block and noise)."""
    from ..synth import format_archive_file, simulate_workbench_archive

    seed = truth["seed"]
    archive = simulate_workbench_archive(truss, block_samples=truth["samples_per_case"], noise_lsb=truth["noise_lsb"],
                                         seed=seed)
    board_name = f"calibrationData{SIMULATED_SERIAL}.dat"
    for name, values in archive.files.items():
        write_text(out_dir / name, format_archive_file(values))
    board = simulated_board_file(archive.true_matrix, seed)
    write_text(out_dir / board_name, format_calibration_dat(board, SIMULATED_SERIAL, board))
    truth.update({
        "format": "workbench archive (unsigned counts, multiples of 8)",
        "matrix": archive.true_matrix.tolist(),
        "offset": archive.true_offset_counts.tolist(),
        "cross_wrench": {name: w.tolist() for name, w in archive.tare_wrench.items()},
    })
    write_json(out_dir / "truth.json", truth)
    return Outcome(exit_code=0, lines=(f"{len(archive.files)} archive files, {board_name} (the sensor's .dat "
                                       "before calibration) and truth.json",), out_dir=out_dir)


SIMULATED_SERIAL = "SIM"
SIMULATOR_REGISTERS = (0x00, 0x80, 0x02, 0x64, 0x29, 0x62)  # the firmware updater's default file


def simulated_board_file(true_matrix: np.ndarray, seed: int) -> FirmwareMatrix:
    """The synthetic sensor's own .dat as read back before calibration: an older matrix
    (the truth with every entry off by up to 3 %), the updater's default amplifier
    registers on every channel, zero tare."""
    rng = np.random.default_rng(seed + 1)
    old = quantize(true_matrix * (1 + rng.uniform(-0.03, 0.03, true_matrix.shape)))
    return FirmwareMatrix(q=old.q, full_scale=old.full_scale, gain=1, serial=SIMULATED_SERIAL, board_type="strain2",
                          file_version=3, tare=np.zeros(6, dtype=np.int64),
                          amplifier_registers=np.tile(np.array(SIMULATOR_REGISTERS, dtype=np.int64), (6, 1)))


def default_truss_path() -> Path:
    return datasets_dir() / "ft" / "truss_icub_v3.yaml"
