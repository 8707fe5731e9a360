"""Reading users' files and writing outputs.

Every check of a column, a unit or a missing value lives here, so that each command
refuses bad input with one message naming the file, the row and the column. Rows are
reported as the 1-based data row and, for CSV files, the line of the file
(header = line 1). Output folders and files are written by :mod:`calib.files`.
"""

from __future__ import annotations

import hashlib
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Iterable, Sequence

import numpy as np
import orjson
import pandas as pd

from . import progress
from .errors import CalibError, InputFileError, OptionError, OutputError
from .files import make_dir as _make_dir
from .files import write_text
from .lines import line_of_row, wrong_width_row

TABLE_SUFFIXES = (".csv", ".parquet", ".pq")


@dataclass(frozen=True)
class InputFile:
    """Name and checksum of an input, as shown in results and reports."""

    name: str
    sha256: str

    def summary(self) -> dict[str, str]:
        return {"name": self.name, "sha256": self.sha256}


def describe_input(path: Path, name: str | None = None) -> InputFile:
    """Return the file's name (its base name unless `name` is given: a dumper's
    data.log files are named by their port folder) and the SHA-256 of its bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return InputFile(name=name or Path(path).name, sha256=digest.hexdigest())


def path_kind(path: Path) -> str:
    """What is at `path`, as a message says it: "a file", "a folder", "a pipe (FIFO)", "a
    socket", "a device", "a link to nothing" or "nothing"."""
    import stat

    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return "a link to nothing" if path.is_symlink() else "nothing"
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISREG(mode):
        return "a file"
    if stat.S_ISFIFO(mode):
        return "a pipe (FIFO)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a device"


def require_file(path: Path, what: str) -> Path:
    """Refuse a path that does not name an existing, readable regular file, saying what it names."""
    return _require(Path(path), what, "file")


def require_folder(path: Path, what: str) -> Path:
    """Refuse a path that does not name an existing folder, saying what it names."""
    return _require(Path(path), what, "folder")


def _require(path: Path, what: str, noun: str) -> Path:
    kind = path_kind(path)
    if kind == f"a {noun}":
        return path
    if kind == "nothing":
        raise InputFileError(f"{what} {noun} {path} does not exist")
    if kind == "a link to nothing" and noun == "file":
        raise InputFileError(f"{what} file {path} is a link to {os.readlink(path)}, which does not exist")
    raise InputFileError(f"{what} {noun} {path} is {kind}, not a {noun}; give the path of a {noun}")


def row_label(path: Path, index: int) -> str:
    """Human label of the 0-based data row `index` of a table file; for a CSV file with the
    line an editor shows, blank lines (which the reader skips) counted. Only for messages:
    a CSV file is read again (about 0.2 s a million lines)."""
    if Path(path).suffix.lower() == ".csv":
        return f"row {index + 1} (line {line_of_row(path, index + 1)})"  # row 0 of line_of_row: the header
    return f"row {index + 1}"


# The widest table calib reads: a log of every joint and channel of a humanoid has a few
# hundred columns; more is a wrong file (each column costs its reading and checks).
MAX_TABLE_COLUMNS = 10_000


def read_table(
    path: Path,
    what: str,
    required: Sequence[str],
    text_columns: Sequence[str] = (),
) -> pd.DataFrame:
    """Read a CSV or Parquet table (chosen by extension) and check its columns.

    `required` columns must be present; `text_columns` (case names, labels) are returned
    as categoricals of stripped strings, and refused when a value is empty. Column names are stripped of surrounding white space. Numeric
    content is checked separately by :func:`numeric_columns`.
    """
    path = require_file(path, what)
    suffix = path.suffix.lower()
    if suffix not in TABLE_SUFFIXES:
        raise InputFileError(
            f"{what} file {path}: unknown extension '{path.suffix}'; use .csv or .parquet"
        )
    columns = _column_count(path, suffix)
    if columns > MAX_TABLE_COLUMNS:
        raise InputFileError(f"{what} file {path} has {columns} columns; calib reads tables of at most "
                             f"{MAX_TABLE_COLUMNS}: is it the right file?")
    with progress.step(f"Reading {shown(path.name)}"):
        frame = _read_frame(path, what, suffix, text_columns)
    frame.columns = [str(name).strip() for name in frame.columns]
    duplicated = sorted(name for name, count in Counter(frame.columns).items() if count > 1)  # linear
    if duplicated:
        raise InputFileError(f"{what} file {path}: column(s) {_listed(duplicated)} appear more than once")
    missing = [name for name in required if name not in frame.columns]
    if missing:
        raise InputFileError(
            f"{what} file {path}: missing column(s) {', '.join(missing)}; "
            f"found {_listed(frame.columns)}; expected at least {', '.join(required)}"
        )
    if len(frame) == 0:
        raise InputFileError(f"{what} file {path} has a header but no data rows")
    for name in text_columns:
        if name in frame.columns:
            frame[name] = _text_column(frame[name], path, what, name)
    return frame


def _column_count(path: Path, suffix: str) -> int:
    """The number of columns of a table, read from its header (CSV: the first record) or
    metadata (Parquet) before the table is, so a wrong file is refused without reading it;
    0 when the header cannot be read (the table reader then says why)."""
    import csv

    try:
        if suffix == ".csv":
            with open(path, encoding="utf-8-sig", errors="replace", newline="") as handle:
                return len(next(csv.reader(handle), []))
        import pyarrow.parquet as pq

        return pq.ParquetFile(path).metadata.num_columns
    except Exception:  # any damage: left to the reader, whose errors name it
        return 0


def _listed(names: Sequence[str], most: int = 30) -> str:
    """Column names for a message: escaped, the first `most` of a long list."""
    shown_names = [shown(name) for name in list(names)[:most]]
    more = f", ... ({len(names)} in all)" if len(names) > most else ""
    return (", ".join(shown_names) or "none") + more


def _read_frame(path: Path, what: str, suffix: str, text_columns: Sequence[str]) -> pd.DataFrame:
    """The table as pandas reads it; every reader's error becomes an InputFileError."""
    try:
        if suffix == ".csv":
            if path.stat().st_size == 0:
                raise InputFileError(f"{what} file {path} is empty")
            try:
                frame = _read_csv_arrow(path, text_columns)
            except (ValueError, TypeError) as exc:  # a conversion pyarrow cannot name by row: read
                text = str(exc).lower()  # again with pandas' parser, whose values the column
                if "cast" not in text and "conversion" not in text:  # checks then name by row
                    raise
                dtypes = {name: "category" for name in text_columns}
                frame = pd.read_csv(path, dtype=dtypes, engine="c", low_memory=False)
        else:
            frame = pd.read_parquet(path)
    except CalibError:
        raise
    except pd.errors.EmptyDataError:
        raise InputFileError(f"{what} file {path} has no columns: is it a CSV file?") from None
    except (ValueError, OSError, UnicodeDecodeError, pd.errors.ParserError) as exc:  # ArrowInvalid is a ValueError
        raise _unreadable(path, what, suffix, exc) from None
    except Exception as exc:  # pyarrow raises its own hierarchy (ArrowInvalid, ...)
        if type(exc).__module__.startswith("pyarrow"):
            raise _unreadable(path, what, suffix, exc) from None
        raise
    return frame


def _unreadable(path: Path, what: str, suffix: str, exc: BaseException) -> InputFileError:
    """The refusal of a table its reader failed on. A CSV parse error (pyarrow's "Expected 6
    columns, got 5: <row>") names no line: the file is read again for the first bad row."""
    detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    if suffix == ".csv" and (isinstance(exc, pd.errors.ParserError) or "parse error" in detail.lower()):
        wrong = wrong_width_row(path)
        if wrong is not None:
            return InputFileError(f"{what} file {path}, {wrong.message()}")
    return InputFileError(f"{what} file {path} could not be read as {suffix[1:]}: {detail}")


# The texts pandas' CSV readers take for a missing value (its documented default
# `na_values`), so that a file reads the same through either reader.
NA_STRINGS = ("", "#N/A", "#N/A N/A", "#NA", "-1.#IND", "-1.#QNAN", "-NaN", "-nan", "1.#IND", "1.#QNAN",
              "<NA>", "N/A", "NA", "NULL", "NaN", "None", "n/a", "nan", "null")


def _read_csv_arrow(path: Path, text_columns: Sequence[str]) -> pd.DataFrame:
    """A CSV file by pyarrow's reader, converted once to pandas: the text columns as
    categoricals (dictionary-encoded while parsing), missing values as pandas reads them
    (its NA strings, empty fields). Blank lines are skipped, a UTF-8 BOM and CRLF line ends
    accepted; duplicated header names are kept (and refused by the caller). About 3x
    faster than pandas' own pyarrow engine on a million rows (no second conversion pass)."""
    import pyarrow as pa
    import pyarrow.csv as arrow_csv

    convert = arrow_csv.ConvertOptions(
        column_types={name: pa.dictionary(pa.int32(), pa.string()) for name in text_columns},
        null_values=list(NA_STRINGS), strings_can_be_null=True)
    table = arrow_csv.read_csv(path, parse_options=arrow_csv.ParseOptions(ignore_empty_lines=True),
                               convert_options=convert)
    return table.to_pandas(split_blocks=True, self_destruct=True)  # a block per column: no consolidating copy


def _text_column(series: pd.Series, path: Path, what: str, name: str) -> pd.Series:
    """A label column as a categorical of stripped strings (cheap for a million rows)."""
    if not isinstance(series.dtype, pd.CategoricalDtype):
        series = series.astype("category")
    blank = series.isna().to_numpy()
    categories = [str(c).strip() for c in series.cat.categories]
    empty_codes = [k for k, c in enumerate(categories) if c == ""]
    if empty_codes:
        blank |= np.isin(series.cat.codes.to_numpy(), empty_codes)
    if blank.any():
        row = int(np.flatnonzero(blank)[0])
        raise InputFileError(f"{what} file {path}, {row_label(path, row)}, column {name}: empty value")
    if len(set(categories)) == len(categories):
        return series.cat.rename_categories(categories)
    return series.astype(str).str.strip().astype("category")


def numeric_columns(frame: pd.DataFrame, path: Path, what: str, columns: Iterable[str]) -> np.ndarray:
    """Return the named columns as a float64 array (rows x columns).

    Refuses, naming file, row and column, any value that is not a number, is missing
    (NaN) or is infinite.
    """
    columns = list(columns)
    out = np.empty((len(frame), len(columns)), dtype=np.float64, order="F")  # columns written whole
    for k, name in enumerate(columns):
        series = frame[name]
        if pd.api.types.is_bool_dtype(series):
            raise InputFileError(f"{what} file {path}, column {name}: expected numbers, found true/false values")
        if pd.api.types.is_integer_dtype(series) and not series.hasnans:  # no NaN or inf possible
            out[:, k] = series.to_numpy()
            continue
        if pd.api.types.is_numeric_dtype(series):
            values = (series.to_numpy() if isinstance(series.dtype, np.dtype)  # NaN is its own missing value
                      else series.to_numpy(dtype=np.float64, na_value=np.nan))  # a nullable extension dtype
        else:
            values = pd.to_numeric(series, errors="coerce").to_numpy(dtype=np.float64, na_value=np.nan)
            text = series.astype("string")
            bad = np.isnan(values) & text.notna().to_numpy() & (text.str.strip() != "").fillna(False).to_numpy()
            if bad.any():
                row = int(np.flatnonzero(bad)[0])
                raise InputFileError(
                    f"{what} file {path}, {row_label(path, row)}, column {name}: "
                    f"'{series.iloc[row]}' is not a number"
                )
        out[:, k] = values
        if not np.isfinite(out[:, k]).all():  # one pass in the common case
            _refuse_not_finite(out[:, k], path, what, name)
    return out


def _refuse_not_finite(values: np.ndarray, path: Path, what: str, name: str) -> None:
    """The refusal of a column holding a missing (NaN) or infinite value, at its first."""
    nan = np.isnan(values)
    if nan.any():
        row = int(np.flatnonzero(nan)[0])
        raise InputFileError(
            f"{what} file {path}, {row_label(path, row)}, column {name}: missing value (NaN); "
            f"{int(nan.sum())} such value(s) in this column; fill or remove those rows"
        )
    row = int(np.flatnonzero(np.isinf(values))[0])
    raise InputFileError(f"{what} file {path}, {row_label(path, row)}, column {name}: infinite value")


def check_outputs_do_not_overwrite_inputs(inputs: Iterable[Path], outputs: Iterable[Path]) -> None:
    """Refuse to run when an output would replace one of the inputs."""
    resolved = {Path(p).resolve() for p in inputs}
    for output in outputs:
        if Path(output).resolve() in resolved:
            raise OptionError(f"output {output} would overwrite an input file; choose another --out")


def prepare_output_file(path: Path, inputs: Iterable[Path]) -> Path:
    """Check, before any work, that a single output file (outside a run folder) can be
    written without replacing an input, and create its folder."""
    path = Path(path)
    check_outputs_do_not_overwrite_inputs(inputs, [path])
    if path.is_dir():
        raise OutputError(f"output {path} is a folder; give a file name")
    _make_dir(path.parent)
    return path


CSV_CHUNK_ROWS = 65536


def _write_csv(handle: BinaryIO, chunks: Iterable[pd.DataFrame]) -> None:
    """The one CSV style of every file calib writes: Arrow's CSV writer (about 10x pandas'
    on numeric tables), floats in their shortest round-trip form, no -0.0, text quoted
    when needed, empty fields for missing values, booleans true/false, LF line ends, text
    cells and header names neutralised against formula injection."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    options = pa_csv.WriteOptions(quoting_style="needed")
    writer = None
    for chunk in chunks:
        table = pa.Table.from_pandas(_without_negative_zero(neutralise_text_cells(chunk)), preserve_index=False)
        table = table.rename_columns([neutralise_cell(str(name)) for name in table.column_names])
        if writer is None:
            writer = pa_csv.CSVWriter(handle, table.schema, write_options=options)
        writer.write_table(table)
    if writer is not None:
        writer.close()


def _without_negative_zero(frame: pd.DataFrame) -> pd.DataFrame:
    floats = [name for name in frame.columns if pd.api.types.is_float_dtype(frame[name])]
    if not floats:
        return frame
    frame = frame.copy()
    for name in floats:
        frame[name] = frame[name] + 0.0  # -0.0 + 0.0 is 0.0; NaN stays NaN
    return frame


def write_csv_chunks(path: Path, chunks: Iterable[pd.DataFrame], single_file: bool = False) -> Path:
    """Stream data frames with identical columns into one CSV file of a run folder, or with
    `single_file` into a file outside one (renamed over the target once complete); memory
    stays at one chunk, whatever the table's length (see :func:`_write_csv`)."""
    from .files import output_path, replaced

    try:
        with (replaced(path) if single_file else open(output_path(path), "wb")) as handle:
            _write_csv(handle, chunks)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    return Path(path)


FORMULA_PREFIXES = ("=", "+", "-", "@", "\t", "\r")


def neutralise_cell(value: object) -> object:
    """A text cell that a spreadsheet would run as a formula gets a leading apostrophe
    (the OWASP rule: cells starting with = + - @ tab or CR); numbers are untouched."""
    if isinstance(value, str) and value.startswith(FORMULA_PREFIXES):
        return "'" + value
    return value


def neutralise_text_cells(frame: pd.DataFrame) -> pd.DataFrame:
    """The frame with every text column neutralised (a copy only when something changes)."""
    changed = {}
    for name in frame.columns:
        column = frame[name]
        if isinstance(column.dtype, pd.CategoricalDtype):
            categories = [neutralise_cell(c) for c in column.cat.categories]
            if categories != list(column.cat.categories):
                changed[name] = column.cat.rename_categories(categories) if len(set(categories)) == len(categories) \
                    else column.astype(object).map(neutralise_cell)
        elif column.dtype == object or pd.api.types.is_string_dtype(column.dtype):
            mapped = column.map(neutralise_cell)
            if not mapped.equals(column):
                changed[name] = mapped
    if not changed:
        return frame
    frame = frame.copy()
    for name, column in changed.items():
        frame[name] = column
    return frame


def csv_text(frame: pd.DataFrame) -> str:
    """A frame as CSV text in the one style of :func:`_write_csv`."""
    import io

    buffer = io.BytesIO()
    _write_csv(buffer, [frame])
    return buffer.getvalue().decode("utf-8")


def write_csv(path: Path, frame: pd.DataFrame) -> Path:
    """Write a data frame as CSV (see :func:`write_csv_chunks`)."""
    return write_csv_chunks(path, (frame.iloc[k : k + CSV_CHUNK_ROWS]
                                   for k in range(0, max(len(frame), 1), CSV_CHUNK_ROWS)))


def dumps_json(value: Any) -> str:
    """The JSON text of every file and line calib writes: 2-space indent, keys in the
    order the document was built (deterministic), a trailing newline; numpy arrays and
    scalars as lists and numbers, NaN and infinities as null (standard JSON).

    Written by orjson. Floats are Python's shortest repr (as json.dumps writes them):
    orjson writes the same digits but a different exponent between 1e-9 and 1e-4
    (``1e-7`` for ``1e-07``, ``0.00001`` for ``1e-05``), so those few go in as
    pre-written fragments, and the bytes of every result.json stay what they were.
    Object keys must be strings: a key of another type (``1`` beside ``"1"``) raises
    TypeError (an internal error), never two equal keys in one object.
    """
    return orjson.dumps(_json_ready(value), option=orjson.OPT_INDENT_2 | orjson.OPT_APPEND_NEWLINE).decode()


def _json_ready(value: Any) -> Any:
    """`value` with numpy values as Python ones and the floats orjson would write
    differently from repr as orjson fragments (see :func:`dumps_json`)."""
    kind = type(value)
    if kind is float or isinstance(value, np.floating):
        value = float(value)
        if value != 0.0 and -1e-4 < value < 1e-4:
            return orjson.Fragment(float.__repr__(value))
        return value  # orjson writes NaN and infinities as null
    if kind is str or value is None or kind is bool:
        return value
    if kind is dict or isinstance(value, dict):
        ready = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise TypeError(f"JSON object key {key!r} is a {type(key).__name__}, not a string")
            ready[str(key)] = _json_ready(item)
        return ready
    if kind is list or kind is tuple or isinstance(value, (list, tuple)):
        return [_json_ready(item) for item in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())  # a list, or the scalar of a 0-d array
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        value = int(value)
        if not -2**63 <= value < 2**64:  # beyond orjson's 64-bit integers
            return orjson.Fragment(int.__repr__(value))
        return value
    if isinstance(value, str):
        return str(value)
    raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")


def write_json(path: Path, value: Any) -> Path:
    return write_text(path, dumps_json(value))


YAML_MAX_BYTES = 1024 * 1024
YAML_MAX_DEPTH = 32


def _strict_yaml_loader():
    """yaml.SafeLoader refusing anchors and aliases (no "billion laughs" expansion) and
    nesting deeper than YAML_MAX_DEPTH (no recursion blow-up)."""
    import yaml

    class StrictLoader(yaml.SafeLoader):
        depth = 0

        def compose_node(self, parent, index):
            event = self.peek_event()
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
                mark = event.start_mark
                raise yaml.YAMLError(f"line {mark.line + 1}: anchors and aliases (& and *) are not accepted")
            self.depth += 1
            if self.depth > YAML_MAX_DEPTH:
                mark = event.start_mark
                raise yaml.YAMLError(f"line {mark.line + 1}: nested deeper than {YAML_MAX_DEPTH} levels")
            try:
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

    return StrictLoader


def read_yaml(path: Path, what: str) -> Any:
    """Parse a small YAML file strictly, refusing syntax errors with the file and line,
    anchors/aliases, deep nesting and files over 1 MiB."""
    import yaml

    text = read_small_text(Path(path), what, YAML_MAX_BYTES)
    try:
        return yaml.load(text, Loader=_strict_yaml_loader())  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f", line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputFileError(f"{what} file {path}{where}: not valid YAML ({shown(problem)})") from None
    except RecursionError:
        raise InputFileError(f"{what} file {path}: nested too deeply") from None


SHOWN_MAX_CHARS = 80


def shown(text: object, limit: int = SHOWN_MAX_CHARS) -> str:
    """User text as it may appear in a message: control characters escaped, cut to `limit`.

    A file's content must never drive the terminal (ESC sequences, NUL) nor flood it.
    """
    from .terminal import escaped

    value = str(text)
    return escaped(value[:limit], keep="") + ("..." if len(value) > limit else "")


def read_small_text(path: Path, what: str, max_bytes: int) -> str:
    """The ASCII/UTF-8 text of a small file (a BOM is accepted), refusing a larger one
    without reading it all."""
    path = require_file(path, what)
    try:
        with open(path, "rb") as handle:
            data = handle.read(max_bytes + 1)
    except OSError as exc:
        raise InputFileError(f"{what} file {path} cannot be read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise InputFileError(f"{what} file {path} is larger than {max_bytes} bytes: it is not a {what} file")
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputFileError(f"{what} file {path}, line {line}: not a text file (byte 0x{data[exc.start]:02x})") from None
