"""`calib firmware show` and `calib firmware compare`: read iCub calibration files."""

from __future__ import annotations

from pathlib import Path

from .. import AXES, AXIS_UNITS
from ..firmware import CAN_OVERFLOW, compare_firmware, read_firmware_file
from ..io import dumps_json, shown
from . import Outcome


def show_firmware(path: Path, as_json: bool = False) -> Outcome:
    """Read a firmware file and describe it: physical matrix, full scales, overflow verdicts.

    Exit code 1 only when some row can overflow within the board's unsaturated input range.
    """
    firmware = read_firmware_file(Path(path))
    code = 1 if firmware.overflow_rows.size else 0
    if as_json:
        return Outcome(exit_code=code, lines=(dumps_json(firmware.summary()).rstrip("\n"),))
    lines = [
        f"{Path(path).name}: serial {shown(firmware.serial) if firmware.serial else 'unknown'}"
        + (f", file version {firmware.file_version}" if firmware.file_version else "")
        + (f", board {firmware.board_type}" if firmware.board_type else ""),
        "physical matrix C (N or N m per count), rows fx..tz, columns ch0..ch5:",
    ]
    verdicts = firmware.verdicts
    for k, axis in enumerate(AXES):
        lines.append(f"  {axis}  " + " ".join(f"{v:>12.5e}" for v in firmware.matrix[k])
                     + f"   FS {int(firmware.full_scale[k]):>5d} {AXIS_UNITS[k]:<3}  sum|q| {int(firmware.row_abs_sum[k]):>5d}"
                     + f"  {verdicts[k]}")
    lines.extend(f"note: {note}" for note in firmware.notes())
    overflow = firmware.overflow_rows
    if overflow.size:
        lines.append("FAIL: row(s) " + ", ".join(AXES[i] for i in overflow) + f" {CAN_OVERFLOW}: sum |q| times the "
                     "largest unsaturated input exceeds the board's 16-bit output; re-quantise the matrix")
    else:
        lines.append("PASS: no row can overflow")
    return Outcome(exit_code=code, lines=tuple(lines))


def compare_firmware_files(path_a: Path, path_b: Path, as_json: bool = False) -> Outcome:
    """Compare two firmware files entry by entry (exit 0 equal, 1 different)."""
    a, b = read_firmware_file(Path(path_a)), read_firmware_file(Path(path_b))
    comparison = compare_firmware(a, b)
    code = 0 if comparison.equal else 1
    if as_json:
        document = {"a": Path(path_a).name, "b": Path(path_b).name, **comparison.summary()}
        return Outcome(exit_code=code, lines=(dumps_json(document).rstrip("\n"),))
    lines = [f"A = {path_a}, B = {path_b}"]
    lines.extend(f"note: A {w}" for w in a.warnings)
    lines.extend(f"note: B {w}" for w in b.warnings)
    lines.extend(f"not compared: {text}" for text in comparison.not_compared)
    if comparison.equal:
        lines.append("EQUAL: every coefficient, full scale and gain"
                     + (" and every register, offset and tare" if a.kind == b.kind == "dat" else "") + " match")
        return Outcome(exit_code=0, lines=tuple(lines))
    lines.append(f"DIFFERENT: {len(comparison.differences)} entries differ:")
    lines.extend(f"  {d.text()}" for d in comparison.differences)
    changed = [(axis, v) for axis, v in zip(AXES, comparison.matrix_relative_change) if v > 0]
    lines.append("physical matrix change per row (largest |C_B - C_A| / largest |C_A| of the row): "
                 + ", ".join(f"{axis} {100 * v:.3g} %" for axis, v in changed))
    return Outcome(exit_code=code, lines=tuple(lines))
