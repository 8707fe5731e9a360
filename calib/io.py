"""Reading users' files and writing outputs.

Every check of a column, a unit or a missing value lives here, so that each command
refuses bad input with one message naming the file, the row and the column. Rows are
reported as the 1-based data row and, for CSV files, the line of the file
(header = line 1). Outputs are written atomically: to a temporary file in the target
folder, then renamed over the target, so a crash never leaves half a file behind.
"""

from __future__ import annotations

import hashlib
import os
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Iterable, Sequence

import numpy as np
import orjson
import pandas as pd

from . import progress
from .errors import CalibError, InputFileError, OptionError, OutputError
from .files import _atomic_write, atomic_output, write_text_atomic
from .files import make_dir as _make_dir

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


def row_label(path: Path, index: int) -> str:
    """Human label of the 0-based data row `index` of a table file."""
    if Path(path).suffix.lower() == ".csv":
        return f"row {index + 1} (line {index + 2})"
    return f"row {index + 1}"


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
    with progress.step(f"Reading {shown(path.name)}"):
        frame = _read_frame(path, what, suffix, text_columns)
    frame.columns = [str(name).strip() for name in frame.columns]
    duplicated = sorted({name for name in frame.columns if list(frame.columns).count(name) > 1})
    if duplicated:
        raise InputFileError(f"{what} file {path}: column(s) {', '.join(duplicated)} appear more than once")
    missing = [name for name in required if name not in frame.columns]
    if missing:
        raise InputFileError(
            f"{what} file {path}: missing column(s) {', '.join(missing)}; "
            f"found {', '.join(frame.columns) or 'none'}; expected at least {', '.join(required)}"
        )
    if len(frame) == 0:
        raise InputFileError(f"{what} file {path} has a header but no data rows")
    for name in text_columns:
        if name in frame.columns:
            frame[name] = _text_column(frame[name], path, what, name)
    return frame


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
    except (ValueError, OSError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputFileError(f"{what} file {path} could not be read as {suffix[1:]}: {detail}") from None
    except Exception as exc:  # pyarrow raises its own hierarchy (ArrowInvalid, ...)
        if type(exc).__module__.startswith("pyarrow"):
            detail = str(exc).strip().splitlines()[0]
            raise InputFileError(f"{what} file {path} could not be read as {suffix[1:]}: {detail}") from None
        raise
    return frame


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
            values = series.to_numpy(dtype=np.float64, na_value=np.nan)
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
        nan = np.isnan(values)
        if nan.any():
            row = int(np.flatnonzero(nan)[0])
            raise InputFileError(
                f"{what} file {path}, {row_label(path, row)}, column {name}: missing value (NaN); "
                f"{int(nan.sum())} such value(s) in this column; fill or remove those rows"
            )
        inf = np.isinf(values)
        if inf.any():
            row = int(np.flatnonzero(inf)[0])
            raise InputFileError(f"{what} file {path}, {row_label(path, row)}, column {name}: infinite value")
        out[:, k] = values
    return out


def check_outputs_do_not_overwrite_inputs(inputs: Iterable[Path], outputs: Iterable[Path]) -> None:
    """Refuse to run when an output would replace one of the inputs."""
    resolved = {Path(p).resolve() for p in inputs}
    for output in outputs:
        if Path(output).resolve() in resolved:
            raise OptionError(f"output {output} would overwrite an input file; choose another --out")


def prepare_output_dir(out_dir: Path, inputs: Iterable[Path], names: Iterable[str]) -> Path:
    """Check, before any work, that `out_dir` can hold the outputs `names` without
    replacing an input, and create it."""
    out_dir = Path(out_dir)
    check_outputs_do_not_overwrite_inputs(inputs, [out_dir / name for name in names])
    _make_dir(out_dir)
    return out_dir


def prepare_output_file(path: Path, inputs: Iterable[Path]) -> Path:
    """The same for a single output file."""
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
    cells neutralised against formula injection."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    options = pa_csv.WriteOptions(quoting_style="needed")
    writer = None
    for chunk in chunks:
        table = pa.Table.from_pandas(_without_negative_zero(neutralise_text_cells(chunk)), preserve_index=False)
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


def write_csv_chunks(path: Path, chunks: Iterable[pd.DataFrame]) -> Path:
    """Stream data frames with identical columns into one CSV file, atomically; memory
    stays at one chunk, whatever the table's length (see :func:`_write_csv`)."""
    with atomic_output(path) as handle:
        _write_csv(handle, chunks)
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


def write_csv_atomic(path: Path, frame: pd.DataFrame) -> Path:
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


def write_json_atomic(path: Path, value: Any) -> Path:
    return write_text_atomic(path, dumps_json(value))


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
    value = str(text)
    cut = len(value) > limit
    value = value[:limit]
    escaped = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in value)
    return escaped + ("..." if cut else "")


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


# --------------------------------------------------------------------------------------
# output folders: one complete run or untouched

MANIFEST = ".calib-run"
PARTIAL_SUFFIX = ".calib-partial"
_PID_FILE = ".calib-pid"
# In-place staging (see :func:`staged_output`): the names calib reserves inside OUT.
IN_PLACE_STAGE = ".calib-partial"
IN_PLACE_OLD = ".calib-old"
COMMIT_JOURNAL = ".calib-commit"
RESERVED_NAMES = (MANIFEST, IN_PLACE_STAGE, IN_PLACE_OLD, COMMIT_JOURNAL)


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    return renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def _owned_by_calib(folder: Path) -> list[str]:
    """Files in `folder` that no calib run wrote (empty list: calib may replace it). The
    names calib reserves are calib's; so is `lost+found` at the root of a file system."""
    ignored = set(RESERVED_NAMES) | ({"lost+found"} if os.path.ismount(folder) else set())
    names = sorted(p.name for p in folder.iterdir() if p.name not in ignored)
    if not names:
        return []
    written = set(_manifest(folder))
    return [name for name in names if name not in written]


def _pid_alive(pid: int) -> bool:
    """Whether process `pid` runs; a zombie (killed, not yet reaped: common in a container
    whose init does not reap) does not."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


def _remove(path: Path) -> None:
    """Remove calib's own leftover `path`: a folder with its content, a file or a link
    (only the link: never what it points to)."""
    import shutil

    if path.is_symlink() or (path.exists() and not path.is_dir()):
        path.unlink(missing_ok=True)
    else:
        shutil.rmtree(path, ignore_errors=True)


def _stage_owner(stage: Path) -> int | None:
    """The process id written in a staging folder, None when there is none (yet)."""
    if stage.is_symlink() or not stage.is_dir():
        return None
    try:
        return int((stage / _PID_FILE).read_text().strip())
    except (OSError, ValueError):
        return None


def _claim(stage: Path, out_dir: Path) -> None:
    """Create the staging folder, which is also the lock of `out_dir`. What a run that died
    left (its pid gone) is calib's own: a commit it had begun is finished first
    (:func:`_roll_forward`), then its staging folder is removed (a link of that name only
    as a link)."""
    for _ in range(3):
        try:
            stage.mkdir()
        except FileExistsError:
            pid = _stage_owner(stage)
            if pid is not None and pid != os.getpid() and _pid_alive(pid):
                raise OutputError(f"another calib run (process {pid}) is writing {out_dir}; wait for it to finish "
                                  "or choose another --out") from None
            if pid is None and stage.is_dir() and not stage.is_symlink() and time_since_modified(stage) < 5.0:
                raise OutputError(f"another calib run is starting in {out_dir}; wait for it or choose another --out") from None
            _remove(stage)
            continue
        except OSError as exc:
            raise OutputError(f"cannot write into {stage.parent}: {exc.strerror or exc}") from None
        (stage / _PID_FILE).write_text(str(os.getpid()))
        return
    raise OutputError(f"cannot claim {out_dir}: a staging folder {stage} keeps reappearing")


def time_since_modified(path: Path) -> float:
    import time

    try:
        return time.time() - path.stat().st_mtime
    except OSError:
        return float("inf")


def output_target(out_dir: Path) -> Path:
    """The folder a run writes: `out_dir` itself or, when it is a symbolic link (relative,
    absolute, or to a folder not yet created), the folder it points to. The link stays."""
    out_dir = Path(out_dir)
    if not out_dir.is_symlink():
        return out_dir
    target = Path(os.path.realpath(out_dir))
    if target.exists() and not target.is_dir():
        raise OutputError(f"--out {out_dir} is a link to {target}, which is a file; give a folder")
    if target.is_symlink():  # a loop of links
        raise OutputError(f"--out {out_dir} is a link that cannot be followed to a folder (a loop of links?)")
    return target


def replaced_in_place(target: Path) -> bool:
    """Whether a run must be moved into `target` name by name instead of replacing it as
    a whole: a mount point (a Docker volume, a USB stick's or an NFS share's root) cannot
    be renamed, nor can a folder whose parent calib may not write; and the working folder
    (`--out .`) or one above it must not be (the shell would be left in a removed folder)."""
    if not target.is_dir():
        return False
    here = Path.cwd()
    absolute = Path(os.path.abspath(target))
    return (os.path.ismount(target) or not os.access(absolute.parent, os.W_OK)
            or absolute == here or absolute in here.parents)


def check_output_folder(out_dir: Path, inputs: Iterable[Path], merge: bool = False) -> None:
    """Refuse, before any work, an --out that is a file, lies under a file, holds an input,
    or holds files calib did not write (unless `merge`: then files are added beside them)."""
    out_dir = Path(out_dir)
    for parent in (out_dir, *out_dir.parents):
        if parent.exists() and not parent.is_dir():
            raise OutputError(f"cannot create output folder {out_dir}: {parent} is a file; choose another --out")
    resolved = out_dir.resolve()
    for item in ([] if merge else inputs):
        item = Path(item).resolve()
        if item == resolved or resolved in item.parents:
            raise OptionError(f"input {item} is inside the output folder {out_dir}, which a new run replaces; "
                              "choose another --out")
    if out_dir.is_dir() and not merge:
        foreign = _owned_by_calib(out_dir)
        if foreign:
            raise OutputError(f"output folder {out_dir} holds files calib did not write ({shown(foreign[0])}"
                              f"{' and more' if len(foreign) > 1 else ''}); choose an empty or new --out")


def _check_merge_clash(names: list[str], out_dir: Path, inputs: list[Path]) -> None:
    resolved_inputs = {p.resolve() for p in inputs}
    clash = [name for name in names if (out_dir / name).resolve() in resolved_inputs]
    if clash:
        raise OptionError(f"output {out_dir / clash[0]} would overwrite an input file; choose another --out")


def _commit(stage: Path, out_dir: Path, inputs: list[Path], merge: bool) -> None:
    """Put the staged run in place of `out_dir` (see :func:`staged_output`)."""
    import shutil

    names = sorted(p.name for p in stage.iterdir() if p.name != _PID_FILE)
    if merge and out_dir.is_dir():
        _check_merge_clash(names, out_dir, inputs)
    if merge or stage.parent == out_dir:
        final = sorted(set(_manifest(out_dir)) | set(names)) if merge else names
        _atomic_write(out_dir / COMMIT_JOURNAL, ("\n".join(final) + "\n").encode())
        _roll_forward(stage, out_dir)
        return
    (stage / _PID_FILE).unlink()
    _atomic_write(stage / MANIFEST, ("\n".join(names) + "\n").encode())
    if not out_dir.exists():
        os.replace(stage, out_dir)
        return
    if not _exchange(stage, out_dir):
        old = out_dir.parent / f".{out_dir.name}.calib-old"
        _remove(old)
        os.replace(out_dir, old)
        os.replace(stage, out_dir)
        stage = old
    shutil.rmtree(stage, ignore_errors=True)  # now the previous run's files, all calib's


def _finish_cut_short_commit(stage: Path, out_dir: Path) -> None:
    """Complete the commit of a run that died while moving its files into `out_dir` (its
    journal is there, its process gone); refuse while that run still lives."""
    if not (out_dir / COMMIT_JOURNAL).is_file():
        return
    pid = _stage_owner(stage)
    if pid is not None and pid != os.getpid() and _pid_alive(pid):
        raise OutputError(f"another calib run (process {pid}) is writing {out_dir}; wait for it to finish "
                          "or choose another --out")
    _roll_forward(stage, out_dir)


def _roll_forward(stage: Path, out_dir: Path) -> None:
    """Move a complete staged run into `out_dir` name by name, as its journal
    (`.calib-commit`, the names of the new run) says: the previous run's files that the
    new one drops go to `.calib-old`, a folder of the same name too, then each new entry
    is renamed in, the manifest written and the journal removed. Each step can be done
    again, so a commit cut short (kill -9, power loss) is finished by the next run before
    anything else; meanwhile the journal marks `out_dir` as incomplete."""
    import shutil

    journal = out_dir / COMMIT_JOURNAL
    final = [name for name in journal.read_text(encoding="utf-8").splitlines() if name]
    staged = [] if stage.is_symlink() or not stage.is_dir() else sorted(
        p.name for p in stage.iterdir() if p.name != _PID_FILE)
    ours = set(_manifest(out_dir))
    for name in staged:  # a folder is replaced only when it is calib's (merge mode: the demo's folders)
        target = out_dir / name
        if target.is_dir() and not target.is_symlink() and name not in ours and _owned_by_calib(target):
            journal.unlink()
            raise OutputError(f"{target} is a folder calib did not write; move it away or choose another --out")
    old = out_dir / IN_PLACE_OLD
    if not (old.is_dir() and not old.is_symlink()):
        _remove(old)
        old.mkdir()
    for name in _manifest(out_dir):
        if name not in final and name not in RESERVED_NAMES and os.path.lexists(out_dir / name):
            _remove(old / name)
            os.replace(out_dir / name, old / name)
    for name in staged:
        target = out_dir / name
        if target.is_dir() and not target.is_symlink():
            _remove(old / name)
            os.replace(target, old / name)
        os.replace(stage / name, target)
    _atomic_write(out_dir / MANIFEST, ("\n".join(final) + "\n").encode())
    journal.unlink()
    shutil.rmtree(old, ignore_errors=True)
    _remove(stage)


def staged_output(out_dir: Path, inputs: Iterable[Path], body, merge: bool = False):
    """Run `body(stage)` writing into a staging folder, then put it in place of `out_dir`:
    after any run, interrupted or not, `out_dir` holds either its complete previous content
    or the complete new content. The staging folder is also the lock that refuses a second
    concurrent run. With `merge` (simulate --force, the demo) the new entries replace their
    namesakes in `out_dir` and other files stay.

    Where: `out_dir` may be a symbolic link; the run is written where it points and the
    link stays (:func:`output_target`). Normally the stage is the sibling
    `.OUT.calib-partial`, swapped with OUT in one atomic rename. A mount point cannot be
    renamed: there the stage is `OUT/.calib-partial` and the run is moved in name by name
    at the end under a journal (:func:`_roll_forward`), with interrupts held back; only a
    kill -9 or a power loss during those renames can cut it short, and the next run
    finishes it before doing anything else. A folder calib cannot write is refused before
    any work.

    Returns what `body` returns, with the staging path in its text replaced by `out_dir`.
    """
    import dataclasses

    out_dir = Path(out_dir)
    target = output_target(out_dir)
    inputs = [Path(p) for p in inputs]
    stage = target / IN_PLACE_STAGE if replaced_in_place(target) else target.parent / f".{target.name}{PARTIAL_SUFFIX}"
    _finish_cut_short_commit(stage, target)
    check_output_folder(target, inputs, merge)
    _make_dir(target.parent)
    partial = str(stage)
    _claim(stage, target)
    try:
        outcome = body(stage)
    except BaseException:
        _remove(stage)
        raise
    # The commit runs with SIGINT/SIGTERM held back: an interrupt then either came before
    # it (the folder is as it was) or is ignored after it (the run is complete).
    blocked = {signal.SIGINT, signal.SIGTERM}
    previous_mask = signal.pthread_sigmask(signal.SIG_BLOCK, blocked)
    try:
        _commit(stage, target, inputs, merge)
    except OSError as exc:
        _remove(stage)
        raise OutputError(f"cannot move the run into {out_dir}: {exc.strerror or exc}") from None
    except BaseException:
        _remove(stage)
        raise
    finally:
        try:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous_mask)
        except KeyboardInterrupt:
            pass  # arrived during the commit: the new run is complete
    if dataclasses.is_dataclass(outcome):
        def moved(value):
            if isinstance(value, Path) and str(value).startswith(partial):
                return Path(str(out_dir) + str(value)[len(partial):])
            return value

        outcome = dataclasses.replace(outcome, lines=tuple(line.replace(partial, str(out_dir)) for line in outcome.lines),
                                      out_dir=moved(outcome.out_dir), report=moved(outcome.report))
    return outcome


def _manifest(folder: Path) -> list[str]:
    path = folder / MANIFEST
    return path.read_text(encoding="utf-8").splitlines() if path.is_file() else []
