"""CSV/Parquet logs (docs/formats.md) read into a :class:`calib.sources.log.RobotLog`.

Joint columns are `q_<joint>` (URDF names, or an alias: an iCub's short names), in
degrees for revolute and continuous joints and metres for prismatic ones: the one place
where a table's positions become SI. The readings are the raw channels ch0..ch5 (signed
16-bit counts), an ATI DAQ sensor's gauge voltages g0..g5 (V) or the wrench fx..tz (N,
N m); optional `time_s` (s), `temperature_c`
(C) and `payload` (labels). A payload log may give the sensor's attitude instead of
joints: its orientation in the world qx qy qz qw, or the gravity in the sensor frame gx
gy gz (m/s^2), and may merge two streams on their own stamps (rows where one stream's
cells are empty).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from .. import AXES, CHANNELS
from ..ati import GAUGES
from ..errors import DataError, InputFileError
from ..ft import ADC_MAX, ADC_MIN
from .log import KIND_COUNTS, KIND_VOLTS, KIND_WRENCH, MAX_WRENCH_READING, RobotLog, implausible_wrench

QUATERNION = ("qx", "qy", "qz", "qw")
GRAVITY = ("gx", "gy", "gz")



def joint_column(columns, joint: str, aliases: dict | None = None) -> str | None:
    """The column of `joint`: q_<joint>, or q_<alias> for an alias of it (`aliases`:
    alias -> joint; an iCub's q_shoulder_pitch for r_shoulder_pitch or the reverse)."""
    names = [f"q_{joint}"] + [f"q_{alias}" for alias, target in (aliases or {}).items() if target == joint]
    return next((name for name in names if name in columns), None)


def joint_columns(columns, joints: Sequence[str], aliases: dict | None = None) -> list[str | None]:
    """:func:`joint_column` of each joint (None where the table has no column for it)."""
    return [joint_column(columns, joint, aliases) for joint in joints]


def postures(frame, path: Path, what: str, space, aliases: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Postures of the joints of `space` (a :class:`calib.robot.joints.JointSpace`) in
    boundary units (deg; m for a prismatic joint) and SI (rad, m), rows x joints; absent
    columns (an iCub's wrist, joints that did not move) are 0."""
    from ..io import numeric_columns

    columns = joint_columns(frame.columns, space.joints, aliases)
    present = [c for c in columns if c is not None]
    values = numeric_columns(frame, path, what, present)
    boundary = np.zeros((len(frame), len(columns)))
    for k, column in enumerate(columns):
        if column is not None:
            boundary[:, k] = values[:, present.index(column)]
    return boundary, space.to_si(boundary)


@dataclass(frozen=True)
class TableRequest:
    """What to read of a table log.

    `space`: the model whose joints (all needed) the log gives (a JointSpace; None: the
    attitude columns only), `aliases` other column names of them and `needed_for` what
    they are needed for (messages). `kinds`: the readings accepted (counts, volts, wrench).
    `temperature`: temperature_c is needed; `payloads`: the known payload labels (None:
    no payload column). `world_gravity` (m/s^2): the attitude columns are accepted
    instead of joints, and two streams may be merged (a payload log).
    """

    space: object = None
    aliases: dict = field(default_factory=dict)
    needed_for: str = ""
    kinds: tuple[str, ...] = (KIND_COUNTS, KIND_VOLTS, KIND_WRENCH)
    temperature: bool = False
    payloads: Sequence[str] | None = None
    world_gravity: np.ndarray | None = None
    allow_saturated: bool = False


def read_table_log(path: Path, request: TableRequest) -> RobotLog:
    """A CSV/Parquet log as a RobotLog (see the module's description)."""
    from ..io import read_table

    path = Path(path)
    payload_log = request.world_gravity is not None
    frame = read_table(path, "log", list(AXES) if payload_log else [],
                       text_columns=(["payload"] if request.payloads is not None else [])
                       + (["session"] if payload_log else []))
    if payload_log:
        return _payload_log(frame, path, request)
    readings, kind = _readings(frame, path, request)
    if request.temperature and "temperature_c" not in frame.columns:
        raise InputFileError(f"log file {path}: missing column(s) temperature_c, which --temperature needs")
    from ..io import numeric_columns

    position = _joints(frame, path, request)
    temperature = numeric_columns(frame, path, "log", ["temperature_c"])[:, 0] if request.temperature else None
    time_s = _recordings_time(frame, path)
    return RobotLog(joints=tuple(request.space.joints), position=position, time_s=time_s, where=f"log file {path}",
                    source="log file", readings=readings, kind=kind, temperature_c=temperature,
                    payload=_payload_labels(frame, path, request.payloads), paths=(path,),
                    notes=radians_note(f"log file {path}", request.space, position))


def _joints(frame, path: Path, request: TableRequest, rows=None) -> np.ndarray:
    """Every joint of the request's model, SI (rad, m); a missing column is refused."""
    from ..io import numeric_columns

    space = request.space
    columns = joint_columns(frame.columns, space.joints, request.aliases)
    for joint, column in zip(space.joints, columns):
        if column is None:
            unit = "metres" if space.unit(joint) == "m" else "degrees"
            raise InputFileError(f"log file {path}: missing column q_{joint} ({unit}): joint {joint} is needed for "
                                 f"{request.needed_for}; write 0 if it did not move")
    values = numeric_columns(frame, path, "log", columns)
    return space.to_si(values if rows is None else values[rows])


RADIANS_NOTE = "these look like radians"


@contextlib.contextmanager
def radians_hint(log: RobotLog) -> Iterator[None]:
    """A refusal of the data (DataError) inside the block carries the log's radians note
    (:func:`radians_note`), if it has one: the likely cause of what went wrong."""
    try:
        yield
    except DataError as exc:
        hint = next((note for note in log.notes if RADIANS_NOTE in note), None)
        if hint is None:
            raise
        raise DataError(f"{exc} (note: {hint})") from None


def radians_note(where: str, space, position_si: np.ndarray) -> tuple[str, ...]:
    """A note when a moving log's angles (given in degrees, here SI) all stay within
    +-pi degrees while the URDF ranges span tens of degrees: radians typed where degrees
    are asked (:meth:`calib.sources.limits.LimitScreen.log_looks_like_radians`)."""
    from .limits import screen_limits

    screen = screen_limits(space.joints, space.lower_rad, space.upper_rad, position_si, space.revolute)
    if not (screen.rows and screen.log_looks_like_radians()):
        return ()
    return (f"{where}: every angle is within +-3.15 deg (largest {screen.largest_angle_deg:.3g}) while the URDF "
            f"ranges span up to {screen.largest_range_deg:.0f} deg: {RADIANS_NOTE}; the q_ columns are in degrees",)


def _readings(frame, path: Path, request: TableRequest) -> tuple[np.ndarray, str]:
    """The six readings and their kind; counts outside 16 bits are refused, and counts
    at a rail unless `allow_saturated`."""
    from ..io import numeric_columns, row_label

    groups = [(kind, names) for kind, names in ((KIND_COUNTS, CHANNELS), (KIND_VOLTS, GAUGES), (KIND_WRENCH, AXES))
              if kind in request.kinds or kind == KIND_WRENCH]
    found = [(kind, names) for kind, names in groups if all(c in frame.columns for c in names)]
    for _, names in groups:
        partial = [c for c in names if c not in frame.columns]
        if 0 < len(partial) < 6 and not found:
            raise InputFileError(f"log file {path}: missing column(s) {', '.join(partial)}; the readings are "
                                 f"{', '.join(names)}")
    if len(found) != 1:
        given = " or ".join(f"{names[0]}..{names[-1]}" for _, names in groups)
        raise InputFileError(f"log file {path}: give one set of readings, {given} "
                             f"({'several' if found else 'none'} found)")
    kind, names = found[0]
    if kind == KIND_WRENCH:
        return checked_wrench(numeric_columns(frame, path, "log", AXES), path), kind
    if kind != KIND_COUNTS:
        return numeric_columns(frame, path, "log", names), kind
    readings = numeric_columns(frame, path, "log", CHANNELS)
    outside = (readings < ADC_MIN) | (readings > ADC_MAX)
    if outside.any():
        row, col = (int(v[0]) for v in np.nonzero(outside))
        raise InputFileError(f"log file {path}, {row_label(path, row)}, column {CHANNELS[col]}: "
                             f"{readings[row, col]:g} is not a signed 16-bit ADC count")
    if not request.allow_saturated:
        rails = (readings <= ADC_MIN) | (readings >= ADC_MAX)
        if rails.any():
            rows, cols = np.nonzero(rails)
            listed = ", ".join(f"{row_label(path, int(r))} {CHANNELS[c]}" for r, c in zip(rows[:4], cols[:4]))
            more = f" and {len(rows) - 4} more" if len(rows) > 4 else ""
            raise DataError(f"log file {path}: saturated samples at {ADC_MIN} or {ADC_MAX}: {listed}{more}; "
                            "pass --allow-saturated to use them anyway")
    return readings, KIND_COUNTS


def _payload_labels(frame, path: Path, known) -> np.ndarray | None:
    """The payload column (labels of `known`); None when not asked for, 'none' when absent."""
    from ..io import row_label, shown

    if known is None:
        return None
    if "payload" not in frame.columns:
        return np.full(len(frame), "none", dtype=object)
    column = frame["payload"]  # read_table's text column: a categorical of stripped strings
    categories = np.asarray([str(label) for label in column.cat.categories], dtype=object)
    codes = column.cat.codes.to_numpy()  # label by label, not row by row: a million rows cost nothing
    unknown = np.flatnonzero(np.isin(codes, [k for k, label in enumerate(categories) if label not in known]))
    if unknown.size:
        row = int(unknown[0])
        raise InputFileError(f"log file {path}, {row_label(path, row)}, column payload: unknown payload "
                             f"'{shown(categories[codes[row]])}'; define it in --payloads (known: "
                             f"{shown(', '.join(sorted(known)))})")
    return categories[codes]


MAX_TIME_RESETS_SHARE = 0.01  # of the rows: more rows where time goes back is not a few joined recordings


def _recordings_time(frame, path: Path) -> np.ndarray | None:
    """time_s (s) of a log that may join a few recordings (each starting its clock again:
    a new recording where time goes back); None without the column. Refused when time
    never advances (one value throughout) or goes back at more than
    MAX_TIME_RESETS_SHARE of the rows (at least 10): a reversed or shuffled column, or not
    a time at all, would make every row a recording of its own, and the screening and the
    folds by time would have nothing to work on."""
    from ..io import numeric_columns, row_label

    if "time_s" not in frame.columns:
        return None
    time_s = numeric_columns(frame, path, "log", ["time_s"])[:, 0]
    if len(time_s) > 1 and float(np.ptp(time_s)) == 0:
        raise InputFileError(f"log file {path}, column time_s: time never advances ({time_s[0]:g} s on every row); "
                             "give the samples' times, or drop the column to treat the log as untimed")
    back = np.flatnonzero(np.diff(time_s) < 0)
    if back.size > max(10, MAX_TIME_RESETS_SHARE * len(time_s)):
        row = int(back[0]) + 1
        raise InputFileError(f"log file {path}, {row_label(path, row)}, column time_s: time goes back at {back.size} "
                             f"of {len(time_s)} rows (first here: {time_s[row]:g} s after {time_s[row - 1]:g} s); a log "
                             "may join a few recordings, each starting its clock again, not this many: give the rows "
                             "in time order")
    return time_s


def _time_column(frame, path: Path) -> np.ndarray | None:
    """time_s (s), refused when it goes backwards; None without the column."""
    from ..io import numeric_columns, row_label

    if "time_s" not in frame.columns:
        return None
    time_s = numeric_columns(frame, path, "log", ["time_s"])[:, 0]
    backwards = np.flatnonzero(np.diff(time_s) < 0)
    if backwards.size:
        raise InputFileError(f"log file {path}, {row_label(path, int(backwards[0]) + 1)}, column time_s: time goes "
                             "backwards; the log must be one recording in time order")
    return time_s


def _payload_log(frame, path: Path, request: TableRequest) -> RobotLog:
    """A payload log: fx..tz and the joints (q_<joint>, needs the model) or the attitude
    (qx..qw or gx..gz); with time_s two streams may be merged, without it every row is
    one static pose. A `session` column labels each row's session (kept for the motion
    rows)."""
    time_s = _time_column(frame, path)
    notes = () if time_s is not None else (f"log file {path} has no time_s: every row is one static pose",)
    has_q = all(c in frame.columns for c in QUATERNION)
    has_g = all(c in frame.columns for c in GRAVITY)
    if has_q and has_g:
        raise InputFileError(f"log file {path}: give the orientation qx,qy,qz,qw or the gravity gx,gy,gz, not both")
    if not (has_q or has_g) and request.space is None:
        raise InputFileError(f"log file {path}: no qx,qy,qz,qw or gx,gy,gz columns; for joint angles (q_<joint>) "
                             "give --urdf and --sensor-frame")
    if has_q or has_g:
        columns = QUATERNION if has_q else GRAVITY
    else:
        columns = joint_columns(frame.columns, request.space.joints, request.aliases)
        if None in columns:
            _joints(frame, path, request)  # names the missing column
    motion_rows, wrench_rows, wrench = _streams(frame, path, columns, time_s is not None)
    rows = np.flatnonzero(motion_rows)
    attitude = {}
    if has_q or has_g:
        attitude = _attitude(frame, path, rows, has_q, request.world_gravity)
        joints, position = (), np.zeros((len(rows), 0))
        source = ("sensor orientations (qx, qy, qz, qw) in the world" if has_q
                  else "gravity in the sensor frame (gx, gy, gz)")
    else:
        joints, position = tuple(request.space.joints), _joints(frame, path, request, motion_rows)
        source = "joint angles (q_<joint>) and the URDF"
        notes += radians_note(f"log file {path}", request.space, position)
    return RobotLog(joints=joints, position=position, time_s=None if time_s is None else time_s[motion_rows],
                    where=f"log file {path}", source=source, readings=wrench, kind=KIND_WRENCH,
                    reading_time_s=None if time_s is None else time_s[wrench_rows], paths=(path,), notes=notes,
                    session=frame["session"].astype(str).to_numpy()[rows] if "session" in frame.columns else None,
                    **attitude)


def _attitude(frame, path: Path, rows: np.ndarray, has_q: bool, world_gravity: np.ndarray, what: str = "log") -> dict:
    """The gravity in the sensor frame (m/s^2) of each motion row, and with a quaternion
    the sensor's rotation in the world. `what` names the file in messages ("log",
    "candidates")."""
    from ..io import numeric_columns, row_label

    if has_q:
        quaternion = unit_quaternions(numeric_columns(frame, path, what, QUATERNION)[rows], path, rows, f"{what} file")
        rotation = quaternion_matrices(quaternion)  # sensor in the world
        return {"rotation": rotation, "gravity_s": np.einsum("nba,b->na", rotation, world_gravity)}
    gravity_s = numeric_columns(frame, path, what, GRAVITY)[rows]
    norms = np.linalg.norm(gravity_s, axis=1)
    expected = float(np.linalg.norm(world_gravity))
    bad = np.flatnonzero(np.abs(norms - expected) > 0.2 * expected)
    if bad.size:
        raise InputFileError(f"{what} file {path}, {row_label(path, int(rows[bad[0]]))}: gravity gx,gy,gz has "
                             f"norm {norms[bad[0]]:.4g} m/s^2, not about {expected:.3g}; give it in m/s^2")
    return {"gravity_s": gravity_s}


def _streams(frame, path: Path, motion_columns, timed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the motion stream and of the wrench stream, and the wrench: a log that
    merges two streams on their own stamps leaves the other stream's cells empty in a
    row (both may be filled). Empty cells are filled with 0 where a whole group is empty
    (so that every other missing or bad value is still refused by row and column), and
    those rows leave that stream. Without time every row is a pose: every cell needed."""
    from ..io import numeric_columns, row_label

    motion_columns = list(motion_columns)
    motion_empty = frame[motion_columns].isna().all(axis=1).to_numpy()
    wrench_empty = frame[list(AXES)].isna().all(axis=1).to_numpy()
    if not timed and (motion_empty.any() or wrench_empty.any()):
        motion_empty = wrench_empty = np.zeros(len(frame), dtype=bool)
    both = motion_empty & wrench_empty
    if both.any():
        raise InputFileError(f"log file {path}, {row_label(path, int(np.flatnonzero(both)[0]))}: neither joints nor "
                             "wrench; remove empty rows")
    if motion_empty.any() or wrench_empty.any():  # the frame is this reader's own copy
        frame.loc[motion_empty, motion_columns] = 0.0
        frame.loc[wrench_empty, list(AXES)] = 0.0
    wrench_all = checked_wrench(numeric_columns(frame, path, "log", AXES), path)
    return ~motion_empty, ~wrench_empty, wrench_all[~wrench_empty]


def checked_wrench(wrench: np.ndarray, path: Path, rows=None) -> np.ndarray:
    """The readings fx..tz (N, N m) of a table, refused at the first that no sensor reads
    (:func:`calib.sources.log.implausible_wrench`), naming its row and column. `rows`:
    the table rows of `wrench`'s rows (default: the same)."""
    from .. import AXIS_UNITS
    from ..io import row_label

    found = implausible_wrench(wrench)
    if found is not None:
        row, column = found
        table_row = row if rows is None else int(rows[row])
        raise InputFileError(f"log file {path}, {row_label(path, table_row)}, column {AXES[column]}: "
                             f"{wrench[row, column]:.4g} {AXIS_UNITS[column]} is not a plausible reading (beyond "
                             f"{MAX_WRENCH_READING:.0e}); a corrupt value or a unit error: fix or remove the row")
    return wrench


def unit_quaternions(quaternion: np.ndarray, path: Path, rows, what: str = "log file") -> np.ndarray:
    """Quaternions qx qy qz qw (n x 4) of table rows `rows`, each refused unless of norm 1
    (within 1e-3), an all-zero one named as such (a placeholder for "no orientation");
    returned normalised."""
    from ..io import row_label

    norms = np.linalg.norm(quaternion, axis=1)
    bad = np.flatnonzero(~(np.abs(norms - 1) <= 1e-3))
    if bad.size:
        where = f"{what} {path}, {row_label(path, int(rows[bad[0]]))}"
        if norms[bad[0]] == 0:
            raise InputFileError(f"{where}: the quaternion qx,qy,qz,qw is all zeros, which is no orientation (a "
                                 "driver's placeholder before its first pose?); give a unit quaternion or remove the row")
        raise InputFileError(f"{where}: the quaternion qx,qy,qz,qw has norm {norms[bad[0]]:.4g}, not 1")
    return quaternion / norms[:, None]


def quaternion_matrices(quaternion: np.ndarray) -> np.ndarray:
    """Rotation matrices (n x 3 x 3) of unit quaternions (n x 4, qx qy qz qw)."""
    x, y, z, w = np.asarray(quaternion, dtype=float).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)
