"""A text file's lines as byte offsets, for the readers of large logs (a 1,000,000-line
yarpdatadumper stateExt:o log is about 450 MB): lines are found, pieces of them cut out
and their numbers parsed over the whole file at once (numpy scans, pandas' C parser),
not with a Python split per line.

Lines are those of :meth:`str.splitlines` on ASCII text and tokens those of
:meth:`str.split`, so that a reader which, after a bulk parse refused its input, looks
for the bad line with those methods names the line the bulk parse refused.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from itertools import repeat

import numpy as np

CHUNK_BYTES = 1 << 20  # scanned a chunk at a time: the comparison stays in the cache
NEWLINE, TAB, SPACE = 10, 9, 32
# NaN as numpy and float() read it: the bulk parse must take the same tokens for numbers
NAN_SPELLINGS = [sign + "".join(c.upper() if (k >> i) & 1 else c for i, c in enumerate("nan"))
                 for sign in ("", "+", "-") for k in range(8)]


@dataclass(frozen=True)
class TextLines:
    """The lines of an ASCII text: `data` (line breaks written as b'\\n'), the offset of
    each line's first byte (`start`) and just past its last (`end`); `clean` when no
    control byte but '\\n' and '\\t' occurs."""

    data: bytes
    start: np.ndarray
    end: np.ndarray
    clean: bool

    def __len__(self) -> int:
        return len(self.start)

    def text(self, row: int) -> str:
        return self.data[self.start[row]:self.end[row]].decode("ascii")

    def texts(self, start: np.ndarray, end: np.ndarray):
        """The pieces [start, end) of every line, as str, one at a time (for messages)."""
        return (self.data[a:b].decode("ascii") for a, b in zip(start.tolist(), end.tolist()))

    def rows(self, keep) -> "TextLines":
        """The lines selected by `keep` (a mask or indices)."""
        return TextLines(self.data, self.start[keep], self.end[keep], self.clean)

    def first(self, byte: int, after: np.ndarray) -> np.ndarray:
        """Per line, the offset of the first `byte` at or after `after` and before the
        line's end; -1 where there is none (bytes.find, in C, within each line)."""
        found = map(self.data.find, repeat(bytes([byte])), after.tolist(), self.end.tolist())
        return np.fromiter(found, dtype=np.int64, count=len(after))


def _line_breaks(array: np.ndarray) -> tuple[np.ndarray, bool]:
    """Offsets of every '\\n', and whether no other control byte than '\\n' and '\\t' occurs."""
    parts, clean = [np.empty(0, np.int64)], True
    for begin in range(0, len(array), CHUNK_BYTES):
        chunk = array[begin:begin + CHUNK_BYTES]
        found = np.flatnonzero(chunk == NEWLINE)
        parts.append(found + begin)
        if clean and np.count_nonzero(chunk < SPACE) != len(found):  # other control bytes, or tabs
            clean = np.count_nonzero(chunk < SPACE) == len(found) + np.count_nonzero(chunk == TAB)
    return np.concatenate(parts), clean


def text_lines(data: bytes) -> TextLines:
    """The lines of ASCII `data` as :meth:`str.splitlines` cuts them (a final line break
    ends the last line, it does not start an empty one)."""
    breaks, clean = _line_breaks(np.frombuffer(data, np.uint8))
    if not clean:  # '\r', '\v', '\f', '\x1c'-'\x1e' also end a line: cut as str does
        data = "".join(line + "\n" for line in data.decode("ascii").splitlines()).encode("ascii")
        breaks, clean = _line_breaks(np.frombuffer(data, np.uint8))
    start = np.concatenate([[0], breaks + 1])
    end = np.concatenate([breaks, [len(data)]])
    if start[-1] == len(data):  # nothing after the last line break
        start, end = start[:-1], end[:-1]
    return TextLines(data, start, end, clean)


def pieces(lines: TextLines, start: np.ndarray, end: np.ndarray) -> bytearray:
    """The bytes [start, end) of every line, each followed by '\\n' (C copies; the
    slices are dropped as they are joined)."""
    data = lines.data
    joined = bytearray(b"\n").join([data[a:b] for a, b in zip(start.tolist(), end.tolist())])
    joined += b"\n"
    return joined


def token_counts(buffer: np.ndarray, bounds: np.ndarray, clean: bool = True) -> np.ndarray:
    """Tokens (as str.split counts them: runs of non-whitespace) in each span between
    consecutive `bounds` (ascending offsets into `buffer`; a span must not cut a token).
    `clean`: no control byte but '\\n' and '\\t' in `buffer`."""
    if buffer.size == 0:
        return np.zeros(max(len(bounds) - 1, 0), dtype=np.int64)
    solid = buffer > SPACE
    if not clean:  # a control byte other than '\\n' and '\\t' is part of a token to str.split
        solid |= (buffer < SPACE) & (buffer != NEWLINE) & (buffer != TAB)
    first = np.flatnonzero(solid[1:] & ~solid[:-1]) + 1
    if solid[0]:
        first = np.concatenate([[0], first])
    return np.diff(np.searchsorted(first, bounds))


def parse_rows(buffer: bytearray, widths: tuple[int, ...], clean: bool = True) -> list[np.ndarray] | None:
    """The lines of `buffer` as float tables, the lines taken in turns of len(widths)
    (line i holds widths[i % len(widths)] numbers): one table per turn, parsed by
    pandas' C parser (correctly rounded, as float() reads them). None if a token is not
    a number or a line holds another count."""
    import pandas as pd

    if any(buffer.find(letter) >= 0 for letter in (b"r", b"R", b"l", b"L")):
        return None  # in no number, and pandas takes True and False for 1 and 0
    array = np.frombuffer(buffer, np.uint8)
    if not clean and np.count_nonzero(array < SPACE) != np.count_nonzero((array == NEWLINE) | (array == TAB)):
        return None  # a control byte inside a token: not a number, whatever the C parser makes of it
    # pandas fills a short line with NaN: where no token can be a NaN (no 'n' or 'N'), a NaN
    # marks a short line; else the tokens are counted
    spelled_nan = buffer.find(b"n") >= 0 or buffer.find(b"N") >= 0
    if spelled_nan:
        counts = token_counts(array, np.concatenate([[0], np.flatnonzero(array == NEWLINE) + 1]), clean)
        if len(counts) % len(widths) or not (counts.reshape(-1, len(widths)) == widths).all():
            return None
    try:
        frame = pd.read_csv(io.BytesIO(buffer), sep=r"\s+", header=None, names=range(max(widths)), dtype=np.float64,
                            engine="c", quoting=csv.QUOTE_NONE, keep_default_na=False, na_values=NAN_SPELLINGS + [""],
                            skip_blank_lines=False, encoding="ascii")
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError):
        return None
    columns = [frame[name].to_numpy() for name in frame.columns]  # one array per column: no interleaved copy
    del frame
    turns = len(widths)
    if len(columns[0]) % turns:
        return None
    if not spelled_nan:  # every NaN is a filled place: none within a line's count, all past it
        for k, width in enumerate(widths):
            for j, column in enumerate(columns):
                missing = np.isnan(column[k::turns])
                if missing.any() if j < width else not missing.all():
                    return None
    return [np.column_stack([column[k::turns] for column in columns[:width]]) for k, width in enumerate(widths)]
