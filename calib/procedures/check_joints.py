"""`calib check-joints`, `calib gravity`, `calib shoulder-coupling`, `calib simulate joints`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .. import __version__, progress
from ..checks import Check, exit_code, verdict_line
from ..robot.icub import MAIN_JOINTS
from ..robot.model import RobotModel
from ..sources.limits import MEASURED_LIMIT_MARGIN_DEG, screen_limits
from ..sources.log import RobotLog
from ..sources.static import StaticOptions, find_static, joint_motion, segment_means
from ..sources.sweeps import read_sweeps
from ..sources.table import joint_column, postures as table_postures
from ..errors import DataError, InputFileError, OptionError
from ..io import (
    shown,
    csv_text,
    prepare_output_file,
    describe_input,
    dumps_json,
    numeric_columns,
    read_table,
    row_label,
    CSV_CHUNK_ROWS,
    write_csv_chunks,
    write_json,
    write_text,
)
from ..joints import JointCheck, JointLimits, both_ways, check_joint
from . import Outcome, command_line, request_paths, writes_output_folder
from .robot_options import RobotOptions, parse_joint_list

SCHEMA = "calib.check-joints/1"


def parse_posture(text: str, arm: RobotModel) -> dict[str, float]:
    """'shoulder_pitch=-30,elbow=45' -> {joint name: degrees (metres for a prismatic joint)};
    names are the model's (an iCub's short names or URDF names, any URDF's joint names)."""
    posture: dict[str, float] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        given = name.strip()
        if not sep:
            raise OptionError(f"--q '{shown(item)}': expected NAME=DEGREES")
        name = arm.resolve(given)
        if name is None:
            raise OptionError(f"--q: unknown joint '{shown(given)}' ({arm.title} has no such joint); use "
                              f"{', '.join(arm.joints)}")
        if name in posture:
            raise OptionError(f"--q: joint {shown(name)} is given twice ('{shown(given)}'); give each joint once")
        try:
            posture[name] = float(value)
        except ValueError:
            raise OptionError(f"--q {shown(name)}: '{shown(value.strip())}' is not a number of degrees") from None
        if not np.isfinite(posture[name]):
            raise OptionError(f"--q {name}: the angle must be finite")
    return posture


def check_postures(arm: RobotModel, q_si: np.ndarray, where: str, row_name=lambda row: f"row {row + 1}",
                   allow_out_of_range: bool = False, margin_deg: float = 0.0, columns=None) -> list[str]:
    """Refuse postures (of the joints `columns`, default all; rad, m) outside the URDF
    limits widened by `margin_deg` (none for a prismatic joint), unless
    `allow_out_of_range`; returns a note when every angle is small enough to be radians.

    `where` names the input ("sweeps file X", "--q"); `row_name(row)` labels a row. Typed
    postures use margin 0; measured ones MEASURED_LIMIT_MARGIN_DEG."""
    columns = list(range(len(arm.joints))) if columns is None else list(columns)
    q_si = np.atleast_2d(np.asarray(q_si, dtype=float))
    screen = screen_limits([arm.joints[k] for k in columns], arm.lower_rad[columns], arm.upper_rad[columns], q_si,
                           arm.revolute[columns], margin_deg)
    notes = []
    if screen.angles_look_like_radians():
        notes.append(f"{where}: every angle is within +-3.15, so these look like radians; angles are in degrees")
    if allow_out_of_range:
        return notes
    angles = [e for e in screen.excursions if e.unit == "deg"]
    if angles:
        rows, which = np.nonzero(np.column_stack([e.outside for e in angles]))
        listed = ", ".join(f"{row_name(int(r))} {angles[c].joint} = {np.rad2deg(q_si[r, angles[c].column]):.6g} deg"
                           for r, c in zip(rows[:4], which[:4]))
        more = f" and {len(rows) - 4} more" if len(rows) > 4 else ""
        limits = "; ".join(f"{e.joint} {e.lower:.6g}..{e.upper:.6g}" for e in angles)
        hint = " (they look like radians: angles are in degrees)" if notes else ""
        beyond = f" by more than {margin_deg:g} deg" if margin_deg else ""
        raise DataError(f"{where}: posture(s) outside the URDF joint limits{beyond}: {listed}{more} (limits in deg: "
                        f"{limits}){hint}; check the units and the joint order, or pass --allow-out-of-range to "
                        "use them")
    for e in screen.excursions:  # prismatic joints, metres
        row = int(np.flatnonzero(e.outside)[0])
        raise DataError(f"{where}: {row_name(row)} {e.joint} = {q_si[row, e.column]:.4g} m is outside the URDF "
                        f"limits {e.lower:.4g}..{e.upper:.4g} m (a prismatic joint's position is in metres); pass "
                        "--allow-out-of-range to use it")
    return notes


def _default_note(arm: RobotModel, left: list[int], default: np.ndarray, where: str) -> list[str]:
    """One note naming the joints `left` out (indices) and the positions they took."""
    if not left:
        return []
    values = ", ".join(f"{arm.joints[k]} = {default[k]:.6g} {arm.unit(arm.joints[k])}" for k in left)
    return [f"joints {where} are at 0, or at the middle of their URDF limits when 0 is outside them: {values}"]


@dataclass(frozen=True)
class GravityRequest:
    """What `calib gravity` is asked: one posture (`q`, 'NAME=DEG,...') or a file of
    postures with the CSV to write (`out`), the robot, JSON output (with `q`), and whether
    postures outside the URDF joint limits are accepted."""

    q: str | None = None
    postures: Path | None = None
    out: Path | None = None
    robot: RobotOptions = RobotOptions()
    as_json: bool = False
    allow_out_of_range: bool = False


def run_gravity(request: GravityRequest) -> Outcome:
    """Gravity torque of every arm joint (of every actuated joint of a non-iCub URDF) for
    one posture (--q) or a file of postures; joints not given are at 0, or at the middle
    of their URDF limits when 0 is outside them (:attr:`JointSpace.default_si`)."""
    if (request.q is None) == (request.postures is None):
        raise OptionError("give either --q NAME=DEG,... or --postures FILE")
    if request.postures is not None and request.out is None:
        raise OptionError("--postures needs --out FILE for the torques")
    arm = request.robot.load()
    if request.q is not None:
        return _gravity_of_posture(request, arm)
    return _gravity_of_file(request, arm)


def _gravity_of_posture(request: GravityRequest, arm: RobotModel) -> Outcome:
    """The torques of the one posture of --q, as text or JSON."""
    posture = parse_posture(request.q, arm)
    default = arm.from_si(arm.default_si)  # deg; m for a prismatic joint: inside the limits
    q_shown = np.array([[posture.get(j, default[k]) for k, j in enumerate(arm.joints)]])
    given = [k for k, j in enumerate(arm.joints) if j in posture]  # the defaults are not the user's
    notes = check_postures(arm, arm.to_si(q_shown)[:, given], "--q", lambda row: "the posture",
                           request.allow_out_of_range, columns=given)
    notes += _default_note(arm, [k for k in range(len(arm.joints)) if k not in given], default, "not in --q")
    torque = arm.gravity_torques(arm.to_si(q_shown))[0]
    if request.as_json:
        prismatic = [j for j in arm.joints if arm.unit(j) == "m"]
        document = {"model": arm.label, "side": request.robot.side if arm.icub else None,
                    "q_deg": {j: float(d) for j, d in zip(arm.joints, q_shown[0]) if arm.unit(j) == "deg"},
                    "torque_nm": {j: float(t) for j, t in zip(arm.joints, torque)}}
        if prismatic:  # their positions are metres and their "torques" forces in N
            document.update({"q_m": {j: float(d) for j, d in zip(arm.joints, q_shown[0]) if arm.unit(j) == "m"},
                             "prismatic_joints": prismatic})
        return Outcome(exit_code=0, lines=(dumps_json(document).rstrip("\n"),))
    lines = [f"{arm.title}, gravity torques (N m; N for a prismatic joint):"]
    width = max(15, *(len(j) for j in arm.joints))
    lines += [f"  {j:<{width}} q = {d:8.3f} {arm.unit(j):<3}   tau = {t:10.5f} {'N m' if arm.unit(j) == 'deg' else 'N'}"
              for j, d, t in zip(arm.joints, q_shown[0], torque)]
    lines += [f"note: {note}" for note in notes]
    return Outcome(exit_code=0, lines=tuple(lines))


def _gravity_of_file(request: GravityRequest, arm: RobotModel) -> Outcome:
    """The postures file with a tau_<joint> column per joint (N m), written to `out`."""
    postures, out = Path(request.postures), Path(request.out)
    prepare_output_file(out, [postures])
    frame = read_table(postures, "postures", [])
    unknown = [c for c in frame.columns if c.startswith("q_") and arm.resolve(c[2:]) is None]
    if unknown:
        raise InputFileError(f"postures file {postures}: column {unknown[0]} names no joint of {arm.title}; "
                             f"use q_ followed by one of {', '.join(arm.joints)}")
    if not any(joint_column(frame.columns, j, arm.aliases) for j in arm.joints):
        raise InputFileError(f"postures file {postures}: no q_<joint> column; expected some of "
                             + ", ".join(f"q_{j}" for j in arm.joints))
    numeric_columns(frame, postures, "postures", [c for c in frame.columns if c.startswith("q_")])  # refuse bad values

    def chunks():
        # Chunked so that memory holds the input table plus one chunk of work, not a copy of it all.
        for start in range(0, len(frame), CSV_CHUNK_ROWS):
            chunk = frame.iloc[start : start + CSV_CHUNK_ROWS]
            _, q_rad = table_postures(chunk, postures, "postures", arm, arm.aliases)
            present = [k for k, j in enumerate(arm.joints) if joint_column(chunk.columns, j, arm.aliases)]
            q_rad[:, missing] = arm.default_si[missing]
            check_postures(arm, q_rad[:, present], f"postures file {postures}",
                           lambda row: row_label(postures, start + row), request.allow_out_of_range, columns=present)
            torque = arm.gravity_torques(q_rad)
            yield chunk.assign(**{f"tau_{joint}": torque[:, k] for k, joint in enumerate(arm.joints)})

    missing = [k for k, j in enumerate(arm.joints) if not joint_column(frame.columns, j, arm.aliases)]
    write_csv_chunks(out, chunks(), single_file=True)
    notes = _default_note(arm, missing, arm.from_si(arm.default_si), f"without a column in {postures}")
    return Outcome(exit_code=0, lines=(f"wrote {out} ({len(frame)} postures, {arm.title})",
                                       *(f"note: {note}" for note in notes)))


def _static_samples(log: RobotLog, arm: RobotModel, static: StaticOptions) -> _Samples:
    """One sweeps row per static posture of a joint-state log and checked joint (an
    iCub's main joints, any other robot's every joint), the effort as the measured torque."""
    if log.effort is None or np.isnan(log.effort).any():
        column = 0 if log.effort is None else int(np.flatnonzero(np.isnan(log.effort).any(axis=0))[0])
        raise DataError(f"{log.where}: joint {log.joints[column]} has no effort in some samples; check-joints "
                        "compares the effort (the measured torque) with the model")
    with progress.step("Finding the static postures"):
        stretches = find_static(log.time_s, joint_motion(log.position, arm.revolute), static)
    if not len(stretches.start):
        raise DataError(f"{log.where}: no static segment (every joint slower than {static.speed_deg_s:g} deg/s for "
                        f"at least {static.min_s:g} s after {static.settle_s:g} s of settling); lower --static-min-s "
                        "or raise --static-speed-deg-s")
    q_si = segment_means(log.position, stretches.start, stretches.end)
    torque = segment_means(log.effort, stretches.start, stretches.end)
    main = [k for k, j in enumerate(arm.joints) if j in MAIN_JOINTS or not arm.icub]
    names = np.repeat(np.array([arm.joints[k] for k in main], dtype=object)[None, :], len(q_si), 0).T.ravel()
    q_si = np.tile(q_si, (len(main), 1))
    measured = np.concatenate([torque[:, k] for k in main])
    postures = len(stretches.start)
    return _Samples(log.where, log, names, arm.from_si(q_si), q_si, measured, None, len(names), postures,
                    lambda row: f"static posture {row % postures + 1}")


@dataclass(frozen=True)
class _Samples:
    """The samples to judge, one row each: the swept joint's name, every joint's position
    as files show it (`q_shown`: deg; m for a prismatic joint) and in SI (rad, m), the
    measured torque (N m), the direction of motion (+1/-1, or None); for a log, the
    number of static postures it held."""

    where: str
    log: RobotLog | None  # the joint-state log the static postures come from; None for a sweeps file
    names: np.ndarray
    q_shown: np.ndarray
    q_si: np.ndarray
    measured: np.ndarray
    direction: np.ndarray | None
    n_samples: int
    postures: int | None = None
    row_name: Callable[[int], str] = lambda row: f"row {row + 1}"


def _report(results, checks, inputs, parameters, out_dir: Path, samples: _Samples, arm: RobotModel) -> Path:
    from ..report import joints_report

    return joints_report(results, checks, inputs, parameters, out_dir, exit_code(checks) == 0,
                         held_postures=_held_postures(results, samples, arm.joints))


def _input_parameters(samples: _Samples, request: CheckJointsRequest) -> dict:
    """result.json's words for the input and, for a log, its static detection."""
    if samples.log is None:
        return {"input": "sweeps file"}
    return {"input": "bag static segments" if request.bag is not None else "dumper static segments",
            "static_speed_deg_s": request.static_speed_deg_s, "static_min_s": request.static_min_s,
            "static_postures": samples.postures}


@dataclass(frozen=True)
class CheckJointsRequest:
    """What `calib check-joints` is asked: one input (a sweeps file; a dumper folder with
    its port map; or a bag with its JointState topic), the robot, the static detection of
    a log (deg/s, s), the pass limits (N m RMS, gain error %), whether postures outside
    the URDF limits are used, and the joints to check (--joints text; None: every joint
    in the input)."""

    sweeps_path: Path | None = None
    dumper: Path | None = None
    ports_path: Path | None = None
    bag: Path | None = None
    joint_topic: str | None = None
    robot: RobotOptions = RobotOptions()
    static_speed_deg_s: float = 0.5
    static_min_s: float = 1.0
    tolerance_nm: float = 0.3
    max_gain_error_pct: float = 5.0
    allow_out_of_range: bool = False
    joints: str | None = None

    @property
    def input_paths(self) -> tuple[Path, ...]:
        return request_paths(self)

    @property
    def static(self) -> StaticOptions:
        return StaticOptions(speed_deg_s=self.static_speed_deg_s, min_s=self.static_min_s)

    def validate(self) -> None:
        """Refuse option values before any work."""
        if sum(x is not None for x in (self.sweeps_path, self.dumper, self.bag)) != 1:
            raise OptionError("give one input: a sweeps file (CSV/Parquet), --dumper DIR or --bag DIR")
        if not (np.isfinite(self.tolerance_nm) and self.tolerance_nm > 0):
            raise OptionError("--tolerance-nm must be a positive number")
        if not (np.isfinite(self.max_gain_error_pct) and 0 < self.max_gain_error_pct <= 100):
            raise OptionError("--max-gain-error must be a percentage in (0, 100]")
        if not (np.isfinite(self.static_speed_deg_s) and self.static_speed_deg_s > 0):
            raise OptionError("--static-speed-deg-s must be a positive number")
        if not (np.isfinite(self.static_min_s) and self.static_min_s > 0):
            raise OptionError("--static-min-s must be a positive number of seconds")


@writes_output_folder
def run_check_joints(request: CheckJointsRequest, *, out_dir: Path = Path("reports/check-joints"),
                     write_report: bool = True) -> Outcome:
    """Compare every swept joint's sensor with the model's gravity torques (the joints of
    --joints only, when given)."""
    out_dir = Path(out_dir)
    request.validate()
    arm = request.robot.load()
    chosen = _chosen_joints(arm, request.joints)
    samples = _read_samples(request, arm)
    angle_notes = check_postures(arm, samples.q_si, samples.where, samples.row_name, request.allow_out_of_range,
                                 margin_deg=MEASURED_LIMIT_MARGIN_DEG)
    results = _check_every_joint(arm, samples, request, chosen)
    checks = _checks(results, request.tolerance_nm, request.max_gain_error_pct)
    code = exit_code(checks)
    inputs = _inputs(request, samples)
    parameters = {"model": arm.label, "side": request.robot.side if arm.icub else None,
                  "gravity_m_per_s2": [float(g) for g in arm.gravity_m_per_s2],
                  "tolerance_nm": request.tolerance_nm, "max_gain_error_pct": request.max_gain_error_pct,
                  "allow_out_of_range": request.allow_out_of_range,
                  "other_joints": "held at 0 unless given in the file (an iCub's wrist joints)",
                  **_input_parameters(samples, request)}
    document = {"schema": SCHEMA, "version": __version__, "command_line": command_line(),
                "inputs": [i.summary() for i in inputs], "parameters": parameters, "pass": code == 0,
                "joints": [r.summary() for r in results], "checks": [c.summary() for c in checks]}
    write_json(out_dir / "result.json", document)
    report = _report(results, checks, inputs, parameters, out_dir, samples, arm) if write_report else None
    reader_notes = samples.log.notes if samples.log is not None else ()  # a dropped half line, a bag's folder
    lines = [*_summary_lines(results, checks, arm.title, samples, request.tolerance_nm),
             *(f"note: {note}" for note in dict.fromkeys([*reader_notes, *angle_notes])), verdict_line(checks)]
    failing = [c.name for c in checks if not c.passed]
    return Outcome(exit_code=code, lines=tuple(lines), out_dir=out_dir, report=report, title="Joint torque sensors",
                   summary=f"{len(results)} joints vs {arm.label} gravity; "
                           + (f"failed: {', '.join(failing)}" if failing else "all within tolerance"))


def _inputs(request: CheckJointsRequest, samples: _Samples) -> list:
    """result.json's inputs: the log's files (or the sweeps file) and the port map."""
    sweeps_path = request.sweeps_path
    inputs = samples.log.inputs() if samples.log is not None else [describe_input(Path(sweeps_path))]
    given = [Path(p) for p in (sweeps_path, request.ports_path) if p]
    return inputs + [describe_input(p) for p in given if p != Path(sweeps_path or "")]


def _chosen_joints(arm: RobotModel, joints: str | None) -> set[str] | None:
    """The joints of --joints, by the model's names (None: every joint in the sweeps)."""
    chosen = parse_joint_list(joints)
    if chosen is None:
        return None
    unknown = [name for name in chosen if arm.resolve(name) is None]
    if unknown:
        raise OptionError(f"--joints: {arm.title} has no joint '{shown(unknown[0])}'; use {', '.join(arm.joints)}")
    return {arm.resolve(name) for name in chosen}


def _read_samples(request: CheckJointsRequest, arm: RobotModel) -> _Samples:
    """The samples of a sweeps file, or of the static postures of a dumper log or a bag."""
    from ..sources.bag import BagRequest, read_bag_log
    from ..sources.dumper import read_dumper_states, read_port_map

    urdf_names = [arm.full_name(j) for j in arm.joints]
    if request.dumper is not None:
        log = read_dumper_states(Path(request.dumper), urdf_names, arm.revolute, read_port_map(request.ports_path))
    elif request.bag is not None:
        log = read_bag_log(Path(request.bag), urdf_names, BagRequest(joint_topic=request.joint_topic, wrench=False,
                                                                     fields=("position", "velocity", "effort")))
    else:
        sweeps_path = Path(request.sweeps_path)
        sweeps = read_sweeps(sweeps_path, arm)
        return _Samples(f"sweeps file {sweeps_path}", None, sweeps.names, sweeps.q_shown, sweeps.q_si, sweeps.measured,
                        sweeps.direction, len(sweeps.names), row_name=lambda row: row_label(sweeps_path, row))
    return _static_samples(log, arm, request.static)


def _check_every_joint(arm: RobotModel, samples: _Samples, request: CheckJointsRequest,
                       chosen: set[str] | None = None) -> list[JointCheck]:
    """Each swept joint's sensor (of `chosen` only, when given) against the model's
    gravity torque at its samples."""
    expected_all = arm.gravity_torques(samples.q_si)
    limits = JointLimits(request.tolerance_nm, request.max_gain_error_pct)
    results: list[JointCheck] = []
    for k, joint in enumerate(arm.joints):
        rows = samples.names == joint
        if not rows.any() or (chosen is not None and joint not in chosen):
            continue
        results.append(check_joint(
            joint, samples.q_shown[rows, k], samples.measured[rows], expected_all[rows, k],
            postures_deg=samples.q_shown[rows],
            direction=None if samples.direction is None else samples.direction[rows], limits=limits,
        ))
    if not results:
        raise DataError(f"{samples.where}: no row of the joint(s) {', '.join(sorted(chosen or ()))} "
                        "given by --joints")
    return results


def _checks(results: list[JointCheck], tolerance_nm: float, max_gain_error_pct: float) -> list[Check]:
    checks = [Check(f"{r.name} RMS error", r.rms_error_nm, tolerance_nm, "N m", r.rms_passed,
                    f"gain {r.gain:.4g} +- {r.gain_std:.2g}, offset {r.offset_nm:.3g} +- {r.offset_std_nm:.2g} N m, "
                    f"RMS after correction {r.rms_after_correction_nm:.3g} N m") for r in results]
    # A sensor can sit inside the RMS tolerance with a wrong gain (small torques hide it):
    # the gain of measured against model torque is judged on its own, with its uncertainty.
    checks += [Check(f"{r.name} gain error", r.gain_error_pct, max_gain_error_pct, "%", r.gain_passed,
                     f"{r.gain_verdict()} (measured = gain x model + offset"
                     f"{' + half the band x direction' if both_ways(r.direction) else ''})") for r in results]
    return checks


def _held_postures(results: list[JointCheck], samples: _Samples, joints) -> dict[str, dict[str, tuple[float, float]]]:
    """The range (deg) of every joint's angle over each swept joint's rows."""
    held = {}
    for r in results:
        rows = samples.names == r.name
        held[r.name] = {other: (float(samples.q_shown[rows, k].min()), float(samples.q_shown[rows, k].max()))
                        for k, other in enumerate(joints)}
    return held


def _summary_lines(results: list[JointCheck], checks: list[Check], title: str, samples: _Samples,
                   tolerance_nm: float) -> list[str]:
    width = max([15, *(len(r.name) for r in results)])  # URDF joint names are longer than the iCub's
    lines = [f"{title}, {samples.n_samples} samples"
             + (f" from {samples.postures} static postures" if samples.postures is not None else "")
             + f"; tolerance {tolerance_nm:g} N m RMS",
             f"{'joint':<{width}} {'n':>4} {'RMS err':>8} {'max err':>8} {'R2':>7} {'gain':>14} {'offset N m':>16} "
             f"{'RMS corr.':>9} {'hyst.':>7}  result"]
    failed_joint = {r.name: any(not c.passed for c in checks if c.name.startswith(r.name + " ")) for r in results}
    for r in results:
        hysteresis = "–" if r.hysteresis_nm is None else f"{r.hysteresis_nm:.3g}"
        lines.append(f"{r.name:<{width}} {r.n:>4} {r.rms_error_nm:>8.3g} {r.max_abs_error_nm:>8.3g} {r.r2:>7.4g} "
                     f"{r.gain:>7.4g}+-{r.gain_std:<6.2g} {r.offset_nm:>8.3g}+-{r.offset_std_nm:<6.2g} "
                     f"{r.rms_after_correction_nm:>9.3g} {hysteresis:>7}  {'FAIL' if failed_joint[r.name] else 'pass'}")
    lines.extend(f"note: {r.name} {r.gain_verdict()}" for r in results if not r.gain_passed)
    return lines


def run_shoulder_coupling(r: float | None = None, as_json: bool = False) -> Outcome:
    from ..robot.icub import PULLEY_RATIO, shoulder_coupling

    coupling = shoulder_coupling(PULLEY_RATIO if r is None else r)
    if as_json:
        return Outcome(exit_code=0, lines=(dumps_json(coupling.summary()).rstrip("\n"),))

    def block(title: str, matrix: np.ndarray) -> list[str]:
        return [title] + ["  [" + " ".join(f"{v:9.5f}" for v in row) + " ]" for row in matrix]

    lines = [f"shoulder cable differential, r = {coupling.r:.6g} (1/r = {1 / coupling.r:.6g}); theta = (pitch, roll, yaw)"]
    lines += block("T (motor angles phi = T theta):", coupling.T)
    lines += block("T^T (joint torques tau = T^T xi):", coupling.T_transpose)
    lines += block("T^-T (motor torques xi = T^-T tau):", coupling.T_inverse_transpose)
    lines += block("T^-1 (encoder mapping theta = T^-1 phi):", coupling.T_inverse)
    ti = coupling.T_inverse
    lines.append(f"yaw = {ti[2, 0]:+.5g} phi1 {ti[2, 1]:+.5g} phi2 {ti[2, 2]:+.5g} phi3 (from the motor encoders)")
    return Outcome(exit_code=0, lines=tuple(lines))


@writes_output_folder
def run_simulate_joints(out_dir: Path, *, seed: int = 0, model: str | None = None, side: str = "right",
                        force: bool = False) -> Outcome:
    from ..synth import simulate_joint_sweeps

    out_dir = Path(out_dir)
    if not 0 <= seed < 2**32:
        raise OptionError(f"--seed must be a whole number from 0 to 4294967295, not {seed}")
    frame, truth = simulate_joint_sweeps(seed=seed, model_name=model, side=side)
    write_text(out_dir / "sweeps.csv", csv_text(frame))
    write_json(out_dir / "truth.json", {"schema": "calib.simulate-joints/1", "version": __version__, **truth})
    return Outcome(exit_code=0, lines=(f"sweeps.csv: {len(frame)} samples; the truth in truth.json",), out_dir=out_dir)
