"""The index page of `calib demo`: one line per report, with its verdict."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from .. import __version__
from ..files import write_text


@dataclass(frozen=True)
class IndexEntry:
    title: str
    href: str
    passed: bool | None
    summary: str
    note: str = ""  # why a failure is expected (the demo's data fail on purpose)
    reasons: tuple[str, ...] = ()  # one line per failed check: its name and why


def render_index(entries: Sequence[IndexEntry], path: Path) -> Path:
    from jinja2 import Environment, PackageLoader

    environment = Environment(loader=PackageLoader("calib", "templates"), autoescape=True)
    html = environment.get_template("index.html.j2").render(entries=entries, version=__version__)
    return write_text(path, html)
