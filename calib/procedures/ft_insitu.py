"""`calib ft-insitu` and `calib simulate insitu`.

ft-insitu carries one :class:`InsituRun` from step to step: the request, the source (the
log as read), the screen (what each row is used for), the fit, the validations, the
checks, and the outputs (:mod:`.insitu_outputs`). The numerics are the library's
(:mod:`calib.insitu`); the screening policy is :mod:`.insitu_screen`.
"""

from __future__ import annotations

import threading
from concurrent.futures import wait
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import __version__, progress
from ..background import in_background
from ..errors import DataError, InputFileError, OptionError
from ..firmware import board_source, choose_serial, format_matrix_txt, quantize, read_firmware_file
from ..insitu import (
    InsituFit,
    Plausibility,
    UnmodelledMass,
    Prior,
    Samples,
    Validation,
    Validity,
    evaluate,
    fit_insitu,
    identifiability,
    plausibility,
    predict,
    recordings,
    rows_used,
    service_loads,
    unmodelled_mass,
    validity,
    verdict,
)
from ..insitu.verdict import kept_suspect_check
from ..robot.icub import arm_short_names
from ..sources.align import AlignOptions
from ..sources.log import KIND_VOLTS, RobotLog, one_payload
from ..sources.payloads import NO_PAYLOAD, read_payloads
from ..sources.table import TableRequest, read_table_log
from ..io import (
    csv_text,
    describe_input,
    write_json,
    write_text,
)
from ..wbd import SECONDARY as SECONDARY_GROUP
from . import Outcome, writes_output_folder
from . import insitu_outputs as outputs
from .ati import insitu_prior
from .insitu_request import InsituOptions, InsituRequest, InsituSimulation  # noqa: F401 (re-exported: cli.py, demo)
from .insitu_screen import HOLDOUT, TRAIN, Screen, load_check, screen

@dataclass
class InsituLog:
    """ft-insitu's view of a :class:`calib.sources.log.RobotLog`: aligned rows of postures
    (`q_rad`: rad, m for a prismatic joint; the sensor model's joints), six readings
    (raw counts, or wrenches already multiplied by the board's matrix), optional
    temperature, payload labels, time, recordings and what was dropped on reading."""

    q_rad: np.ndarray
    readings: np.ndarray
    kind: str  # "counts", "volts" or "wrench"
    temperature_c: np.ndarray | None
    payload: np.ndarray
    time_s: np.ndarray | None
    recording: np.ndarray | None = None
    dropped: dict = field(default_factory=dict)
    paths: tuple = ()
    lost: object = None  # dumper, bag: the samples left out on reading (calib.sources.align.Lost)


def _insitu_log(log: RobotLog) -> InsituLog:
    payload = log.payload if log.payload is not None else one_payload(log.rows, NO_PAYLOAD)
    return InsituLog(q_rad=log.position, readings=log.readings, kind=log.kind, temperature_c=log.temperature_c,
                     payload=payload, time_s=log.time_s, recording=log.recording, dropped=log.dropped,
                     paths=log.paths, lost=log.lost)


@dataclass(frozen=True)
class LogInput:
    """One log to read: a table file, a yarpdatadumper folder or a ROS 2 bag (with its
    wrench and joint topics)."""

    log_path: Path | None = None
    dumper: Path | None = None
    bag: Path | None = None
    topics: tuple[str | None, str | None] = (None, None)


def _open_log(run: "InsituRun", given: LogInput) -> RobotLog:
    """The log of the one input given, read by its container's reader."""
    from ..sources.bag import BagRequest, read_bag_log
    from ..sources.dumper import read_dumper_log, read_port_map

    options, sensor_model = run.request.options, run.sensor_model
    streams = AlignOptions(max_gap_s=options.max_gap_s, window=options.window)
    if given.dumper is not None or given.bag is not None:
        if options.temperature:
            what = "dumper log's FT port" if given.dumper is not None else "bag's WrenchStamped"
            raise OptionError(f"--temperature needs a temperature for every sample; a {what} has none "
                              "(use a CSV log with temperature_c)")
        if given.dumper is not None:
            return read_dumper_log(Path(given.dumper), sensor_model.joints, sensor_model.revolute,
                                   read_port_map(run.request.ports_path), sensor_model.sensor, streams)
        return read_bag_log(Path(given.bag), sensor_model.joints, BagRequest(*given.topics, align=streams))
    request = TableRequest(space=sensor_model, aliases=arm_short_names(sensor_model.joints, run.request.robot.side),
                           needed_for=f"the {sensor_model.sensor} reading with the robot held at "
                                      f"{sensor_model.fixed_frame}",
                           temperature=options.temperature, payloads=tuple(run.payloads),
                           allow_saturated=options.allow_saturated)
    return read_table_log(Path(given.log_path), request)


def _prior(log: InsituLog, prior_path: Path | None, sensor: str) -> tuple[Prior, object]:
    """What the fit is regularised towards, and the file it was read from (counts: the firmware
    file; volts: the ATI .cal file)."""
    from ..wbd import read_secondary

    if log.kind == KIND_VOLTS:
        if prior_path is None:
            raise OptionError("gauge voltages (g0..g5) need --prior: the sensor's ATI calibration file (.cal)")
        return insitu_prior(Path(prior_path))
    if prior_path is not None and Path(prior_path).suffix.lower() == ".cal":
        raise OptionError(f"an ATI .cal prior calibrates gauge voltages: the log must give g0..g5 (V), not "
                          f"{'ch0..ch5' if log.kind == 'counts' else 'fx..tz'}")
    if log.kind == "counts":
        if prior_path is None:
            raise OptionError("raw counts need --prior: the sensor's current firmware matrix (.txt or .dat)")
        if Path(prior_path).suffix.lower() == ".xml":
            raise OptionError("raw counts (ch0..ch5) are calibrated by a firmware matrix; --prior must be the "
                              "sensor's matrix_<SN>.txt or calibrationData<SN>.dat, not a wholeBodyDynamics XML")
        firmware = read_firmware_file(Path(prior_path))
        tare = np.zeros(6) if firmware.tare is None else firmware.tare.astype(float)
        return Prior(firmware.matrix, -firmware.matrix @ tare, None,
                     f"{Path(prior_path).name}" + (", with its tare as offset" if firmware.tare is not None
                                                   else "; offset zero (a matrix_<SN>.txt has no tare)")), firmware
    if prior_path is None:
        return Prior(np.eye(6), np.zeros(6), None, "identity secondary matrix, zero offset"), None
    if Path(prior_path).suffix.lower() != ".xml":
        raise OptionError("wrench readings (fx..tz, a dumper analog:o) are calibrated by wholeBodyDynamics' secondary "
                          "matrix; --prior must be its wholeBodyDynamics XML configuration (or none: the identity)")
    secondary = read_secondary(Path(prior_path), sensor)
    return Prior(secondary.matrix, -secondary.offset, secondary.temperature_coefficients,
                 f"{SECONDARY_GROUP} of {Path(prior_path).name}"), None


@dataclass
class InsituRun:
    """One ft-insitu run, filled step by step (options -> source -> screen -> fit ->
    validations -> checks -> result -> outputs); each step reads what the earlier ones
    left and adds its own typed result."""

    request: InsituRequest
    out_dir: Path
    sensor: str = ""
    sensor_model: object = None
    payloads: dict = field(default_factory=dict)
    source: Source | None = None
    hashing: object = None  # the future of the inputs' checksums
    prior: Prior | None = None
    firmware: object = None  # the prior's firmware file (counts) or ATI .cal file (volts)
    board: object = None  # the .dat whose registers a new .dat keeps
    file_serial: str | None = None
    serial_from: str | None = None
    samples: Samples | None = None
    screen: Screen | None = None
    fit: InsituFit | None = None
    validations: list[Validation] = field(default_factory=list)
    checks: list = field(default_factory=list)
    validity: Validity | None = None
    unmodelled: UnmodelledMass | None = None
    plausibility: Plausibility | None = None
    identifiability: str = ""
    firmware_form: object = None  # the new matrix in Q1.15 (counts)
    files: dict = field(default_factory=dict)
    withheld: list[str] = field(default_factory=list)
    inputs: list = field(default_factory=list)
    predictions: dict = field(default_factory=dict)
    figure_data: object = None  # what the report's figures draw (calib.report.InsituFigureData)
    report: Path | None = None


@writes_output_folder
def run_ft_insitu(request: InsituRequest, out_dir: Path = Path("reports/ft-insitu"), write_report: bool = True
                  ) -> Outcome:
    """Calibrate (or, with options.evaluate_only, validate) a mounted FT sensor from a log."""
    run = _open(request, Path(out_dir))
    options = request.options
    run.screen = screen(run.source, run.samples, run.prior.matrix, run.sensor_model, options)
    run.fit = fit_insitu(run.samples, run.screen.fit_rows, run.prior, options.fit_settings)
    side = in_background(_side_results, run, write_report)  # alongside the checks
    stop = threading.Event()
    samples = outputs.samples_in_background(run, side, stop)  # then samples.parquet
    try:
        _checks(run)
        run.predictions, run.figure_data = side.result()
        run.report = outputs.write_outputs(run, samples, report=write_report)
    except BaseException:
        stop.set()  # a samples.parquet not yet begun is skipped
        raise
    finally:
        wait([samples])  # nothing writes into the folder once the run has ended
    return outputs.outcome(run)


# ---------------------------------------------------------------------------------------
# the steps


def _checks(run: InsituRun) -> None:
    """The validations, the checks and what the result states beside the fit: validity,
    identifiability, the firmware form, the calibration files and the inputs' checksums."""
    request, options = run.request, run.request.options
    run.validations = _validations(run)
    run.checks = verdict(run.fit, run.validations, run.prior.matrix, (options.tolerance_n, options.tolerance_nm),
                         show_prior=not outputs.prior_as_given_hidden(run.source.log.kind, run.prior))
    run.checks.append(load_check(run.samples, run.screen, run.prior.matrix))
    if options.keep_suspect and run.screen.suspect_intervals and not options.evaluate_only:
        run.checks.append(kept_suspect_check(sum(i.samples for i in run.screen.suspect_intervals)))
    run.checks += _model_errors(run)
    expected = run.samples.expected[run.screen.fit_rows]
    full_scale = run.firmware.full_scale if run.source.log.kind == "counts" else None  # of the firmware file
    run.validity = validity(run.fit, expected, run.prior.matrix, service_loads(
        run.sensor_model, run.payloads, full_scale, expected, run.fit.excitation.lever_m))
    run.identifiability = identifiability(run.fit, run.prior)
    if run.source.log.kind == "counts" and not options.evaluate_only:
        run.firmware_form = quantize(run.fit.beta[:6].T, serial=run.file_serial)
    run.files, run.withheld = outputs.calibration_files(run)
    others = [path for validation in run.validations for path in validation.paths]
    run.inputs = run.hashing.result() + [
        describe_input(path, outputs.input_label(path, [(request.validate_dumper, "validation log ")]))
        for path in dict.fromkeys(others)]


def _side_results(run: InsituRun, figures: bool) -> tuple[dict[str, np.ndarray], object]:
    """The wrench (n x 6, N and N m) of the prior with its offset refitted and of the new
    fit on every row read (samples.parquet's and the report's), then, with `figures`,
    what the report's figures draw of the rows (:func:`.insitu_outputs.figure_data`):
    numpy passes over every row that need only the screen and the fit."""
    predictions = {name: run.samples.predict(run.fit.betas[name]) for name in ("prior_offset", "new")
                   if name in run.fit.shown}
    return predictions, outputs.figure_data(run, predictions) if figures else None


def _open(request: InsituRequest, out_dir: Path) -> InsituRun:
    """Check the request, read the model, payloads, log and prior, and compute the
    expected wrench: everything the screen and the fit need."""
    from ..robot.ft_sensor import require_carried_load

    r, options = request, request.options
    run = InsituRun(request, out_dir)
    run.sensor = request.check()
    given = [Path(p) for p in (r.log_path, r.prior_path, r.payloads_path, r.registers_path, r.ports_path,
                               r.validate_log) if p]
    run.sensor_model = _sensor_model(r, run.sensor)
    run.payloads = read_payloads(r.payloads_path, run.sensor_model)
    require_carried_load(run.sensor_model, run.payloads)
    run.source = _read_source(run, LogInput(r.log_path, r.dumper, r.bag, (r.wrench_topic, r.joint_topic)))
    log = run.source.log
    run.prior, run.firmware = _prior(log, r.prior_path, run.sensor)
    if log.kind == "counts":
        run.board = board_source(run.firmware, r.registers_path)
        run.file_serial, run.serial_from = choose_serial(r.serial, run.board, run.firmware)
    run.samples = _samples(log, run.sensor_model, run.payloads, options)
    # hashed once the expected wrench (two threads) is done, alongside the single-threaded screening
    run.hashing = outputs.hash_in_background([*log.paths, *given], [(r.dumper, ""), (r.validate_dumper,
                                                                                      "validation log ")])
    return run


def _samples(log: InsituLog, sensor_model, payloads, options: InsituOptions) -> Samples:
    """The log as the fit sees it: readings, the expected wrench, temperature, time and
    recordings."""
    import pandas as pd

    from ..robot.ft_sensor import RowPayloads

    codes, labels = pd.factorize(log.payload, use_na_sentinel=False)  # rows by payload label, one hashing pass
    with progress.step("Computing the expected wrench from the model"):
        expected = sensor_model.expected_wrench(log.q_rad, RowPayloads(tuple(payloads[label] for label in labels), codes))
    return Samples(log.readings, expected, log.temperature_c, options.t0_c, log.time_s,
                   recordings(codes, log.time_s, log.recording))


def _model_errors(run: InsituRun) -> list:
    """Before the residual is blamed on the sensor: is it a mass missing beyond it
    (:mod:`calib.insitu.unmodelled`), and is the new calibration one a sensor in service
    could need (:mod:`calib.insitu.plausibility`; not for an evaluation)? Their checks."""
    samples, fit = run.samples, run.fit
    index = rows_used(run.screen.fit_rows)
    temperature = None if samples.temperature_c is None else samples.temperature_c[index]
    residual = predict(samples.readings[index], temperature, samples.t0_c, fit.betas["prior_offset"])
    residual -= samples.expected[index]
    gravity = run.sensor_model.gravity_in_sensor(run.source.log.q_rad[index])
    run.unmodelled = unmodelled_mass(gravity, residual, None if samples.time_s is None else samples.time_s[index],
                                     fit.rms["prior_offset"], fit.rms["new"], run.sensor_model.sensor_frame)
    if fit.evaluate_only:
        return [run.unmodelled.check()]
    run.plausibility = plausibility(fit.betas["new"][:6].T, run.prior.matrix, fit.excitation.lever_m)
    return [run.unmodelled.check(), run.plausibility.check()]


def _validations(run: InsituRun) -> list[Validation]:
    """RMS of the three models on the --validate-window rows and on another log."""
    r, options, source = run.request, run.request.options, run.source
    found = []
    if options.validate_window is not None:
        rows = run.screen.use == HOLDOUT
        name = f"--validate-window {options.validate_window[0]:g}:{options.validate_window[1]:g}"
        if not rows.any():
            raise DataError(f"{name} holds no usable sample of {source.where} (its samples span {_span(source.log)})")
        found.append(evaluate(name, run.samples, rows, run.fit))
    for path, is_dumper in ((r.validate_dumper, True), (r.validate_log, False)):
        if path is None:
            continue
        other = _read_source(run, LogInput(dumper=path) if is_dumper else LogInput(log_path=path))
        if other.log.kind != source.log.kind:
            raise InputFileError(f"{other.where} holds {other.log.kind} readings, the log {source.log.kind}: a "
                                 "validation log must be of the same sensor and kind")
        samples = _samples(other.log, run.sensor_model, run.payloads, options)
        other_screen = screen(other, samples, run.prior.matrix, run.sensor_model,
                              replace(options, validate_window=None, exclude=()))
        found.append(replace(evaluate(f"--validate-{'dumper' if is_dumper else 'log'} {path}", samples,
                                      other_screen.use == TRAIN, run.fit), paths=other.log.paths))
    return found


def _span(log: InsituLog) -> str:
    if log.time_s is None or not len(log.time_s):
        return f"rows 1-{len(log.readings)}, no time_s"
    return f"{float(log.time_s.min()):.3f} to {float(log.time_s.max()):.3f} s"


def _sensor_model(request: InsituRequest, sensor: str):
    from ..robot.ft_sensor import load_ft_sensor
    from .robot_options import parse_gravity

    robot = request.robot
    gravity = parse_gravity(robot.gravity) if robot.gravity is not None else None
    return load_ft_sensor(robot.model, robot.urdf, sensor=sensor, fixed_frame=robot.fixed_frame,
                          gravity=gravity, sensor_frame=robot.sensor_frame)


@dataclass(frozen=True)
class Source:
    """A log as read, with how to name it in messages."""

    log: InsituLog
    where: str


def _read_source(run: "InsituRun", given: "LogInput") -> Source:
    log = _open_log(run, given)
    where = (f"dumper log {given.dumper}" if given.dumper is not None else f"bag {given.bag}" if given.bag is not None
             else f"log file {given.log_path}")
    return Source(_insitu_log(log), where)


@writes_output_folder
def run_simulate_insitu(request: InsituSimulation, *, out_dir: Path, force: bool = False) -> Outcome:
    from ..synth import DumperLogSpec, InsituLogSpec, simulate_dumper_log, simulate_insitu_log

    seed, sensor, fixed_frame = request.seed, request.sensor, request.fixed_frame
    if not 0 <= seed < 2**32:
        raise OptionError("--seed must be a whole number from 0 to 4294967295")
    out_dir = Path(out_dir)
    if request.dumper:
        if not (np.isfinite(request.seconds) and 10 <= request.seconds <= 36000):
            raise OptionError("--seconds must be between 10 and 36000")
        truth = simulate_dumper_log(out_dir, DumperLogSpec(seed=seed, seconds=request.seconds, model_name=request.model,
                                                           sensor=sensor, fixed_frame=fixed_frame))
        write_json(out_dir / "truth.json", {"schema": "calib.simulate-dumper/1", "version": __version__, **truth})
        return Outcome(exit_code=0, lines=(f"a yarpdatadumper folder: {truth['n_ft_samples']} FT samples of {sensor}, "
                                           f"held at {fixed_frame}; the truth in truth.json",),
                       out_dir=out_dir)
    if not 100 <= request.rows <= 10_000_000:
        raise OptionError("--rows must be between 100 and 10000000")
    frame, payload_text, prior, truth = simulate_insitu_log(InsituLogSpec(seed=seed, rows=request.rows,
                                                                          model_name=request.model, side=request.side))
    write_text(out_dir / "log.csv", csv_text(frame))
    write_text(out_dir / "payloads.yaml", payload_text)
    write_text(out_dir / "matrix_PRIOR.txt", format_matrix_txt(prior), newline="\r\n")
    write_json(out_dir / "truth.json", {"schema": "calib.simulate-insitu/1", "version": __version__, **truth})
    return Outcome(exit_code=0, lines=(f"log.csv: {len(frame)} rows, with payloads.yaml and matrix_PRIOR.txt; the truth "
                                       "in truth.json",), out_dir=out_dir)
