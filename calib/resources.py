"""Files shipped inside the package: the datasets (and what else ships with calib)."""

from __future__ import annotations

from pathlib import Path

from .errors import InputFileError


def datasets_dir() -> Path:
    """The shipped datasets: inside the installed package, or the source tree's folder."""
    package = Path(__file__).resolve().parent
    for candidate in (package / "datasets", package.parent / "datasets"):
        if (candidate / "README.md").is_file():
            return candidate
    raise InputFileError(f"the shipped datasets were not found next to {package}; reinstall calib")


def schema_path(command: str) -> Path:
    """The JSON Schema of `calib <command>`'s result.json (schema `calib.<command>/1`)."""
    path = Path(__file__).resolve().parent / "schemas" / f"{command}.schema.json"
    if not path.is_file():
        raise InputFileError(f"no result schema for '{command}'")
    return path
