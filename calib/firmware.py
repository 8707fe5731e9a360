"""iCub strain-board calibration files (docs/formats.md, iCub firmware files).

The board computes per axis i, in fixed point, count_i = sum_j q_ij x_j / 32768 with
q_ij a signed Q1.15 coefficient and x_j = adc_j - 32768 - tare_j the channel's signed
reading, and the host driver converts with f_i = count_i FS_i / 32768, FS_i the integer
full scale (N or N m). Hence

    C_ij = q_ij FS_i / 32768^2.

Writing: FS_i is the smallest integer for which the rounded coefficients satisfy
sum_j |q_ij| <= 32767 (no output can overflow, whatever the input; smallest FS = finest
resolution), and must fit 16 bits (1..65535).

Reading: files in service are not all of that form. The public MATLAB tool chooses
FS_i = ceil(32767 sum_j |C_ij|) (C per count/32767), which leaves rows at sum |q| =
32768..32769; the strain2 firmware converts only samples with every channel within
1000..64000 (|adc - 32768| <= 31768), so with no tare a row cannot overflow while
sum |q| <= 32767 * 32768 / 31768 = 33798. Each row gets one of three verdicts (see
:func:`row_verdicts`); only "can overflow" is a defect.

Files:
- ``matrix_<SERIAL>.txt``: 36 lines of q_ij (row-major) as upper-case 16-bit
  two's-complement hex without leading zeros, a line ``1`` (matrix gain), 6 lines of
  full scales in decimal. Written with CRLF like the MATLAB tool; LF, lower-case hex and
  trailing blank lines are read too, and the MATLAB tool's token ``10000`` (its
  conversion of a tiny negative coefficient) is read as the 0x0000 the updater sends.
- ``calibrationData<SERIAL>.dat`` (firmware updater): header lines followed by values,
  version 3 for strain2 boards (amplifier registers) and version 2 for strain1 (DAC
  offsets); LF endings. A .dat is written only with the registers (or offsets) and tare
  read from the sensor's own .dat: invented registers would reprogram the amplifiers.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import AXES, CHANNELS
from .errors import DataError, InputFileError, OptionError

Q15 = 32768
Q15_ROW_LIMIT = 32767
FULL_SCALE_MAX = 65535
ADC_MID = 32768
UNSATURATED_MIN, UNSATURATED_MAX = 1000, 64000  # strain2 raw range it converts (unsigned counts)
SERIAL_PATTERN = re.compile(r"^[A-Za-z0-9_.-]{1,32}$")
DEFAULT_SERIAL = "UNKNOWN"
MAX_FILE_BYTES = 64 * 1024  # a real file is under 1 KiB
BOARD_TYPES = {3: "strain2"}  # file version -> the board type it must name
DAC_OFFSET_MAX = 0x3FF

SAFE_ANY_INPUT = "safe for any input"
SAFE_UNSATURATED = "safe within the unsaturated input range"
CAN_OVERFLOW = "can overflow"
VERDICT_KEYS = {SAFE_ANY_INPUT: "safe_any_input", SAFE_UNSATURATED: "safe_unsaturated", CAN_OVERFLOW: "can_overflow"}

_HEX16 = re.compile(r"^[0-9A-Fa-f]{1,4}$")
_REGISTER = re.compile(r"^0x[0-9A-Fa-f]{1,2}$")
_DECIMAL = re.compile(r"^[+-]?[0-9]{1,10}$")
MATLAB_TOKEN = "10000"


def check_serial(serial: str) -> str:
    """Serial numbers become file names: letters, digits, '_', '-', '.' only."""
    if not SERIAL_PATTERN.match(serial) or serial in (".", ".."):
        raise OptionError(f"serial '{serial}' is not usable in a file name; use 1 to 32 letters, digits, '_', '-' or '.'")
    return serial


def entry_name(row: int, channel: int) -> str:
    """'fy/ch1': the label of coefficient q[row, channel]."""
    return f"{AXES[row]}/{CHANNELS[channel]}"


def _max_deviation(tare: np.ndarray | None, low: int, high: int) -> np.ndarray:
    """Largest |x_j| = |adc_j - 32768 - tare_j| over adc_j in low..high (unsigned counts)."""
    t = np.zeros(6, dtype=np.int64) if tare is None else np.asarray(tare, dtype=np.int64)
    return np.maximum(np.abs(low - ADC_MID - t), np.abs(high - ADC_MID - t))


def row_verdicts(q: np.ndarray, tare: np.ndarray | None = None) -> list[str]:
    """Overflow verdict of each row of a Q1.15 matrix (docs/procedures.md, firmware quantisation and overflow).

    The board's output count_i = sum_j q_ij x_j / 32768 fits 16 bits for every input
    when sum_j |q_ij| max|x_j| <= 32767 * 32768, max|x_j| taken over all ADC values
    (0..65535) or over the range the strain2 firmware converts (1000..64000). With no
    tare these are sum |q| <= 32767 and sum |q| <= 33798. Exact integer arithmetic.
    """
    q = np.abs(np.asarray(q, dtype=np.int64))
    limit = Q15_ROW_LIMIT * Q15
    any_input = q @ _max_deviation(tare, 0, 0xFFFF)
    unsaturated = q @ _max_deviation(tare, UNSATURATED_MIN, UNSATURATED_MAX)
    return [SAFE_ANY_INPUT if a <= limit else SAFE_UNSATURATED if u <= limit else CAN_OVERFLOW
            for a, u in zip(any_input, unsaturated)]


def quantization_error_pct(q: np.ndarray) -> np.ndarray:
    """Relative quantisation error of each row of a Q1.15 matrix, % of the row's range.

    The measure of ft-matrix's quantisation check (the RMS of the extra error of the
    rounded matrix, as % of the axis's range), for a file alone, whose exact matrix and
    loads are unknown: each coefficient is taken as rounded to the nearest integer (error
    uniform in +-0.5, variance 1/12), the six inputs as spread uniformly over the board's
    input range +-X (variance X^2/3). The RMS error is then sqrt(6 / 12 * X^2 / 3) = X / sqrt(6)
    and the row's output range 2 X sum_j |q_ij|, hence

        error_i = 100 / (2 sqrt(6) sum_j |q_ij|)  %.

    A row using the whole Q1.15 range (sum |q| = 32767) loses 6.2e-4 %; one whose
    coefficients are a few counts (sum |q| = 12) keeps a few significant bits and loses
    1.7 %. A row of zeros has no range: inf.
    """
    row_sum = np.abs(np.asarray(q, dtype=np.int64)).sum(axis=1).astype(float)
    with np.errstate(divide="ignore"):
        return np.where(row_sum > 0, 100.0 / (2.0 * np.sqrt(6.0) * np.where(row_sum > 0, row_sum, 1.0)), np.inf)


@dataclass(frozen=True)
class FirmwareMatrix:
    """A calibration as the board stores it: Q1.15 integers and integer full scales.

    `warnings` are what reading the file noticed without refusing it (each names its
    line); `source` is the file it was read from.
    """

    q: np.ndarray  # (6, 6) int64, each in [-32768, 32767]
    full_scale: np.ndarray  # (6,) int64, 1..65535
    gain: int = 1
    serial: str | None = None
    board_type: str | None = None
    file_version: int | None = None
    tare: np.ndarray | None = None
    amplifier_registers: np.ndarray | None = None  # (6, 6) bytes (strain2)
    dac_offsets: np.ndarray | None = None  # (6,) (strain1)
    warnings: tuple[str, ...] = field(default=())
    source: str | None = None

    @property
    def kind(self) -> str:
        return "dat" if self.file_version is not None else "txt"

    @property
    def matrix(self) -> np.ndarray:
        """Physical matrix C (N or N m per count): q_ij FS_i / 32768^2 (the gain is not used)."""
        return self.q.astype(float) * self.full_scale.astype(float)[:, None] / float(Q15) ** 2

    @property
    def row_abs_sum(self) -> np.ndarray:
        return np.abs(self.q).sum(axis=1)

    @property
    def verdicts(self) -> list[str]:
        return row_verdicts(self.q, self.tare)

    @property
    def overflow_rows(self) -> np.ndarray:
        """Rows whose output can overflow the board's 16-bit output within its input range."""
        return np.array([i for i, v in enumerate(self.verdicts) if v == CAN_OVERFLOW], dtype=np.int64)

    @property
    def quantization_error_pct(self) -> np.ndarray:
        """Each row's relative quantisation error, % of its range (:func:`quantization_error_pct`)."""
        return quantization_error_pct(self.q)

    @property
    def resolution(self) -> np.ndarray:
        """One output count of axis i, FS_i / 32768 (N or N m)."""
        return self.full_scale.astype(float) / Q15

    def notes(self) -> list[str]:
        """What a reader should know about this file beyond the numbers."""
        notes = list(self.warnings)
        verdicts = self.verdicts
        unsaturated = [AXES[i] for i, v in enumerate(verdicts) if v == SAFE_UNSATURATED]
        if unsaturated:
            sums = ", ".join(f"{AXES[i]} {int(self.row_abs_sum[i])}" for i, v in enumerate(verdicts) if v == SAFE_UNSATURATED)
            matlab = all(32768 <= self.row_abs_sum[i] <= 32769 for i, v in enumerate(verdicts) if v == SAFE_UNSATURATED)
            notes.append(
                f"row(s) {', '.join(unsaturated)} have sum |q| above 32767 ({sums}): safe, because the strain2 "
                "firmware converts only inputs within 1000..64000"
                + (" (rows at 32768..32769 are the signature of the reference MATLAB tool, "
                   "FS = ceil(32767 sum |C|); such files are in service)" if matlab else "")
            )
        if self.tare is not None and np.any(self.tare != 0):
            notes.append("overflow verdicts account for the file's tare")
        return notes

    def summary(self) -> dict:
        verdicts = self.verdicts
        return {
            "file": self.source,
            "serial": self.serial,
            "file_version": self.file_version,
            "board_type": self.board_type,
            "gain": self.gain,
            "q15": self.q.tolist(),
            "full_scale": self.full_scale.tolist(),
            "matrix": self.matrix.tolist(),
            "row_abs_sum": self.row_abs_sum.tolist(),
            "quantization_error_pct": self.quantization_error_pct.tolist(),
            "row_verdict": [VERDICT_KEYS[v] for v in verdicts],
            "overflow_rows": self.overflow_rows.tolist(),
            "tare": None if self.tare is None else self.tare.tolist(),
            "amplifier_registers": None if self.amplifier_registers is None else self.amplifier_registers.tolist(),
            "dac_offsets": None if self.dac_offsets is None else self.dac_offsets.tolist(),
            "notes": self.notes(),
        }


def quantize(matrix: np.ndarray, serial: str | None = None) -> FirmwareMatrix:
    """Full scales and Q1.15 coefficients for the physical matrix C (rows fx..tz).

    FS_i starts at ceil(32768^2 sum_j |C_ij| / 32767) (no overflow before rounding) and is
    raised until the rounded row also satisfies sum_j |q_ij| <= 32767. No coefficient is
    -1 (:func:`_round_q15`).
    """
    matrix = np.asarray(matrix, dtype=float)
    if not np.all(np.isfinite(matrix)):
        raise DataError("the calibration matrix has non-finite entries: no firmware file can hold it")
    row_sum = np.abs(matrix).sum(axis=1)
    q = np.zeros((6, 6), dtype=np.int64)
    full_scale = np.zeros(6, dtype=np.int64)
    for i in range(6):
        if row_sum[i] == 0:
            raise DataError(f"row {AXES[i]} of the calibration matrix is all zeros: no full scale can be chosen")
        start = float(Q15) ** 2 * row_sum[i] / Q15_ROW_LIMIT
        if start > FULL_SCALE_MAX:
            raise DataError(
                f"row {AXES[i]} of the calibration matrix needs a full scale of {start:.6g}, which does not fit "
                f"16 bits (max {FULL_SCALE_MAX}): the sensor's counts are too coarse for this range"
            )
        fs = max(1, int(np.ceil(start - 1e-9)))
        while True:
            row = _round_q15(matrix[i] * float(Q15) ** 2 / fs)
            if np.abs(row).sum() <= Q15_ROW_LIMIT:
                break
            fs += 1
        if fs > FULL_SCALE_MAX:
            raise DataError(
                f"row {AXES[i]} of the calibration matrix needs a full scale of {fs}, which does not fit "
                f"16 bits (max {FULL_SCALE_MAX}): the sensor's counts are too coarse for this range"
            )
        q[i], full_scale[i] = row, fs
    return FirmwareMatrix(q=q, full_scale=full_scale, gain=1, serial=serial)


def _round_q15(exact: np.ndarray) -> np.ndarray:
    """Coefficients rounded to integers, except that -1 (0xFFFF, the word of a failed
    read-back, see :mod:`calib.firmware_integrity`) becomes the nearer of 0 and -2: an
    extra error below one count, so that FFFF in a read-back always means a read error."""
    row = np.round(exact).astype(np.int64)
    for j in np.flatnonzero(row == -1):
        row[j] = -2 if exact[j] < -1 else 0
    return row


def _to_u16(value: int) -> int:
    return int(value) & 0xFFFF


def _from_u16(value: int) -> int:
    return value - 0x10000 if value >= 0x8000 else value


def hex16(value: int) -> str:
    """A coefficient as the matrix file writes it: 16-bit two's complement, upper case."""
    return f"{_to_u16(value):X}"


def format_matrix_txt(firmware: FirmwareMatrix) -> str:
    """Text of ``matrix_<SERIAL>.txt`` with LF line ends (write it with CRLF)."""
    lines = [hex16(v) for v in firmware.q.ravel()]
    lines.append(str(firmware.gain))
    lines.extend(str(int(v)) for v in firmware.full_scale)
    return "\n".join(lines) + "\n"


def format_calibration_dat(firmware: FirmwareMatrix, serial: str, board: FirmwareMatrix) -> str:
    """Text of ``calibrationData<SERIAL>.dat`` for the new matrix of `firmware`.

    Everything that is not the matrix (file version, board type, amplifier registers or
    DAC offsets, tare) is copied from `board`, the sensor's own .dat as read by
    :func:`read_firmware_file`: calib never writes register values it did not read.
    """
    if board.file_version not in (2, 3):
        raise OptionError(f"{board.source or 'the register file'} is not a calibrationData .dat file: "
                          "the amplifier registers can only come from the sensor's own .dat")
    lines = ["File version:", str(board.file_version)]
    if board.file_version == 3:
        lines += ["Board type:", str(board.board_type), "Serial number:", serial, "Amplifier registers:"]
        lines += [" ".join(f"0x{int(b):02x}" for b in row) for row in board.amplifier_registers]
    else:
        lines += ["Serial number:", serial, "Offsets:"]
        lines += [str(int(v)) for v in board.dac_offsets]
    lines.append("Calibration matrix:")
    lines += [f"{_to_u16(v):x}" for v in firmware.q.ravel()]
    lines += ["Matrix gain:", str(firmware.gain), "Tare:"]
    lines += [str(int(v)) for v in board.tare]
    lines.append("Full scale values:")
    lines += [str(int(v)) for v in firmware.full_scale]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class FirmwareFiles:
    """The firmware files of a new matrix: name -> (text, newline), and what was not written."""

    files: dict[str, tuple[str, str]]
    withheld: tuple[str, ...]

    def names(self) -> list[str]:
        return list(self.files)


def firmware_files(firmware: FirmwareMatrix, serial: str, board: FirmwareMatrix | None,
                   withhold_reason: str | None = None) -> FirmwareFiles:
    """`matrix_<SERIAL>.txt` always and `calibrationData<SERIAL>.dat` when `board` (the
    sensor's own .dat) gives its registers; nothing when `withhold_reason` is given."""
    from .files import file_name

    serial = file_name(serial, "serial")
    txt, dat = f"matrix_{serial}.txt", f"calibrationData{serial}.dat"
    if withhold_reason:
        return FirmwareFiles({}, (f"{txt} and {dat} not written: {withhold_reason}",))
    files = {txt: (format_matrix_txt(firmware), "\r\n")}
    withheld: tuple[str, ...] = ()
    if board is not None and board.file_version in (2, 3):
        files[dat] = (format_calibration_dat(firmware, serial, board), "\n")
    else:
        withheld = (f"{dat} not written: its amplifier registers (strain2) or DAC offsets (strain1) must come from "
                    "the sensor's own calibrationData .dat (--prior calibrationData<SN>.dat or --amplifier-registers "
                    "FILE.dat); calib does not invent them",)
    return FirmwareFiles(files, withheld)


def board_source(prior: FirmwareMatrix | None, registers_path: Path | None) -> FirmwareMatrix | None:
    """The sensor's own .dat that a new .dat takes its registers and tare from, if any."""
    if registers_path is not None:
        board = read_firmware_file(Path(registers_path))
        if board.kind != "dat":
            raise OptionError(f"--amplifier-registers {registers_path} is a matrix .txt; give the sensor's "
                              "calibrationData<SN>.dat, which holds its amplifier registers")
        return board
    if prior is not None and prior.kind == "dat":
        return prior
    return None


def choose_serial(serial: str | None, board: FirmwareMatrix | None,
                  prior: FirmwareMatrix | None = None) -> tuple[str, str | None]:
    """The serial of the firmware file names and, when it was not given, where it came
    from: --serial, else the register file's (a .dat), else the prior's (its .dat serial
    or its file name, matrix_<SERIAL>.txt), else UNKNOWN. Refuses a register file of
    another sensor, and a serial taken from a file that cannot be a file name."""
    if serial is not None:
        check_serial(serial)
    if board is not None and board.serial:
        if serial is not None and serial != board.serial:
            raise OptionError(
                f"the amplifier registers come from {board.source} of serial {_shown(board.serial)}, not {serial}: "
                "give the .dat of this sensor, or the matching --serial")
        if serial is None:
            return _serial_from(board), f"serial {board.serial} taken from {board.source} (pass --serial to change it)"
        return serial, None
    if serial is not None:
        return serial, None
    if prior is not None and prior.serial:
        return _serial_from(prior), f"serial {prior.serial} taken from --prior {prior.source} (pass --serial to change it)"
    return DEFAULT_SERIAL, (f"no serial given or found (no --serial, no register file, no prior naming one): the "
                            f"files are named {DEFAULT_SERIAL}; pass --serial with the sensor's serial")


class SerialOf(NamedTuple):
    """A serial and what it belongs to, for :func:`serial_mismatch`: `label` names the
    file or matrix ("A", "the prior matrix_SN026.txt"), `origin` where the serial was read
    ("in the file", "--serial")."""

    label: str
    serial: str | None
    origin: str


def serial_origin(firmware: FirmwareMatrix) -> str:
    """Where a firmware file's serial is read: a .dat names it inside, a .txt in its name (matrix_<SERIAL>.txt)."""
    return {"dat": "in the file", "txt": "from its file name"}[firmware.kind]


def serial_mismatch(a: SerialOf, b: SerialOf, consequence: str) -> str | None:
    """One warning line when both serials are known and differ (two sensors' files are
    being compared: `consequence` says what follows), else None. Used by `firmware
    compare` and by ft-matrix's prior."""
    if not (a.serial and b.serial) or a.serial == b.serial:
        return None
    return (f"{a.label} is of serial {_shown(a.serial)} ({a.origin}), {b.label} of serial {_shown(b.serial)} "
            f"({b.origin}): {consequence}")


def _serial_from(firmware: FirmwareMatrix) -> str:
    try:
        return check_serial(firmware.serial)
    except OptionError:
        raise OptionError(f"the serial '{_shown(firmware.serial)}' of {firmware.source} is not usable in a file name; "
                          "pass --serial") from None



# --------------------------------------------------------------------------------------
# reading


class _Lines:
    """The non-blank lines of a file with their 1-based line numbers."""

    def __init__(self, text: str, path: Path):
        self.path = path
        self.items = [(k + 1, line.strip()) for k, line in enumerate(text.splitlines()) if line.strip()]

    def error(self, line: int | None, message: str) -> InputFileError:
        where = f", line {line}" if line is not None else ""
        return InputFileError(f"firmware file {self.path}{where}: {message}")


def _shown(token: str) -> str:
    from .io import shown

    return shown(token)


def _hex16(token: str, lines: _Lines, line: int, warnings: list[str] | None = None) -> int:
    if warnings is not None and token == MATLAB_TOKEN:
        warnings.append(f"line {line}: '10000' (0x10000, the MATLAB tool's form of a tiny negative coefficient) "
                        "read as 0, the low 16 bits the firmware updater sends")
        return 0
    if not _HEX16.match(token):
        raise lines.error(line, f"'{_shown(token)}' is not a 16-bit hexadecimal coefficient (1 to 4 hex digits, no prefix)")
    return _from_u16(int(token, 16))


def _decimal(token: str, lines: _Lines, line: int, what: str) -> int:
    if not _DECIMAL.match(token):
        raise lines.error(line, f"{what} '{_shown(token)}' is not a whole number")
    return int(token)


MATRIX_GAIN = 1  # the one gain the firmware updater writes and the driver's conversion assumes


def _check_gain(gain: int, lines: _Lines, line: int) -> int:
    """The matrix gain must be 1: the firmware updater writes 1, the board only stores the
    byte and the driver converts with C = q FS / 32768^2, so any other value (0 included)
    means a file the iCub tools did not write, whose matrix cannot be read unambiguously."""
    if gain != MATRIX_GAIN:
        raise lines.error(line, f"matrix gain {gain}: the iCub firmware uses gain {MATRIX_GAIN} only (the updater "
                                f"writes {MATRIX_GAIN}, the driver's conversion assumes it); correct the line to "
                                f"{MATRIX_GAIN} if the coefficients and full scales are right")
    return gain


def _check_full_scale(full_scale: np.ndarray, numbers: list[int], lines: _Lines) -> None:
    for value, line in zip(full_scale, numbers):
        if not 0 < value <= FULL_SCALE_MAX:
            raise lines.error(line, f"full scale {int(value)} outside 1..{FULL_SCALE_MAX}")


def parse_matrix_txt(text: str, path: Path) -> FirmwareMatrix:
    lines = _Lines(text, Path(path))
    items = lines.items
    if len(items) != 43:
        raise lines.error(None, f"expected 43 non-empty lines (36 coefficients, gain, 6 full scales), found {len(items)}")
    warnings: list[str] = []
    q = np.array([_hex16(token, lines, n, warnings) for n, token in items[:36]], dtype=np.int64).reshape(6, 6)
    gain = _check_gain(_decimal(items[36][1], lines, items[36][0], "matrix gain"), lines, items[36][0])
    full_scale = np.array([_decimal(token, lines, n, "full scale") for n, token in items[37:]], dtype=np.int64)
    _check_full_scale(full_scale, [n for n, _ in items[37:]], lines)
    serial = None
    match = re.match(r"matrix_(.+)\.txt$", Path(path).name)
    if match:
        serial = match.group(1)
    return FirmwareMatrix(q=q, full_scale=full_scale, gain=gain, serial=serial, warnings=tuple(warnings),
                          source=Path(path).name)


class _Sections:
    """The sections of a firmware-updater file read in order: a header line ('Tare:')
    then its values, each refused with its line number when missing or short."""

    def __init__(self, lines: "_Lines", text: str) -> None:
        self.lines, self.items, self.text, self.position = lines, lines.items, text, 0

    def take(self, count: int, header: str) -> list[tuple[int, str]]:
        """The `count` (line number, token) values under `header`."""
        items, position = self.items, self.position
        if position >= len(items) or items[position][1] != header:
            found = _shown(items[position][1]) if position < len(items) else "end of file"
            where = items[position][0] if position < len(items) else len(self.text.splitlines())
            raise self.lines.error(where, f"expected '{header}', found '{found}'")
        values = items[position + 1: position + 1 + count]
        if len(values) < count:
            raise self.lines.error(items[position][0], f"section '{header}' has fewer than {count} values")
        for n, token in values:
            if token.endswith(":"):
                raise self.lines.error(n, f"section '{header}' has fewer than {count} values (found '{_shown(token)}')")
        self.position += 1 + count
        return values

    def numbers(self, count: int, header: str, what: str) -> tuple[np.ndarray, list[int]]:
        """The `count` decimal values under `header` and their line numbers."""
        values = self.take(count, header)
        return (np.array([_decimal(t, self.lines, n, what) for n, t in values], dtype=np.int64),
                [n for n, _ in values])

    def serial(self) -> str:
        """The serial may be empty (a blank line) in files of unconfigured boards."""
        items, position = self.items, self.position
        if position >= len(items) or items[position][1] != "Serial number:":
            self.take(1, "Serial number:")  # refuses, naming what is there
        if position + 1 < len(items) and items[position + 1][1].endswith(":"):
            self.position += 1
            return ""
        return self.take(1, "Serial number:")[0][1]

    def end(self) -> None:
        """Refuse anything after the last section."""
        if self.position < len(self.items):
            n, token = self.items[self.position]
            raise self.lines.error(n, f"unexpected '{_shown(token)}' after the last section (Full scale values)")


def _board_sections(sections: _Sections, version: int, line: int) -> dict:
    """The sections between the file version and the matrix: version 3 (strain2) the board
    type, serial and amplifier registers; version 2 (strain1) the serial and DAC offsets."""
    lines = sections.lines
    if version == 3:
        n, board_type = sections.take(1, "Board type:")[0]
        if board_type != BOARD_TYPES[3]:
            raise lines.error(n, f"board type '{_shown(board_type)}' with file version 3; the firmware updater "
                                 f"accepts only '{BOARD_TYPES[3]}'")
        serial = sections.serial()
        registers = np.zeros((6, 6), dtype=np.int64)
        for k, (n, row) in enumerate(sections.take(6, "Amplifier registers:")):
            tokens = row.split()
            if len(tokens) != 6 or not all(_REGISTER.match(t) for t in tokens):
                raise lines.error(n, f"expected six register bytes as 0x00..0xff, found '{_shown(row)}'")
            registers[k] = [int(t, 16) for t in tokens]
        return {"board_type": board_type, "serial": serial, "amplifier_registers": registers}
    if version == 2:
        serial = sections.serial()
        offsets, numbers = sections.numbers(6, "Offsets:", "DAC offset")
        for value, n in zip(offsets, numbers):
            if not 0 <= value <= DAC_OFFSET_MAX:
                raise lines.error(n, f"DAC offset {int(value)} outside 0..{DAC_OFFSET_MAX}")
        return {"serial": serial, "dac_offsets": offsets}
    raise lines.error(line, f"unsupported file version {version} (2 and 3 are known)")


def parse_calibration_dat(text: str, path: Path) -> FirmwareMatrix:
    """Read a firmware-updater file, version 2 (strain1) or 3 (strain2), strictly."""
    lines = _Lines(text, Path(path))
    sections = _Sections(lines, text)
    n, token = sections.take(1, "File version:")[0]
    version = _decimal(token, lines, n, "file version")
    board = _board_sections(sections, version, n)
    q = np.array([_hex16(t, lines, n) for n, t in sections.take(36, "Calibration matrix:")],
                 dtype=np.int64).reshape(6, 6)
    n, token = sections.take(1, "Matrix gain:")[0]
    gain = _check_gain(_decimal(token, lines, n, "matrix gain"), lines, n)
    tare, numbers = sections.numbers(6, "Tare:", "tare")
    for value, n in zip(tare, numbers):
        if not -32768 <= value <= 32767:
            raise lines.error(n, f"tare {int(value)} does not fit a signed 16-bit value")
    full_scale, numbers = sections.numbers(6, "Full scale values:", "full scale")
    _check_full_scale(full_scale, numbers, lines)
    sections.end()
    return FirmwareMatrix(q=q, full_scale=full_scale, gain=gain, file_version=version, tare=tare,
                          source=Path(path).name, **board)


def parse_firmware_text(text: str, path: Path) -> FirmwareMatrix:
    """Either file format from its text; the content, not the name, decides which."""
    first = next((line.strip() for line in text.splitlines() if line.strip()), "")
    if not first:
        raise InputFileError(f"firmware file {path} is empty")
    if first == "File version:":
        return parse_calibration_dat(text, path)
    return parse_matrix_txt(text, path)


def read_firmware_file(path: Path) -> FirmwareMatrix:
    """Read either file format; the content, not the name, decides which."""
    from .io import read_small_text

    path = Path(path)
    return parse_firmware_text(read_small_text(path, "firmware", MAX_FILE_BYTES), path)
