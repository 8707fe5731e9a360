"""Procedures: read the inputs, run the pure fits, write every output of one command.

Each ``run_*`` function is what one command of the CLI does, minus argument parsing and
printing, and returns an :class:`Outcome`. The numerics live in the library modules
(:mod:`calib.ft`, :mod:`calib.firmware`, ...), never here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Outcome:
    """What a command prints and its exit code (0 pass, 1 a validation check failed)."""

    exit_code: int
    lines: tuple[str, ...]
    out_dir: Path | None = None
    report: Path | None = None
    title: str = ""
    summary: str = ""
    outputs: tuple[str, ...] = field(default=())

    @property
    def passed(self) -> bool:
        return self.exit_code == 0
