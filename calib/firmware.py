"""iCub strain-board calibration files (domain.md section 4, *iCub tools*).

The board computes per axis i, in fixed point, count_i = sum_j q_ij v_j / 32768 with
q_ij a signed Q1.15 coefficient, and the host driver converts with
f_i = count_i FS_i / 32768, FS_i the integer full scale (N or N m). Hence

    C_ij = q_ij FS_i / 32768^2.

This module writes and reads with exactly that convention (the driver's, 32768; the
public MATLAB tool uses 32767 in one place, a difference of at most one count).
No output can overflow iff sum_j |q_ij| <= 32767 for every row, so FS_i is chosen as the
smallest integer for which the rounded coefficients satisfy that (smallest FS = finest
resolution), and must fit 16 bits (1..65535).

Files:
- ``matrix_<SERIAL>.txt``: 36 lines of q_ij (row-major) as upper-case 16-bit
  two's-complement hex without leading zeros, a line ``1`` (matrix gain), 6 lines of
  full scales in decimal. Written with CRLF like the MATLAB tool; LF is read too.
- ``calibrationData<SERIAL>.dat`` (firmware updater): header lines followed by values,
  version 3 for strain2 boards (amplifier registers) and version 2 for strain1 (DAC
  offsets); LF endings.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputFileError, DataError, OptionError

Q15 = 32768
Q15_ROW_LIMIT = 32767
FULL_SCALE_MAX = 65535
SERIAL_PATTERN = re.compile(r"^[A-Za-z0-9_.-]{1,32}$")
DEFAULT_SERIAL = "UNKNOWN"


def check_serial(serial: str) -> str:
    """Serial numbers become file names: letters, digits, '_', '-', '.' only."""
    if not SERIAL_PATTERN.match(serial) or serial in (".", ".."):
        raise OptionError(f"serial '{serial}' is not usable in a file name; use letters, digits, '_', '-' or '.'")
    return serial


@dataclass(frozen=True)
class FirmwareMatrix:
    """A calibration as the board stores it: Q1.15 integers and integer full scales."""

    q: np.ndarray  # (6, 6) int64, each in [-32768, 32767]
    full_scale: np.ndarray  # (6,) int64, 1..65535
    gain: int = 1
    serial: str | None = None
    board_type: str | None = None
    file_version: int | None = None
    tare: np.ndarray | None = None
    amplifier_registers: np.ndarray | None = None  # (6, 6) bytes (strain2)
    dac_offsets: np.ndarray | None = None  # (6,) (strain1)

    @property
    def matrix(self) -> np.ndarray:
        """Physical matrix C (N or N m per count): q_ij FS_i / 32768^2."""
        return self.q.astype(float) * self.full_scale.astype(float)[:, None] / float(Q15) ** 2

    @property
    def row_abs_sum(self) -> np.ndarray:
        return np.abs(self.q).sum(axis=1)

    @property
    def overflow_rows(self) -> np.ndarray:
        """Rows whose output can overflow the board's 16-bit accumulator."""
        return np.flatnonzero(self.row_abs_sum > Q15_ROW_LIMIT)

    @property
    def resolution(self) -> np.ndarray:
        """One output count of axis i, FS_i / 32768 (N or N m)."""
        return self.full_scale.astype(float) / Q15

    def summary(self) -> dict:
        return {
            "serial": self.serial,
            "file_version": self.file_version,
            "board_type": self.board_type,
            "gain": self.gain,
            "q15": self.q.tolist(),
            "full_scale": self.full_scale.tolist(),
            "matrix": self.matrix.tolist(),
            "row_abs_sum": self.row_abs_sum.tolist(),
            "overflow_rows": self.overflow_rows.tolist(),
        }


def quantize(matrix: np.ndarray, serial: str | None = None) -> FirmwareMatrix:
    """Full scales and Q1.15 coefficients for the physical matrix C (rows fx..tz).

    FS_i starts at ceil(32768^2 sum_j |C_ij| / 32767) (no overflow before rounding) and is
    raised until the rounded row also satisfies sum_j |q_ij| <= 32767.
    """
    matrix = np.asarray(matrix, dtype=float)
    row_sum = np.abs(matrix).sum(axis=1)
    q = np.zeros((6, 6), dtype=np.int64)
    full_scale = np.zeros(6, dtype=np.int64)
    for i in range(6):
        if row_sum[i] == 0:
            raise DataError(f"row {i} of the calibration matrix is all zeros: no full scale can be chosen")
        fs = max(1, int(np.ceil(float(Q15) ** 2 * row_sum[i] / Q15_ROW_LIMIT - 1e-9)))
        while True:
            row = np.round(matrix[i] * float(Q15) ** 2 / fs).astype(np.int64)
            if np.abs(row).sum() <= Q15_ROW_LIMIT:
                break
            fs += 1
        if fs > FULL_SCALE_MAX:
            raise DataError(
                f"row {i} of the calibration matrix needs a full scale of {fs}, which does not fit "
                f"16 bits (max {FULL_SCALE_MAX}): the sensor's counts are too coarse for this range"
            )
        q[i], full_scale[i] = row, fs
    return FirmwareMatrix(q=q, full_scale=full_scale, gain=1, serial=serial)


def _to_u16(value: int) -> int:
    return int(value) & 0xFFFF


def _from_u16(value: int) -> int:
    return value - 0x10000 if value >= 0x8000 else value


def format_matrix_txt(firmware: FirmwareMatrix) -> str:
    """Text of ``matrix_<SERIAL>.txt`` with LF line ends (write it with CRLF)."""
    lines = [f"{_to_u16(v):X}" for v in firmware.q.ravel()]
    lines.append(str(firmware.gain))
    lines.extend(str(int(v)) for v in firmware.full_scale)
    return "\n".join(lines) + "\n"


def format_calibration_dat(
    firmware: FirmwareMatrix,
    serial: str,
    amplifier_registers: np.ndarray | None = None,
    tare: np.ndarray | None = None,
) -> str:
    """Text of ``calibrationData<SERIAL>.dat``, version 3 (strain2)."""
    registers = np.zeros((6, 6), dtype=int) if amplifier_registers is None else np.asarray(amplifier_registers, dtype=int)
    tare = np.zeros(6, dtype=int) if tare is None else np.asarray(tare, dtype=int)
    lines = ["File version:", "3", "Board type:", "strain2", "Serial number:", serial, "Amplifier registers:"]
    lines += [" ".join(f"0x{int(b):02x}" for b in row) for row in registers]
    lines.append("Calibration matrix:")
    lines += [f"{_to_u16(v):x}" for v in firmware.q.ravel()]
    lines += ["Matrix gain:", str(firmware.gain), "Tare:"]
    lines += [str(int(v)) for v in tare]
    lines.append("Full scale values:")
    lines += [str(int(v)) for v in firmware.full_scale]
    return "\n".join(lines) + "\n"


def _hex16(token: str, path: Path, line: int) -> int:
    try:
        value = int(token, 16)
    except ValueError:
        raise InputFileError(f"firmware file {path}, line {line}: '{token}' is not a hexadecimal number") from None
    if not 0 <= value <= 0xFFFF:
        raise InputFileError(f"firmware file {path}, line {line}: '{token}' does not fit 16 bits")
    return _from_u16(value)


def _decimal(token: str, path: Path, line: int) -> int:
    try:
        return int(token)
    except ValueError:
        raise InputFileError(f"firmware file {path}, line {line}: '{token}' is not a whole number") from None


def _check_full_scale(full_scale: np.ndarray, path: Path) -> None:
    bad = [int(v) for v in full_scale if not 0 < v <= FULL_SCALE_MAX]
    if bad:
        raise InputFileError(f"firmware file {path}: full scale(s) {bad} outside 1..{FULL_SCALE_MAX}")


def parse_matrix_txt(text: str, path: Path) -> FirmwareMatrix:
    lines = [(k + 1, line.strip()) for k, line in enumerate(text.splitlines()) if line.strip()]
    if len(lines) != 43:
        raise InputFileError(
            f"firmware file {path}: expected 43 non-empty lines (36 coefficients, gain, 6 full scales), found {len(lines)}"
        )
    q = np.array([_hex16(token, path, n) for n, token in lines[:36]], dtype=np.int64).reshape(6, 6)
    gain = _decimal(lines[36][1], path, lines[36][0])
    full_scale = np.array([_decimal(token, path, n) for n, token in lines[37:]], dtype=np.int64)
    _check_full_scale(full_scale, path)
    serial = None
    match = re.match(r"matrix_(.+)\.txt$", Path(path).name)
    if match:
        serial = match.group(1)
    return FirmwareMatrix(q=q, full_scale=full_scale, gain=gain, serial=serial)


def parse_calibration_dat(text: str, path: Path) -> FirmwareMatrix:
    """Read a firmware-updater file, version 2 (strain1) or 3 (strain2)."""
    lines = [(k + 1, line.strip()) for k, line in enumerate(text.splitlines()) if line.strip()]
    position = 0

    def take(count: int, header: str) -> list[tuple[int, str]]:
        nonlocal position
        if position >= len(lines) or lines[position][1] != header:
            found = lines[position][1] if position < len(lines) else "end of file"
            where = lines[position][0] if position < len(lines) else len(text.splitlines())
            raise InputFileError(f"firmware file {path}, line {where}: expected '{header}', found '{found}'")
        values = lines[position + 1 : position + 1 + count]
        if len(values) < count:
            raise InputFileError(f"firmware file {path}: section '{header}' has fewer than {count} values")
        position += 1 + count
        return values

    n, token = take(1, "File version:")[0]
    version = _decimal(token, path, n)
    board_type = None
    registers = offsets = None
    if version == 3:
        board_type = take(1, "Board type:")[0][1]
        serial = take(1, "Serial number:")[0][1]
        rows = take(6, "Amplifier registers:")
        registers = np.zeros((6, 6), dtype=np.int64)
        for k, (n, row) in enumerate(rows):
            tokens = row.split()
            if len(tokens) != 6:
                raise InputFileError(f"firmware file {path}, line {n}: expected six register bytes, found '{row}'")
            registers[k] = [_hex16(t, path, n) & 0xFF for t in tokens]
    elif version == 2:
        serial = take(1, "Serial number:")[0][1]
        offsets = np.array([_decimal(t, path, n) for n, t in take(6, "Offsets:")], dtype=np.int64)
    else:
        raise InputFileError(f"firmware file {path}: unsupported file version {version} (2 and 3 are known)")
    q = np.array([_hex16(t, path, n) for n, t in take(36, "Calibration matrix:")], dtype=np.int64).reshape(6, 6)
    n, token = take(1, "Matrix gain:")[0]
    gain = _decimal(token, path, n)
    tare = np.array([_decimal(t, path, n) for n, t in take(6, "Tare:")], dtype=np.int64)
    full_scale = np.array([_decimal(t, path, n) for n, t in take(6, "Full scale values:")], dtype=np.int64)
    _check_full_scale(full_scale, path)
    return FirmwareMatrix(
        q=q, full_scale=full_scale, gain=gain, serial=serial, board_type=board_type,
        file_version=version, tare=tare, amplifier_registers=registers, dac_offsets=offsets,
    )


def read_firmware_file(path: Path) -> FirmwareMatrix:
    """Read either file format; the content, not the name, decides which."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"firmware file {path} does not exist")
    try:
        text = path.read_bytes().decode("ascii")
    except UnicodeDecodeError:
        raise InputFileError(f"firmware file {path} is not a text file") from None
    first = next((line.strip() for line in text.splitlines() if line.strip()), "")
    if not first:
        raise InputFileError(f"firmware file {path} is empty")
    if first == "File version:":
        return parse_calibration_dat(text, path)
    return parse_matrix_txt(text, path)
