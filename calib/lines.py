"""Where a row of a text file is, for messages only (each function reads the file again):
the line of a data row (the readers skip blank lines; the line number counts them, as an
editor does), and the first CSV record whose number of fields is not its header's (a
file cut while it was written, a comma missing)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


def line_of_row(path: Path, row: int) -> int:
    """1-based line of a text file's 0-based data row, blank lines not counted (the
    readers skip them). Reads the file again: only used to name a bad line."""
    seen = -1
    with open(path, "rb") as handle:
        for number, raw in enumerate(handle, start=1):
            if raw.strip():
                seen += 1
                if seen == row:
                    return number
    return row + 1


@dataclass(frozen=True)
class WrongWidth:
    """A CSV record with other than the header's number of fields: its 1-based data row,
    its line (header = line 1, blank lines counted as an editor counts them), and whether
    it is a short last line without a line end (a file cut while it was written)."""

    row: int
    line: int
    fields: int
    header_fields: int
    cut: bool

    def message(self) -> str:
        where = (f"row {self.row} (line {self.line}): {self.fields} field{'' if self.fields == 1 else 's'} "
                 f"where the header has {self.header_fields}")
        if self.cut:
            return f"{where}; the file looks truncated (cut mid-line): remove or complete line {self.line}"
        return f"{where}; give line {self.line} one value per header column (a comma missing or too many?)"


def wrong_width_row(path: Path) -> WrongWidth | None:
    """The first data record of a CSV file whose number of fields is not its header's, read
    by Python's csv module (pyarrow's dialect: commas, double quotes, blank lines skipped;
    `line_num` counts physical lines); None when there is none or the file cannot be split
    into records. A second reading, only once a reader has failed."""
    import csv

    with open(path, encoding="utf-8-sig", errors="replace", newline="") as handle:
        reader, header_fields, row = csv.reader(handle), 0, 0
        try:
            for fields in (record for record in reader if record):  # [] is a blank line
                if not header_fields:
                    header_fields = len(fields)
                    continue
                row += 1
                if len(fields) != header_fields:
                    line = reader.line_num
                    cut = (len(fields) < header_fields and not _ends_with_line_end(path)
                           and next((rest for rest in reader if rest), None) is None)
                    return WrongWidth(row, line, len(fields), header_fields, cut)
        except csv.Error:  # e.g. a field past the csv module's size limit: the reader's message stands
            return None
    return None


def _ends_with_line_end(path: Path) -> bool:
    """Whether a non-empty file's last byte ends a line (LF, or CR)."""
    with open(path, "rb") as handle:
        handle.seek(-1, os.SEEK_END)
        return handle.read(1) in (b"\n", b"\r")
