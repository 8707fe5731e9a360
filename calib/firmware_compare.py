"""Comparing two iCub firmware files entry by entry (`calib firmware compare`;
docs/procedures.md, firmware: comparing)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import AXES, CHANNELS
from .firmware import FirmwareMatrix, SerialOf, _shown, entry_name, hex16, serial_mismatch, serial_origin


@dataclass(frozen=True)
class Difference:
    """One entry that differs between two files (values as the files show them).

    `change` is B - A in `change_unit`: for a coefficient, the change of the physical
    entry C_ij as a share (%) of the row's largest |C| (of A, or of B when A's row is
    zeros); for a full scale, in the axis's unit (N or N m); None for other entries."""

    entry: str
    a: str
    b: str
    change: float | None = None
    change_unit: str = ""

    def text(self) -> str:
        if self.change is None:
            return f"{self.entry}: {self.a} vs {self.b}"
        if self.change_unit == "%":
            return f"{self.entry}: {self.a} vs {self.b} ({self.change:+.3g} % of the row's largest |C|)"
        return f"{self.entry}: {self.a} vs {self.b} {self.change_unit} ({self.change:+.6g} {self.change_unit})"

    def summary(self) -> dict:
        return {"entry": self.entry, "a": self.a, "b": self.b, "change": self.change, "change_unit": self.change_unit}


@dataclass(frozen=True)
class FirmwareComparison:
    """Entry-by-entry comparison of two firmware files.

    `matrix_relative_change` is max |C_b - C_a| / max |C_a| per row (fx..tz): the change
    of the physical matrix relative to the row's largest entry. `not_compared` lists
    sections only one file has (a .txt has no registers or tare); `warnings` what makes
    the comparison doubtful (files of different serials).
    """

    differences: tuple[Difference, ...]
    matrix_relative_change: tuple[float, ...]
    not_compared: tuple[str, ...]
    warnings: tuple[str, ...] = ()

    @property
    def equal(self) -> bool:
        return not self.differences

    def summary(self) -> dict:
        return {
            "equal": self.equal,
            "differences": [d.summary() for d in self.differences],
            "matrix_relative_change": dict(zip(AXES, self.matrix_relative_change)),
            "not_compared": list(self.not_compared),
            "warnings": list(self.warnings),
        }


def _field_text(value) -> str:
    """A header field as text: never Python's None or an empty string."""
    if value is None:
        return "not given"
    return _shown(str(value)) if str(value) else "empty"


def _serial_warning(a: FirmwareMatrix, b: FirmwareMatrix) -> tuple[str, ...]:
    warning = serial_mismatch(SerialOf("A", a.serial, serial_origin(a)), SerialOf("B", b.serial, serial_origin(b)),
                              "compare the files of one sensor")
    return () if warning is None else (warning,)


def compare_firmware(a: FirmwareMatrix, b: FirmwareMatrix) -> FirmwareComparison:
    """Compare q, full scales, gain and, when both files have them, the board sections."""
    from . import AXIS_UNITS

    differences: list[Difference] = []
    matrix_a, matrix_b = a.matrix, b.matrix
    row_scale = np.abs(matrix_a).max(axis=1)
    row_scale = np.where(row_scale > 0, row_scale, np.abs(matrix_b).max(axis=1))
    for i, j in zip(*np.nonzero(a.q != b.q)):
        change = 100.0 * float((matrix_b[i, j] - matrix_a[i, j]) / row_scale[i]) if row_scale[i] > 0 else None
        differences.append(Difference(entry_name(i, j), hex16(a.q[i, j]), hex16(b.q[i, j]), change,
                                      "%" if change is not None else ""))
    for i in np.flatnonzero(a.full_scale != b.full_scale):
        differences.append(Difference(f"full scale {AXES[i]}", str(int(a.full_scale[i])), str(int(b.full_scale[i])),
                                      float(b.full_scale[i] - a.full_scale[i]), AXIS_UNITS[i]))
    if a.gain != b.gain:
        differences.append(Difference("matrix gain", str(a.gain), str(b.gain)))
    not_compared = []
    sections = (("tare", lambda f: f.tare, lambda k: CHANNELS[k]),
                ("DAC offset", lambda f: f.dac_offsets, lambda k: CHANNELS[k]),
                ("amplifier register", lambda f: f.amplifier_registers, lambda k: f"{CHANNELS[k // 6]} byte {k % 6}"))
    for name, get, label in sections:
        va, vb = get(a), get(b)
        if va is None and vb is None:
            continue
        if va is None or vb is None:
            not_compared.append(f"{name}s (only {'B' if va is None else 'A'} has them)")
            continue
        fmt = (lambda v: f"0x{int(v):02x}") if name == "amplifier register" else (lambda v: str(int(v)))
        for k in np.flatnonzero(np.ravel(va) != np.ravel(vb)):
            differences.append(Difference(f"{name} {label(int(k))}", fmt(np.ravel(va)[k]), fmt(np.ravel(vb)[k])))
    for name in ("file_version", "board_type", "serial"):
        va, vb = getattr(a, name), getattr(b, name)
        if a.kind == b.kind == "dat" and va != vb:
            differences.append(Difference(name.replace("_", " "), _field_text(va), _field_text(vb)))
    change = np.abs(matrix_b - matrix_a).max(axis=1)
    scale = np.abs(matrix_a).max(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        row_change = np.where(scale > 0, change / scale, np.where(change > 0, np.inf, 0.0))
    return FirmwareComparison(tuple(differences), tuple(float(v) for v in row_change), tuple(not_compared),
                              _serial_warning(a, b))
