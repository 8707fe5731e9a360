"""Is a firmware matrix what a calibration tool wrote, or a corrupted read-back?
(docs/formats.md, iCub strain-board firmware files: read-backs.)

Two field failures: a coefficient read back as FFFF (robotology/mesh-support #236,
"one calibration matrix value set to ffff"), and reads with a different element wrong
each time (#181). Two signals tell such a matrix from the files in service:

1. **Normalisation.** The iCub tools choose each row's full scale as the smallest that
   holds the row (FS = ceil(32767 sum |C|) in the MATLAB tool; the smallest FS with
   sum |q| <= 32767 in calib), so sum_j |q_ij| >= 32767 (FS_i - 1) / FS_i: with one count
   less of full scale the row would not fit. Rounding moves each of the six coefficients
   by at most one count (half a count, or one where calib moves a coefficient off -1),
   so the rounded sum is within 6 of the exact one; when the rounded row overflows, calib
   raises FS by one from an exact sum above 32767 - 6, which costs 6 more. Hence the rule

       sum_j |q_ij| >= 32767 (FS_i - 1) / FS_i - 12.

   All 31 normalised public matrices in service (insitu-ft-analysis, 186 rows) meet
   sum |q| >= 32767 (FS - 1) / FS itself, the closest row by 0.6 counts; the 32nd keeps
   a few bits per row (sum |q| 0.04 to 8 % of 32767) and fails the quantisation check
   already. A coefficient that loses more than about 32767 / FS + 12 counts breaks it
   (some 34 counts on a force row of full scale 1500, 1650 on a torque row of full
   scale 20): 983 of the 1116 FFFF variants of those 31 matrices do.
2. **FFFF.** An entry that reads FFFF (-1) replacing a small coefficient barely moves the
   sum. None of the 1116 coefficients of the 31 normalised matrices in service is -1
   (the smallest magnitudes are 0, 2, 2, 3); FFFF is the word of a failed read. An FFFF
   entry fails; calib's quantiser never writes -1 (it writes the nearer of 0 and -2),
   so a file calib wrote never trips it. A file by another tool may hold a real -1 (about
   one matrix in 50, from the 12 coefficients of |q| <= 10 in service): `calib firmware
   compare` with the file flashed tells a real -1 from a read error.

The factory identity (q = 32767 on the diagonal, 0 elsewhere) passes both: it is named
as uncalibrated instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import AXES
from .firmware import Q15_ROW_LIMIT, FirmwareMatrix, entry_name

READ_ERROR_VALUE = -1  # 0xFFFF as a signed Q1.15 coefficient
ROUNDING_SLACK = 12  # counts: six coefficients rounded by up to one count each, and one re-quantisation step


def minimum_row_sum(full_scale: int) -> int:
    """The smallest sum |q| of a row whose full scale FS is the smallest that holds it."""
    return max(0, int(np.ceil(Q15_ROW_LIMIT * (full_scale - 1) / full_scale)) - ROUNDING_SLACK)


@dataclass(frozen=True)
class RowIntegrity:
    """One row's two signals: its sum |q| against :func:`minimum_row_sum`, and the
    channels reading FFFF."""

    row: int
    row_sum: int
    full_scale: int
    minimum: int
    ffff_channels: tuple[int, ...]

    @property
    def normalised(self) -> bool:
        return self.row_sum >= self.minimum

    @property
    def passed(self) -> bool:
        return self.normalised and not self.ffff_channels

    def entries(self) -> list[str]:
        return [entry_name(self.row, j) for j in self.ffff_channels]

    def text(self) -> str:
        """Why the row fails, naming the row and the coefficient."""
        parts = []
        if self.ffff_channels:
            parts.append(f"{', '.join(self.entries())} FFFF (-1), the word of a failed read")
        if not self.normalised:
            parts.append(f"sum |q| {self.row_sum}, below the {self.minimum} its full scale {self.full_scale} implies")
        return f"row {AXES[self.row]}: " + ", and ".join(parts)

    def summary(self) -> dict:
        return {"row": AXES[self.row], "row_abs_sum": self.row_sum, "minimum_row_abs_sum": self.minimum,
                "normalised": self.normalised, "ffff_entries": self.entries(), "pass": self.passed}


def row_integrity(firmware: FirmwareMatrix) -> list[RowIntegrity]:
    """Both signals for each row of a firmware matrix."""
    sums = np.abs(firmware.q).sum(axis=1)
    return [RowIntegrity(i, int(sums[i]), int(firmware.full_scale[i]), minimum_row_sum(int(firmware.full_scale[i])),
                         tuple(int(j) for j in np.flatnonzero(firmware.q[i] == READ_ERROR_VALUE)))
            for i in range(6)]


def is_factory_identity(firmware: FirmwareMatrix) -> bool:
    """The matrix a strain board holds before calibration: 32767 (0x7FFF) on the diagonal."""
    return bool(np.array_equal(firmware.q, Q15_ROW_LIMIT * np.eye(6, dtype=np.int64)))
