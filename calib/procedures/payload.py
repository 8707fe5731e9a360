"""`calib payload`: the mass, centre of mass and force/torque bias of a tool on an FT
sensor from static poses (the choice of poses to record, --plan, is in
:mod:`.payload_plan`)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .. import AXES, __version__, progress
from ..checks import Check, exit_code, verdict_line
from ..errors import DataError, OptionError
from ..io import (
    csv_text,
    describe_input,
    shown,
    write_json,
    write_text,
)
from ..payload import (
    KTH_SIGN_COMMENT,
    DRIFT_P,
    BiasDrift,
    MassBeyond,
    NonPositiveMass,
    PayloadFit,
    bias_drift,
    fit_payload,
    fit_payload_with_rotation,
    force_torque_tools_parameters,
    ft_tools_parameters,
    model_beyond_sensor,
    parameters_yaml,
    tool_alone,
    total_beyond_sensor,
)
from ..sources.align import AlignOptions, stale_mask
from ..sources.log import KIND_WRENCH, RobotLog
from ..sources.static import StaticOptions, Stretches, average_wrench, find_static, joint_motion, segment_means
from ..sources.table import TableRequest, radians_hint, read_table_log
from . import Outcome, command_line, request_paths, writes_output_folder
from .payload_checks import (COM_TOL_M, MASS_TOL_KG, expectation_checks, expectation_lines, screen_pose_limits,
                             validate_expectation, withheld_files)
from .robot_options import RobotOptions, parse_gravity

SCHEMA = "calib.payload/1"
OUTPUTS = ("result.json", "poses.csv", "ft_tools_calibration.yaml", "force_torque_tools_calibration.yaml",
           "payload_residuals.png", "payload_sphere.png", "report.html")
SIGN_CONVENTION = ("reading = the wrench the tool applies to the sensor, in the sensor frame, torque about its "
                   "origin: f = m g + f0, tau = c x (m g) + t0 with g the gravity (pointing down) in the sensor "
                   "frame; a driver publishing the opposite is read with --flip-sign")


@dataclass(frozen=True)
class PayloadOptions:
    """Static detection, sign and fit options (units in the names)."""

    static_speed_deg_s: float = 0.5
    static_min_s: float = 1.0
    settle_s: float = 0.25
    max_gap_s: float = 0.1
    flip_sign: bool = False
    fit_rotation: bool = False
    kth_before_2021: bool = False  # a kth measurement file from before PR #18: its g is the accelerometer's reading
    tolerance_n: float = 2.0  # a wrist sensor's cable pulls by up to about a newton
    tolerance_nm: float = 0.2
    # the known-weight check, the joint-limit policy and the files a failed check withholds (payload_checks.py)
    expect_mass_kg: float | None = None
    expect_com_m: tuple[float, float, float] | None = None
    mass_tol_kg: float = MASS_TOL_KG
    com_tol_m: float = COM_TOL_M
    allow_out_of_range: bool = False
    write_files_on_fail: bool = False

    def validate(self) -> None:
        for name, value in (("--static-speed-deg-s", self.static_speed_deg_s), ("--static-min-s", self.static_min_s),
                            ("--max-gap-s", self.max_gap_s), ("--tolerance-n", self.tolerance_n),
                            ("--tolerance-nm", self.tolerance_nm)):
            if not (np.isfinite(value) and value > 0):
                raise OptionError(f"{name} must be a positive number")
        if not (np.isfinite(self.settle_s) and self.settle_s >= 0):
            raise OptionError("--settle-s must be zero or a positive number of seconds")
        validate_expectation(self.expect_mass_kg, self.expect_com_m, self.mass_tol_kg, self.com_tol_m)

    @property
    def static(self) -> StaticOptions:
        return StaticOptions(self.static_speed_deg_s, self.static_min_s, self.settle_s, self.max_gap_s)


@dataclass(frozen=True)
class PoseTable:
    """The static poses: per pose the mean reading (N, N m; sign convention applied), the
    gravity in the sensor frame (m/s^2), the wrench of the URDF's links beyond the sensor
    (subtracted before the fit), the stretch's times, wrench samples and their spread,
    the mean posture (rad, m) when the input has joints, and what was dropped; `session`
    labels each pose's session (None: one), `timed` says whether the times are times (a
    table without time_s numbers its rows)."""

    gravity_s: np.ndarray
    wrench: np.ndarray
    model_wrench: np.ndarray
    start_s: np.ndarray
    end_s: np.ndarray
    samples: np.ndarray
    reading_std: np.ndarray
    posture: np.ndarray | None
    dropped: dict
    session: np.ndarray | None = None
    timed: bool = True

    @property
    def time_s(self) -> np.ndarray | None:
        """Each pose's mid time (s), None without times."""
        return (self.start_s + self.end_s) / 2 if self.timed else None


def _motion(log: RobotLog, sensor_model) -> np.ndarray:
    """What the static detection watches: the joints (deg, mm), or the sensor's attitude
    (its rotation's entries, or its unit gravity, as degree-like numbers)."""
    if log.joints:
        return joint_motion(log.position, sensor_model.revolute)
    if log.rotation is not None:
        return np.rad2deg(log.rotation.reshape(len(log.rotation), 9))
    return np.rad2deg(log.gravity_s / np.linalg.norm(log.gravity_s, axis=1)[:, None])


def static_poses(log: RobotLog, sensor_model, options: PayloadOptions) -> PoseTable:
    """Find the static stretches of the motion stream, average the wrench samples stamped
    inside each, and the posture (or gravity) over it. A table without time_s is a table
    of poses: each row one stretch."""
    rows_are_poses = log.time_s is None
    motion_time = np.arange(log.rows, dtype=float) * 1e6 if rows_are_poses else log.time_s
    wrench_time = (motion_time if rows_are_poses else
                   log.reading_time_s if log.reading_time_s is not None else log.time_s)
    with progress.step("Finding the static stretches"):
        stretches = _stretches(log, motion_time, sensor_model, options)
    dropped = dict(log.dropped)
    stale = stale_mask(log.readings) if not rows_are_poses else np.zeros(len(log.readings), dtype=bool)
    dropped["stale wrench samples"] = int(stale.sum())
    wrench_time, wrench = wrench_time[~stale], log.readings[~stale]
    if options.flip_sign:
        wrench = -wrench
    mean, std, counts = average_wrench(wrench_time, wrench, stretches.start_s, stretches.end_s)
    keep = counts > 0
    dropped["static stretches without wrench samples"] = int((~keep).sum())
    start, end = stretches.start[keep], stretches.end[keep]
    posture = segment_means(log.position, start, end) if log.joints else None
    if posture is not None:
        gravity_s = sensor_model.gravity_in_sensor(posture)
        model_wrench = sensor_model.expected_wrench(posture)
    else:
        gravity_s = segment_means(log.gravity_s, start, end)
        model_wrench = np.zeros((len(start), 6))
    return PoseTable(gravity_s=gravity_s, wrench=mean[keep], model_wrench=model_wrench,
                     start_s=stretches.start_s[keep], end_s=stretches.end_s[keep], samples=counts[keep],
                     reading_std=std[keep], posture=posture, dropped=dropped,
                     session=None if log.session is None else np.asarray(log.session)[start], timed=not rows_are_poses)


def _session_runs(session: np.ndarray | None, rows: int) -> list[tuple[int, int]]:
    """Row ranges [a, b) of one session label each (the whole log without sessions)."""
    if session is None or rows == 0:
        return [(0, rows)]
    labels = np.asarray(session)
    edges = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    bounds = [0, *edges.tolist(), rows]
    return list(zip(bounds[:-1], bounds[1:]))


def _stretches(log: RobotLog, motion_time: np.ndarray, sensor_model, options: PayloadOptions) -> Stretches:
    """The static stretches, none across a change of session (the sensor zeroed anew)."""
    if log.time_s is None:
        index = np.arange(log.rows)
        return Stretches(start=index, end=index + 1, start_s=motion_time, end_s=motion_time)
    motion = _motion(log, sensor_model)
    parts = [(a, find_static(motion_time[a:b], motion[a:b], options.static))
             for a, b in _session_runs(log.session, log.rows)]
    stretches = Stretches(*(np.concatenate([getattr(part, name) + (a if name in ("start", "end") else 0)
                                            for a, part in parts]) for name in ("start", "end", "start_s", "end_s")))
    if len(stretches.start) == 0:
        raise DataError(f"{log.source}: no static stretch (no run in which everything is slower than "
                        f"{options.static_speed_deg_s:g} deg/s for at least {options.static_min_s:g} s after "
                        f"{options.settle_s:g} s of settling); "
                        "hold each pose still longer, or raise --static-speed-deg-s / lower --static-min-s")
    return stretches


@dataclass(frozen=True)
class Carried:
    """What the sensor carries: the fitted tool, the URDF's links beyond the sensor and
    their total (what ft_tools and kth must subtract)."""

    tool: MassBeyond
    urdf: MassBeyond
    total: MassBeyond

    def summary(self) -> dict:
        total = self.total.summary()
        total["urdf_links"] = {**self.urdf.summary(), "rigidity_misfit_nm": float(self.urdf.spread_nm)}
        del total["urdf_links"]["std"]
        return {"tool": self.tool.summary(), "total": total}


@dataclass(frozen=True)
class PayloadRequest:
    """What `calib payload` is asked: one input (a log file; bags, one session each, with
    their topics; or a dumper folder with its port map), the robot and its sensor, and the
    static detection, sign and fit options."""

    log_path: Path | None = None
    bags: tuple[Path, ...] = ()
    wrench_topic: str | None = None
    joint_topic: str | None = None
    dumper: Path | None = None
    ports_path: Path | None = None
    robot: RobotOptions = RobotOptions()
    options: PayloadOptions = PayloadOptions()

    @property
    def input_paths(self) -> tuple[Path, ...]:
        return request_paths(self)

    def check(self) -> None:
        """Refuse option values and inputs before any work: one input; a dumper log (which
        says nothing of its robot) with its model and sensor; each bag once."""
        from ..robot.icub import available_models

        self.options.validate()
        seen = [Path(b).resolve() for b in self.bags]
        for k, folder in enumerate(seen):
            if folder in seen[:k]:
                raise OptionError(f"--bag {shown(str(self.bags[k]))} is given twice; give each session's bag once")
        if sum(x is not None for x in (self.log_path, self.bags or None, self.dumper)) != 1:
            raise OptionError("give one input: a log file (CSV/Parquet), --bag DIR or --dumper DIR")
        if self.dumper is not None and not self.robot.given:
            raise OptionError("--dumper needs the robot's model: pass --model NAME (icub-models: "
                              f"{', '.join(available_models())}) or --urdf FILE")
        if self.dumper is not None and self.robot.sensor is None:
            raise OptionError("--dumper reads an iCub FT sensor's port: give --sensor (e.g. r_arm_ft)")


@dataclass(frozen=True)
class PayloadRun:
    """One payload run once fitted: the poses, the fit, what the sensor carries, the bias
    drift, the checks, the input files and result.json's parameters (the report's input)."""

    poses: PoseTable
    fit: PayloadFit
    carried: Carried
    drift: BiasDrift
    checks: list
    inputs: list
    parameters: dict

    @property
    def passed(self) -> bool:
        return exit_code(self.checks) == 0


@writes_output_folder
def run_payload(request: PayloadRequest, *, out_dir: Path = Path("reports/payload"),
                write_report: bool = True) -> Outcome:
    """Identify the tool on an FT sensor from the static poses of a log, bags (one session
    each) or dumper log."""
    out_dir = Path(out_dir)
    request.check()
    world_gravity = np.asarray(parse_gravity(request.robot.gravity), dtype=float)
    sensor_model = request.robot.load_sensor()
    if (request.bags or request.dumper is not None) and sensor_model is None:
        raise OptionError(f"{'--bag' if request.bags else '--dumper'} gives joint angles: give --urdf (or --model) "
                          "and --sensor-frame so that gravity can be found in the sensor frame")
    log, poses = _read_poses(request, sensor_model, world_gravity)
    limit_notes, joint_limits = screen_pose_limits(poses.posture, sensor_model, request.options.allow_out_of_range,
                                                   log.where)
    log = replace(log, notes=(*log.notes, *limit_notes))
    run = _fitted(request, log, poses, sensor_model, world_gravity)
    code = exit_code(run.checks)
    comment, withheld = withheld_files(run.checks, request.options.write_files_on_fail)
    fit = run.fit
    document = {
        "schema": SCHEMA, "version": __version__, "command_line": command_line(),
        "inputs": [i.summary() for i in run.inputs], "parameters": run.parameters, "pass": code == 0,
        **fit.summary(), **run.carried.summary(), "drift": run.drift.summary(), "poses": _pose_rows(poses, fit),
        "dropped": poses.dropped, "notes": list(log.notes), "checks": [c.summary() for c in run.checks],
        "joint_limits": joint_limits, "withheld": withheld,
    }
    frame_name = request.robot.sensor_frame or request.robot.sensor or "sensor"
    _write_outputs(out_dir, document, poses, fit, (frame_name, run.carried.total), comment, withheld)
    report = _report(run, out_dir) if write_report else None
    lines = _summary_lines(fit, poses, log, run.carried, run.drift)
    lines += expectation_lines(fit, request.options, run.checks) + withheld
    lines.append(verdict_line(run.checks))
    return Outcome(exit_code=code, lines=tuple(lines), out_dir=out_dir, report=report, title="Tool payload",
                   summary=f"{fit.mass_kg:.4g} kg from {fit.n_poses} poses")


def _read_poses(request: PayloadRequest, sensor_model, world_gravity: np.ndarray) -> tuple[RobotLog, PoseTable]:
    """The log of the input (several bags as one) and its static poses."""
    bags = [Path(b) for b in request.bags]
    logs = [_open_log(request, one, sensor_model, world_gravity) for one in (bags or [None])]
    sessions = []
    for one in logs:
        with radians_hint(one):  # a refusal for too few poses names radians in degree columns
            sessions.append(static_poses(one, sensor_model, request.options))
    return _combined(logs), _session_poses(sessions, bags)


def _fitted(request: PayloadRequest, log: RobotLog, poses: PoseTable, sensor_model,
            world_gravity: np.ndarray) -> PayloadRun:
    """The fit of the poses, what the sensor carries, the bias drift and the checks."""
    fit = _fit(poses, log, request.options)
    drift = bias_drift(poses.gravity_s, poses.wrench - poses.model_wrench, poses.time_s, poses.session)
    given = [Path(p) for p in (request.log_path, request.robot.urdf, request.ports_path) if p]
    inputs = [describe_input(p, log.names.get(p)) for p in dict.fromkeys([*log.paths, *given])]
    model_mass = float(sensor_model.total_mass_kg) if sensor_model is not None else 0.0
    return PayloadRun(poses, fit, _carried(fit, poses), drift, _checks(fit, request.options), inputs,
                      _parameters(log, sensor_model, request, world_gravity, model_mass))


def _session_poses(tables: list[PoseTable], bags: list[Path]) -> PoseTable:
    """The poses of every log as one table; with several bags, each bag a session named
    by its folder as given."""
    if len(tables) == 1:
        return tables[0]
    names = [str(b) for b in bags]
    first = tables[0]
    dropped = {key: sum(t.dropped.get(key, 0) for t in tables) for t in tables for key in t.dropped}

    def joined(name):
        values = [getattr(t, name) for t in tables]
        return None if values[0] is None else np.concatenate(values)

    return replace(first, **{name: joined(name) for name in (
        "gravity_s", "wrench", "model_wrench", "start_s", "end_s", "samples", "reading_std", "posture")},
        dropped=dropped, session=np.concatenate([np.full(len(t.gravity_s), n, dtype=object)
                                                 for t, n in zip(tables, names)]))


def _combined(logs: list[RobotLog]) -> RobotLog:
    """One log standing for several bags in messages, inputs and notes."""
    if len(logs) == 1:
        return logs[0]
    names = {path: name for one in logs for path, name in one.names.items()}
    return replace(logs[0], source=f"{len(logs)} {logs[0].source.replace('ROS 2 bag', 'ROS 2 bags')}, one session each",
                   where=f"{len(logs)} bags", paths=tuple(p for one in logs for p in one.paths), names=names,
                   notes=tuple(n for one in logs for n in one.notes))


def _fit(poses: PoseTable, log: RobotLog, options: PayloadOptions) -> PayloadFit:
    """The payload fit of the poses, the URDF's links beyond the sensor subtracted, with a
    bias per session when the poses have sessions."""
    with progress.step("Fitting the payload"):
        try:
            return (fit_payload_with_rotation if options.fit_rotation else fit_payload)(
                poses.gravity_s, poses.wrench - poses.model_wrench, f"{log.source}", poses.session)
        except NonPositiveMass as exc:
            advice = ("remove --flip-sign (with it every reading is negated)" if options.flip_sign
                      else "pass --flip-sign")
            raise DataError(f"{exc}; {advice}, or check --sensor-frame and --gravity") from None


def _carried(fit: PayloadFit, poses: PoseTable) -> Carried:
    """The tool, the URDF's links beyond the sensor (from the model's wrench at the poses)
    and their total."""
    urdf = model_beyond_sensor(poses.gravity_s, poses.model_wrench)
    return Carried(tool=tool_alone(fit), urdf=urdf, total=total_beyond_sensor(fit, urdf))


def _open_log(request: PayloadRequest, bag: Path | None, sensor_model, world_gravity: np.ndarray) -> RobotLog:
    """The log of the one input given (of one `bag` of several), read by its container's reader."""
    from ..sources.bag import BagRequest, read_bag_log
    from ..sources.dumper import read_dumper_log, read_port_map

    log_path, options = request.log_path, request.options
    if bag is not None:
        with progress.step("Reading the bag (rosbags)"):
            log = read_bag_log(Path(bag), sensor_model.joints, BagRequest(request.wrench_topic, request.joint_topic))
        frame = (log.frame_id or "").lstrip("/")
        if frame and frame != sensor_model.sensor:
            return replace(log, notes=(*log.notes, f"{log.where}: the wrench messages' frame_id is '{shown(frame)}', not the "
                                                   f"sensor frame '{sensor_model.sensor}': the readings are taken to "
                                                   f"be in {sensor_model.sensor}'s axes"))
        return log
    if request.dumper is not None:
        log = read_dumper_log(Path(request.dumper), sensor_model.joints, sensor_model.revolute,
                              read_port_map(request.ports_path),
                              sensor_model.sensor, AlignOptions(max_gap_s=options.max_gap_s))
        return _recordings_as_sessions(log)
    from ..sources.kth import is_kth_measurements, read_kth_measurements

    if is_kth_measurements(Path(log_path)):
        return read_kth_measurements(Path(log_path), options.kth_before_2021, float(np.linalg.norm(world_gravity)))
    if options.kth_before_2021:
        raise OptionError(f"--kth-before-2021 is for kth's ft_calib_meas.txt; {shown(log_path, 200)} is not one "
                          "(its first line is not the node's '%' header)")
    needed_for = "" if sensor_model is None else f"turning {sensor_model.sensor} relative to gravity"
    return read_table_log(Path(log_path), TableRequest(space=sensor_model, needed_for=needed_for,
                                                       kinds=(KIND_WRENCH,), world_gravity=world_gravity))


def _recordings_as_sessions(log: RobotLog) -> RobotLog:
    """A dumper log of several recordings (the FT stream stopped between them): each is a
    session, with its own bias, since the sensor may be zeroed when the stream restarts."""
    if log.recording is None or len(np.unique(log.recording)) < 2:
        return log
    session = np.array([f"recording {int(r) + 1}" for r in log.recording], dtype=object)
    return replace(log, session=session, notes=(*log.notes, f"{log.where}: {len(np.unique(log.recording))} recordings "
                                                            "(gaps in the FT stream): each is a session with its own "
                                                            "bias"))


def _checks(fit, options: PayloadOptions) -> list[Check]:
    """The residual checks, and the known-weight checks when asked for."""
    return [
        Check("force residual RMS", fit.force_rms_n, options.tolerance_n, "N", bool(fit.force_rms_n <= options.tolerance_n),
              f"over {fit.n_poses} static poses, per axis"),
        Check("torque residual RMS", fit.torque_rms_nm, options.tolerance_nm, "N m",
              bool(fit.torque_rms_nm <= options.tolerance_nm), f"over {fit.n_poses} static poses, per axis"),
        *expectation_checks(fit, options),
    ]


def _parameters(log, sensor_model, request: PayloadRequest, world_gravity, model_mass) -> dict:
    options = request.options
    return {
        "source": log.source, "model": sensor_model.label if sensor_model is not None else None,
        "sensor": request.robot.sensor, "sensor_frame": request.robot.sensor_frame,
        "fixed_frame": sensor_model.fixed_frame if sensor_model is not None else None,
        "gravity_m_per_s2": [float(g) for g in (sensor_model.gravity_m_per_s2 if sensor_model is not None
                                                  else world_gravity)],
        "model_mass_beyond_sensor_kg": model_mass,
        "static_speed_deg_s": options.static_speed_deg_s, "static_min_s": options.static_min_s,
        "settle_s": options.settle_s, "max_gap_s": options.max_gap_s, "flip_sign": options.flip_sign,
        "fit_rotation": options.fit_rotation, "tolerance_n": options.tolerance_n,
        "tolerance_nm": options.tolerance_nm, "sign_convention": SIGN_CONVENTION,
        "expect_mass_kg": options.expect_mass_kg,
        "expect_com_m": list(options.expect_com_m) if options.expect_com_m is not None else None,
        "mass_tol_kg": options.mass_tol_kg, "com_tol_m": options.com_tol_m,
        "allow_out_of_range": options.allow_out_of_range, "write_firmware_on_fail": options.write_files_on_fail,
        "wrench_topic": request.wrench_topic, "joint_topic": request.joint_topic,
    }


def _pose_rows(poses, fit) -> list[dict]:
    residual = fit.residuals
    return [{
        "pose": k + 1, "start_s": float(poses.start_s[k]), "end_s": float(poses.end_s[k]),
        "samples": int(poses.samples[k]), "gravity_s": [float(v) for v in poses.gravity_s[k]],
        "reading": [float(v) for v in poses.wrench[k]],
        "residual": [float(v) for v in residual[k]],
        "residual_force_n": float(np.linalg.norm(residual[k, :3])),
        "residual_torque_nm": float(np.linalg.norm(residual[k, 3:])),
    } for k in range(len(poses.gravity_s))]


def _write_outputs(out_dir: Path, document: dict, poses, fit, files, comment: str | None = None,
                   withheld: list[str] = ()) -> None:
    """result.json and poses.csv; the ft_tools and kth files of `files` (the sensor frame's
    name, and what the sensor carries: the files hold the total) only when every check
    passed, or with `comment` (the failed checks) first (payload_checks.withheld_files)."""
    frame_name, carried = files
    write_json(out_dir / "result.json", document)
    write_text(out_dir / "poses.csv", csv_text(_pose_frame(poses, fit)))
    if withheld:
        return
    write_text(out_dir / "ft_tools_calibration.yaml",
               (comment or "") + parameters_yaml(ft_tools_parameters(fit, carried)))
    write_text(out_dir / "force_torque_tools_calibration.yaml",
               (comment or "") + KTH_SIGN_COMMENT + parameters_yaml(force_torque_tools_parameters(fit, frame_name,
                                                                                                   carried)))


def _report(run: PayloadRun, out_dir: Path) -> Path:
    from ..report.payload import payload_report

    return payload_report(run, out_dir)


def _pose_frame(poses: PoseTable, fit: PayloadFit):
    import pandas as pd

    columns = {"pose": np.arange(1, len(poses.gravity_s) + 1), "start_s": poses.start_s, "end_s": poses.end_s,
               "samples": poses.samples}
    for k, axis in enumerate("xyz"):
        columns[f"g{axis}"] = poses.gravity_s[:, k]
    for k, axis in enumerate(AXES):
        columns[axis] = poses.wrench[:, k]
    for k, axis in enumerate(AXES):
        columns[f"residual_{axis}"] = fit.residuals[:, k]
    return pd.DataFrame(columns)


def _vector(values, std, scale=1.0, digits=4) -> str:
    return "(" + ", ".join(f"{v * scale:.{digits}g} +- {s * scale:.2g}" for v, s in zip(values, std)) + ")"


def _summary_lines(fit: PayloadFit, poses: PoseTable, log: RobotLog, carried: Carried, drift: BiasDrift) -> list[str]:
    lines = [f"{log.source}: {fit.n_poses} static poses (gravity spread {fit.direction_spread:.2f}, "
             f"condition number {fit.condition_number:.3g})"]
    if carried.urdf.mass_kg > 0:
        lines.append(f"the URDF's links beyond the sensor ({carried.urdf.mass_kg:.4g} kg) are subtracted: the result "
                     "is the rest")
    lines += [
        f"mass          {fit.mass_kg:.5g} +- {fit.std['mass_kg']:.2g} kg",
        f"centre of mass {_vector(fit.com_m, fit.std['com_m'], 1000.0)} mm (sensor frame)",
        *_bias_lines(fit),
        f"residual RMS  {fit.force_rms_n:.3g} N, {fit.torque_rms_nm:.3g} N m per axis",
    ]
    if fit.rotation_rad is not None:
        lines.append(f"mounting rotation {_vector(np.rad2deg(fit.rotation_rad), np.rad2deg(fit.rotation_std_rad))} deg "
                     "(sensor axes relative to the model frame, rotation vector)")
    lines += _carried_lines(carried) + _drift_lines(drift)
    lines += [f"note: {note}" for note in log.notes]
    return lines


def _bias_lines(fit: PayloadFit) -> list[str]:
    if fit.sessions is None or len(fit.sessions) == 1:
        return [*([f"one session: {shown(fit.sessions[0].name)}"] if fit.sessions else []),
                f"force bias    {_vector(fit.force_bias_n, fit.std['force_bias_n'])} N",
                f"torque bias   {_vector(fit.torque_bias_nm, fit.std['torque_bias_nm'])} N m"]
    lines = [f"{len(fit.sessions)} sessions (the sensor zeroed anew in each), a bias each:"]
    for session in fit.sessions:
        lines += [f"  {shown(session.name)} ({session.n_poses} pose{'s' if session.n_poses > 1 else ''}): force "
                  f"{_vector(session.force_bias_n, session.force_bias_std_n)} N, torque "
                  f"{_vector(session.torque_bias_nm, session.torque_bias_std_nm)} N m"]
        if session.from_others:
            lines.append(f"  note: session {shown(session.name)} has one pose: it tells nothing about the tool, and its "
                         "bias is its reading less the tool fitted from the other sessions")
    lines.append(f"the files hold the last session's bias ({shown(fit.sessions[-1].name)})")
    return lines


def _carried_lines(carried: Carried) -> list[str]:
    if carried.urdf.mass_kg <= 0:
        return ["the ft_tools and kth files hold the tool (nothing beyond the sensor in the model)"]
    total = carried.total
    lines = [f"total beyond the sensor {total.mass_kg:.5g} +- {total.mass_std_kg:.2g} kg at "
             f"{_vector(total.com_m, total.com_std_m, 1000.0)} mm (the tool and the URDF's links): what the ft_tools "
             "and kth files hold, since they know nothing of the URDF"]
    if carried.urdf.spread_nm > 1e-6:
        lines.append(f"note: the URDF's links beyond the sensor move between the poses: one fixed centre of mass misses "
                     f"their torque by {carried.urdf.spread_nm:.2g} N m RMS; the files' total is the poses' "
                     "least-squares average")
    return lines


def _drift_lines(drift: BiasDrift) -> list[str]:
    if not drift.estimated:
        return [f"bias drift not estimated: {drift.reason}"]
    if drift.warning:
        return [f"warning: {drift.warning}"]
    return [f"bias drift over {drift.span_s:.3g} s: ({', '.join(f'{v:+.2g}' for v in drift.force_n)}) N, "
            f"({', '.join(f'{v:+.2g}' for v in drift.torque_nm)}) N m, at most {float(drift.z.max()):.1f} standard "
            f"errors: within the noise (a chance of {drift.p_value:.2g} for noise alone; a warning below "
            f"{DRIFT_P:g})"]
