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

import csv
import io
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .. import AXES, AXIS_UNITS, progress
from ..errors import DataError, InputFileError, OptionError
from ..io import read_yaml, shown
from ..lines import line_of_row
from ..robot.icub import ICUB_PARTS, ICUB_SENSORS
from .align import AlignOptions, Samples, align
from .lines import NEWLINE, TextLines, parse_rows, pieces, text_lines
from .log import KIND_WRENCH, RobotLog, implausible_wrench

OPEN, CLOSE = ord("("), ord(")")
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


def _folder_names(port: str) -> tuple[str, str]:
    """The names a port's folder has on disk: as dumped (colon kept), or ':' written '_'."""
    return port, port.replace(":", "_")


def port_folder(root: Path, prefix: str, part: str, port: str) -> Path | None:
    """The folder of a port: its name as dumped (colon kept) or with ':' written as '_'.
    Its info.log, when present, must say the dump is of Bottles."""
    for name in _folder_names(port):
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
        return _analog_samples(path, table, columns)
    with open(path, "rb") as handle:
        data = handle.read()
    head, tail = _last_line(data)
    table = _analog_table(path, io.BytesIO(head), columns) if head.strip() else None
    if table is not None and _is_partial(tail, table.shape[1]):
        return replace(_analog_samples(path, table, columns), notes=(_partial_note(head.count(b"\n") + 1),))
    raise _analog_error(path, width, columns)


def _analog_samples(path: Path, table: np.ndarray, columns: int) -> Samples:
    """Times and readings copied out of the parsed table (contiguous, for the steps that
    follow; the table is let go)."""
    return Samples(path=path, time_s=np.ascontiguousarray(table[:, 1]),
                   values=np.ascontiguousarray(table[:, table.shape[1] - columns:]))


def _analog_table(path: Path, source, columns: int) -> np.ndarray | None:
    """The lines of `source` (the file, or its bytes) as a (samples x 8 or 9) table,
    parsed in C; None if a line does not fit."""
    import pandas as pd

    width = columns + 2
    try:
        table = pd.read_csv(source, sep=r"\s+", header=None, dtype=np.float64, engine="c", quoting=csv.QUOTE_NONE,
                            encoding="ascii").to_numpy()  # a quoted token is a Bottle's string, not a number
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
                if not _is_number(token):
                    return _parse_error(path, number, f"'{shown(token)}' is not a number")
                if not np.isfinite(float(token)):
                    return _parse_error(path, number, f"'{shown(token)}' is not a finite number")
    return InputFileError(f"dumper log {path} has no samples")


def read_state(path: Path, n_joints: int, groups: tuple[str, ...] = ("q",)) -> Samples:
    """A `stateExt:o` data.log: `<seq> <time> (q) [ok] (dq) [ok] ...`; returns the time,
    the positions (degrees, first group, always read) and the requested groups.

    A last line that does not fit and is shorter than the one before (the dumper was
    stopped while writing it) is left out with a note; a bad line anywhere else
    refuses the log.
    """
    lines = _text_lines(path)
    try:
        return _state_samples(path, lines, n_joints, groups)
    except InputFileError:
        if len(lines) < 2 or len(lines.text(-1).split()) >= len(lines.text(-2).split()):
            raise
        lines = lines.rows(slice(0, len(lines) - 1))
    state = _state_samples(path, lines, n_joints, groups)  # a bad line before the last is still refused
    return replace(state, notes=(_partial_note(line_of_row(path, len(lines))),))


def _state_samples(path: Path, lines: TextLines, n_joints: int, groups: tuple[str, ...]) -> Samples:
    """The whole file at once: the groups of each line located in C, cut out and parsed
    by pandas (:mod:`calib.sources.lines`); a line that does not fit is then found and
    named (:func:`_positions_error`, and each group's checks in turn)."""
    wanted = [STATE_GROUPS.index(g) for g in groups]
    times, positions, end = _positions(path, lines, n_joints)
    out = {"q": positions}
    for k in range(1, max(wanted, default=0) + 1):
        start = lines.first(OPEN, end)
        _refuse_at(path, start < 0, f"no group {k + 1} ({STATE_GROUPS[k]})")
        end = lines.first(CLOSE, start)
        _refuse_at(path, end < 0, f"group {k + 1} ({STATE_GROUPS[k]}) is missing or not closed by ')'")
        if k in wanted:
            out[STATE_GROUPS[k]] = _group_table(path, lines, (start + 1, end), k, n_joints)
    _refuse_at(path, ~np.isfinite(times), "time is not finite")
    return Samples(path=path, time_s=times, values=positions, groups={g: out[g] for g in groups})


def _refused_at(path: Path, bad: np.ndarray, why: str) -> InputFileError:
    """The refusal naming the first line marked `bad` (indices of the lines read)."""
    return _parse_error(path, line_of_row(path, int(np.flatnonzero(bad)[0])), why)


def _refuse_at(path: Path, bad: np.ndarray, why: str) -> None:
    if bad.any():
        raise _refused_at(path, bad, why)


def _positions(path: Path, lines: TextLines, n_joints: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time (s), the first `n_joints` positions and the offset of the first ')' of each
    line. Each line is cut at its first ')' and its one '(' made a line break, so that
    `<seq> <time> [<sender time>]` and the positions parse as two lines of one table;
    every head must hold 2 or 3 numbers and every group the count of the first line's
    (at least `n_joints`)."""
    end = lines.first(CLOSE, lines.start)
    parts = None
    if (end >= 0).all():
        buffer = pieces(lines, lines.start, end)
        opens = np.flatnonzero(np.frombuffer(buffer, np.uint8) == OPEN)
        bounds = np.concatenate([[0], np.cumsum(end - lines.start + 1)])
        if len(opens) == len(lines) and (opens >= bounds[:-1]).all() and (opens < bounds[1:]).all():
            np.frombuffer(buffer, np.uint8)[opens] = NEWLINE
            head, _, group = lines.text(0).partition(")")[0].partition("(")
            widths = (len(head.split()), len(group.split()))
            if widths[0] in (2, 3) and widths[1] >= n_joints:
                parts = parse_rows(buffer, widths, lines.clean)
        del buffer
    if parts is None:
        raise _positions_error(path, lines, n_joints)
    positions = np.ascontiguousarray(parts[1][:, :n_joints])  # a copy: the table's other columns are let go
    _refuse_at(path, ~np.isfinite(positions).all(axis=1), "a value is not finite")
    return np.ascontiguousarray(parts[0][:, 1]), positions, end


def _positions_error(path: Path, lines: TextLines, n_joints: int) -> InputFileError:
    """Why the heads and positions could not be read, from the first line that does not
    fit: no '(', a head that is not `<seq> <time> [<sender time>]`, no ')', then the
    positions themselves."""
    start = lines.first(OPEN, lines.start)
    if (start < 0).any():
        row = int(np.flatnonzero(start < 0)[0])
        # a blank line kept (the last is not blank) is line row + 1: line_of_row skips blank lines
        line = row + 1 if not lines.text(row).strip() else line_of_row(path, row)
        raise _parse_error(path, line, "expected '<sequence> <time> (positions) [ok] ...'")
    error = _head_error(path, lines, start)
    if error is not None:
        return error
    end = lines.first(CLOSE, start)
    _refuse_at(path, end < 0, "group 1 (q) is missing or not closed by ')'")
    return _group_error(path, lines.texts(start + 1, end), 0, n_joints)


def _head_error(path: Path, lines: TextLines, start: np.ndarray) -> InputFileError | None:
    """The first line whose `<seq> <time> [<sender time>]` is not 2 or 3 numbers like the
    first line's; None if every head is fine."""
    width = None
    for index, head in enumerate(lines.texts(lines.start, start)):
        fields = head.split()
        width = len(fields) if width is None else width
        if len(fields) != width or width not in (2, 3):
            return _parse_error(path, line_of_row(path, index), "expected '<sequence> <time> (positions) ...'")
        if not all(map(_is_number, fields)):
            return _parse_error(path, line_of_row(path, index), f"'{shown(head.strip())}' is not a sequence "
                                "number and a time")
    return None


def _is_number(token: str) -> bool:
    """A number as the parsers read it (float() also takes '1_000': they do not)."""
    try:
        float(token)
    except ValueError:
        return False
    return "_" not in token


def _text_lines(path: Path) -> TextLines:
    """The lines of an ASCII data.log (blank lines left out when the last one is blank,
    as a closing blank line is harmless); refuses an empty or a binary file."""
    _check_size(path)
    with open(path, "rb") as handle:
        data = handle.read()
    if not data.isascii():
        first = int(np.flatnonzero(np.frombuffer(data, np.uint8) > 127)[0])
        raise _parse_error(path, data[:first].count(b"\n") + 1, "not a text line")
    lines = text_lines(data)
    del data
    if len(lines) and not lines.text(-1).strip():
        candidates = np.flatnonzero(lines.first(OPEN, lines.start) < 0)  # a line with a '(' is not blank
        blank = np.zeros(len(lines), dtype=bool)
        blank[candidates] = [not text.strip() for text in lines.texts(lines.start[candidates], lines.end[candidates])]
        lines = lines.rows(~blank)
    if not len(lines):
        raise InputFileError(f"dumper log {path} has no samples")
    return lines


def _group_table(path: Path, lines: TextLines, span: tuple[np.ndarray, np.ndarray], k: int,
                 n_joints: int) -> np.ndarray:
    """(samples x n_joints) values of group k, the bytes [start, end) of each line; every
    line must hold the count of the first line's."""
    start, end = span
    width = len(lines.data[start[0]:end[0]].split())
    parts = parse_rows(pieces(lines, start, end), (width,), lines.clean) if width >= n_joints else None
    if parts is None:
        raise _group_error(path, lines.texts(start, end), k, n_joints)
    table = np.ascontiguousarray(parts[0][:, :n_joints])
    _refuse_at(path, ~np.isfinite(table).all(axis=1), "a value is not finite")
    return table


def _group_error(path: Path, rows: Iterable[str], k: int, n_joints: int) -> InputFileError:
    """The first line whose group k is short, non-numeric or of another length."""
    expected = None
    for index, inside in enumerate(rows):
        values = inside.split()
        for token in values:
            if not _is_number(token):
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


def _held_ft_ports(root: Path, port_map: PortMap) -> str:
    """The FT ports of the port map that the dump holds, each with the --sensor that reads
    it (its first name in the map: r_leg_ft, not its legacy r_leg_ft_sensor), for the
    refusal of a sensor whose port is missing."""
    held: dict[str, str] = {}
    for sensor, (part, port) in port_map.sensors.items():
        name = f"{port_map.prefix}/{part}/{port}"
        if name not in held and any((Path(root) / port_map.prefix / part / folder / "data.log").is_file()
                                    for folder in _folder_names(port)):
            held[name] = sensor
    if not held:
        return "; the dump holds none of the port map's FT ports"
    return "; the dump holds " + ", ".join(f"{shown(name)} (--sensor {shown(sensor)})" for name, sensor in held.items())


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
                             + (layout_hint(root, port_map.prefix, part, port) or _held_ft_ports(root, port_map)))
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
            for column in np.flatnonzero(mask):  # in place, a column at a time: no second copy of the stream
                np.deg2rad(state.values[:, column], out=state.values[:, column])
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
