"""What the `calib` command line shows on a terminal besides its lines: text with its
control characters escaped, and the progress display (a rich progress bar per step the
library announces through :mod:`calib.progress`). Used by cli.py (the reports use
:func:`escaped` too); rich is imported only when the bars are shown, so that `calib --help`
does not import it."""

from __future__ import annotations

import contextlib
import sys


def escaped(text: str, keep: str = "\t\n") -> str:
    """Text safe for a terminal, a report or a figure: every character that is not
    printable (ESC, NUL, form feed, ...) but those in `keep` shown as its Python escape
    (``\\x0c``), so that user text neither drives a terminal nor goes missing from a
    page or a font."""
    return "".join(c if c.isprintable() or c in keep else c.encode("unicode_escape").decode("ascii") for c in str(text))


def working(quiet: bool):
    """On a terminal, a progress display while a command works: a spinner with the
    elapsed time for the whole command, and a bar for each step the library announces
    (:mod:`calib.progress`: reading, fitting, drawing N figures). Nothing when stdout or
    stderr is not a terminal, or with --quiet. Lines printed meanwhile show above it."""
    if quiet or not (sys.stdout.isatty() and sys.stderr.isatty()):
        return contextlib.nullcontext()
    return ProgressBars(" ".join(sys.argv[1:3]) if len(sys.argv) > 1 else "")


class ProgressBars:
    """A :class:`calib.progress.Listener` drawing rich progress bars; transient (the bars
    go away when the command ends, the printed lines stay). A line printed while the bars
    are shown (the demo's verdicts) goes through their console, which writes it above the
    bars; written past rich, the next redraw of the bars would erase it."""

    live: "ProgressBars | None" = None  # the display on screen, if any
    REFRESH_PER_SECOND = 10  # redraws by rich's thread (the spinner, the elapsed time)

    def __init__(self, command: str) -> None:
        self.command = command

    def __enter__(self):
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn,
                                   TimeElapsedColumn)

        from calib import progress

        self.bars = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                             TimeElapsedColumn(), transient=True,
                             refresh_per_second=self.REFRESH_PER_SECOND)
        self.stack = contextlib.ExitStack()
        self.stack.enter_context(self.bars)
        self.stack.enter_context(progress.listening(self))
        self.bars.add_task(f"calib {escaped(self.command)}", total=None)
        self.stack.callback(setattr, ProgressBars, "live", None)
        ProgressBars.live = self
        return self

    def __exit__(self, *exc_info):
        return self.stack.__exit__(*exc_info)

    def say(self, line: str) -> None:
        """`line` as it is: no markup, highlighting or emoji; a long line wraps in the terminal."""
        self.bars.console.print(line, markup=False, highlight=False, emoji=False, soft_wrap=True)

    def start(self, description: str, total: int | None) -> object:
        return self.bars.add_task("  " + escaped(description), total=total)

    def advance(self, handle, amount: float) -> None:
        self.bars.advance(handle, amount)

    def finish(self, handle) -> None:
        # Redrawn at once (rich's remove_task does not): otherwise the next line printed
        # and rich's refresh thread can each position the cursor by a different height of
        # the bars, leaving a bar on screen or erasing the line above (issue 22's CI run).
        self.bars.remove_task(handle)
        self.bars.refresh()
