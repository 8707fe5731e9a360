"""The HTML page of a report: what it shows (:class:`ReportDoc`, :class:`Table`) and its
rendering as one self-contained file. Figures are embedded (base64) and every string is
escaped by Jinja2's autoescaping, its control characters shown as escapes (case names and
file names come from users' files).
"""

from __future__ import annotations

import base64
import contextvars
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

if TYPE_CHECKING:
    from ..io import InputFile

from .. import __version__, progress
from ..checks import Check
from ..files import write_text
from ..terminal import escaped
from .figures import FigureRef


@dataclass(frozen=True)
class Table:
    title: str
    columns: Sequence[str]
    rows: Sequence[Sequence[Any]]
    caption: str = ""


@dataclass
class ReportDoc:
    """Everything a report shows; rendered by :func:`render_report`."""

    title: str
    command: str
    passed: bool
    inputs: Sequence[InputFile]
    parameters: dict[str, Any]
    checks: Sequence[Check] = ()
    tables: Sequence[Table] = ()
    figures: Sequence[FigureRef] = ()
    notes: Sequence[str] = ()
    outputs: Sequence[str] = ()
    version: str = field(default=__version__)


def _format_cell(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (float, np.floating)):
        if not np.isfinite(value):
            return "–"
        if 1e4 <= abs(value) < 1e9:  # counts, ohms: every digit of the integer part, not 3.428e+04
            return f"{value:.1f}".removesuffix(".0")
        return f"{value:.4g}"
    return str(value)


# Set by `calib demo` while it runs: each report then links back to the index.
INDEX_LINK: contextvars.ContextVar[str | None] = contextvars.ContextVar("calib_index_link", default=None)


def _visible(value: Any) -> Any:
    """Every value the page prints, with its control characters (a form feed in a case
    name: invisible whitespace to a browser) shown escaped as ``\\x0c``; Jinja2 then
    escapes the HTML."""
    if isinstance(value, str) and not hasattr(value, "__html__"):
        return escaped(value)
    return value


def render_report(doc: ReportDoc, out_dir: Path, filename: str = "report.html") -> Path:
    """Render `doc` as one self-contained HTML file in `out_dir`."""
    with progress.step(f"Writing {filename}"):
        return _render_report(doc, out_dir, filename)


def _render_report(doc: ReportDoc, out_dir: Path, filename: str) -> Path:
    from jinja2 import Environment, PackageLoader

    environment = Environment(loader=PackageLoader("calib", "templates"), autoescape=True, finalize=_visible)
    environment.filters["cell"] = _format_cell
    images = {}
    for figure in doc.figures:
        data = (Path(out_dir) / figure.filename).read_bytes()
        images[figure.filename] = base64.b64encode(data).decode("ascii")
    html = environment.get_template("report.html.j2").render(doc=doc, images=images, index_link=INDEX_LINK.get())
    return write_text(Path(out_dir) / filename, html)
