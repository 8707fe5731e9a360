"""The one shape every robot log takes once read, whatever its container (CSV/Parquet
table, yarpdatadumper folder, ROS 2 bag): SI units inside (s, rad, m, N, N m)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .align import Lost

KIND_WRENCH = "wrench"  # fx fy fz (N), tx ty tz (N m)
KIND_COUNTS = "counts"  # ch0..ch5, signed 16-bit ADC counts
KIND_VOLTS = "volts"  # g0..g5, an ATI DAQ sensor's gauge voltages (V)
# The largest wrench reading taken as a measurement (N, N m): no six-axis FT sensor
# measures a million newtons (the largest ATI sensors, the Omega series, are rated at
# some tens of kN), so a reading beyond it is a corrupt value, a unit or a scale error.
MAX_WRENCH_READING = 1e6


def implausible_wrench(values: np.ndarray) -> tuple[int, int] | None:
    """(row, column) of the first reading (N, N m) that is not finite or beyond
    MAX_WRENCH_READING in magnitude, or None. Every reader of wrenches checks with it."""
    values = np.asarray(values, dtype=float)
    bad = ~(np.abs(values) <= MAX_WRENCH_READING)
    if not bad.any():
        return None
    row, column = (int(v[0]) for v in np.nonzero(bad))
    return row, column


@dataclass(frozen=True)
class RobotLog:
    """One robot log.

    Rows are joint samples at `time_s` (s; None for a table of postures without time).
    `position` is rows x `joints` (URDF names; rad, m for a prismatic joint);
    `velocity` (rad/s, m/s) and `effort` (N m, N) where the log has them. `readings`
    (six per sample, `kind` KIND_WRENCH, KIND_COUNTS or KIND_VOLTS) are on the rows' times, or on their own
    stamps `reading_time_s` when the container keeps two streams apart (a bag's topics,
    a table merging two streams). A table may give the sensor's attitude instead of
    joints: `gravity_s` (m/s^2 in the sensor frame) and `rotation` (sensor in the world,
    rows x 3 x 3).

    `recording` numbers the runs between FT gaps; `session` labels each row's session (a
    payload log's `session` column: the sensor zeroed anew in each); `dropped` counts what was left out on
    reading and why, `lost` holds those samples; `paths` are the files read and `names`
    the names they go by in result.json (a dumper's data.log by its port folder);
    `where` names the log in messages ("bag X", "dumper log X", "log file X").
    """

    joints: tuple[str, ...]
    position: np.ndarray
    time_s: np.ndarray | None
    where: str
    source: str = ""
    readings: np.ndarray | None = None
    kind: str | None = None
    reading_time_s: np.ndarray | None = None
    velocity: np.ndarray | None = None
    effort: np.ndarray | None = None
    temperature_c: np.ndarray | None = None
    payload: np.ndarray | None = None
    gravity_s: np.ndarray | None = None
    rotation: np.ndarray | None = None
    recording: np.ndarray | None = None
    session: np.ndarray | None = None
    dropped: dict = field(default_factory=dict)
    lost: Lost | None = None
    paths: tuple[Path, ...] = ()
    names: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    frame_id: str | None = None  # the readings' frame as the container names it (a bag's header.frame_id)

    @property
    def rows(self) -> int:
        return len(self.position)

    def inputs(self) -> list:
        """The files read, by name, with their SHA-256 (:func:`calib.io.describe_input`)."""
        from ..io import describe_input

        return [describe_input(path, self.names.get(path)) for path in dict.fromkeys(self.paths)]


def one_payload(rows: int, label: str) -> np.ndarray:
    """Every row carrying the same payload label (containers without a payload column)."""
    return np.full(rows, label, dtype=object)
