"""`calib check-joints`, `calib gravity`, `calib shoulder-coupling`, `calib simulate joints`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..checks import Check, exit_code, verdict_line
from ..dynamics import (MAIN_JOINTS, MEASURED_LIMIT_MARGIN_DEG, ArmModel, arm_postures_rad, check_postures,
                        load_arm_from_options, parse_joint_list, posture_column)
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
from ..joints import JointCheck, check_joint
from . import Outcome, command_line, writes_output_folder

SCHEMA = "calib.check-joints/1"
REQUIRED = ["joint", *[f"q_{j}" for j in MAIN_JOINTS], "tau_measured_nm"]
MAX_JOINT_TORQUE_NM = 1e5  # far above any robot joint; beyond it the column is not in N m


def parse_posture(text: str, arm: ArmModel) -> dict[str, float]:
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
        try:
            posture[name] = float(value)
        except ValueError:
            raise OptionError(f"--q {shown(name)}: '{shown(value.strip())}' is not a number of degrees") from None
        if not np.isfinite(posture[name]):
            raise OptionError(f"--q {name}: the angle must be finite")
    return posture


def run_gravity(
    *, q: str | None = None, postures: Path | None = None, out: Path | None = None, model: str | None = None,
    urdf: Path | None = None, side: str = "right", gravity: str | None = None, as_json: bool = False,
    allow_out_of_range: bool = False,
) -> Outcome:
    """Gravity torque of every arm joint (of every actuated joint of a non-iCub URDF) for
    one posture (--q) or a file of postures; joints not given are at 0."""
    if (q is None) == (postures is None):
        raise OptionError("give either --q NAME=DEG,... or --postures FILE")
    if postures is not None and out is None:
        raise OptionError("--postures needs --out FILE for the torques")
    arm = load_arm_from_options(model, urdf, side, gravity)
    if q is not None:
        posture = parse_posture(q, arm)
        degrees = np.array([[posture.get(j, 0.0) for j in arm.joints]])
        given = [k for k, j in enumerate(arm.joints) if j in posture]  # the joints left at 0 are not the user's
        notes = check_postures(arm, arm.to_si(degrees)[:, given], "--q", lambda row: "the posture", allow_out_of_range,
                               columns=given)
        torque = arm.gravity_torques(arm.to_si(degrees))[0]
        if as_json:
            prismatic = [j for j in arm.joints if arm.unit(j) == "m"]
            document = {"model": arm.label, "side": side if arm.icub else None,
                        "q_deg": {j: float(d) for j, d in zip(arm.joints, degrees[0]) if arm.unit(j) == "deg"},
                        "torque_nm": {j: float(t) for j, t in zip(arm.joints, torque)}}
            if prismatic:  # their positions are metres and their "torques" forces in N
                document.update({"q_m": {j: float(posture.get(j, 0.0)) for j in prismatic},
                                 "prismatic_joints": prismatic})
            return Outcome(exit_code=0, lines=(dumps_json(document).rstrip("\n"),))
        lines = [f"{arm.title}, gravity torques (N m; N for a prismatic joint):"]
        width = max(15, *(len(j) for j in arm.joints))
        lines += [f"  {j:<{width}} q = {d:8.3f} {arm.unit(j):<3}   tau = {t:10.5f} {'N m' if arm.unit(j) == 'deg' else 'N'}"
                  for j, d, t in zip(arm.joints, degrees[0], torque)]
        lines += [f"note: {note}" for note in notes]
        return Outcome(exit_code=0, lines=tuple(lines))
    postures, out = Path(postures), Path(out)
    prepare_output_file(out, [postures])
    frame = read_table(postures, "postures", [])
    unknown = [c for c in frame.columns if c.startswith("q_") and arm.resolve(c[2:]) is None]
    if unknown:
        raise InputFileError(f"postures file {postures}: column {unknown[0]} names no joint of {arm.title}; "
                             f"use q_ followed by one of {', '.join(arm.joints)}")
    if not any(posture_column(frame.columns, arm, j) for j in arm.joints):
        raise InputFileError(f"postures file {postures}: no q_<joint> column; expected some of "
                             + ", ".join(f"q_{j}" for j in arm.joints))
    numeric_columns(frame, postures, "postures", [c for c in frame.columns if c.startswith("q_")])  # refuse bad values

    def chunks():
        # Chunked so that memory holds the input table plus one chunk of work, not a copy of it all.
        for start in range(0, len(frame), CSV_CHUNK_ROWS):
            chunk = frame.iloc[start : start + CSV_CHUNK_ROWS]
            _, q_rad = arm_postures_rad(chunk, postures, "postures", arm)
            present = [k for k, j in enumerate(arm.joints) if posture_column(chunk.columns, arm, j)]
            check_postures(arm, q_rad[:, present], f"postures file {postures}",
                           lambda row: row_label(postures, start + row), allow_out_of_range, columns=present)
            torque = arm.gravity_torques(q_rad)
            yield chunk.assign(**{f"tau_{joint}": torque[:, k] for k, joint in enumerate(arm.joints)})

    write_csv_chunks(out, chunks(), single_file=True)
    return Outcome(exit_code=0, lines=(f"wrote {out} ({len(frame)} postures, {arm.title})",))


def read_sweeps(path: Path, arm: ArmModel):
    """(frame, joint names, postures deg, postures rad, measured N m, direction or None).

    An iCub's sweeps need the main arm joints' columns; any other robot's name its joints
    by their URDF names (q_<joint>, degrees; metres for a prismatic joint), absent ones 0."""
    required = REQUIRED if arm.icub else ["joint", "tau_measured_nm"]
    frame = read_table(path, "sweeps", required, text_columns=["joint"])
    if not any(posture_column(frame.columns, arm, j) for j in arm.joints):
        raise InputFileError(f"sweeps file {path}: no q_<joint> column of {arm.title}; expected some of "
                             + ", ".join(f"q_{j}" for j in arm.joints))
    names = frame["joint"].astype(str).to_numpy()
    resolved = np.array([arm.resolve(name) or "" for name in names], dtype=object)
    bad = np.flatnonzero(resolved == "")
    if bad.size:
        row = int(bad[0])
        raise InputFileError(f"sweeps file {path}, {row_label(path, row)}, column joint: unknown joint "
                             f"'{shown(names[row])}'; use one of {', '.join(arm.joints)}")
    names = resolved
    degrees, q_rad = arm_postures_rad(frame, path, "sweeps", arm)
    measured = numeric_columns(frame, path, "sweeps", ["tau_measured_nm"])[:, 0]
    huge = np.flatnonzero(np.abs(measured) > MAX_JOINT_TORQUE_NM)
    if huge.size:
        row = int(huge[0])
        raise InputFileError(f"sweeps file {path}, {row_label(path, row)}, column tau_measured_nm: {measured[row]:.6g} "
                             f"N m is not a torque a joint sensor reads (|value| above {MAX_JOINT_TORQUE_NM:g} N m); "
                             "check the column's unit")
    direction = None
    if "direction" in frame.columns:
        direction = numeric_columns(frame, path, "sweeps", ["direction"])[:, 0]
        bad = np.flatnonzero(~np.isin(direction, [1.0, -1.0]))
        if bad.size:
            row = int(bad[0])
            raise InputFileError(f"sweeps file {path}, {row_label(path, row)}, column direction: "
                                 f"{direction[row]:g}; use +1 or -1 (the way the joint moved to reach the posture)")
    return frame, names, degrees, q_rad, measured, direction


def read_dumper_sweeps(root: Path, arm: ArmModel, ports_path: Path | None, speed_threshold_deg_s: float,
                       min_duration_s: float):
    """Static postures of the arm from a dumper log, as sweeps: one row per posture and
    main joint, the torque group as the measured torque."""
    from ..dumper import read_arm_state, read_port_map

    port_map = read_port_map(ports_path)
    part = port_map.parts.get(f"{arm.side}_arm", ())
    columns = []
    for joint in arm.joints:
        full = arm.full_name(joint)
        if full not in part:
            raise DataError(f"joint {full} is in no port of the port map (part {arm.side}_arm)")
        columns.append(part.index(full))
    stream = read_arm_state(root, arm.side, port_map, max(columns) + 1)
    return _static_sweeps(arm, stream, columns, speed_threshold_deg_s, min_duration_s)


def read_bag_sweeps(bag: Path, arm: ArmModel, joint_topic: str | None, speed_threshold_deg_s: float,
                    min_duration_s: float):
    """Static postures from a ROS 2 bag's JointState (joints by their URDF names), its
    effort as the measured torque: the same sweeps as from a dumper log."""
    from ..rosbag import joint_state_stream

    stream = joint_state_stream(Path(bag), [arm.full_name(j) for j in arm.joints], joint_topic, arm.revolute)
    return _static_sweeps(arm, stream, list(range(len(arm.joints))), speed_threshold_deg_s, min_duration_s)


def _static_sweeps(arm: ArmModel, stream, columns: list[int], speed_threshold_deg_s: float, min_duration_s: float):
    """One sweeps row per static posture and checked joint (an iCub's main joints, any
    other robot's every joint)."""
    from ..dumper import static_postures

    static = static_postures(stream, speed_threshold_deg_s, min_duration_s)
    degrees_all = static.q_deg[:, columns]
    torque_all = static.torque_nm[:, columns]
    main = [k for k, j in enumerate(arm.joints) if j in MAIN_JOINTS or not arm.icub]
    names = np.repeat(np.array([arm.joints[k] for k in main], dtype=object)[None, :], len(degrees_all), 0).T.ravel()
    degrees = np.tile(degrees_all, (len(main), 1))
    measured = np.concatenate([torque_all[:, k] for k in main])
    return stream.path, static, names, degrees, arm.to_si(degrees), measured, None


@dataclass(frozen=True)
class _Samples:
    """The samples to judge, one row each: the swept joint's name, every joint's angle
    (deg and rad), the measured torque (N m), the direction of motion (+1/-1, or None)."""

    path: Path
    static: Any  # the dumper's static segments, or None for a sweeps file
    names: np.ndarray
    degrees: np.ndarray
    q_rad: np.ndarray
    measured: np.ndarray
    direction: np.ndarray | None
    n_samples: int


@writes_output_folder
def run_check_joints(
    sweeps_path: Path | None = None,
    *,
    dumper: Path | None = None,
    ports_path: Path | None = None,
    static_speed_deg_s: float = 0.5,
    static_min_s: float = 1.0,
    model: str | None = None,
    urdf: Path | None = None,
    side: str = "right",
    gravity: str | None = None,
    tolerance_nm: float = 0.3,
    max_gain_error_pct: float = 5.0,
    allow_out_of_range: bool = False,
    out_dir: Path = Path("reports/check-joints"),
    write_report: bool = True,
    joints: str | None = None,
    bag: Path | None = None,
    joint_topic: str | None = None,
) -> Outcome:
    """Compare every swept joint's sensor with the model's gravity torques (the joints of
    --joints only, when given)."""
    out_dir = Path(out_dir)
    if sum(x is not None for x in (sweeps_path, dumper, bag)) != 1:
        raise OptionError("give one input: a sweeps file (CSV/Parquet), --dumper DIR or --bag DIR")
    if not (np.isfinite(tolerance_nm) and tolerance_nm > 0):
        raise OptionError("--tolerance-nm must be a positive number")
    if not (np.isfinite(max_gain_error_pct) and 0 < max_gain_error_pct <= 100):
        raise OptionError("--max-gain-error must be a percentage in (0, 100]")
    given = [Path(p) for p in (sweeps_path, ports_path) if p]
    arm = load_arm_from_options(model, urdf, side, gravity)
    chosen = _chosen_joints(arm, joints)
    samples = _read_samples(sweeps_path, dumper, ports_path, arm, static_speed_deg_s, static_min_s, bag, joint_topic)
    angle_notes = check_postures(arm, samples.q_rad, f"sweeps file {samples.path}",
                                 lambda row: row_label(samples.path, row), allow_out_of_range,
                                 margin_deg=MEASURED_LIMIT_MARGIN_DEG)
    results = _check_every_joint(arm, samples, tolerance_nm, max_gain_error_pct, chosen)
    checks = _checks(results, tolerance_nm, max_gain_error_pct)
    code = exit_code(checks)
    inputs = [describe_input(p) for p in dict.fromkeys([samples.path, *given])]
    source = "bag static segments" if bag is not None else "dumper static segments"
    parameters = {"model": arm.label, "side": side if arm.icub else None,
                  "gravity_m_per_s2": [float(g) for g in arm.gravity_m_per_s2],
                  "tolerance_nm": tolerance_nm, "max_gain_error_pct": max_gain_error_pct,
                  "allow_out_of_range": allow_out_of_range,
                  "other_joints": "held at 0 unless given in the file (an iCub's wrist joints)",
                  "input": source if samples.static is not None else "sweeps file"}
    if samples.static is not None:
        parameters.update({"static_speed_deg_s": static_speed_deg_s, "static_min_s": static_min_s,
                           "static_postures": int(len(samples.static.q_deg))})
    document = {"schema": SCHEMA, "version": __version__, "command_line": command_line(),
                "inputs": [i.summary() for i in inputs], "parameters": parameters, "pass": code == 0,
                "joints": [r.summary() for r in results], "checks": [c.summary() for c in checks]}
    write_json(out_dir / "result.json", document)
    report = None
    if write_report:
        from ..report import joints_report

        report = joints_report(results, checks, inputs, parameters, out_dir, code == 0,
                               held_postures=_held_postures(results, samples, arm.joints))
    lines = [*_summary_lines(results, checks, arm.title, samples, tolerance_nm),
             *(f"note: {note}" for note in angle_notes), verdict_line(checks)]
    failing = [c.name for c in checks if not c.passed]
    return Outcome(exit_code=code, lines=tuple(lines), out_dir=out_dir, report=report, title="Joint torque sensors",
                   summary=f"{len(results)} joints vs {arm.label} gravity; "
                           + (f"failed: {', '.join(failing)}" if failing else "all within tolerance"))


def _chosen_joints(arm: ArmModel, joints: str | None) -> set[str] | None:
    """The joints of --joints, by the model's names (None: every joint in the sweeps)."""
    chosen = parse_joint_list(joints)
    if chosen is None:
        return None
    unknown = [name for name in chosen if arm.resolve(name) is None]
    if unknown:
        raise OptionError(f"--joints: {arm.title} has no joint '{shown(unknown[0])}'; use {', '.join(arm.joints)}")
    return {arm.resolve(name) for name in chosen}


def _read_samples(sweeps_path: Path | None, dumper: Path | None, ports_path: Path | None, arm: ArmModel,
                  static_speed_deg_s: float, static_min_s: float, bag: Path | None = None,
                  joint_topic: str | None = None) -> _Samples:
    """The samples of a sweeps file, or of the static postures of a dumper log or a bag."""
    if dumper is not None or bag is not None:
        source, static, names, degrees, q_rad, measured, direction = (
            read_dumper_sweeps(Path(dumper), arm, ports_path, static_speed_deg_s, static_min_s) if dumper is not None
            else read_bag_sweeps(Path(bag), arm, joint_topic, static_speed_deg_s, static_min_s))
        return _Samples(source, static, names, degrees, q_rad, measured, direction, len(names))
    sweeps_path = Path(sweeps_path)
    frame, names, degrees, q_rad, measured, direction = read_sweeps(sweeps_path, arm)
    return _Samples(sweeps_path, None, names, degrees, q_rad, measured, direction, len(frame))


def _check_every_joint(arm: ArmModel, samples: _Samples, tolerance_nm: float, max_gain_error_pct: float,
                       chosen: set[str] | None = None) -> list[JointCheck]:
    """Each swept joint's sensor (of `chosen` only, when given) against the model's
    gravity torque at its samples."""
    expected_all = arm.gravity_torques(samples.q_rad)
    results: list[JointCheck] = []
    for k, joint in enumerate(arm.joints):
        rows = samples.names == joint
        if not rows.any() or (chosen is not None and joint not in chosen):
            continue
        results.append(check_joint(
            joint, samples.degrees[rows, k], samples.measured[rows], expected_all[rows, k],
            postures_deg=samples.degrees[rows],
            direction=None if samples.direction is None else samples.direction[rows], tolerance_nm=tolerance_nm,
            max_gain_error_pct=max_gain_error_pct,
        ))
    if not results:
        raise DataError(f"sweeps file {samples.path}: no row of the joint(s) {', '.join(sorted(chosen or ()))} "
                        "given by --joints")
    return results


def _checks(results: list[JointCheck], tolerance_nm: float, max_gain_error_pct: float) -> list[Check]:
    checks = [Check(f"{r.name} RMS error", r.rms_error_nm, tolerance_nm, "N m", r.rms_passed,
                    f"gain {r.gain:.4g} +- {r.gain_std:.2g}, offset {r.offset_nm:.3g} +- {r.offset_std_nm:.2g} N m, "
                    f"RMS after correction {r.rms_after_correction_nm:.3g} N m") for r in results]
    # A sensor can sit inside the RMS tolerance with a wrong gain (small torques hide it):
    # the gain of measured against model torque is judged on its own, with its uncertainty.
    checks += [Check(f"{r.name} gain error", r.gain_error_pct, max_gain_error_pct, "%", r.gain_passed,
                     f"{r.gain_verdict()} (measured = gain x model + offset)") for r in results]
    return checks


def _held_postures(results: list[JointCheck], samples: _Samples, joints) -> dict[str, dict[str, tuple[float, float]]]:
    """The range (deg) of every joint's angle over each swept joint's rows."""
    held = {}
    for r in results:
        rows = samples.names == r.name
        held[r.name] = {other: (float(samples.degrees[rows, k].min()), float(samples.degrees[rows, k].max()))
                        for k, other in enumerate(joints)}
    return held


def _summary_lines(results: list[JointCheck], checks: list[Check], title: str, samples: _Samples,
                   tolerance_nm: float) -> list[str]:
    width = max([15, *(len(r.name) for r in results)])  # URDF joint names are longer than the iCub's
    lines = [f"{title}, {samples.n_samples} samples"
             + (f" from {len(samples.static.q_deg)} static postures" if samples.static is not None else "")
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
    from ..coupling import PULLEY_RATIO, shoulder_coupling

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
