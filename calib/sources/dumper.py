"""yarpdatadumper logs (docs/formats.md, yarpdatadumper logs) read into a
:class:`calib.sources.log.RobotLog`, and the port map that says where a robot's ports are.

A dump holds one folder per port, ``<root>/<prefix>/<part>/<port>/data.log`` with an
``info.log`` (``Type: Bottle;`` then ``[<unix time>] /<prefix>/<part>/<port> [connected]``).
``analog:o`` lines are ``<seq> <time s> fx fy fz tx ty tz`` (N, N m, already multiplied by
the board's matrix); ``stateExt:o`` lines are ``<seq> <time> (q ...) [ok] (dq) [ok] (ddq)
[ok] (motor q) [ok] (motor dq) [ok] (motor ddq) [ok] (torque) [ok] ...`` with positions in
degrees for revolute joints and metres for prismatic ones (speeds per second), torques
in N m. Ports run on their own clocks: streams are aligned by their time stamps
(:mod:`calib.sources.align`).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field, replace
from itertools import repeat
from pathlib import Path
from typing import Sequence

import numpy as np

from .. import AXES, AXIS_UNITS, progress
from ..errors import DataError, InputFileError, OptionError
from ..io import line_of_row, read_yaml, shown
from ..robot.icub import ICUB_PARTS, ICUB_SENSORS
from .align import AlignOptions, Samples, align
from .log import KIND_WRENCH, RobotLog, implausible_wrench

STATE_GROUPS = ("q", "dq", "ddq", "motor_q", "motor_dq", "motor_ddq", "torque")
MAX_LOG_BYTES = 8 * 1024**3


@dataclass(frozen=True)
class PortMap:
    """Where a robot's ports are: the prefix folder, the state port, part -> joints and
    FT sensor -> (part, port)."""

    prefix: str = "icub"
    state_port: str = "stateExt:o"
    parts: dict[str, tuple[str, ...]] = field(default_factory=lambda: dict(ICUB_PARTS))
    sensors: dict[str, tuple[str, str]] = field(default_factory=lambda: dict(ICUB_SENSORS))
    path: Path | None = None  # the --ports file it was read from

    def part_of(self, joint: str) -> str | None:
        return next((part for part, joints in self.parts.items() if joint in joints), None)


def read_port_map(path: Path | None) -> PortMap:
    """`--ports FILE`: a YAML with optional `prefix`, `state_port`, `parts` (part -> list
    of joint names in the order of the state port's groups) and `sensors` (sensor ->
    {part, port}); what it omits keeps iCub's values."""
    if path is None:
        return PortMap()
    document = read_yaml(Path(path), "port map")
    if not isinstance(document, dict):
        raise InputFileError(f"port map {path}: expected a mapping with prefix, state_port, parts, sensors")
    unknown = [str(k) for k in document if k not in ("prefix", "state_port", "parts", "sensors")]
    if unknown:
        raise InputFileError(f"port map {path}: unknown key '{shown(unknown[0])}'; the keys are prefix, state_port, "
                             "parts, sensors")
    base = PortMap()
    prefix = document.get("prefix", base.prefix)
    state_port = document.get("state_port", base.state_port)
    for name, value in (("prefix", prefix), ("state_port", state_port)):
        if not isinstance(value, str) or not value or "/" in value.strip("/") and name == "state_port":
            raise InputFileError(f"port map {path}: '{name}' must be a folder name")
    given = document.get("parts") or {}
    if not isinstance(given, dict):
        raise InputFileError(f"port map {path}: 'parts' must map part names to lists of joint names")
    parts: dict[str, tuple[str, ...]] = {}
    for part, joints in given.items():
        if not isinstance(joints, list) or not all(isinstance(j, str) or j is None for j in joints):
            raise InputFileError(f"port map {path}, part {shown(part)}: expected a list of joint names (null to skip)")
        parts[str(part)] = tuple("" if j is None else j for j in joints)
    for part, joints in base.parts.items():  # the file's parts first: a joint it lists is looked up there
        parts.setdefault(part, joints)
    sensors = dict(base.sensors)
    for sensor, spec in (document.get("sensors") or {}).items():
        if not isinstance(spec, dict) or not isinstance(spec.get("part"), str) or not isinstance(spec.get("port"), str):
            raise InputFileError(f"port map {path}, sensor {shown(sensor)}: expected {{part: ..., port: ...}}")
        sensors[str(sensor)] = (spec["part"], spec["port"])
    return PortMap(prefix=prefix.strip("/"), state_port=state_port, parts=parts, sensors=sensors, path=Path(path))


def port_folder(root: Path, prefix: str, part: str, port: str) -> Path | None:
    """The folder of a port: its name as dumped (colon kept) or with ':' written as '_'.
    Its info.log, when present, must say the dump is of Bottles."""
    for name in (port, port.replace(":", "_")):
        folder = Path(root) / prefix / part / name
        if (folder / "data.log").is_file():
            check_info(folder / "info.log")
            return folder
    return None


def layout_hint(root: Path, prefix: str, part: str, port: str) -> str:
    """What to pass instead when `root` is one level off the dumper's layout."""
    root = Path(root)
    if port_folder(root.parent, prefix, part, port) is not None and root.name == prefix:
        return f"; {root} is the dumper's {prefix} folder itself: pass its parent, --dumper {root.parent}"
    nested = sorted(p.parent.parent.parent for p in root.glob(f"*/{prefix}/{part}/*/data.log"))
    if nested:
        return f"; the dump lies one level deeper: pass --dumper {nested[0]}"
    return ""


def check_info(path: Path) -> None:
    """yarpdatadumper's info.log starts with `Type: Bottle;`; other types (images) are refused."""
    if not path.is_file():
        return
    with open(path, "rb") as handle:
        first = handle.readline(256).decode("ascii", errors="replace").strip()
    if first.startswith("Type:") and first.removeprefix("Type:").strip().rstrip(";").strip() != "Bottle":
        raise InputFileError(f"dumper port {path.parent}: info.log says '{shown(first)}'; only Bottle dumps "
                             "(numbers as text) can be read")


def _check_size(path: Path) -> None:
    if path.stat().st_size > MAX_LOG_BYTES:
        raise InputFileError(f"dumper log {path} is larger than 8 GiB")


def _parse_error(path: Path, line: int, why: str) -> InputFileError:
    return InputFileError(f"dumper log {path}, line {line}: {why}")


def read_analog(path: Path, columns: int = 6) -> Samples:
    """An `analog:o` data.log: `<seq> <time> v1 .. v6` per line. A half-written last line
    (the dumper was stopped while writing it) is left out with a note; a bad line
    anywhere else refuses the log."""
    _check_size(path)
    width = columns + 2
    table = _analog_table(path, path, columns) if path.stat().st_size > 0 else None
    if table is not None:
        return Samples(path=path, time_s=table[:, 1], values=table[:, table.shape[1] - columns:])
    with open(path, "rb") as handle:
        data = handle.read()
    head, tail = _last_line(data)
    table = _analog_table(path, io.BytesIO(head), columns) if head.strip() else None
    if table is not None and _is_partial(tail, table.shape[1]):
        return Samples(path=path, time_s=table[:, 1], values=table[:, table.shape[1] - columns:],
                       notes=(_partial_note(head.count(b"\n") + 1),))
    raise _analog_error(path, width, columns)


def _analog_table(path: Path, source, columns: int) -> np.ndarray | None:
    """The lines of `source` (the file, or its bytes) as a (samples x 8 or 9) table,
    parsed in C; None if a line does not fit."""
    import pandas as pd

    width = columns + 2
    try:
        table = pd.read_csv(source, sep=r"\s+", header=None, dtype=np.float64, engine="c",
                            encoding="ascii").to_numpy()
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError):
        return None
    if table.shape[1] not in (width, width + 1) or not np.isfinite(table).all():
        return None
    if table.shape[1] == width + 1 and not np.all(np.abs(table[:, 2] - table[:, 1]) < 3600):
        raise _parse_error(path, 1, f"{width + 1} values per line, and the third is not a sender time "
                                    f"(yarpdatadumper --txTime): expected sequence, time and {columns} readings")
    # yarpdatadumper --txTime adds the sender's time after the receive time: one more column
    return table


def _last_line(data: bytes) -> tuple[bytes, bytes]:
    """`data` split before its last non-blank line: (the lines before, that line)."""
    body = data.rstrip()
    cut = body.rfind(b"\n") + 1
    return body[:cut], body[cut:]


def _is_partial(line: bytes, width: int) -> bool:
    """A line cut short while it was written: fewer values than a full line (`width`),
    every one but the last (which may be cut in the middle) a number."""
    try:
        parts = line.decode("ascii").split()
    except UnicodeDecodeError:
        return False
    if not 0 < len(parts) < width:
        return False
    try:
        [float(token) for token in parts[:-1]]
    except ValueError:
        return False
    return True


def _partial_note(line: int) -> str:
    return f"line {line} (the last) is half-written (the dumper was stopped while writing it)"


def _analog_error(path: Path, width: int, columns: int) -> InputFileError:
    """The first line of an analog:o data.log that does not fit."""
    first = None
    with open(path, "rb") as handle:
        for number, raw in enumerate(handle, start=1):
            try:
                parts = raw.decode("ascii").split()
            except UnicodeDecodeError:
                return _parse_error(path, number, "not a text line")
            if not parts:
                continue
            if len(parts) not in (width, width + 1):
                return _parse_error(path, number, f"{len(parts)} values, expected {width} (sequence, time, {columns} "
                                    f"readings) or {width + 1} (with the sender's time, --txTime)")
            first = first or len(parts)
            if len(parts) != first:
                return _parse_error(path, number, f"{len(parts)} values where the first line has {first}")
            for token in parts:
                try:
                    value = float(token)
                except ValueError:
                    return _parse_error(path, number, f"'{shown(token)}' is not a number")
                if not np.isfinite(value):
                    return _parse_error(path, number, f"'{shown(token)}' is not a finite number")
    return InputFileError(f"dumper log {path} has no samples")


def read_state(path: Path, n_joints: int, groups: tuple[str, ...] = ("q",)) -> Samples:
    """A `stateExt:o` data.log: `<seq> <time> (q) [ok] (dq) [ok] ...`; returns the time,
    the positions (degrees, first group) and the requested groups.

    A last line that does not fit and is shorter than the one before (the dumper was
    stopped while writing it) is left out with a note; a bad line anywhere else
    refuses the log.
    """
    lines = _text_lines(path)
    try:
        return _state_samples(path, lines, n_joints, groups)
    except InputFileError:
        if len(lines) < 2 or len(lines[-1].split()) >= len(lines[-2].split()):
            raise
        lines.pop()
    state = _state_samples(path, lines, n_joints, groups)  # a bad line before the last is still refused
    return replace(state, notes=(_partial_note(line_of_row(path, len(lines))),))


def _state_samples(path: Path, lines: list[str], n_joints: int, groups: tuple[str, ...]) -> Samples:
    """The whole file is split with string methods (list comprehensions, one numpy
    conversion per group); a line that does not fit is then found and named."""
    wanted = [STATE_GROUPS.index(g) for g in groups]
    # positions of each group's parentheses, found in C (map over str.find); only the
    # needed pieces of each line are copied
    starts = list(map(str.find, lines, repeat("(")))
    if min(starts) < 0:
        index = starts.index(-1)
        raise _parse_error(path, line_of_row(path, index), "expected '<sequence> <time> (positions) [ok] ...'")
    heads = [line[:start] for line, start in zip(lines, starts)]
    head_values = _numbers(" ".join(heads))
    head_width = len(heads[0].split())  # 2, or 3 with the sender's time (yarpdatadumper --txTime)
    if head_values is None or head_width not in (2, 3) or head_values.size != head_width * len(heads):
        for index, head in enumerate(heads):
            fields = head.split()
            if len(fields) != head_width or head_width not in (2, 3):
                raise _parse_error(path, line_of_row(path, index), "expected '<sequence> <time> (positions) ...'")
            try:
                float(fields[1])
                float(fields[0])
            except ValueError:
                raise _parse_error(path, line_of_row(path, index), f"'{shown(head.strip())}' is not a sequence "
                                   "number and a time") from None
    times = head_values.reshape(-1, head_width)[:, 1]
    del heads
    out: dict[str, np.ndarray] = {}
    for k in range(max(wanted) + 1):
        ends = list(map(str.find, lines, repeat(")"), starts))
        if min(ends) < 0:
            index = ends.index(-1)
            raise _parse_error(path, line_of_row(path, index),
                               f"group {k + 1} ({STATE_GROUPS[k]}) is missing or not closed by ')'")
        if k in wanted:
            rows = [line[a + 1: b] for line, a, b in zip(lines, starts, ends)]
            out[STATE_GROUPS[k]] = _group_table(path, rows, k, n_joints)
        if k < max(wanted):
            starts = list(map(str.find, lines, repeat("("), ends))
            if min(starts) < 0:
                index = starts.index(-1)
                raise _parse_error(path, line_of_row(path, index), f"no group {k + 2} ({STATE_GROUPS[k + 1]})")
    if not np.isfinite(times).all():
        raise _parse_error(path, line_of_row(path, int(np.flatnonzero(~np.isfinite(times))[0])), "time is not finite")
    return Samples(path=path, time_s=times, values=out["q"] if "q" in out else next(iter(out.values())), groups=out)


def _text_lines(path: Path) -> list[str]:
    """The non-empty lines of an ASCII data.log; refuses an empty or a binary file."""
    _check_size(path)
    with open(path, "rb") as handle:
        data = handle.read()
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        raise _parse_error(path, data[: exc.start].count(b"\n") + 1, "not a text line") from None
    del data
    lines = text.splitlines()
    del text
    if lines and not lines[-1].strip():
        lines = [line for line in lines if line.strip()]
    if not lines:
        raise InputFileError(f"dumper log {path} has no samples")
    return lines


def _numbers(text: str) -> np.ndarray | None:
    """Whitespace-separated numbers parsed in C; None if a token is not a number."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy warns (and stops) at a token it cannot parse
        try:
            return np.fromstring(text, sep=" ")
        except (ValueError, DeprecationWarning):
            return None


def _group_table(path: Path, rows: list[str], k: int, n_joints: int) -> np.ndarray:
    """(samples x n_joints) values of one group; every line must hold the same count."""
    spaces = set(map(str.count, rows, repeat(" ")))  # one count per line, in C
    width = len(rows[0].split())
    table = None
    if width >= n_joints and len(spaces) == 1:
        values = _numbers(" ".join(rows))
        if values is not None and values.size == len(rows) * width:
            table = values.reshape(len(rows), width)[:, :n_joints]
    if table is None:  # irregular spacing, or a real fault: count the values of each line exactly
        lengths = {len(row.split()) for row in rows}
        values = _numbers(" ".join(rows)) if len(lengths) == 1 else None
        width = lengths.pop() if len(lengths) == 1 else 0
        if values is None or width < n_joints or values.size != len(rows) * width:
            raise _group_error(path, rows, k, n_joints)
        table = values.reshape(len(rows), width)[:, :n_joints]
    if not np.isfinite(table).all():
        row = int(np.flatnonzero(~np.isfinite(table).all(axis=1))[0])
        raise _parse_error(path, line_of_row(path, row), "a value is not finite")
    return table


def _group_error(path: Path, rows: list[str], k: int, n_joints: int) -> InputFileError:
    """The first line whose group k is short, non-numeric or of another length."""
    expected = None
    for index, inside in enumerate(rows):
        values = inside.split()
        for token in values:
            try:
                float(token)
            except ValueError:
                return _parse_error(path, line_of_row(path, index), f"'{shown(token)}' is not a number")
        if len(values) < n_joints:
            return _parse_error(path, line_of_row(path, index), f"group {k + 1} ({STATE_GROUPS[k]}) has "
                                f"{len(values)} values, expected at least {n_joints}")
        if expected is None:
            expected = len(values)
        elif len(values) != expected:
            return _parse_error(path, line_of_row(path, index), f"group {k + 1} ({STATE_GROUPS[k]}) has "
                                f"{len(values)} values where the first line has {expected}")
    return _parse_error(path, 1, f"group {k + 1} ({STATE_GROUPS[k]}) could not be read")




def _state_path(root: Path, port_map: PortMap, part: str, joints: Sequence[str]) -> Path:
    folder = port_folder(root, port_map.prefix, part, port_map.state_port)
    if folder is None:
        raise InputFileError(
            f"dumper folder {root}: port folder {port_map.prefix}/{part}/{port_map.state_port} (with data.log) is "
            f"missing; it was looked for the joints {', '.join(joints)} of part {part}")
    return folder / "data.log"


def _joint_ports(port_map: PortMap, joints: Sequence[str], needed_for: str) -> dict[str, tuple[str, int]]:
    """joint -> (part, column in the part's state groups)."""
    columns: dict[str, tuple[str, int]] = {}
    for joint in joints:
        owner = port_map.part_of(joint)
        if owner is None:
            raise DataError(f"joint {joint}, which the model needs{needed_for}, is in no port of the port map; "
                            "add its part under 'parts' in --ports")
        columns[joint] = (owner, port_map.parts[owner].index(joint))
    return columns


def _to_si(values: np.ndarray, revolute: np.ndarray) -> np.ndarray:
    """Dumper positions or speeds (deg; m for a prismatic joint) -> rad, m."""
    return np.where(revolute, np.deg2rad(values), values)


def _inputs(root: Path, paths: Sequence[Path], port_map: PortMap) -> tuple[tuple, dict]:
    """The files read (and the --ports file), named by their path under the dump."""
    names = {Path(p): str(Path(p).relative_to(root)) for p in paths if Path(p).is_relative_to(root)}
    return tuple(paths) + ((port_map.path,) if port_map.path else ()), names


def read_dumper_log(root: Path, joints: Sequence[str], revolute, port_map: PortMap, sensor: str,
                    options: AlignOptions = AlignOptions()) -> RobotLog:
    """The FT port of `sensor` and the state ports of the parts holding `joints` (URDF
    names; `revolute` marks the angles), the joints interpolated to the FT samples."""
    from ..io import require_folder

    root = require_folder(Path(root), "dumper")
    if sensor not in port_map.sensors:
        raise OptionError(f"sensor {sensor} has no port in the port map; add it under 'sensors' in --ports")
    part, port = port_map.sensors[sensor]
    folder = port_folder(root, port_map.prefix, part, port)
    if folder is None:
        raise InputFileError(f"dumper folder {root}: port folder {port_map.prefix}/{part}/{port} (with data.log) is "
                             f"missing; it holds the readings of {sensor} (part {part})"
                             + layout_hint(root, port_map.prefix, part, port))
    columns = _joint_ports(port_map, joints, f" for {sensor}")
    by_part: dict[str, list[str]] = {}
    for joint, (owner, _) in columns.items():
        by_part.setdefault(owner, []).append(joint)
    state_paths = {owner: _state_path(root, port_map, owner, needed) for owner, needed in by_part.items()}
    revolute = np.asarray(revolute, dtype=bool)
    with progress.step("Reading the dumper log (port files)", total=1 + len(state_paths)):
        ft = read_analog(folder / "data.log")
        _check_wrench(ft)
        progress.advance()
        states = {}
        for owner, path in state_paths.items():
            state = read_state(path, max(columns[j][1] for j in by_part[owner]) + 1)
            mask = np.zeros(state.values.shape[1], dtype=bool)  # which columns of this part are angles
            for k, joint in enumerate(joints):
                if columns[joint][0] == owner:
                    mask[columns[joint][1]] = revolute[k]
            state.values[:, mask] = np.deg2rad(state.values[:, mask])  # in place: no second copy of the stream
            states[owner] = state
            progress.advance()
    with progress.step("Aligning the streams"):
        aligned = align(ft, states, columns, options, "dumper log")
    paths, names = _inputs(root, [ft.path, *(s.path for s in states.values())], port_map)
    dropped, notes = dict(aligned.dropped), _notes([ft, *states.values()], names)
    for stream in (s for s in [ft, *states.values()] if s.notes):
        dropped[f"half-written last line of {names.get(stream.path, stream.path)}"] = 1
    return RobotLog(joints=tuple(joints), position=aligned.position, time_s=aligned.time_s, where=f"dumper log {root}",
                    source="yarpdatadumper log", readings=aligned.readings, kind=KIND_WRENCH, recording=aligned.recording,
                    dropped=dropped, lost=aligned.lost, paths=paths, names=names, notes=notes)


def _check_wrench(ft: Samples) -> None:
    """Refuse a wrench port whose reading no sensor gives (:func:`calib.sources.log.implausible_wrench`)."""
    found = implausible_wrench(ft.values)
    if found is not None:
        row, column = found
        raise InputFileError(f"dumper log {ft.path}, line {row + 1}: value {column + 1} of the wrench ({AXES[column]}), "
                             f"{ft.values[row, column]:.4g} {AXIS_UNITS[column]}, is not a plausible reading (beyond "
                             "1e+06): a corrupt line or a unit error")


def _notes(streams: Sequence[Samples], names: dict) -> tuple[str, ...]:
    """What the readers of the port files left out, each note naming its file."""
    return tuple(f"dumper log {names.get(s.path, s.path)}: {note}" for s in streams for note in s.notes)


def read_dumper_states(root: Path, joints: Sequence[str], revolute, port_map: PortMap) -> RobotLog:
    """The positions, speeds and torques of `joints` (URDF names, all of one part) from
    that part's state port, on its own times (s from its first sample)."""
    from ..io import require_folder

    root = require_folder(Path(root), "dumper")
    columns = _joint_ports(port_map, joints, "")
    parts = sorted({part for part, _ in columns.values()})
    if len(parts) != 1:
        raise DataError(f"the joints {', '.join(joints)} are in the parts {', '.join(parts)} of the port map; the "
                        "joint states are read from one state port")
    path = _state_path(root, port_map, parts[0], joints)
    index = [column for _, column in columns.values()]
    with progress.step("Reading the dumper log (joint states)"):
        state = read_state(path, max(index) + 1, groups=("q", "dq", "torque"))
    revolute = np.asarray(revolute, dtype=bool)
    paths, names = _inputs(root, [path], port_map)
    return RobotLog(joints=tuple(joints), position=_to_si(state.groups["q"][:, index], revolute),
                    time_s=state.time_s - state.time_s[0], where=f"dumper log {path}", source="yarpdatadumper log",
                    velocity=_to_si(state.groups["dq"][:, index], revolute), effort=state.groups["torque"][:, index],
                    paths=paths, names=names, notes=_notes([state], names))
