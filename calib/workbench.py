"""The workbench acquisition archive of one FT sensor (docs/formats.md, workbench acquisition archive).

One text file per mounting of the sensor on the calibration cross (iCub: ``output1.dat``,
``output3.dat`` .. ``output6.dat``, ``output81.dat`` .. ``output88.dat``), whitespace-
separated numbers in 7 columns: a sample counter, then the six channels' raw counts as
unsigned offset-binary (0..65535, mid-scale 32768). Samples come in blocks of equal
length (1000 by default); the FIRST block of every file is that file's own unloaded tare
(the cross loads the sensor differently in each orientation), then one block per case.
The truss file says which file and block hold which case.

The archive is read into the same per-sample form as a raw CSV (signed counts, one case
label and one group per sample, the group being the file), so that every later step is
shared: each case is tared by its own file's tare.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import CHANNELS, progress
from .errors import DataError, InputFileError
from .firmware import ADC_MID, UNSATURATED_MAX, UNSATURATED_MIN
from .io import shown
from .lines import line_of_row
from .truss import TrussLoads

COLUMNS = 7
ARCHIVE_PATTERN = re.compile(r"^output\d+\.dat$", re.IGNORECASE)
MAX_BLOCK_SAMPLES = 1_000_000
MAX_FILE_BYTES = 2 * 1024**3


@dataclass(frozen=True)
class ArchiveSamples:
    """Every sample of the archive: signed counts (samples x 6), case label and file."""

    counts: np.ndarray
    cases: np.ndarray  # object array of labels ('tare' for block 0 of each file)
    files: np.ndarray  # object array of file names
    paths: tuple[Path, ...]  # in the truss's order of first appearance
    file_cases: dict[str, list[str]]


def _diagnose(path: Path) -> InputFileError:
    """Find the first malformed line of a file that pandas could not read as 7 numbers."""
    with open(path, "rb") as handle:
        for number, raw in enumerate(handle, start=1):
            try:
                line = raw.decode("ascii")
            except UnicodeDecodeError:
                return InputFileError(f"workbench file {path}, line {number}: not a text line")
            tokens = line.split()
            if not tokens:
                continue
            if len(tokens) != COLUMNS:
                return InputFileError(f"workbench file {path}, line {number}: {len(tokens)} columns, expected {COLUMNS} "
                                      "(sample counter, then ch0..ch5)")
            for column, token in enumerate(tokens, start=1):
                try:
                    value = float(token)
                except ValueError:
                    return InputFileError(f"workbench file {path}, line {number}, column {column}: "
                                          f"'{shown(token)}' is not a number")
                if not np.isfinite(value):
                    return InputFileError(f"workbench file {path}, line {number}, column {column}: '{shown(token)}' "
                                          "is not a finite number")
    return InputFileError(f"workbench file {path} could not be read as 7 whitespace-separated numbers per line")


def read_archive_file(path: Path) -> np.ndarray:
    """The (samples x 7) numbers of one archive file, refusing malformed lines by number."""
    if path.stat().st_size > MAX_FILE_BYTES:
        raise InputFileError(f"workbench file {path} is larger than 2 GiB; it is not an acquisition file")
    if path.stat().st_size == 0:
        raise InputFileError(f"workbench file {path} is empty")
    try:
        frame = pd.read_csv(path, sep=r"\s+", header=None, dtype=np.float64, engine="c",
                            skip_blank_lines=True, encoding="ascii")
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError):
        raise _diagnose(path) from None
    values = frame.to_numpy()
    if values.shape[1] != COLUMNS or not np.isfinite(values).all():
        raise _diagnose(path)
    return values


def read_archive(directory: Path, truss: TrussLoads, block_samples: int) -> ArchiveSamples:
    """Read and check every file the truss layout names; refuse missing or extra files,
    wrong lengths, wrong column counts, non-numeric and out-of-range values."""
    from .io import path_kind, require_folder

    directory = require_folder(Path(directory), "workbench")
    if truss.layout is None:
        raise InputFileError("the truss file gives no 'file'/'block' for its cases, so the workbench archive cannot be "
                             "matched to them; add them (see the shipped truss_icub_v3.yaml) or use --raw")
    if not 1 <= block_samples <= MAX_BLOCK_SAMPLES:
        raise InputFileError(f"--block-samples must be between 1 and {MAX_BLOCK_SAMPLES}")
    file_cases = truss.files()
    present = {p.name: p for p in directory.iterdir() if p.is_file() and ARCHIVE_PATTERN.match(p.name)}
    lower = {name.lower(): name for name in present}
    missing = [name for name in file_cases if name.lower() not in lower]
    if missing:
        kind = path_kind(directory / missing[0])
        if kind != "nothing":
            raise InputFileError(f"workbench folder {directory}: {missing[0]} is {kind}, not a file; the archive needs "
                                 "it as a file")
        raise InputFileError(f"workbench folder {directory}: file {missing[0]} is missing "
                             f"({len(missing)} of the {len(file_cases)} files the truss names)")
    wanted = {name.lower() for name in file_cases}
    extra = sorted(name for name in present if name.lower() not in wanted)
    if extra:
        raise InputFileError(f"workbench folder {directory}: file {extra[0]} is not in the truss layout; "
                             "move it away or add its cases to the truss file")
    counts, cases, files, paths = [], [], [], []
    for name, names in progress.track(list(file_cases.items()), "Reading the workbench archive (files)"):
        path = present[lower[name.lower()]]
        values = read_archive_file(path)
        expected = (1 + len(names)) * block_samples
        if len(values) != expected:
            raise InputFileError(
                f"workbench file {path}: {len(values)} samples, expected {expected} = (1 tare + {len(names)} cases) "
                f"x {block_samples} (--block-samples)")
        raw = values[:, 1:]
        bad = (raw < 0) | (raw > 0xFFFF) | (raw != np.round(raw))
        if bad.any():
            row, col = (int(v[0]) for v in np.nonzero(bad))
            raise InputFileError(
                f"workbench file {path}, line {line_of_row(path, row)}, {CHANNELS[col]}: {raw[row, col]:g} is not a raw "
                "count 0..65535 (unsigned offset-binary); the archive must hold the board's raw ADC values")
        counts.append(raw - ADC_MID)
        labels = np.repeat(np.array(["tare", *names], dtype=object), block_samples)
        cases.append(labels)
        files.append(np.full(len(values), path.name, dtype=object))
        paths.append(path)
    return ArchiveSamples(counts=np.vstack(counts), cases=np.concatenate(cases), files=np.concatenate(files),
                          paths=tuple(paths), file_cases=file_cases)


def saturation_error(archive: ArchiveSamples) -> DataError | None:
    """Samples outside the strain2 unsaturated range 1000..64000, named by file, line, case."""
    low, high = UNSATURATED_MIN - ADC_MID, UNSATURATED_MAX - ADC_MID
    outside = (archive.counts < low) | (archive.counts > high)
    if not outside.any():
        return None
    rows, cols = np.nonzero(outside)
    row, col = int(rows[0]), int(cols[0])
    name = archive.files[row]
    path = next(p for p in archive.paths if p.name == name)
    start = int(np.flatnonzero(archive.files == name)[0])
    n_cases = len({(archive.cases[r], archive.files[r]) for r in rows[:100000]})
    return DataError(
        f"workbench file {path}, line {line_of_row(path, row - start)}, case {archive.cases[row]}, {CHANNELS[col]}: "
        f"{archive.counts[row, col] + ADC_MID:g} is outside the strain2 unsaturated range "
        f"{UNSATURATED_MIN}..{UNSATURATED_MAX} ({rows.size} saturated values in {n_cases} block(s)); reduce the load "
        "or the amplifier gain, or pass --allow-saturated to use them anyway")
