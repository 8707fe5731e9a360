"""kth force_torque_tools' measurement file (``ft_calib_meas.txt``, docs/formats.md) read
into a :class:`calib.sources.log.RobotLog` of static poses for `calib payload`.

force_torque_sensor_calib's ft_calib_node writes two header lines and one line per pose
(saveMeasurements, kth-ros-pkg/force_torque_tools):

    % gravity , f/t measurements all expressed in F/T sensor frame
    % [gx, gy, gz, fx, fy, fz, tx, ty, tz]
    gx gy gz fx fy fz tx ty tz

with g the accelerometer's gravity vector turned into the sensor frame (m/s^2) and the
wrench the *negated* mean of the pose's readings (the node negates its average before it
stores and fits it: -w = H(g) p). Both are in the sensor frame, so no URDF is needed.

Sign of g: kth's PR #18 (2021) negated the gravity vector. A file from 2021 on holds the
gravity (pointing down: calib's g); an older one holds the accelerometer's reading as it
comes (pointing up at rest), read with ``before_2021`` (g negated). The wrench columns
mean the same in both: calib's reading is their negative.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .log import KIND_WRENCH, RobotLog

MAX_KTH_BYTES = 16 * 1024 * 1024  # a pose per line: far beyond any calibration
COLUMNS = ("gx", "gy", "gz", "fx", "fy", "fz", "tx", "ty", "tz")


def is_kth_measurements(path: Path) -> bool:
    """Whether a log file is kth's measurement file: its first line is a '%' comment (the
    node's header; a CSV or Parquet log never starts so)."""
    try:
        with open(path, "rb") as handle:
            start = handle.read(256)
    except OSError:
        return False
    return start.lstrip().startswith(b"%")


def read_kth_measurements(path: Path, before_2021: bool = False, gravity_norm: float = 9.81) -> RobotLog:
    """The poses of a kth measurement file: gravity in the sensor frame (m/s^2, pointing
    down) and the reading (N, N m) of each pose, every line one static pose. Refused, by
    line: a line of other than nine numbers, a non-finite value, a gravity whose norm is
    not within 20 % of `gravity_norm`; and a file without a pose."""
    from ..io import read_small_text, shown

    path = Path(path)
    text = read_small_text(path, "kth measurement", MAX_KTH_BYTES)
    rows = []
    for number, line in enumerate(text.splitlines(), 1):
        body = line.strip()
        if not body or body.startswith("%"):
            continue
        tokens = body.replace(",", " ").split()
        where = f"kth measurement file {path}, line {number}"
        if len(tokens) != len(COLUMNS):
            raise InputFileError(f"{where}: {len(tokens)} values; a line holds nine: {' '.join(COLUMNS)}")
        try:
            values = [float(t) for t in tokens]
        except ValueError:
            bad = next(t for t in tokens if not _is_number(t))
            raise InputFileError(f"{where}: '{shown(bad)}' is not a number") from None
        if not np.all(np.isfinite(values)):
            raise InputFileError(f"{where}: a value is not finite")
        norm = float(np.linalg.norm(values[:3]))
        if abs(norm - gravity_norm) > 0.2 * gravity_norm:
            raise InputFileError(f"{where}: gravity gx gy gz has norm {norm:.4g} m/s^2, not about {gravity_norm:.3g}")
        rows.append(values)
    if not rows:
        raise InputFileError(f"kth measurement file {path}: no pose (only comment lines)")
    table = np.array(rows)
    gravity_s = -table[:, :3] if before_2021 else table[:, :3]
    meaning = ("before kth's PR #18 (--kth-before-2021): g is the accelerometer's reading, negated here"
               if before_2021 else "kth's convention since PR #18 (2021): g is the gravity; for an older file pass "
                                   "--kth-before-2021")
    return RobotLog(joints=(), position=np.zeros((len(table), 0)), time_s=None, where=f"kth measurement file {path}",
                    source="kth force_torque_tools measurement file (gravity and wrench in the sensor frame)",
                    readings=-table[:, 3:], kind=KIND_WRENCH, gravity_s=gravity_s, paths=(path,),
                    notes=(f"kth measurement file {path.name}: {len(table)} poses; the wrench columns are minus the "
                           f"readings (as kth stores them); {meaning}",))


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True
