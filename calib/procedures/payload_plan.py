"""`calib payload --plan`: choose the poses to record from a file of candidate postures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import progress
from ..errors import InputFileError, OptionError
from ..io import csv_text, numeric_columns, read_table, write_text
from ..payload import MIN_POSES
from ..payload_plan import plan_poses
from ..sources.table import GRAVITY, QUATERNION, joint_columns, postures as table_postures, quaternion_matrices
from . import Outcome, writes_output_folder
from .payload import _load_sensor
from .robot_options import parse_gravity

def _candidate_gravity(frame, path: Path, sensor_model, world_gravity: np.ndarray) -> np.ndarray:
    """Gravity in the sensor frame (m/s^2) of each candidate: from qx..qw, gx..gz or the
    joints' q_<joint> columns (deg; m for a prismatic joint) and the model."""
    if all(c in frame.columns for c in QUATERNION):
        quaternion = numeric_columns(frame, path, "candidates", QUATERNION)
        rotation = quaternion_matrices(quaternion / np.linalg.norm(quaternion, axis=1)[:, None])
        return np.einsum("nba,b->na", rotation, world_gravity)
    if all(c in frame.columns for c in GRAVITY):
        return numeric_columns(frame, path, "candidates", GRAVITY)
    if sensor_model is None:
        raise InputFileError(f"candidates file {path}: no qx,qy,qz,qw or gx,gy,gz columns; for joint angles "
                             "(q_<joint>) give --urdf and --sensor-frame")
    missing = [j for j, c in zip(sensor_model.joints, joint_columns(frame.columns, sensor_model.joints)) if c is None]
    if missing:
        by_unit = [(unit, [f"q_{j}" for j in missing if sensor_model.unit(j) == unit]) for unit in ("deg", "m")]
        listed = "; ".join(f"{', '.join(names)} ({'degrees' if unit == 'deg' else 'metres, prismatic'})"
                           for unit, names in by_unit if names)
        raise InputFileError(f"candidates file {path}: missing column(s) {listed}")
    _, posture = table_postures(frame, path, "candidates", sensor_model)
    return sensor_model.gravity_in_sensor(posture)


@writes_output_folder
def run_payload_plan(
    candidates_path: Path,
    n: int,
    *,
    model: str | None = None,
    urdf: Path | None = None,
    sensor: str | None = None,
    sensor_frame: str | None = None,
    fixed_frame: str | None = None,
    gravity: str | None = None,
    noise_n: float = 0.1,
    noise_nm: float = 0.005,
    out_dir: Path = Path("reports/payload-plan"),
) -> Outcome:
    """Choose `n` poses of a candidates file by D-optimal design and write them (plan.csv)."""
    out_dir = Path(out_dir)
    if not (np.isfinite(noise_n) and noise_n > 0 and np.isfinite(noise_nm) and noise_nm > 0):
        raise OptionError("--noise-n and --noise-nm must be positive numbers")
    if n < MIN_POSES:
        raise OptionError(f"--plan {n}: at least {MIN_POSES} poses are needed")
    candidates_path = Path(candidates_path)
    world_gravity = np.asarray(parse_gravity(gravity), dtype=float)
    sensor_model = _load_sensor(model, urdf, sensor, sensor_frame, fixed_frame, gravity)
    frame = read_table(candidates_path, "candidates", [])
    gravity_s = _candidate_gravity(frame, candidates_path, sensor_model, world_gravity)
    if n > len(gravity_s):
        raise OptionError(f"--plan {n}: the candidates file has only {len(gravity_s)} postures")
    with progress.step("Choosing the poses (D-optimal)"):
        plan = plan_poses(gravity_s, n, noise_n, noise_nm)
    chosen = frame.iloc[plan.chosen].reset_index(drop=True)
    chosen.insert(0, "pose", np.arange(1, len(chosen) + 1))
    chosen.insert(1, "candidate_row", plan.chosen + 1)
    write_text(out_dir / "plan.csv", csv_text(chosen))
    s = plan.predicted_std
    lines = [f"chose {n} of {len(frame)} candidate poses (D-optimal; noise per averaged pose {noise_n:g} N, "
             f"{noise_nm:g} N m); predicted standard errors:",
             f"  mass            {s[0]:.3g} kg",
             f"  mass x COM      ({s[1]:.3g}, {s[2]:.3g}, {s[3]:.3g}) kg m (divide by the mass for the COM in m)",
             f"  force bias      ({s[4]:.3g}, {s[5]:.3g}, {s[6]:.3g}) N",
             f"  torque bias     ({s[7]:.3g}, {s[8]:.3g}, {s[9]:.3g}) N m",
             "plan.csv: the candidate rows in the order to record"]
    return Outcome(exit_code=0, lines=tuple(lines), out_dir=out_dir)
