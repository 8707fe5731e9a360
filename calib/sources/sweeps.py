"""Joint sweeps files (docs/formats.md, joint sweeps): one row per static posture, the
swept joint's name, every joint's q_<joint> (degrees; metres for a prismatic joint;
absent columns 0), the joint sensor's torque and the direction of motion."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..io import numeric_columns, read_table, row_label, shown
from ..robot.icub import MAIN_JOINTS
from .table import joint_column, postures

REQUIRED = ["joint", *[f"q_{j}" for j in MAIN_JOINTS], "tau_measured_nm"]
MAX_JOINT_TORQUE_NM = 1e5  # far above any robot joint; beyond it the column is not in N m


@dataclass(frozen=True)
class Sweeps:
    """Per row: the swept joint (the model's name), every joint's position as written
    (deg; m for a prismatic joint) and in SI (rad, m), the measured torque (N m) and the
    direction (+1/-1; None without the column)."""

    names: np.ndarray
    q_shown: np.ndarray
    q_si: np.ndarray
    measured: np.ndarray
    direction: np.ndarray | None


def read_sweeps(path: Path, arm) -> Sweeps:
    """A sweeps file of the joints of `arm` (a :class:`calib.robot.model.RobotModel`).

    An iCub's sweeps need the main arm joints' columns; any other robot's name its joints
    by their URDF names (q_<joint>, degrees; metres for a prismatic joint), absent ones 0."""
    required = REQUIRED if arm.icub else ["joint", "tau_measured_nm"]
    frame = read_table(path, "sweeps", required, text_columns=["joint"])
    if not any(joint_column(frame.columns, j, arm.aliases) for j in arm.joints):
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
    q_shown, q_si = postures(frame, path, "sweeps", arm, arm.aliases)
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
    return Sweeps(names, q_shown, q_si, measured, direction)


