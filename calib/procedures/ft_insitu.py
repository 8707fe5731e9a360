"""`calib ft-insitu` and `calib simulate insitu`."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import AXES, AXIS_UNITS, CHANNELS, __version__, progress
from ..checks import Check, exit_code, verdict_line
from ..errors import DataError, InputFileError, OptionError
from ..dynamics import ARM_JOINTS, MEASURED_LIMIT_MARGIN_DEG, SIDES
from ..firmware import (
    board_source,
    check_serial,
    choose_serial,
    firmware_files,
    format_matrix_txt,
    quantize,
    read_firmware_file,
)
from ..insitu import MODEL_TITLES
from ..ft import ADC_MAX, ADC_MIN
from ..io import (
    csv_text,
    describe_input,
    numeric_columns,
    read_table,
    read_yaml,
    row_label,
    shown,
    write_json,
    write_text,
)
from ..wbd import SECONDARY as SECONDARY_GROUP
from ..wbd import SecondaryCalibration, format_secondary
from . import Outcome, command_line, writes_output_folder

SCHEMA = "calib.ft-insitu/1"
NO_PAYLOAD = "none"


@dataclass(frozen=True)
class InsituOptions:
    temperature: bool = False
    lam: float | None = None
    lambda_sweep: bool = False
    folds: int = 5
    evaluate_only: bool = False
    tolerance_n: float | None = None
    tolerance_nm: float | None = None
    t0_c: float = 20.0
    allow_saturated: bool = False
    allow_out_of_range: bool = False
    keep_suspect: bool = False
    exclude: tuple[tuple[float, float], ...] = ()
    validate_window: tuple[float, float] | None = None
    noise_correction: bool = True
    max_gap_s: float = 0.1
    window: tuple[float, float] | None = None

    def validate(self) -> None:
        """Refuse option values before any work."""
        if self.folds != 0 and not 2 <= self.folds <= 50:
            raise OptionError("--folds must be 0 (no cross-validation) or from 2 to 50")
        if self.lam is not None and (not np.isfinite(self.lam) or self.lam < 0):
            raise OptionError("--lambda must be zero or a positive finite number")
        if self.lam is not None and self.lambda_sweep:
            raise OptionError("give --lambda or --lambda-sweep, not both")
        if self.lambda_sweep and self.folds == 0:
            raise OptionError("--lambda-sweep chooses lambda by cross-validation: --folds must be 2 or more")
        for name, value in (("--tolerance-n", self.tolerance_n), ("--tolerance-nm", self.tolerance_nm)):
            if value is not None and not (np.isfinite(value) and value > 0):
                raise OptionError(f"{name} must be a positive finite number")
        if not (np.isfinite(self.t0_c) and -100 <= self.t0_c <= 200):
            raise OptionError("--t0 must be a temperature between -100 and 200 C")
        if not (np.isfinite(self.max_gap_s) and self.max_gap_s > 0):
            raise OptionError("--max-gap-s must be a positive number of seconds")


def read_payloads(path: Path | None, load) -> dict[str, list]:
    """Payload file: label -> {mass_kg, frame, com_m}; returns label -> point masses."""
    payloads: dict[str, list] = {NO_PAYLOAD: []}
    if path is None:
        return payloads
    document = read_yaml(Path(path), "payloads")
    if not isinstance(document, dict) or not document:
        raise InputFileError(f"payloads file {path}: expected a mapping label -> {{mass_kg, frame, com_m}}")
    for label, spec in document.items():
        label = shown(str(label).strip())
        if label == NO_PAYLOAD:
            raise InputFileError(f"payloads file {path}: '{NO_PAYLOAD}' is the label of the rows without a payload; "
                                 "name the payload otherwise")
        if not isinstance(spec, dict):
            raise InputFileError(f"payloads file {path}, payload {label}: expected mass_kg, frame and com_m")
        unknown = sorted(str(k) for k in spec if k not in ("mass_kg", "frame", "com_m"))
        if unknown:
            raise InputFileError(f"payloads file {path}, payload {label}: unknown key '{shown(unknown[0])}'; the keys "
                                 "are mass_kg, frame, com_m")
        mass = spec.get("mass_kg")
        if isinstance(mass, bool) or not isinstance(mass, (int, float)) or not 0 < mass <= 1000:
            raise InputFileError(f"payloads file {path}, payload {label}: 'mass_kg' must be a positive number (kg, at "
                                 "most 1000)")
        frame = spec.get("frame")
        if not isinstance(frame, str):
            raise InputFileError(f"payloads file {path}, payload {label}: 'frame' must name a URDF frame")
        com = spec.get("com_m", [0.0, 0.0, 0.0])
        try:
            com = np.asarray(com, dtype=float)
        except (TypeError, ValueError):
            com = np.array([])
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise InputFileError(f"payloads file {path}, payload {label}: 'com_m' must be three numbers (m)")
        try:
            payloads[label] = [load.point_mass_in_frame(frame, float(mass), com)]
        except InputFileError as exc:
            raise InputFileError(f"payloads file {path}, payload {label}: {exc}") from None
    return payloads


@dataclass
class InsituLog:
    """Aligned rows of one log: postures (rad, the sensor model's joints), six readings
    (raw counts, or wrenches already multiplied by the board's matrix), optional
    temperature, payload labels, time, recordings and what was dropped on reading."""

    q_rad: np.ndarray
    readings: np.ndarray
    kind: str  # "counts" or "wrench"
    temperature_c: np.ndarray | None
    payload: np.ndarray
    time_s: np.ndarray | None
    recording: np.ndarray | None = None
    dropped: dict = field(default_factory=dict)
    paths: tuple = ()
    lost: object = None  # dumper: the AlignedLog whose dropped_* are the samples left out on reading


def _posture_columns(frame, path: Path, sensor_model, side: str) -> np.ndarray:
    """q_<joint> (URDF name) for every joint the sensor model needs; the --side arm's
    joints may also be given by their short names (q_shoulder_pitch)."""
    prefix = f"{SIDES[side]}_"
    columns = []
    for joint in sensor_model.joints:
        names = [f"q_{joint}"]
        if joint.startswith(prefix) and joint[len(prefix):] in ARM_JOINTS:
            names.append(f"q_{joint[len(prefix):]}")
        found = next((n for n in names if n in frame.columns), None)
        if found is None:
            raise InputFileError(
                f"log file {path}: missing column {names[0]} (degrees): joint {joint} is needed for the "
                f"{sensor_model.sensor} reading with the robot held at {sensor_model.fixed_frame}; write 0 if it did "
                "not move")
        columns.append(found)
    return sensor_model.to_si(numeric_columns(frame, path, "log", columns))  # deg (m for a prismatic joint)


def read_log(path: Path, sensor_model, side: str, payloads: dict[str, list], options: InsituOptions) -> InsituLog:
    """A CSV/Parquet log: q_<joint> (deg), ch0..ch5 (counts) or fx..tz (wrench), optional
    temperature_c, payload, time_s."""
    frame = read_table(path, "log", [], text_columns=["payload"])
    has_counts = all(c in frame.columns for c in CHANNELS)
    has_wrench = all(a in frame.columns for a in AXES)
    for names in (CHANNELS, AXES):
        partial = [c for c in names if c not in frame.columns]
        if 0 < len(partial) < 6 and not (has_counts or has_wrench):
            raise InputFileError(f"log file {path}: missing column(s) {', '.join(partial)}; the readings are "
                                 f"{', '.join(names)}")
    if has_counts == has_wrench:
        raise InputFileError(f"log file {path}: give either the raw channels ch0..ch5 or the wrench fx..tz "
                             f"({'both' if has_counts else 'neither'} found)")
    if options.temperature and "temperature_c" not in frame.columns:
        raise InputFileError(f"log file {path}: missing column(s) temperature_c, which --temperature needs")
    q_rad = _posture_columns(frame, path, sensor_model, side)
    if has_counts:
        readings = numeric_columns(frame, path, "log", CHANNELS)
        outside = (readings < ADC_MIN) | (readings > ADC_MAX)
        if outside.any():
            row, col = (int(v[0]) for v in np.nonzero(outside))
            raise InputFileError(f"log file {path}, {row_label(path, row)}, column {CHANNELS[col]}: "
                                 f"{readings[row, col]:g} is not a signed 16-bit ADC count")
        if not options.allow_saturated:
            rails = (readings <= ADC_MIN) | (readings >= ADC_MAX)
            if rails.any():
                rows, cols = np.nonzero(rails)
                listed = ", ".join(f"{row_label(path, int(r))} {CHANNELS[c]}" for r, c in zip(rows[:4], cols[:4]))
                more = f" and {len(rows) - 4} more" if len(rows) > 4 else ""
                raise DataError(f"log file {path}: saturated samples at {ADC_MIN} or {ADC_MAX}: {listed}{more}; "
                                "pass --allow-saturated to use them anyway")
    else:
        readings = numeric_columns(frame, path, "log", AXES)
    temperature = numeric_columns(frame, path, "log", ["temperature_c"])[:, 0] if options.temperature else None
    time_s = numeric_columns(frame, path, "log", ["time_s"])[:, 0] if "time_s" in frame.columns else None
    if "payload" in frame.columns:
        labels = frame["payload"].astype(str).to_numpy()
        unknown = np.flatnonzero(~np.isin(labels, list(payloads)))
        if unknown.size:
            row = int(unknown[0])
            known = ", ".join(sorted(payloads))
            raise InputFileError(f"log file {path}, {row_label(path, row)}, column payload: unknown payload "
                                 f"'{shown(labels[row])}'; define it in --payloads (known: {shown(known)})")
    else:
        labels = np.full(len(frame), NO_PAYLOAD, dtype=object)
    return InsituLog(q_rad=q_rad, readings=readings, kind="counts" if has_counts else "wrench",
                     temperature_c=temperature, payload=labels, time_s=time_s, paths=(Path(path),))


def read_dumper_log(root: Path, sensor_model, ports_path: Path | None, options: InsituOptions) -> InsituLog:
    """A yarpdatadumper folder: the sensor's analog:o (wrenches) and the state ports of
    the parts holding the joints the model needs, aligned to the FT samples."""
    from ..dumper import read_dumper, read_port_map

    if options.temperature:
        raise OptionError("--temperature needs a temperature for every sample; a dumper log's FT port has none "
                          "(use a CSV log with temperature_c)")
    aligned = read_dumper(root, sensor_model.sensor, sensor_model.joints, read_port_map(ports_path),
                          max_gap_s=options.max_gap_s, window=options.window)
    return InsituLog(q_rad=np.deg2rad(aligned.q_deg), readings=aligned.readings, kind="wrench", temperature_c=None,
                     payload=np.full(len(aligned.readings), NO_PAYLOAD, dtype=object), time_s=aligned.time_s,
                     recording=aligned.recording, dropped=aligned.dropped, lost=aligned,
                     paths=tuple(Path(p) for p in aligned.ports) + ((Path(ports_path),) if ports_path else ()))


def read_bag_log(bag: Path, sensor_model, wrench_topic: str | None, joint_topic: str | None,
                 options: InsituOptions) -> InsituLog:
    """A ROS 2 bag: the WrenchStamped readings, and the JointState positions (matched by
    name; rad, m) interpolated to the wrench stamps; stale samples and gaps dropped as for
    the dumper (:func:`calib.dumper.align`)."""
    from ..dumper import Stream, align
    from ..rosbag import read_bag

    if options.temperature:
        raise OptionError("--temperature needs a temperature for every sample; a bag's WrenchStamped has none "
                          "(use a CSV log with temperature_c)")
    log = read_bag(Path(bag), wrench_topic=wrench_topic, joint_topic=joint_topic, joints=sensor_model.joints,
                   joint_fields=("position",))
    q_user = sensor_model.from_si(log.joints.position)
    files = tuple(sorted(p for p in log.path.iterdir() if p.suffix in (".yaml", ".db3", ".mcap")))
    ft = Stream(path=log.path / log.wrench.topic.strip("/"), time_s=log.wrench.time_s, values=log.wrench.wrench)
    joints = Stream(path=log.path / log.joints.topic.strip("/"), time_s=log.joints.time_s, values=q_user)
    aligned = align(ft, {"joint_states": joints}, {j: ("joint_states", k) for k, j in enumerate(sensor_model.joints)},
                    max_gap_s=options.max_gap_s, window=options.window)
    return InsituLog(q_rad=sensor_model.to_si(aligned.q_deg), readings=aligned.readings, kind="wrench",
                     temperature_c=None, payload=np.full(len(aligned.readings), NO_PAYLOAD, dtype=object),
                     time_s=aligned.time_s, recording=aligned.recording, dropped=aligned.dropped, paths=files,
                     lost=aligned)


def _per_axis(values) -> dict[str, float]:
    return {axis: float(v) for axis, v in zip(AXES, values)}


@dataclass(frozen=True)
class Prior:
    """What the fit is regularised towards, and how the prior as given is evaluated."""

    matrix: np.ndarray
    offset_term: np.ndarray  # b of f = C v + b
    temperature: np.ndarray | None
    description: str
    firmware: object | None = None


def _prior(log: InsituLog, prior_path: Path | None, sensor: str) -> Prior:
    from ..wbd import read_secondary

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
                                                   else "; offset zero (a matrix_<SN>.txt has no tare)"),
                     firmware)
    if prior_path is None:
        return Prior(np.eye(6), np.zeros(6), None, "identity secondary matrix, zero offset")
    if Path(prior_path).suffix.lower() != ".xml":
        raise OptionError("wrench readings (fx..tz, a dumper analog:o) are calibrated by wholeBodyDynamics' secondary "
                          "matrix; --prior must be its wholeBodyDynamics XML configuration (or none: the identity)")
    secondary = read_secondary(Path(prior_path), sensor)
    return Prior(secondary.matrix, -secondary.offset, secondary.temperature_coefficients,
                 f"{SECONDARY_GROUP} of {Path(prior_path).name}")


USE_NAMES = ("train", "holdout", "excluded")
TRAIN, HOLDOUT, EXCLUDED = 0, 1, 2
REASONS = ("", "joint past its URDF limits", "excluded by hand", "suspect: residual shifted")
PAST_LIMIT, BY_HAND, SUSPECT = 1, 2, 3
BEATS_TOLERANCE = 0.01  # "beats prior + offset": not worse by more than 1 % (a right prior ties with its refit)
YARDSTICK_GAIN = 0.25  # --evaluate-only: a fresh calibration may improve the prior + offset by at most 25 %
NOISE_FLOOR_FACTOR = 2.0  # ... or the prior + offset's error may be up to twice the readings' noise through it
SHOWN_INTERVALS = 5


@dataclass(frozen=True)
class Screen:
    """What each row of the log is used for, and why rows are left out."""

    use: np.ndarray  # per row: TRAIN, HOLDOUT (--validate-window) or EXCLUDED
    reason: np.ndarray  # per row: index into REASONS (0: not excluded)
    recording: np.ndarray
    excursions: tuple  # JointExcursion per joint past its limits
    excluded_intervals: tuple  # Interval: joints past limits (unless --allow-out-of-range) and --exclude
    suspect_intervals: tuple  # Interval: residual shifts (excluded unless --keep-suspect)
    notes: tuple[str, ...]

    @property
    def fit_rows(self) -> np.ndarray:
        return self.use == TRAIN


@dataclass(frozen=True)
class InsituFit:
    """The three models of the log and how well each explains it."""

    betas: dict  # prior, prior_offset, new: (p x 6) rows C^T, b, [k]
    lam: float | None
    lambda_curve: list
    rms: dict  # per model: cross-validated RMS per axis (prior: over the fit rows)
    judged_on: str  # "cross-validated" or "in-sample"
    equations: object  # NormalEquations of every fit row
    scale: np.ndarray
    noise: np.ndarray
    noise_var: np.ndarray | None
    folds: int
    excitation: object


@dataclass(frozen=True)
class Validation:
    """RMS of each model on motions left out of the fit."""

    name: str
    rows: int
    rms: dict
    paths: tuple = ()  # the files of another log, for the inputs' checksums

    def summary(self) -> dict:
        return {"name": self.name, "rows": self.rows, "rms": {m: _per_axis(v) for m, v in self.rms.items()}}


@writes_output_folder
def run_ft_insitu(
    log_path: Path | None = None,
    prior_path: Path | None = None,
    *,
    dumper: Path | None = None,
    ports_path: Path | None = None,
    sensor: str | None = None,
    fixed_frame: str = "root_link",
    model: str | None = None,
    urdf: Path | None = None,
    side: str = "right",
    gravity: str | None = None,
    payloads_path: Path | None = None,
    options: InsituOptions = InsituOptions(),
    serial: str | None = None,
    registers_path: Path | None = None,
    validate_dumper: Path | None = None,
    validate_log: Path | None = None,
    out_dir: Path = Path("reports/ft-insitu"),
    write_report: bool = True,
    write_firmware_on_fail: bool = False,
    sensor_frame: str | None = None,
    bag: Path | None = None,
    wrench_topic: str | None = None,
    joint_topic: str | None = None,
) -> Outcome:
    """Calibrate (or, with evaluate_only, validate) a mounted FT sensor from a log.
    `sensor_frame`: a sensor declared by a link or joint of any URDF instead of `sensor`."""
    from ..dynamics import require_carried_load

    out_dir = Path(out_dir)
    sensor = _check_request(log_path, dumper, bag, model, urdf, side, serial, sensor, sensor_frame, options)
    given = [Path(p) for p in (log_path, prior_path, payloads_path, registers_path, ports_path, validate_log) if p]
    sensor_model = _sensor_model(model, urdf, sensor, fixed_frame, gravity, sensor_frame)
    payloads = read_payloads(payloads_path, sensor_model)
    require_carried_load(sensor_model, payloads)
    source = _read_source(log_path, dumper, bag, (wrench_topic, joint_topic), ports_path, sensor_model, side, payloads,
                          options)
    hashing = _hash_in_background([*source.log.paths, *given], [(dumper, ""), (validate_dumper, "validation log ")])
    prior = _prior(source.log, prior_path, sensor)
    board = board_source(prior.firmware, registers_path) if source.log.kind == "counts" else None
    file_serial, serial_from = (choose_serial(serial, board, prior.firmware) if source.log.kind == "counts"
                                else (None, None))
    expected = _expected_wrench(sensor_model, source.log, payloads)
    screen = _screen(source, expected, prior, sensor_model, options)
    fit = _fit(source.log, expected, screen, prior, options)
    validations = _validations(source, expected, screen, fit, prior, sensor_model, payloads, options,
                               validate_dumper, validate_log, ports_path, side)
    checks = _checks(fit, validations, prior, options)
    probes = _validity(expected, screen, fit, prior, options)
    files, withheld = _calibration_files(source.log, sensor, fit, checks, probes, options, board, file_serial,
                                         write_firmware_on_fail)
    others = [path for validation in validations for path in validation.paths]
    inputs = hashing.result() + [describe_input(path, _label(path, [(validate_dumper, "validation log ")]))
                                 for path in dict.fromkeys(others)]
    document = _result_document(source, sensor_model, sensor, fixed_frame, prior, expected, screen, fit, validations,
                                checks, probes, files, withheld, file_serial, options, inputs)
    document["parameters"]["serial_from"] = serial_from
    predictions = {name: _predict(source.log, fit.betas[name], options.t0_c)
                   for name in ("prior_offset", "new") if not (options.evaluate_only and name == "new")}
    _write_outputs(out_dir, document, files, source.log, expected, screen, fit, predictions, options)
    report = _report(out_dir, source, sensor_model, sensor, fixed_frame, prior, expected, screen, fit, predictions,
                     checks, probes, document, inputs, files, withheld, options) if write_report else None
    return _outcome(out_dir, report, source, sensor_model, sensor, fixed_frame, prior, screen, fit, validations,
                    checks, probes, files, [*withheld, *([serial_from] if serial_from else [])], options)


# ---------------------------------------------------------------------------------------
# the steps


def _check_request(log_path, dumper, bag, model, urdf, side, serial, sensor, sensor_frame,
                   options: InsituOptions) -> str:
    """Refuse contradictory or missing options before any work; returns the sensor name."""
    from ..dynamics import available_models

    options.validate()
    if sum(x is not None for x in (log_path, dumper, bag)) != 1:
        raise OptionError("give one input: a log file (CSV/Parquet), --dumper DIR or --bag DIR")
    if (dumper is not None or bag is not None) and model is None and urdf is None:
        raise OptionError(f"--{'dumper' if dumper is not None else 'bag'} needs the robot's model: pass --model NAME "
                          f"(icub-models: {', '.join(available_models())}) or --urdf FILE")
    if sensor_frame is not None and sensor is not None:
        raise OptionError("give either --sensor (a URDF <sensor> tag) or --sensor-frame (a link or joint), not both")
    if side not in SIDES:
        raise OptionError(f"--side must be right or left, not '{shown(side)}'")
    if serial is not None:
        check_serial(serial)
    return sensor_frame or sensor or f"{SIDES[side]}_arm_ft"


def _sensor_model(model, urdf, sensor, fixed_frame, gravity, sensor_frame):
    from ..dynamics import load_ft_sensor, parse_gravity

    return load_ft_sensor(model, urdf, sensor=sensor, fixed_frame=fixed_frame,
                          gravity=parse_gravity(gravity) if gravity is not None else None, sensor_frame=sensor_frame)


@dataclass(frozen=True)
class Source:
    """A log as read, with how to name it in messages."""

    log: InsituLog
    where: str


def _read_source(log_path, dumper, bag, topics, ports_path, sensor_model, side, payloads, options) -> Source:
    if dumper is not None:
        return Source(read_dumper_log(Path(dumper), sensor_model, ports_path, options), f"dumper log {dumper}")
    if bag is not None:
        return Source(read_bag_log(Path(bag), sensor_model, *topics, options), f"bag {bag}")
    return Source(read_log(Path(log_path), sensor_model, side, payloads, options), f"log file {log_path}")


def _expected_wrench(sensor_model, log: InsituLog, payloads) -> np.ndarray:
    row_masses = [payloads[label] for label in log.payload]
    with progress.step("Computing the expected wrench from the model"):
        return sensor_model.expected_wrench(log.q_rad, row_masses)


def _recordings(log: InsituLog) -> np.ndarray:
    from ..insitu import recordings

    return recordings(log.payload, log.time_s, log.recording)


def _screen(source: Source, expected, prior: Prior, sensor_model, options: InsituOptions) -> Screen:
    """Rows past the joint limits, excluded by hand, in the validate window, and the
    suspect stretches where the residual shifts (each excluded unless kept by option;
    the first and the last with screening.GUARD_S on each side: the transients)."""
    from .. import screening

    log = source.log
    n = len(log.readings)
    evidence, outside, excursions = screening.joint_angles(sensor_model.joints, sensor_model.lower_rad,
                                                           sensor_model.upper_rad, log.q_rad, log.time_s,
                                                           MEASURED_LIMIT_MARGIN_DEG)
    if evidence:
        raise DataError(f"{source.where}: {evidence}")
    _refuse_constant(log, expected, source.where, sensor_model)
    use = np.full(n, TRAIN, dtype=np.int8)
    reason = np.zeros(n, dtype=np.int8)
    excluded = []
    if not options.allow_out_of_range:
        for excursion in excursions:
            excluded.extend(excursion.intervals)
        _exclude(use, reason, screening.pad(outside, log.time_s), PAST_LIMIT)
    manual, by_hand = screening.manual_exclusions(log.time_s, options.exclude, source.where)
    excluded.extend(by_hand)
    _exclude(use, reason, manual, BY_HAND)
    if options.validate_window is not None:
        start, end = options.validate_window
        if log.time_s is None:
            raise OptionError(f"--validate-window needs times: {source.where} has no time_s column")
        window = (log.time_s >= start) & (log.time_s <= end) & (use == TRAIN)
        use[window] = HOLDOUT
    recording = _recordings(log)
    shifts = _suspects(log, expected, use, recording, prior, options)
    if not options.keep_suspect:
        _exclude(use, reason, screening.pad(shifts.mask, log.time_s), SUSPECT)
    if not (use == TRAIN).any():
        raise DataError(f"{source.where}: every sample is excluded ({_count_reasons(reason)}); pass "
                        "--allow-out-of-range or --keep-suspect to use them, narrow --exclude, or record the sensor "
                        "within the model")
    notes = list(shifts.notes)
    if excursions and options.allow_out_of_range:
        notes.append("samples past the URDF joint limits are kept in the fit (--allow-out-of-range)")
    return Screen(use, reason, recording, tuple(excursions), tuple(excluded), tuple(shifts.stretches), tuple(notes))


def _refuse_constant(log: InsituLog, expected, where: str, sensor_model) -> None:
    if (float(np.ptp(expected, axis=0).max()) == 0 and sensor_model.total_mass_kg == 0
            and np.all(log.payload == NO_PAYLOAD)):
        raise DataError(f"{where}: the expected wrench is zero on every row: nothing with mass lies beyond "
                        f"{sensor_model.sensor} in the model, and the log names no payload (a bag or a dumper log "
                        "carries no payload column); identify the tool with calib payload, or give a CSV log with "
                        "a payload column and --payloads")
    if float(np.ptp(expected, axis=0).max()) == 0 or float(np.ptp(log.readings, axis=0).max()) == 0:
        still = "postures" if float(np.ptp(expected, axis=0).max()) == 0 else "readings"
        raise DataError(f"{where}: the log's {still} never change over its {len(log.readings)} rows: it cannot "
                        "calibrate anything; record the robot moving through different postures")


def _exclude(use: np.ndarray, reason: np.ndarray, mask: np.ndarray, why: int) -> None:
    fresh = mask & (use != EXCLUDED)
    use[fresh] = EXCLUDED
    reason[fresh] = why


def _count_reasons(reason: np.ndarray) -> str:
    counts = np.bincount(reason, minlength=len(REASONS))
    return ", ".join(f"{c} {name}" for name, c in zip(REASONS[1:], counts[1:]) if c) or "none"


SUSPECT_ITERATIONS = 4


def _suspects(log: InsituLog, expected, use, recording, prior: Prior, options: InsituOptions):
    """Suspect stretches: a robust provisional fit (see :func:`calib.insitu.robust_fit`),
    refitted without the stretches between opposite steps of its residual (what a long
    contact that bent even that fit leaves, :func:`calib.screening.step_stretches`);
    then the stretches where the residual of that fit stays shifted
    (:func:`calib.screening.detect_shifts`), refitted without them until the set no
    longer changes."""
    from .. import insitu, screening

    candidates = use != EXCLUDED
    fit_rows = use == TRAIN
    empty = screening.Shifts(np.zeros(len(use), bool), (), np.zeros(6), 0)
    if fit_rows.sum() < 8:
        return empty
    scale = insitu.column_scale(log.readings, log.temperature_c, options.t0_c)
    with progress.step("Looking for stretches the model cannot explain"):
        equations = insitu.accumulate(log.readings, log.temperature_c, options.t0_c, expected, fit_rows, scale)
        tiny = 1e-6 * equations.n * float(np.mean(scale[:6] ** 2))
        start = insitu.solve(equations, prior.matrix, 0.0, offset_only=True)
        if log.temperature_c is not None and start.shape[0] > 7:
            start[7] = 0.0
        beta = insitu.robust_fit(log.readings, log.temperature_c, options.t0_c, expected, fit_rows, scale,
                                 prior.matrix, start, tiny)
        residual = expected - _predict(log, beta, options.t0_c)
        stepped = screening.step_stretches(residual, log.time_s, recording, candidates)
        if stepped.any():
            rows = fit_rows & ~stepped
            beta = insitu.solve(insitu.accumulate(log.readings, log.temperature_c, options.t0_c, expected, rows,
                                                  scale), prior.matrix, tiny)
        suspect = None
        for _ in range(SUSPECT_ITERATIONS):
            residual = expected - _predict(log, beta, options.t0_c)
            shifts = screening.detect_shifts(residual, log.time_s, recording, candidates)
            if (suspect is not None and np.array_equal(shifts.mask, suspect)) or (
                    suspect is None and not stepped.any() and not shifts.mask.any()):
                break  # stable, or a clean log whose robust fit is already the least-squares one
            suspect = shifts.mask
            rows = fit_rows & ~suspect
            if rows.sum() < 8:
                break
            try:
                beta = insitu.solve(insitu.accumulate(log.readings, log.temperature_c, options.t0_c, expected, rows,
                                                      scale), prior.matrix, tiny)
            except np.linalg.LinAlgError:
                break
    return shifts


def _fit(log: InsituLog, expected, screen: Screen, prior: Prior, options: InsituOptions) -> InsituFit:
    """The prior as given, the prior with its offset refitted and the new calibration,
    judged by blocked cross-validation over the whole log (in-sample with --folds 0)."""
    from .. import insitu

    rows = screen.fit_rows
    insitu.check_rows(int(rows.sum()), options.temperature)
    scale = insitu.column_scale(log.readings, log.temperature_c, options.t0_c)
    equations = insitu.accumulate(log.readings, log.temperature_c, options.t0_c, expected, rows, scale)
    noise = insitu.noise_counts(log.readings[rows], screen.recording[rows])
    noise_var = noise**2 if options.noise_correction else None
    p = len(scale)
    betas = {"prior": insitu.prior_coefficients(prior.matrix, prior.offset_term, p, prior.temperature),
             "prior_offset": insitu.solve(equations, prior.matrix, 0.0, offset_only=True)}
    folds = None
    if options.folds >= 2 and rows.sum() >= 20 * options.folds:
        folds = insitu.blocked_folds(log.readings, log.temperature_c, options.t0_c, expected, rows, scale,
                                     options.folds, buffer_rows=_buffer_rows(log, rows))

    def fitter(lam):
        return lambda train: insitu.solve(train, prior.matrix, lam, noise_var_counts=noise_var)

    lam, curve = _choose_lambda(folds, equations, scale, fitter, options)
    try:
        betas["new"] = insitu.solve(equations, prior.matrix, lam, noise_var_counts=noise_var)
    except np.linalg.LinAlgError:
        raise DataError("the log does not determine the matrix and lambda = 0 leaves it singular; "
                        "pass --lambda > 0 or --lambda-sweep so that the prior fills the gaps") from None
    rms = {"prior": equations.rms(betas["prior"])}
    if folds is not None:
        offset_fit = lambda train: insitu.solve(train, prior.matrix, 0.0, offset_only=True)  # noqa: E731
        rms["prior_offset"] = np.sqrt(insitu.cross_validated_sse(folds, offset_fit) / equations.n)
        rms["new"] = np.sqrt(insitu.cross_validated_sse(folds, fitter(lam)) / equations.n)
    else:
        rms["prior_offset"], rms["new"] = equations.rms(betas["prior_offset"]), equations.rms(betas["new"])
    return InsituFit(betas, lam, curve, rms, "cross-validated" if folds is not None else "in-sample", equations,
                     scale, noise, noise_var, folds.n_folds if folds is not None else 0,
                     insitu.excitation(expected[rows]))


def _buffer_rows(log: InsituLog, rows) -> int:
    """Rows in BLOCK_BUFFER_S at the log's sample rate (50 without time)."""
    if log.time_s is None:
        return 50
    steps = np.diff(log.time_s[rows])
    steps = steps[steps > 0]
    return int(np.clip(round(BLOCK_BUFFER_S / float(np.median(steps))), 1, 10_000)) if steps.size else 50


BLOCK_BUFFER_S = 0.5


def _choose_lambda(folds, equations, scale, fitter, options: InsituOptions) -> tuple[float, list]:
    """--lambda as given; else the lambda of the smallest cross-validated error (among
    scores within 1e-9 of it, the smallest lambda: the one that leans least on the
    prior); 0 without folds."""
    from .. import insitu

    if options.lam is not None or folds is None:
        return (options.lam if options.lam is not None else 0.0), []
    reference = equations.n * float(np.mean(scale[:6] ** 2))
    grid = [0.0] + list(reference * np.logspace(-8, 2, 21))
    sse = {}
    for candidate in progress.track(grid, "Choosing lambda by cross-validation"):
        values = insitu.cross_validated_sse(folds, fitter(candidate))
        if np.all(np.isfinite(values)):
            sse[candidate] = values
    if not sse:
        raise DataError("the log does not determine the matrix at any lambda; record more postures")
    baseline = np.maximum(np.min(np.array(list(sse.values())), axis=0), 1e-300)
    curve = [(candidate, float(np.mean(values / baseline))) for candidate, values in sse.items()]
    best = min(score for _, score in curve)
    return min(lam for lam, score in curve if score <= best * (1 + 1e-9)), curve


def _validations(source: Source, expected, screen: Screen, fit: InsituFit, prior: Prior, sensor_model, payloads,
                 options: InsituOptions, validate_dumper, validate_log, ports_path, side) -> list[Validation]:
    """RMS of the three models on the --validate-window rows and on another log."""
    found = []
    if options.validate_window is not None:
        rows = screen.use == HOLDOUT
        if not rows.any():
            raise DataError(f"--validate-window {options.validate_window[0]:g}:{options.validate_window[1]:g} holds no "
                            f"usable sample of {source.where} (its samples span {_span(source.log)})")
        found.append(_evaluate(f"--validate-window {options.validate_window[0]:g}:{options.validate_window[1]:g}",
                               source.log, expected, rows, fit, options))
    for path, is_dumper in ((validate_dumper, True), (validate_log, False)):
        if path is None:
            continue
        other = _read_source(None if is_dumper else path, path if is_dumper else None, None, (None, None), ports_path,
                             sensor_model, side, payloads, options)
        if other.log.kind != source.log.kind:
            raise InputFileError(f"{other.where} holds {other.log.kind} readings, the log {source.log.kind}: a "
                                 "validation log must be of the same sensor and kind")
        other_expected = _expected_wrench(sensor_model, other.log, payloads)
        other_options = replace(options, validate_window=None, exclude=())
        other_screen = _screen(other, other_expected, prior, sensor_model, other_options)
        found.append(replace(_evaluate(f"--validate-{'dumper' if is_dumper else 'log'} {path}", other.log,
                                       other_expected, other_screen.use == TRAIN, fit, options), paths=other.log.paths))
    return found


def _span(log: InsituLog) -> str:
    if log.time_s is None or not len(log.time_s):
        return f"rows 1-{len(log.readings)}, no time_s"
    return f"{float(log.time_s.min()):.3f} to {float(log.time_s.max()):.3f} s"


def _evaluate(name, log: InsituLog, expected, rows, fit: InsituFit, options) -> Validation:
    from .. import insitu

    equations = insitu.accumulate(log.readings, log.temperature_c, options.t0_c, expected, rows, fit.scale)
    return Validation(name, int(rows.sum()), {model: equations.rms(beta) for model, beta in fit.betas.items()})


def _checks(fit: InsituFit, validations: list[Validation], prior: Prior, options: InsituOptions) -> list[Check]:
    """The verdict. A calibration passes when it beats prior + offset on every axis
    (cross-validated, and on every validation); --evaluate-only passes a prior that a
    fresh calibration would improve by at most 25 % on any axis, or whose error is within
    twice the readings' own noise through the prior (a fresh fit "improves" an axis the
    log never loads by ignoring its noisy reading); --tolerance-n/-nm add absolute limits
    on the judged model."""
    judged = "prior_offset" if options.evaluate_only else "new"
    noise_floor = np.sqrt((np.asarray(prior.matrix) ** 2) @ (np.asarray(fit.noise) ** 2))
    checks = []
    for where, rms in [(fit.judged_on, fit.rms)] + [(v.name, v.rms) for v in validations]:
        for k, axis in enumerate(AXES):
            new, reference = float(rms["new"][k]), float(rms["prior_offset"][k])
            if options.evaluate_only:
                limit = float(max(new * (1 + YARDSTICK_GAIN), NOISE_FLOOR_FACTOR * noise_floor[k]))
                checks.append(Check(f"prior + refitted offset RMS {axis} ({where}) against a fresh calibration", reference,
                                    limit, AXIS_UNITS[k], bool(reference <= limit),
                                    f"a fresh in-situ calibration gives {new:.4g}, the readings' noise through the "
                                    f"prior {noise_floor[k]:.3g}; limit = the larger of {1 + YARDSTICK_GAIN:g} x the "
                                    f"first and {NOISE_FLOOR_FACTOR:g} x the second"))
            else:
                checks.append(Check(f"new fit RMS {axis} ({where}) against prior + refitted offset", new,
                                    float(reference * (1 + BEATS_TOLERANCE)), AXIS_UNITS[k],
                                    bool(new <= reference * (1 + BEATS_TOLERANCE)),
                                    f"prior + refitted offset {reference:.4g}, prior as given {float(rms['prior'][k]):.4g}"))
    for k, axis in enumerate(AXES):
        limit = options.tolerance_n if k < 3 else options.tolerance_nm
        if limit is not None:
            value = float(fit.rms[judged][k])
            checks.append(Check(f"{MODEL_TITLES[judged]} RMS {axis} ({fit.judged_on})", value, float(limit),
                                AXIS_UNITS[k], bool(value <= limit), "--tolerance-n / --tolerance-nm"))
    return checks


def _validity(expected, screen: Screen, fit: InsituFit, prior: Prior, options):
    from .. import insitu

    if options.evaluate_only:
        return []
    return insitu.validity_probes(expected[screen.fit_rows], fit.betas["new"], prior.matrix, fit.equations,
                                  fit.noise_var, fit.excitation)


VALIDITY_ADVICE = ("the calibration holds for loads like those in the log; check it before use under other loads "
                   "(a leg in stance carries many times the free leg's weight)")
FAILED_NOTE = "FAILED_CHECKS.txt"


def _calibration_files(log, sensor, fit: InsituFit, checks, probes, options, board, file_serial,
                       write_firmware_on_fail) -> tuple[dict, list[str]]:
    """The files to flash (counts) or load (wholeBodyDynamics XML), under the rules of
    ft-matrix; a file written despite a failed check says so (an XML comment, or
    FAILED_CHECKS.txt beside firmware files, whose format has no comments)."""
    failed = [c.name for c in checks if not c.passed]
    if options.evaluate_only:
        return {}, []
    withhold = ("a validation check failed (pass --write-firmware-on-fail to write them anyway)"
                if failed and not write_firmware_on_fail else None)
    beta = fit.betas["new"]
    files: dict[str, tuple[str, str]] = {}
    withheld: list[str] = []
    warnings = [p.warning for p in probes if p.warning]
    if log.kind == "counts":
        written = firmware_files(quantize(beta[:6].T, serial=file_serial), file_serial, board, withhold)
        files.update(written.files)
        withheld.extend(written.withheld)
        if failed and files:
            files[FAILED_NOTE] = ("These calibration files were written with --write-firmware-on-fail although "
                                  "these checks failed:\n" + "".join(f"- {name}\n" for name in failed), "\n")
        return files, withheld
    name = f"wholebodydynamics_{sensor}.xml"
    if withhold:
        return {}, [f"{name} not written: {withhold}"]
    comments = [f"calib {__version__} ft-insitu: secondary calibration of {sensor}, f = C2 f_board - o + k (T - T0)"]
    if failed:
        comments.append(f"WRITTEN DESPITE FAILED CHECKS (option write-firmware-on-fail): {'; '.join(failed)}")
    comments += [f"VALIDITY WARNING: {w}; {VALIDITY_ADVICE}" for w in warnings]
    calibration = SecondaryCalibration(
        matrix=beta[:6].T, offset=-beta[6],
        temperature_coefficients=np.array(beta[7]) if options.temperature else None,
        t0_c=options.t0_c if options.temperature else None)
    files[name] = (format_secondary(sensor, calibration, comments), "\n")
    return files, withheld


def _result_offset(log: InsituLog, beta) -> tuple[np.ndarray, str]:
    from ..insitu import offset_counts

    if log.kind == "counts":
        return offset_counts(beta), "raw-count offset o of f = C (v - o)"
    return -beta[6], "FT_OFFSET o that wholeBodyDynamics subtracts: f = C2 f_board - o + k (T - T0)"


def _identifiability(fit: InsituFit, prior: Prior, options) -> str:
    """Which wrench directions the log barely excites and, for each, how much the new
    calibration moved along it: "leans on the prior" only when it did not move."""
    from ..insitu import PROBE_CHANGE_SHARE, PROBE_Z, weak_direction_moves

    excitation = fit.excitation
    lever = f"tx/L..tz/L are torques divided by the log's lever arm L = {excitation.lever_m:.3g} m"
    if excitation.identifiable:
        return "the log excites every wrench direction"
    named = "; ".join(excitation.weak_wrench_directions)
    if options.evaluate_only:
        return f"the log barely excites {named} ({lever}): there the prior is hardly tested"
    moves = weak_direction_moves(fit.betas["new"], prior.matrix, fit.equations, fit.noise_var, excitation)
    moved = ", ".join(f"{100 * m:.0f} %" for m, _ in moves)
    if all(m < PROBE_CHANGE_SHARE for m, _ in moves):
        return (f"the log barely excites {named} ({lever}): along those the result leans on the prior "
                f"({prior.description}; lambda = {fit.lam:.3g}; moved by {moved})")
    parts = [f"{100 * m:.0f} % ({f'{z:.3g}' if z >= 0.01 else 'under 0.01'} standard errors: "
             + ("determined by the log despite the weak excitation)" if z > PROBE_Z else
                "not determined by the log; see the validity probes)") for m, z in moves]
    return f"the log barely excites {named} ({lever}); the calibration moved along it by " + "; ".join(parts)


def _result_document(source: Source, sensor_model, sensor, fixed_frame, prior, expected, screen: Screen,
                     fit: InsituFit, validations, checks, probes, files, withheld, file_serial, options,
                     inputs) -> dict:
    log = source.log
    judged = "prior_offset" if options.evaluate_only else "new"
    result_beta = fit.betas[judged]
    offset, offset_meaning = _result_offset(log, result_beta)
    std = None if options.evaluate_only else _matrix_std(fit)
    firmware = (quantize(result_beta[:6].T, serial=file_serial)
                if (not options.evaluate_only and log.kind == "counts") else None)
    fit_rows = screen.fit_rows
    parameters = {
        "model": sensor_model.label, "sensor": sensor, "fixed_frame": fixed_frame,
        "gravity_m_per_s2": [float(g) for g in sensor_model.gravity_m_per_s2],
        "free_side": sensor_model.free_side, "free_mass_kg": sensor_model.total_mass_kg,
        "joints": list(sensor_model.joints), "readings": log.kind, "temperature": options.temperature,
        "t0_c": options.t0_c if options.temperature else None, "folds": fit.folds,
        "evaluate_only": options.evaluate_only,
        "lambda_choice": "given" if options.lam is not None else ("cross-validation" if fit.lambda_curve else "none"),
        "tolerance_n": options.tolerance_n, "tolerance_nm": options.tolerance_nm, "serial": file_serial,
        "noise_correction": options.noise_correction, "prior": prior.description,
        "allow_out_of_range": options.allow_out_of_range, "keep_suspect": options.keep_suspect,
        "joint_limit_margin_deg": MEASURED_LIMIT_MARGIN_DEG, "exclude_s": [list(w) for w in options.exclude],
        "validate_window_s": list(options.validate_window) if options.validate_window else None,
        "max_gap_s": options.max_gap_s if log.time_s is not None and log.recording is not None else None,
        "window_s": list(options.window) if options.window else None,
        "sign_convention": "reading = the URDF sensor's measurement (child_to_parent) with one full-wrench contact at "
                           "the fixed frame: the weight of the free side, sensor frame, torque about its origin",
    }
    return {
        "schema": SCHEMA, "version": __version__, "command_line": command_line(),
        "inputs": [i.summary() for i in inputs], "parameters": parameters,
        "pass": exit_code(checks) == 0, "n_rows": len(log.readings), "n_train": int(fit_rows.sum()),
        "n_holdout": int((screen.use == HOLDOUT).sum()), "n_excluded": int((screen.use == EXCLUDED).sum()),
        "n_recordings": int(screen.recording.max() + 1) if len(screen.recording) else 0,
        "dropped": dict(log.dropped),
        "excluded_intervals": [i.summary() for i in screen.excluded_intervals],
        "suspect_intervals": [i.summary() for i in screen.suspect_intervals],
        "joints_out_of_range": [e.summary() for e in screen.excursions],
        "matrix": result_beta[:6].T.tolist(),
        "matrix_std_error": std,
        "prior_matrix": np.asarray(prior.matrix).tolist(),
        "offset": offset.tolist(), "offset_meaning": offset_meaning,
        "temperature_coefficients": result_beta[7].tolist() if options.temperature else None,
        "temperature_coefficients_unit": ("N/C, N m/C per axis" if options.temperature else None),
        "lambda": None if options.evaluate_only else fit.lam,
        "lambda_insitu_ft_analysis": (None if options.evaluate_only or fit.lam is None
                                      else fit.lam / (6 * fit.equations.n)),
        "lambda_curve": [{"lambda": a, "score": b} for a, b in fit.lambda_curve] or None,
        "holdout_rms": {name: _per_axis(values) for name, values in fit.rms.items()
                        if not (options.evaluate_only and name == "new")},
        "rms_meaning": (f"{fit.judged_on} RMS over the fit rows ({fit.folds} folds of contiguous blocks spread "
                        "through the log); prior: the prior as given over the fit rows"),
        "validation": [v.summary() for v in validations],
        "validity": _validity_summary(expected[fit_rows], probes),
        "noise": fit.noise.tolist(), "noise_unit": "counts" if log.kind == "counts" else "N, N m",
        "singular_values": fit.excitation.singular_values_n.tolist(),
        "excitation_lever_m": fit.excitation.lever_m,
        "weak_directions": list(fit.excitation.weak_wrench_directions),
        "identifiable": fit.excitation.identifiable,
        "identifiability": _identifiability(fit, prior, options),
        "full_scale": None if firmware is None else firmware.full_scale.tolist(),
        "q15": None if firmware is None else firmware.q.tolist(),
        "overflow_verdicts": None if firmware is None else firmware.verdicts,
        "checks": [c.summary() for c in checks],
        "calibration_files": list(files), "calibration_withheld": withheld,
    }


def _matrix_std(fit: InsituFit) -> list:
    from ..insitu import coefficient_std

    return coefficient_std(fit.equations, fit.betas["new"], fit.lam or 0.0, fit.noise_var)[:6].T.tolist()


def _hash_in_background(paths, roots):
    """The inputs' names and SHA-256, computed by a thread while the command works (a
    dumper log is a gigabyte: hashlib releases the GIL, so the second core hashes it)."""
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="calib-hash")
    future = pool.submit(lambda: [describe_input(path, _label(path, roots)) for path in dict.fromkeys(paths)])
    pool.shutdown(wait=False)
    return future


def _label(path: Path, roots) -> str | None:
    """A dumper file's name: its path inside its dumper folder (all are data.log)."""
    for root, prefix in roots:
        if root is not None and Path(path).is_relative_to(Path(root)):
            return prefix + str(Path(path).relative_to(Path(root)))
    return None


def _validity_summary(expected, probes) -> dict:
    """Per axis, the range of the expected wrench over the fit rows, then the probes."""
    expected_range = {axis: [float(expected[:, k].min()), float(expected[:, k].max())] for k, axis in enumerate(AXES)}
    return {"range": expected_range, "probes": [p.summary() for p in probes],
            "warnings": [p.warning for p in probes if p.warning],
            "advice": VALIDITY_ADVICE if any(p.warning for p in probes) else None}


def _write_outputs(out_dir: Path, document, files, log: InsituLog, expected, screen: Screen, fit: InsituFit,
                   predictions, options) -> None:
    for name, (text, newline) in files.items():
        write_text(out_dir / name, text, newline=newline)
    write_samples(out_dir / "samples.parquet", log, expected, screen, fit, predictions, options)
    write_json(out_dir / "result.json", document)


def write_samples(path: Path, log: InsituLog, expected, screen: Screen, fit: InsituFit, predictions: dict,
                  options) -> None:
    """samples.parquet: one row per FT sample read (after --window), in time order.

    time_s (as the intervals count them; NaN without time), log_row (the row index the
    intervals' start_row/end_row count; null for a sample left out on reading: stale,
    in a state gap), use (train, holdout, excluded), reason (why excluded; empty
    otherwise), expected_* (the model; NaN without a posture), prior_* (the readings
    through the prior matrix with its offset refitted: the "prior + offset" of the
    verdict), new_* (the new calibration; not with --evaluate-only). N and N m.
    `predictions` holds the log rows' wrenches of the models (prior_offset, new).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    n = len(expected)
    time_s = log.time_s if log.time_s is not None else np.full(n, np.nan)
    lost = log.lost if log.lost is not None and len(log.lost.dropped_time_s) else None
    names = list(REASONS)
    if lost is None:
        def merged(rows, dropped):
            return rows
        lost_reason = lost_predictions = None
    else:  # both are in time order: the merged position of every row, without a sort
        m = len(lost.dropped_time_s)
        at = np.arange(n) + np.searchsorted(lost.dropped_time_s, time_s, side="right")
        lost_at = np.arange(m) + np.searchsorted(time_s, lost.dropped_time_s, side="left")

        def merged(rows, dropped):
            out = np.empty(n + m, dtype=np.result_type(rows, dropped))
            out[at], out[lost_at] = rows, dropped
            return out
        lost_names, lost_codes = np.unique(lost.dropped_reason.astype(str), return_inverse=True)
        lost_reason = len(names) + lost_codes.astype(np.int32)
        names += lost_names.tolist()
        lost_log = replace(log, readings=lost.dropped_readings, temperature_c=None)
        lost_predictions = {name: _predict(lost_log, fit.betas[name], options.t0_c) for name in predictions}
    row = merged(np.arange(n, dtype=np.int64), np.full(0 if lost is None else len(lost_at), -1, dtype=np.int64))
    columns = {
        "time_s": pa.array(merged(time_s, None if lost is None else lost.dropped_time_s)),
        "log_row": pa.array(row, mask=row < 0),
        "use": pa.DictionaryArray.from_arrays(pa.array(merged(screen.use.astype(np.int8), np.full(
            0 if lost is None else len(lost_at), EXCLUDED, dtype=np.int8))), pa.array(USE_NAMES)),
        "reason": pa.DictionaryArray.from_arrays(pa.array(merged(screen.reason.astype(np.int32), lost_reason)),
                                                 pa.array(names)),
    }
    models = [("expected", expected, None if lost is None else np.full((len(lost_at), 6), np.nan)),
              ("prior", predictions["prior_offset"], None if lost is None else lost_predictions["prior_offset"])]
    if not options.evaluate_only:
        models.append(("new", predictions["new"], None if lost is None else lost_predictions["new"]))
    for prefix, values, dropped in models:
        for k, axis in enumerate(AXES):
            columns[f"{prefix}_{axis}"] = pa.array(merged(values[:, k], None if dropped is None else dropped[:, k]))
    table = pa.table(columns).replace_schema_metadata(
        {"calib": f"calib {__version__} ft-insitu samples; forces N, torques N m"})
    # dictionaries only for the two text columns: attempting them on floats costs half the write
    pq.write_table(table, path, compression="zstd", use_dictionary=["use", "reason"])


def _report(out_dir, source: Source, sensor_model, sensor, fixed_frame, prior, expected, screen: Screen,
            fit: InsituFit, predictions, checks, probes, document, inputs, files, withheld, options):
    from ..report import Table, insitu_report

    log = source.log
    shown_betas = {name: beta for name, beta in fit.betas.items() if not (options.evaluate_only and name == "new")}
    judged = "prior_offset" if options.evaluate_only else "new"
    offset, offset_meaning = _result_offset(log, fit.betas[judged])
    tables = _report_tables(log, prior, fit.betas[judged], offset, options, document, offset_meaning)
    tables += _screen_tables(screen, document["validation"], probes, options)
    reading_kind = ("raw counts" if log.kind == "counts"
                    else "wrench readings: the wholeBodyDynamics secondary calibration")
    notes = [f"Model f = C v + b + k (T - T0) ({reading_kind}), least squares regularised towards the prior "
             f"({prior.description}). Expected wrench: {sensor} of {sensor_model.label} held at {fixed_frame}, "
             f"free side {sensor_model.free_side} ({sensor_model.total_mass_kg:.4g} kg)."]
    notes += [f"Calibration files: {text}" for text in withheld] + list(screen.notes)
    notes += [f"Validity warning: {p.warning}; {VALIDITY_ADVICE}." for p in probes if p.warning]
    shaded = [(i.start_s, i.end_s, "excluded") for i in screen.excluded_intervals if i.start_s is not None]
    shaded += [(i.start_s, i.end_s, "suspect") for i in screen.suspect_intervals if i.start_s is not None]
    return insitu_report(expected, predictions, screen.use, log.payload, log.time_s, fit.lambda_curve,
                         fit.lam, checks, inputs, document["parameters"], document["identifiability"],
                         {k: v for k, v in fit.rms.items() if k in shown_betas}, out_dir, exit_code(checks) == 0,
                         title=_title(sensor, sensor_model, options), extra_tables=[Table(*t) for t in tables],
                         notes=notes, outputs=["result.json", "samples.parquet", *files],
                         lambda_unit="counts²" if log.kind == "counts" else "N²",
                         shaded=shaded, rms_label=fit.judged_on)


def _title(sensor, sensor_model, options) -> str:
    return f"FT sensor {sensor} in situ ({sensor_model.label})" + (" (evaluation)" if options.evaluate_only else "")


def _screen_tables(screen: Screen, validations, probes, options) -> list:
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
        tables.append(("Joints past their URDF limits", ["joint", "samples", "largest excess [deg]", "limits [deg]"],
                       [[e.joint, e.samples, e.largest_excess_deg, f"{e.lower_deg:.1f}..{e.upper_deg:.1f}"]
                        for e in screen.excursions]))
    for validation in validations:
        tables.append((f"RMS on {validation['name']} ({validation['rows']} samples)",
                       ["component", *[MODEL_TITLES[m] for m in validation["rms"]]],
                       [[f"{axis} [{AXIS_UNITS[k]}]", *[v[axis] for v in validation["rms"].values()]]
                        for k, axis in enumerate(AXES)]))
    if probes:
        tables.append(("Validity beyond the log: probe loads on one axis at 3x the log's largest",
                       ["probe", "load", "change |new - prior| [%]", "largest change / std error", "along weak [%]",
                        "warning"],
                       [[p.axis, p.load, 100 * p.relative_change,
                         float(np.max(np.abs(p.change) / np.maximum(p.std_error, 1e-300))), 100 * p.weak_share,
                         p.warning or ""] for p in probes],
                       "Change of the new calibration's output from the prior's for the reading the prior maps to "
                       "the probe load; a warning when it exceeds 10 % and the log does not determine it."))
    return tables


def _outcome(out_dir, report, source: Source, sensor_model, sensor, fixed_frame, prior, screen: Screen,
             fit: InsituFit, validations, checks, probes, files, withheld, options) -> Outcome:
    log = source.log
    n = len(log.readings)
    lines = [f"model {sensor_model.label}: {sensor} held at {fixed_frame}, free mass "
             f"{sensor_model.total_mass_kg:.4g} kg",
             f"{n} rows: {int(screen.fit_rows.sum())} fitted, {int((screen.use == HOLDOUT).sum())} held out, "
             f"{int((screen.use == EXCLUDED).sum())} excluded (the stretches below, with 0.1 s on each side of those "
             f"not excluded by hand); {int(screen.recording.max() + 1)} recordings"
             + ("" if options.evaluate_only or fit.lam is None else f", lambda {fit.lam:.4g}")]
    dropped = {k: v for k, v in log.dropped.items() if v}
    if dropped:
        lines.append("dropped on reading: " + ", ".join(f"{v} {k}" for k, v in dropped.items()))
    lines += _interval_lines("excluded", screen.excluded_intervals)
    lines += _interval_lines("suspect" + (" (kept: --keep-suspect)" if options.keep_suspect else ", excluded"),
                             screen.suspect_intervals)
    titles = dict(MODEL_TITLES, new="fresh fit (the yardstick)" if options.evaluate_only else MODEL_TITLES["new"])
    lines.append(f"{'RMS, ' + fit.judged_on + ' (N, N m)':<29}" + " ".join(f"{a:>9}" for a in AXES))
    for name in fit.rms:
        lines.append(f"  {titles[name]:<27}" + " ".join(f"{v:>9.4g}" for v in fit.rms[name]))
    for validation in validations:
        lines.append(f"RMS on {shown(validation.name)} ({validation.rows} samples):")
        for name in validation.rms:
            lines.append(f"  {titles[name]:<27}" + " ".join(f"{v:>9.4g}" for v in validation.rms[name]))
    lines.append(_identifiability(fit, prior, options))
    lines.extend(f"note: {note}" for note in screen.notes)
    lines.extend(f"warning: {p.warning}; {VALIDITY_ADVICE}" for p in probes if p.warning)
    lines.append(verdict_line(checks))
    lines.extend(f"note: {text}" for text in withheld)
    judged = "prior_offset" if options.evaluate_only else "new"
    return Outcome(exit_code=exit_code(checks), lines=tuple(lines), out_dir=out_dir, report=report,
                   title=_title(sensor, sensor_model, options),
                   summary=f"{n} rows; {fit.judged_on} RMS force/torque, {MODEL_TITLES[judged]}: "
                           f"{max(fit.rms[judged][:3]):.3g} N / {max(fit.rms[judged][3:]):.3g} N m")


def _interval_lines(kind: str, found) -> list[str]:
    """One line per interval, at most SHOWN_INTERVALS, then a count."""
    lines = [f"{kind}: {shown(i.describe(), 200)}" for i in found[:SHOWN_INTERVALS]]
    if len(found) > SHOWN_INTERVALS:
        lines.append(f"{kind}: and {len(found) - SHOWN_INTERVALS} more stretches (result.json, report)")
    return lines


def _report_tables(log, prior, beta, offset, options, document, offset_meaning):
    """Tables of the in-situ report: the new terms and their change from the prior (not
    with --evaluate-only, which fits only the offset), the offset, the firmware form
    (counts input) and what was dropped on reading."""
    matrix = beta[:6].T
    columns = list(CHANNELS) if log.kind == "counts" else [f"{a} (board)" for a in AXES]
    tables = []
    if not options.evaluate_only:
        rows = [[f"{axis} [{AXIS_UNITS[k]}{'/count' if log.kind == 'counts' else '/(' + AXIS_UNITS[k] + ')'}]",
                 *matrix[k]] for k, axis in enumerate(AXES)]
        tables.append(("New matrix" + (" C (N or N m per count)" if log.kind == "counts" else " C2 (secondary)"),
                       ["component", *columns], rows))
        with np.errstate(divide="ignore", invalid="ignore"):
            change = (matrix - prior.matrix) / np.abs(prior.matrix).max(axis=1, keepdims=True)
        tables.append(("Change from the prior, relative to each row's largest prior entry", ["component", *columns],
                       [[axis, *change[k]] for k, axis in enumerate(AXES)],
                       "(new - prior) / max_j |prior_ij|: 0.1 is a 10 % change of the row's scale."))
    temperature = beta[7] if options.temperature else None
    tables.append(("Offset" + (" and temperature coefficients" if options.temperature else ""),
                   ["component", f"offset [{'counts' if log.kind == 'counts' else 'N or N m'}]",
                    "temperature coefficient [N/C or N m/C]"],
                   [[axis, offset[k], None if temperature is None else temperature[k]] for k, axis in enumerate(AXES)],
                   offset_meaning))
    if document.get("q15") is not None:
        tables.append(("Firmware matrix (Q1.15 integers), full scales and overflow verdicts",
                       ["component", *CHANNELS, "FS", "overflow"],
                       [[axis, *[int(v) for v in document["q15"][k]], int(document["full_scale"][k]),
                         document["overflow_verdicts"][k]] for k, axis in enumerate(AXES)]))
    if log.dropped:
        tables.append(("What was dropped on reading", ["reason", "samples"],
                       [[reason, count] for reason, count in log.dropped.items()]))
    return tables


def _predict(log: InsituLog, beta: np.ndarray, t0_c: float) -> np.ndarray:
    """f = C v + b [+ k (T - T0)] for every row (beta rows C^T, b, [k])."""
    # einsum: OpenBLAS's gemm is several times slower for (n x 6) @ (6 x 6)
    wrench = np.einsum("ij,jk->ik", np.asarray(log.readings, dtype=float), beta[:6])
    wrench += beta[6]
    if beta.shape[0] == 8 and log.temperature_c is not None:
        wrench += (np.asarray(log.temperature_c, dtype=float) - t0_c)[:, None] * beta[7][None, :]
    return wrench


@writes_output_folder
def run_simulate_insitu(out_dir: Path, *, seed: int = 0, rows: int = 20000, model: str | None = None,
                        side: str = "right", dumper: bool = False, sensor: str = "r_leg_ft",
                        fixed_frame: str = "l_sole", seconds: float = 120.0, force: bool = False) -> Outcome:
    from ..synth import simulate_dumper_log, simulate_insitu_log

    if not 0 <= seed < 2**32:
        raise OptionError("--seed must be a whole number from 0 to 4294967295")
    out_dir = Path(out_dir)
    if dumper:
        if not (np.isfinite(seconds) and 10 <= seconds <= 36000):
            raise OptionError("--seconds must be between 10 and 36000")
        truth = simulate_dumper_log(out_dir, seed=seed, seconds=seconds, model_name=model, sensor=sensor,
                                    fixed_frame=fixed_frame)
        write_json(out_dir / "truth.json", {"schema": "calib.simulate-dumper/1", "version": __version__, **truth})
        return Outcome(exit_code=0, lines=(f"a yarpdatadumper folder: {truth['n_ft_samples']} FT samples of {sensor}, "
                                           f"held at {fixed_frame}; the truth in truth.json",),
                       out_dir=out_dir)
    if not 100 <= rows <= 10_000_000:
        raise OptionError("--rows must be between 100 and 10000000")
    frame, payload_text, prior, truth = simulate_insitu_log(seed=seed, rows=rows, model_name=model, side=side)
    write_text(out_dir / "log.csv", csv_text(frame))
    write_text(out_dir / "payloads.yaml", payload_text)
    write_text(out_dir / "matrix_PRIOR.txt", format_matrix_txt(prior), newline="\r\n")
    write_json(out_dir / "truth.json", {"schema": "calib.simulate-insitu/1", "version": __version__, **truth})
    return Outcome(exit_code=0, lines=(f"log.csv: {len(frame)} rows, with payloads.yaml and matrix_PRIOR.txt; the truth "
                                       "in truth.json",), out_dir=out_dir)
