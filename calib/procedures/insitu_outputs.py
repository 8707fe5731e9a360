"""ft-insitu's outputs, from the typed results of one run (:class:`.ft_insitu.InsituRun`):
the calibration files, result.json, samples.parquet, the report and the printed lines."""

from __future__ import annotations

from concurrent.futures import Future, wait
from pathlib import Path

import numpy as np

from .. import AXES, AXIS_UNITS, CHANNELS, __version__
from ..background import in_background
from ..checks import exit_code, verdict_line
from ..sources.limits import MEASURED_LIMIT_MARGIN_DEG
from ..files import file_name, output_path
from ..firmware import firmware_files
from ..insitu import MODEL_TITLES, VALIDITY_ADVICE, offset_counts, predict
from ..insitu.verdict import axis_verdicts
from ..io import describe_input, shown, write_json, write_text
from ..wbd import SecondaryCalibration, format_secondary
from . import Outcome, command_line
from ..ati import GAUGES
from ..sources.log import KIND_VOLTS
from .ati import insitu_cal_files
from .insitu_screen import EXCLUDED, HOLDOUT, REASONS, USE_NAMES

SCHEMA = "calib.ft-insitu/1"
READING_UNITS = {"counts": "counts", KIND_VOLTS: "V", "wrench": "N, N m"}  # of the readings, by kind
FAILED_NOTE = "FAILED_CHECKS.txt"
SHOWN_INTERVALS = 5


def calibration_files(run) -> tuple[dict, list[str]]:
    """The files to flash (counts) or load (wholeBodyDynamics XML), under the rules of
    ft-matrix; a file written despite a failed check says so (an XML comment, or
    FAILED_CHECKS.txt beside firmware files, whose format has no comments)."""
    # a yes/no check (unit "") carries its reason in its detail: the file says it too
    failed = [c.name + (f" ({c.detail})" if c.unit == "" and c.detail else "") for c in run.checks if not c.passed]
    options = run.request.options
    if options.evaluate_only:
        return {}, []
    withhold = ("a validation check failed (pass --write-firmware-on-fail to write anyway)"
                if failed and not run.request.write_firmware_on_fail else None)
    if run.source.log.kind == KIND_VOLTS:
        return insitu_cal_files(run, withhold, failed)
    beta = run.fit.betas["new"]
    files: dict[str, tuple[str, str]] = {}
    if run.source.log.kind == "counts":
        written = firmware_files(run.firmware_form, run.file_serial, run.board, withhold)
        files.update(written.files)
        if failed and files:
            files[FAILED_NOTE] = ("These calibration files were written with --write-firmware-on-fail although "
                                  "these checks failed:\n" + "".join(f"- {name}\n" for name in failed), "\n")
        return files, list(written.withheld)
    name = f"wholebodydynamics_{file_name(run.sensor, 'sensor')}.xml"
    if withhold:
        return {}, [f"{name} not written: {withhold}"]
    comments = [f"calib {__version__} ft-insitu: secondary calibration of {run.sensor}, "
                "f = C2 f_board - o + k (T - T0)"]
    if failed:
        comments.append(f"WRITTEN DESPITE FAILED CHECKS (option write-firmware-on-fail): {'; '.join(failed)}")
    comments += [f"VALIDITY WARNING: {w}; {VALIDITY_ADVICE}" for w in run.validity.warnings]
    calibration = SecondaryCalibration(
        matrix=beta[:6].T, offset=-beta[6],
        temperature_coefficients=np.array(beta[7]) if options.temperature else None,
        t0_c=options.t0_c if options.temperature else None)
    files[name] = (format_secondary(run.sensor, calibration, comments), "\n")
    return files, []


def result_offset(kind: str, beta: np.ndarray) -> tuple[np.ndarray, str]:
    """The offset as the calibration file states it, and what it means."""
    if kind == "counts":
        return offset_counts(beta), "raw-count offset o of f = C (v - o)"
    if kind == KIND_VOLTS:
        return offset_counts(beta), ("gauge-voltage bias o (V) of f = C (v - o): the unloaded voltages ATI's software "
                                     "removes when it biases the sensor (a .cal file has no offset)")
    return -beta[6], "FT_OFFSET o that wholeBodyDynamics subtracts: f = C2 f_board - o + k (T - T0)"


def parameters(run) -> dict:
    """The parameters of the run, as result.json and the report state them."""
    request, options, log, model = run.request, run.request.options, run.source.log, run.sensor_model
    return {
        "model": model.label, "sensor": run.sensor, "fixed_frame": request.robot.fixed_frame,
        "gravity_m_per_s2": [float(g) for g in model.gravity_m_per_s2],
        "free_side": model.free_side, "free_mass_kg": model.total_mass_kg,
        "joints": list(model.joints), "readings": log.kind, "temperature": options.temperature,
        "t0_c": options.t0_c if options.temperature else None, "folds": run.fit.folds,
        "evaluate_only": options.evaluate_only,
        "lambda_choice": "given" if options.lam is not None else ("cross-validation" if run.fit.lambda_curve else "none"),
        "tolerance_n": options.tolerance_n, "tolerance_nm": options.tolerance_nm, "serial": run.file_serial,
        "noise_correction": options.noise_correction, "prior": run.prior.description,
        "allow_out_of_range": options.allow_out_of_range, "keep_suspect": options.keep_suspect,
        "joint_limit_margin_deg": MEASURED_LIMIT_MARGIN_DEG, "exclude_s": [list(w) for w in options.exclude],
        "validate_window_s": list(options.validate_window) if options.validate_window else None,
        "max_gap_s": options.max_gap_s if log.time_s is not None and log.recording is not None else None,
        "window_s": list(options.window) if options.window else None,
        "sign_convention": "reading = the URDF sensor's measurement (child_to_parent) with one full-wrench contact at "
                           "the fixed frame: the weight of the free side, sensor frame, torque about its origin",
        "serial_from": run.serial_from,
    }


# the order of result.json's keys (a reader diffing two results sees them in this order)
RESULT_KEYS = (
    "schema", "version", "command_line", "inputs", "parameters", "pass", "n_rows", "n_train", "n_holdout",
    "n_excluded", "n_recordings", "dropped", "excluded_intervals", "suspect_intervals", "joints_out_of_range",
    "matrix", "matrix_std_error", "prior_matrix", "offset", "offset_meaning", "temperature_coefficients",
    "temperature_coefficients_unit", "lambda", "lambda_insitu_ft_analysis", "axes", "lambda_curve", "holdout_rms",
    "rms_meaning", "validation", "validity", "noise", "noise_unit", "condition_number", "singular_values", "excitation_lever_m",
    "weak_directions", "identifiable", "identifiability", "full_scale", "q15", "overflow_verdicts",
    "unmodelled_mass", "plausibility", "checks",
    "calibration_files", "calibration_withheld",
)


def result_document(run) -> dict:
    """result.json: the typed results' summaries, and the offset and firmware form of the
    judged model."""
    log, fit, firmware = run.source.log, run.fit, run.firmware_form
    offset, offset_meaning = result_offset(log.kind, fit.beta)
    parts = {
        "schema": SCHEMA, "version": __version__, "command_line": command_line(),
        "inputs": [i.summary() for i in run.inputs], "parameters": parameters(run),
        "pass": exit_code(run.checks) == 0, "n_rows": len(log.readings), **run.screen.summary(),
        "dropped": dict(log.dropped), **fit.summary(), "prior_matrix": np.asarray(run.prior.matrix).tolist(),
        "offset": offset.tolist(), "offset_meaning": offset_meaning,
        "validation": [v.summary() for v in run.validations], "validity": run.validity.summary(),
        "noise_unit": READING_UNITS[log.kind], "identifiability": run.identifiability,
        "full_scale": None if firmware is None else firmware.full_scale.tolist(),
        "q15": None if firmware is None else firmware.q.tolist(),
        "overflow_verdicts": None if firmware is None else firmware.verdicts,
        "unmodelled_mass": run.unmodelled.summary(),
        "plausibility": None if run.plausibility is None else run.plausibility.summary(),
        "checks": [c.summary() for c in run.checks],
        "calibration_files": list(run.files), "calibration_withheld": run.withheld,
    }
    if parts["axes"] is not None:
        passed = axis_verdicts(run.checks)
        parts["axes"] = {axis: {**choice, "pass": passed[axis]} for axis, choice in parts["axes"].items()}
    return {key: parts[key] for key in RESULT_KEYS}


def hash_in_background(paths, roots):
    """The inputs' names and SHA-256, computed by a second thread while the command works
    (a dumper log is a gigabyte: hashlib releases the GIL); a Future of the list."""
    return in_background(lambda: [describe_input(path, input_label(path, roots)) for path in dict.fromkeys(paths)])


def input_label(path: Path, roots) -> str | None:
    """A dumper file's name: its path inside its dumper folder (all are data.log)."""
    for root, prefix in roots:
        if root is not None and Path(path).is_relative_to(Path(root)):
            return prefix + str(Path(path).relative_to(Path(root)))
    return None


def samples_in_background(run, side, stop) -> Future:
    """samples.parquet, written by a second thread as soon as `side` (the Future of the
    models' predictions and the figure data) is done, unless the Event `stop` is set by
    then (the run failed): pyarrow encodes and compresses without the GIL, so on a
    million-row log its second hides behind the checks and the figures. The caller waits
    for it before the run ends (:func:`write_outputs`, and on any error)."""
    return in_background(_samples_when_ready, run, side, stop)


def _samples_when_ready(run, side, stop) -> None:
    predictions = side.result()[0]
    if not stop.is_set():
        write_samples(run.out_dir / "samples.parquet", run, predictions)


def write_outputs(run, samples: Future, report: bool = True) -> Path | None:
    """The calibration files, result.json and (with `report`) the report; the report's
    path. `samples` is the Future of samples.parquet (:func:`samples_in_background`): its
    error, if any, is raised once the rest is written; on any error it is waited for, so
    nothing writes into the folder after the run ends."""
    try:
        for name, (text, newline) in run.files.items():
            write_text(run.out_dir / name, text, newline=newline)
        write_json(run.out_dir / "result.json", result_document(run))
        path = write_report(run) if report else None
    finally:
        wait([samples])
    samples.result()
    return path


def write_samples(path: Path, run, predictions: dict) -> None:
    """samples.parquet: one row per FT sample read (after --window), in time order.

    time_s (as the intervals count them; NaN without time), log_row (the row index the
    intervals' start_row/end_row count; null for a sample left out on reading: stale,
    in a state gap), use (train, holdout, excluded), reason (why excluded; empty
    otherwise), the raw readings (:func:`reading_columns`), temperature_c (when the log
    has it), the joint positions the model used (q_<joint>_rad, _m for a prismatic joint;
    float32; NaN for a sample dropped on reading), expected_* (the model; NaN without a
    posture), prior_* (the readings through the prior matrix with its offset refitted: the "prior + offset" of the
    verdict), new_* (the new calibration; not with --evaluate-only): `predictions`. N and N m.
    """
    import pyarrow as pa

    log, screen, fit = run.source.log, run.screen, run.fit
    n = len(log.readings)
    time_s = log.time_s if log.time_s is not None else np.full(n, np.nan)
    lost = log.lost if log.lost is not None and len(log.lost.dropped_time_s) else None
    names = list(REASONS)
    merged = _merger(time_s, lost)
    if lost is None:
        lost_reason = lost_predictions = None
    else:
        lost_names, lost_codes = np.unique(lost.dropped_reason.astype(str), return_inverse=True)
        lost_reason = len(names) + lost_codes.astype(np.int32)
        names += lost_names.tolist()
        lost_predictions = {name: predict(lost.dropped_readings, None, run.request.options.t0_c, fit.betas[name])
                            for name in predictions}
    missing = 0 if lost is None else len(lost.dropped_time_s)
    row = merged(np.arange(n, dtype=np.int64), np.full(missing, -1, dtype=np.int64))
    columns = {
        "time_s": pa.array(merged(time_s, None if lost is None else lost.dropped_time_s)),
        "log_row": pa.array(row, mask=row < 0),
        "use": pa.DictionaryArray.from_arrays(pa.array(merged(screen.use.astype(np.int8), np.full(
            missing, EXCLUDED, dtype=np.int8))), pa.array(USE_NAMES)),
        "reason": pa.DictionaryArray.from_arrays(pa.array(merged(screen.reason.astype(np.int32), lost_reason)),
                                                 pa.array(names)),
    }
    for name, values, dropped in _raw_columns(run, missing):
        columns[name] = pa.array(merged(values, dropped))
    models = [("expected", run.samples.expected, None if lost is None else np.full((missing, 6), np.nan))]
    models += [(prefix, predictions[name], None if lost is None else lost_predictions[name])
               for prefix, name in (("prior", "prior_offset"), ("new", "new")) if name in predictions]
    for prefix, values, dropped in models:
        for k, axis in enumerate(AXES):
            columns[f"{prefix}_{axis}"] = pa.array(merged(values[:, k], None if dropped is None else dropped[:, k]))
    _write_table(path, columns)


def _merger(time_s: np.ndarray, lost):
    """merged(rows, dropped): the values of the rows read and of the samples dropped on
    reading (`lost`, None: none) in one time-ordered column. Both are in time order: the
    merged position of every row, without a sort."""
    if lost is None:
        return lambda rows, dropped: rows
    n, m = len(time_s), len(lost.dropped_time_s)
    at = np.arange(n) + np.searchsorted(lost.dropped_time_s, time_s, side="right")
    lost_at = np.arange(m) + np.searchsorted(time_s, lost.dropped_time_s, side="left")

    def merged(rows, dropped):
        out = np.empty(n + m, dtype=np.result_type(rows, dropped))
        out[at], out[lost_at] = rows, dropped
        return out
    return merged


def _write_table(path: Path, columns: dict) -> None:
    """The columns (pyarrow arrays) as samples.parquet, with calib's version and units."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(columns).replace_schema_metadata(
        {"calib": f"calib {__version__} ft-insitu samples; forces N, torques N m"})
    # dictionaries only for the two text columns (attempting them on floats costs half the
    # write); floats split by byte stream, then LZ4: on a million-row log 15 % smaller and
    # 40 % faster to write than zstd on the plain floats
    floats = [name for name, column in columns.items() if pa.types.is_floating(column.type)]
    pq.write_table(table, output_path(path), compression="lz4", use_dictionary=["use", "reason"],
                   use_byte_stream_split=floats)


def reading_columns(kind: str) -> list[str]:
    """samples.parquet's names of the six raw readings: ch0_counts..ch5_counts, the
    gauge voltages g0_v..g5_v (an ATI .cal prior), or the board's wrench
    board_fx_n..board_tz_nm (wholeBodyDynamics' input)."""
    if kind == "counts":
        return [f"{channel}_counts" for channel in CHANNELS]
    if kind == KIND_VOLTS:
        return [f"{gauge}_v" for gauge in GAUGES]
    return [f"board_{axis}_{'n' if k < 3 else 'nm'}" for k, axis in enumerate(AXES)]


def _raw_columns(run, missing: int):
    """(name, values per row read, values per sample dropped on reading) of the raw
    readings, the temperature and the joint positions the model used (q_<joint>_rad, or
    _m for a prismatic joint; NaN for a dropped sample, which has no posture)."""
    log, model = run.source.log, run.sensor_model
    lost = log.lost if missing else None
    readings = np.asarray(log.readings)
    if log.kind == "counts" and lost is None and np.array_equal(readings, np.rint(readings)):
        readings = readings.astype(np.int32)  # whole counts, exactly (and a third of the write time)
    else:
        readings = readings.astype(float)
    for k, name in enumerate(reading_columns(log.kind)):
        yield name, readings[:, k], None if lost is None else np.asarray(lost.dropped_readings, dtype=float)[:, k]
    if log.temperature_c is not None:
        yield "temperature_c", np.asarray(log.temperature_c, dtype=float), None if lost is None else np.full(missing, np.nan)
    revolute = np.asarray(model.revolute, dtype=bool)
    positions = np.asarray(log.q_rad, dtype=np.float32)  # 1e-7 rad: far finer than any limit or margin
    for j, joint in enumerate(model.joints):
        yield (f"q_{joint}_{'rad' if revolute[j] else 'm'}", positions[:, j],
               None if lost is None else np.full(missing, np.nan, dtype=np.float32))


def prior_as_given_hidden(kind: str, prior) -> str:
    """Why the prior as given is not shown (empty when it is). A prior that removes no
    offset (no tare in a matrix_<SN>.txt; for wrench readings, which keep the board's tare,
    no FT_OFFSET) errs by the readings' offset as well as by its matrix, e.g. 190 N: a
    number that tells a reader little of the matrix."""
    if np.any(np.asarray(prior.offset_term) != 0):
        return ""
    what = ("raw counts keep the ADC's offset, and the prior has no tare" if kind == "counts" else
            "gauge voltages keep their bias, and a .cal file has none" if kind == KIND_VOLTS else
            "wrench readings keep the board's tare, and the prior has no FT_OFFSET")
    return (f"the prior as given is not shown: it removes no offset ({what}), so its error holds that offset and "
            "says little of the matrix; it is in result.json, and the prior with its offset refitted is the comparison")


def shown_rms(hidden: str, rms: dict) -> dict:
    """The models whose RMS a reader is shown (not the prior as given when `hidden` says why)."""
    return {name: values for name, values in rms.items() if not (hidden and name == "prior")}


def title(run) -> str:
    return (f"FT sensor {run.sensor} in situ ({run.sensor_model.label})"
            + (" (evaluation)" if run.request.options.evaluate_only else ""))


def figure_data(run, predictions: dict):
    """What the report's figures draw of the run's rows (:func:`calib.report.insitu_figure_data`
    of the rows :func:`write_report` shows), from the models' `predictions`."""
    from ..report import insitu_figure_data

    return insitu_figure_data(run.samples.expected, predictions, run.screen.use, run.source.log.payload,
                              run.source.log.time_s)


def write_report(run) -> Path:
    """report.html and its figures (drawn from `run.figure_data` when the run has it)."""
    from ..report import InsituPage, Table, insitu_report

    log, prior, screen = run.source.log, run.prior, run.screen
    reading_kind = ("raw counts" if log.kind == "counts" else "gauge voltages g0..g5 (V)" if log.kind == KIND_VOLTS
                    else "wrench readings: the wholeBodyDynamics secondary calibration")
    notes = [f"Model f = C v + b + k (T - T0) ({reading_kind}), least squares regularised towards the prior "
             f"({prior.description}). Expected wrench: {run.sensor} of {run.sensor_model.label} held at "
             f"{run.request.robot.fixed_frame}, free side {run.sensor_model.free_side} "
             f"({run.sensor_model.total_mass_kg:.4g} kg)."]
    notes += [f"Calibration files: {text}" for text in run.withheld] + list(screen.notes)
    hidden = prior_as_given_hidden(log.kind, prior)
    notes += [hidden[0].upper() + hidden[1:] + "."] if hidden else []
    notes += [f"Validity warning: {warning}; {VALIDITY_ADVICE}." for warning in run.validity.warnings]
    notes += [f"Mass missing from the model (docs/procedures.md, model errors and implausible calibrations): "
              f"{run.unmodelled.detail()}."]
    if run.plausibility is not None:
        notes += [f"Plausibility of the change from the prior: {run.plausibility.detail()}."]
    frame_note = fixed_frame_note(run)
    notes += [frame_note[0].upper() + frame_note[1:] + "."] if frame_note else []
    shaded = [(i.start_s, i.end_s, "excluded") for i in screen.excluded_intervals if i.start_s is not None]
    shaded += [(i.start_s, i.end_s, "suspect") for i in screen.suspect_intervals if i.start_s is not None]
    page = InsituPage(
        title=title(run), passed=exit_code(run.checks) == 0, checks=run.checks, inputs=run.inputs,
        parameters=parameters(run), expected=run.samples.expected, predictions=run.predictions, use=screen.use,
        payload=log.payload, time_s=log.time_s, fit=run.fit, identifiability=run.identifiability, shaded=shaded,
        tables=[Table(*t) for t in _report_tables(run) + _screen_tables(run)], notes=notes,
        outputs=["result.json", "samples.parquet", *run.files],
        lambda_unit={"counts": "counts²", KIND_VOLTS: "V²"}.get(log.kind, "N²"), hide_prior=bool(hidden),
        figure_data=run.figure_data)
    return insitu_report(page, run.out_dir)


def _screen_tables(run) -> list:
    screen, options, probes = run.screen, run.request.options, run.validity.probes
    tables = []
    kept = {"excluded": options.allow_out_of_range, "suspect": options.keep_suspect}
    stretches = [*(("excluded", i) for i in screen.excluded_intervals),
                 *(("suspect", i) for i in screen.suspect_intervals)]
    if stretches:
        tables.append(("Stretches the model cannot explain",
                       ["start [s]", "end [s]", "samples", "reason", "shift", "fit"],
                       [[i.start_s, i.end_s, i.samples, i.reason,
                         ", ".join(f"{a} {v:+.3g}" for a, v in (i.shift or {}).items() if v is not None),
                         "kept (option)" if kept[kind] and "by hand" not in i.reason else "left out"]
                        for kind, i in sorted(stretches, key=lambda item: item[1].start_row)],
                       "Shifts: the median residual inside the stretch minus the rest of the log's (N, N m). Left-out "
                       "stretches lose 0.1 s more on each side (the transients), except those excluded by hand."))
    if screen.excursions:
        tables.append(("Joints past their URDF limits", ["joint", "samples", "largest excess [deg]", "limits [deg]",
                                                         "left out (model failing there)"],
                       [[e.joint, e.samples, e.largest_excess_deg, f"{e.lower_deg:.1f}..{e.upper_deg:.1f}",
                         sum(i.samples for i in e.left_out)] for e in screen.excursions]))
    hidden = prior_as_given_hidden(run.source.log.kind, run.prior)
    for validation in run.validations:
        rms = shown_rms(hidden, validation.rms)
        tables.append((f"RMS on {validation.name} ({validation.rows} samples)",
                       ["component", *[MODEL_TITLES[m] for m in rms]],
                       [[f"{axis} [{AXIS_UNITS[k]}]", *[float(v[k]) for v in rms.values()]]
                        for k, axis in enumerate(AXES)]))
    if probes:
        tables.append(("Validity at the loads of service: probe loads on one axis",
                       ["probe", "load", "load of", "change |new - prior| [%]", "largest change / std error",
                        "along weak [%]", "warning"],
                       [[p.axis, p.load, p.source, 100 * p.relative_change,
                         float(np.max(np.abs(p.change) / np.maximum(p.std_error, 1e-300))), 100 * p.weak_share,
                         p.warning or ""] for p in probes],
                       "Change of the new calibration's output from the prior's for the reading the prior maps to "
                       "the probe load; a warning when it exceeds 10 % and the log does not determine it."))
    return tables


def _report_tables(run) -> list:
    """Tables of the in-situ report: the new terms and their change from the prior (not
    with --evaluate-only, which fits only the offset), the offset, the firmware form
    (counts input) and what was dropped on reading."""
    log, prior, options, beta, firmware = run.source.log, run.prior, run.request.options, run.fit.beta, run.firmware_form
    offset, offset_meaning = result_offset(log.kind, beta)
    matrix = beta[:6].T
    raw = log.kind in ("counts", KIND_VOLTS)
    columns = list(CHANNELS) if log.kind == "counts" else list(GAUGES) if raw else [f"{a} (board)" for a in AXES]
    per = "count" if log.kind == "counts" else "V"
    tables = []
    if not options.evaluate_only:
        rows = [[f"{axis} [{AXIS_UNITS[k]}/{per}]" if raw else
                 f"{axis} [{AXIS_UNITS[k]}/N | {AXIS_UNITS[k]}/(N m)]", *matrix[k]] for k, axis in enumerate(AXES)]
        tables.append(("New matrix" + (f" C (N or N m per {per})" if raw else " C2 (secondary)"),
                       ["component", *columns], rows,
                       "" if raw else
                       "Each row's unit per block: on the force columns (fx..fz), then on the torque columns "
                       "(tx..tz); N/(N m) is 1/m and N m/N is m."))
        with np.errstate(divide="ignore", invalid="ignore"):
            change = (matrix - prior.matrix) / np.abs(prior.matrix).max(axis=1, keepdims=True)
        tables.append(("Change from the prior, relative to each row's largest prior entry", ["component", *columns],
                       [[axis, *change[k]] for k, axis in enumerate(AXES)],
                       "(new - prior) / max_j |prior_ij|: 0.1 is a 10 % change of the row's scale."))
    if not options.evaluate_only:
        tables.append(_axes_table(run))
    temperature = beta[7] if options.temperature else None
    tables.append(("Offset" + (" and temperature coefficients" if options.temperature else ""),
                   ["component", f"offset [{ {'counts': 'counts', KIND_VOLTS: 'V'}.get(log.kind, 'N or N m')}]",
                    "temperature coefficient [N/C or N m/C]"],
                   [[axis, offset[k], None if temperature is None else temperature[k]] for k, axis in enumerate(AXES)],
                   offset_meaning))
    if firmware is not None:
        tables.append(("Firmware matrix (Q1.15 integers), full scales and overflow verdicts",
                       ["component", *CHANNELS, "FS", "overflow"],
                       [[axis, *[int(v) for v in firmware.q[k]], int(firmware.full_scale[k]),
                         firmware.verdicts[k]] for k, axis in enumerate(AXES)]))
    if log.dropped:
        tables.append(("What was dropped on reading", ["reason", "samples"],
                       [[reason, count] for reason, count in log.dropped.items()]))
    return tables


def _axes_table(run) -> tuple:
    """Per axis: kept or replaced, its lambda, the cross-validated RMS of its model and of
    the prior + refitted offset by time and by posture, the margin, its verdict."""
    unit = {"counts": "counts²", KIND_VOLTS: "V²"}.get(run.source.log.kind, "N²")
    passed = axis_verdicts(run.checks)

    def pair(values):
        return (None, None) if values is None else values
    rows = [[f"{c.axis} [{AXIS_UNITS[k]}]", "kept (prior's row)" if c.kept else "replaced", c.lam,
             *pair(c.rms_time), *pair(c.rms_posture), c.margin, "pass" if passed[c.axis] else "FAIL"]
            for k, c in enumerate(run.fit.axes)]
    return ("Per axis: the prior's row kept or replaced",
            ["axis", "choice", f"lambda [{unit}]", "by time: new", "by time: prior + offset", "by posture: new",
             "by posture: prior + offset", "standard errors better than the prior", "verdict"], rows,
            "Each axis chooses its lambda on samples the fit has not seen (folds by time and by posture): the most "
            "conservative candidate (the prior's row first, then the largest lambda) within one standard error of "
            "the best. RMS in the axis's unit; empty cells: lambda given (--lambda) or no folds.")


def outcome(run) -> Outcome:
    """What the command prints, and its exit code."""
    log, screen, fit, options = run.source.log, run.screen, run.fit, run.request.options
    n, excluded, recordings = len(log.readings), int((screen.use == EXCLUDED).sum()), int(screen.recording.max() + 1)
    lines = [f"model {run.sensor_model.label}: {run.sensor} held at {run.request.robot.fixed_frame}, free mass "
             f"{run.sensor_model.total_mass_kg:.4g} kg",
             f"{n} rows: {int(screen.fit_rows.sum())} fitted, {int((screen.use == HOLDOUT).sum())} held out, "
             f"{excluded} excluded" + (" (the stretches below, with 0.1 s on each side of those not excluded by hand)"
                                       if excluded else "") + f"; {recordings} recording{'s' * (recordings != 1)}"]
    if not options.evaluate_only:
        lines.append(axes_line(fit))
    dropped = {k: v for k, v in log.dropped.items() if v}
    if dropped:
        lines.append("dropped on reading: " + ", ".join(f"{v} {k}" for k, v in dropped.items()))
    lines += _interval_lines("excluded", screen.excluded_intervals)
    lines += _interval_lines("suspect" + (" (kept: --keep-suspect)" if options.keep_suspect else ", excluded"),
                             screen.suspect_intervals)
    titles = dict(MODEL_TITLES, new="fresh fit (the yardstick)" if options.evaluate_only else MODEL_TITLES["new"])
    lines.append(f"{'RMS, ' + fit.judged_on + ' (N, N m)':<29}" + " ".join(f"{a:>9}" for a in AXES))
    hidden = prior_as_given_hidden(log.kind, run.prior)
    for name in shown_rms(hidden, fit.rms):
        lines.append(f"  {titles[name]:<27}" + " ".join(f"{v:>9.4g}" for v in fit.rms[name]))
    for validation in run.validations:
        lines.append(f"RMS on {shown(validation.name)} ({validation.rows} samples):")
        for name in shown_rms(hidden, validation.rms):
            lines.append(f"  {titles[name]:<27}" + " ".join(f"{v:>9.4g}" for v in validation.rms[name]))
    lines.append(run.identifiability)
    if hidden:
        lines.append(f"note: {hidden}")
    lines.extend(f"note: {note}" for note in screen.notes)
    lines.extend(f"warning: {warning}; {VALIDITY_ADVICE}" for warning in run.validity.warnings)
    lines.append(verdict_line(run.checks))
    lines.extend(f"note: {text}" for text in [*run.withheld, *([run.serial_from] if run.serial_from else []),
                                              *filter(None, [fixed_frame_note(run)])])
    out_dir = run.out_dir
    return Outcome(exit_code=exit_code(run.checks), lines=tuple(lines), out_dir=out_dir, report=run.report,
                   title=title(run),
                   summary=f"{n} rows; {fit.judged_on} RMS force/torque, {MODEL_TITLES[fit.judged]}: "
                           f"{max(fit.rms[fit.judged][:3]):.3g} N / {max(fit.rms[fit.judged][3:]):.3g} N m")


STANCE_FRAMES = ("l_sole", "r_sole")  # the frames a standing humanoid is held at


def fixed_frame_note(run) -> str | None:
    """On a failed run of a leg sensor with the model hung from its root (the default
    --fixed-frame, a robot on a pole): a robot standing on a foot is held at that foot,
    and a model held elsewhere turns every gravity the wrong way, which no matrix fixes."""
    model, frame = run.sensor_model, run.request.robot.fixed_frame
    loads = run.validity.loads if run.validity is not None else None
    stance = [f for f in STANCE_FRAMES if f != frame and model.model.existFrame(f)]
    if exit_code(run.checks) == 0 or loads is None or loads.kind != "leg" or not stance or frame in STANCE_FRAMES:
        return None
    return (f"the model holds the robot at {frame} (hung from it, as on a pole); if the robot stood on a foot in "
            f"this log, hold it there: --fixed-frame {' or '.join(stance)}, the foot on the ground")


def axes_line(fit) -> str:
    """Per axis: its lambda, or kept (the prior's row with its offset refitted)."""
    parts = [f"{c.axis} kept" if c.kept else f"{c.axis} lambda {c.lam:.3g}" for c in fit.axes]
    return "per axis: " + ", ".join(parts) + (" (kept: the prior's row, offset refitted)"
                                              if any(c.kept for c in fit.axes) else "")


def _interval_lines(kind: str, found) -> list[str]:
    """One line per interval, at most SHOWN_INTERVALS, then a count."""
    lines = [f"{kind}: {shown(i.describe(), 200)}" for i in found[:SHOWN_INTERVALS]]
    if len(found) > SHOWN_INTERVALS:
        lines.append(f"{kind}: and {len(found) - SHOWN_INTERVALS} more stretches (result.json, report)")
    return lines
