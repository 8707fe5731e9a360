"""`calib firmware show` and `calib firmware compare`: read iCub calibration files."""

from __future__ import annotations

import math
from pathlib import Path

from .. import AXES, AXIS_UNITS, CHANNELS
from ..errors import OptionError
from ..firmware import CAN_OVERFLOW, FirmwareMatrix, parse_firmware_text
from ..firmware_compare import compare_firmware
from ..firmware_integrity import is_factory_identity, row_integrity
from ..ft import FTLimits
from ..io import dumps_json, shown
from . import Outcome

DEFAULT_MAX_QUANTIZATION_PCT = FTLimits().max_quantization_pct


def _check_limit(max_quantization_pct: float) -> None:
    if not (math.isfinite(max_quantization_pct) and 0 < max_quantization_pct <= 100):
        raise OptionError(f"--max-quantization-pct must be a number in (0, 100], not {max_quantization_pct:.6g}")


def firmware_checks(firmware: FirmwareMatrix, max_quantization_pct: float) -> dict:
    """The three checks of a firmware file: no row can overflow (within the board's input
    range), every row keeps its matrix to within `max_quantization_pct` % of its range
    (:func:`calib.firmware.quantization_error_pct`, the measure of ft-matrix's check), and
    no row looks like a corrupted read-back (:mod:`calib.firmware_integrity`)."""
    quantization = firmware.quantization_error_pct
    coarse = [i for i, value in enumerate(quantization) if not value <= max_quantization_pct]
    overflow = firmware.overflow_rows.tolist()
    integrity = row_integrity(firmware)
    return {
        "overflow": {"pass": not overflow, "rows": [AXES[i] for i in overflow]},
        "quantisation": {"pass": not coarse, "limit_pct": max_quantization_pct, "rows": [AXES[i] for i in coarse]},
        "integrity": {"pass": all(r.passed for r in integrity), "rows": [AXES[r.row] for r in integrity if not r.passed],
                      "ffff_entries": [e for r in integrity for e in r.entries()],
                      "per_row": [r.summary() for r in integrity]},
    }


CHECK_NAMES = ("overflow", "quantisation", "integrity")


def _check_texts(firmware: FirmwareMatrix, checks: dict) -> dict:
    quantization = firmware.quantization_error_pct
    limit = checks["quantisation"]["limit_pct"]
    texts = {}
    if checks["overflow"]["pass"]:
        texts["overflow"] = "no row can overflow"
    else:
        texts["overflow"] = (f"row(s) {', '.join(checks['overflow']['rows'])} {CAN_OVERFLOW} (sum |q| times the largest "
                             "unsaturated input exceeds the board's 16-bit output; re-quantise the matrix)")
    if checks["quantisation"]["pass"]:
        worst = max(range(6), key=lambda i: quantization[i])
        texts["quantisation"] = (f"every row within {limit:g} % of its range (largest {AXES[worst]} "
                                 f"{quantization[worst]:.2g} %)")
    else:
        listed = ", ".join(f"{axis} {quantization[AXES.index(axis)]:.3g} %" for axis in checks["quantisation"]["rows"])
        texts["quantisation"] = (f"row(s) {listed} above {limit:g} % of their range: their coefficients keep too few "
                                 "significant bits; re-quantise the matrix with smaller full scales")
    if checks["integrity"]["pass"]:
        texts["integrity"] = "every row normalised for its full scale, no FFFF"
    else:
        failed = [r for r in row_integrity(firmware) if not r.passed]
        texts["integrity"] = ("; ".join(r.text() for r in failed)
                              + " (a coefficient read back wrong, or a full scale larger than the row needs: "
                                "compare with the file flashed, calib firmware compare FLASHED FILE)")
    return texts


def _verdict(firmware: FirmwareMatrix, checks: dict) -> str:
    """One sentence naming every check, the failed ones first: "no overflow" alone never
    reads as "this file is good"; the factory identity is named as uncalibrated."""
    texts = _check_texts(firmware, checks)
    failed = [name for name in CHECK_NAMES if not checks[name]["pass"]]
    if not failed:
        head = ("PASS (uncalibrated: the factory identity matrix, 7FFF on the diagonal: the board passes its channels "
                "through)" if is_factory_identity(firmware) else "PASS")
        return head + ": " + "; ".join(f"{name}: {texts[name]}" for name in CHECK_NAMES)
    passed = [name for name in CHECK_NAMES if checks[name]["pass"]]
    return ("FAIL: " + "; ".join(f"{name}: {texts[name]}" for name in failed)
            + "".join(f"; {name} passed: {texts[name]}" for name in passed))


WIDTH = 100  # columns of the printed text


def wrapped(text: str, indent: str = "  ") -> list[str]:
    """A long sentence as lines of at most WIDTH columns (words are not split, nor a
    number from its unit: "0.1 %", "0.5 N m")."""
    import re
    import textwrap

    glued = re.sub(r"(\d) (%|N m\b|N\b)", lambda m: m.group(1) + "\0" + m.group(2).replace(" ", "\0"), text)
    lines = textwrap.wrap(glued, WIDTH, subsequent_indent=indent, break_long_words=False, break_on_hyphens=False)
    return [line.replace("\0", " ") for line in lines]


def show_firmware(path: Path, as_json: bool = False,
                  max_quantization_pct: float = DEFAULT_MAX_QUANTIZATION_PCT) -> Outcome:
    """Read a calibration file and describe it: an ATI .cal (:mod:`calib.procedures.ati`),
    or an iCub firmware file: physical matrix, full scales, each row's overflow verdict,
    quantisation error and read-back integrity, and a .dat's registers or offsets and tare.

    Exit code 1 when some row can overflow within the board's unsaturated input range,
    keeps its matrix less precisely than `max_quantization_pct` % of its range, or looks
    like a corrupted read-back (:mod:`calib.firmware_integrity`).
    """
    _check_limit(max_quantization_pct)
    firmware = read_calibration_file(Path(path))
    if firmware.kind == "ati":
        from .ati import show_ati

        return show_ati(firmware, as_json)
    checks = firmware_checks(firmware, max_quantization_pct)
    passed = all(check["pass"] for check in checks.values())
    code = 0 if passed else 1
    if as_json:
        document = {**firmware.summary(), "checks": checks, "uncalibrated": is_factory_identity(firmware),
                    "pass": passed}
        return Outcome(exit_code=code, lines=(dumps_json(document).rstrip("\n"),))
    lines = [
        f"{shown(Path(path).name)}: serial {shown(firmware.serial) if firmware.serial else 'unknown'}"
        + (f", file version {firmware.file_version}" if firmware.file_version else "")
        + (f", board {firmware.board_type}" if firmware.board_type else ""),
        "physical matrix C (N or N m per count), rows fx..tz:",
        "    " + "".join(f"{channel:>13}" for channel in CHANNELS),
    ]
    lines.extend(f"  {axis}  " + " ".join(f"{v:>12.5e}" for v in firmware.matrix[k]) for k, axis in enumerate(AXES))
    lines.append("per row: FS full scale, sum|q| of its Q1.15 coefficients, quant.: quantisation error (% of range):")
    verdicts = firmware.verdicts
    quantization = firmware.quantization_error_pct
    for k, axis in enumerate(AXES):
        lines.append(f"  {axis}  FS {int(firmware.full_scale[k]):>5d} {AXIS_UNITS[k]:<3}  sum|q| "
                     f"{int(firmware.row_abs_sum[k]):>5d}  quant. {quantization[k]:>8.2g} %  {verdicts[k]}")
    lines.extend(_board_lines(firmware))
    for note in firmware.notes():
        lines.extend(wrapped(f"note: {note}"))
    lines.extend(wrapped(_verdict(firmware, checks)))
    return Outcome(exit_code=code, lines=tuple(lines))


def read_calibration_file(path: Path):
    """A firmware file (:func:`calib.firmware.read_firmware_file`) or an ATI .cal: the
    content decides (an XML document is a .cal)."""
    from ..ati import MAX_CAL_BYTES, is_cal_text, parse_cal
    from ..io import read_small_text

    text = read_small_text(Path(path), "calibration", MAX_CAL_BYTES)
    if is_cal_text(text):
        return parse_cal(text, Path(path))
    return parse_firmware_text(text, Path(path))


def _board_lines(firmware: FirmwareMatrix) -> list[str]:
    """A .dat's amplifier registers (strain2) or DAC offsets (strain1), and its tare."""
    lines = []
    if firmware.amplifier_registers is not None:
        lines.append("amplifier registers (PGA308, six bytes per channel):")
        lines.extend(f"  {channel}  " + " ".join(f"0x{int(b):02x}" for b in row)
                     for channel, row in zip(CHANNELS, firmware.amplifier_registers))
    if firmware.dac_offsets is not None:
        lines.append("DAC offsets: " + ", ".join(f"{channel} {int(v)}" for channel, v in zip(CHANNELS, firmware.dac_offsets)))
    if firmware.tare is not None:
        lines.append("tare [counts]: " + ", ".join(f"{channel} {int(v)}" for channel, v in zip(CHANNELS, firmware.tare)))
    return lines


def compare_firmware_files(path_a: Path, path_b: Path, as_json: bool = False) -> Outcome:
    """Compare two firmware files, or two ATI .cal files (:mod:`calib.procedures.ati`),
    entry by entry (exit 0 equal, 1 different); a .cal and a firmware file are refused."""
    a, b = read_calibration_file(Path(path_a)), read_calibration_file(Path(path_b))
    if "ati" in (a.kind, b.kind):
        from .ati import compare_ati

        return compare_ati(a, b, Path(path_a), Path(path_b), as_json)
    comparison = compare_firmware(a, b)
    code = 0 if comparison.equal else 1
    if as_json:
        document = {"a": Path(path_a).name, "b": Path(path_b).name, **comparison.summary()}
        return Outcome(exit_code=code, lines=(dumps_json(document).rstrip("\n"),))
    lines = [f"A = {shown(path_a, 200)}", f"B = {shown(path_b, 200)}"]
    texts = ([f"warning: {text}" for text in comparison.warnings] + [f"note: A {w}" for w in a.warnings]
             + [f"note: B {w}" for w in b.warnings])
    for text in texts:
        lines.extend(wrapped(text))
    lines.extend(f"not compared: {text}" for text in comparison.not_compared)
    if comparison.equal:
        lines.append("EQUAL: every coefficient, full scale and gain"
                     + (" and every register, offset and tare" if a.kind == b.kind == "dat" else "") + " match")
        return Outcome(exit_code=0, lines=tuple(lines))
    lines.append(f"DIFFERENT: {len(comparison.differences)} entries differ:")
    lines.extend(f"  {d.text()}" for d in comparison.differences)
    changed = [(axis, v) for axis, v in zip(AXES, comparison.matrix_relative_change) if v > 0]
    if changed:
        lines.extend(wrapped("physical matrix change per row (largest |C_B - C_A| / largest |C_A| of the row): "
                             + ", ".join(f"{axis} {100 * v:.3g} %" for axis, v in changed)))
    return Outcome(exit_code=code, lines=tuple(lines))
