"""Writing output files atomically: a file is replaced only once its new content is
complete."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Iterator

from .errors import OutputError


def make_dir(folder: Path) -> None:
    for parent in (folder, *folder.parents):
        if parent.exists() and not parent.is_dir():
            raise OutputError(f"cannot create output folder {folder}: {parent} is a file; choose another --out")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create output folder {folder}: {exc.strerror or exc}") from None


def _default_file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_output(path: Path) -> Iterator[BinaryIO]:
    """A binary file handle whose content replaces `path` only when the block succeeds."""
    path = Path(path)
    make_dir(path.parent)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as handle:
            yield handle
        os.chmod(tmp_name, _default_file_mode())  # mkstemp creates 0600
        os.replace(tmp_name, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise


def _atomic_write(path: Path, data: bytes) -> None:
    with atomic_output(path) as handle:
        handle.write(data)


def write_bytes_atomic(path: Path, data: bytes) -> Path:
    _atomic_write(path, data)
    return Path(path)


def write_text_atomic(path: Path, text: str, newline: str = "\n") -> Path:
    """Write text with the given line ending (the text itself uses '\\n')."""
    if newline != "\n":
        text = text.replace("\n", newline)
    _atomic_write(path, text.encode("utf-8"))
    return Path(path)
