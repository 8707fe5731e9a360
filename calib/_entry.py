"""The `calib` console script: installs the interrupt handling before anything heavy is
imported, so that Ctrl-C or SIGTERM at any moment ends in exit 130 and one line."""

from __future__ import annotations

import os
import signal
import sys


# The default --out of the commands that write a run folder (cli.py), named when an
# interrupt leaves it as it was; a plain module constant: nothing heavy is imported here.
DEFAULT_OUT = {"demo": "reports", "ft-matrix": "reports/ft-matrix", "fit-temperature": "reports/fit-temperature",
               "check-joints": "reports/check-joints", "ft-insitu": "reports/ft-insitu", "payload": "reports/payload"}


def _out_argument(argv: list[str]) -> str | None:
    """The output folder of the command line: its --out, else the command's default."""
    for k, arg in enumerate(argv):
        if arg == "--out" and k + 1 < len(argv):
            return argv[k + 1]
        if arg.startswith("--out="):
            return arg.split("=", 1)[1]
    command = next((arg for arg in argv if not arg.startswith("-")), None)
    return DEFAULT_OUT.get(command)


_INTERRUPTED = False


def interrupted() -> bool:
    """Whether SIGINT or SIGTERM arrived. A C extension (matplotlib's Agg) can swallow the
    KeyboardInterrupt raised inside it and report an unrelated error instead; the CLI
    asks this before calling such an error a bug."""
    return _INTERRUPTED


def _unraisable(info) -> None:
    """An interrupt raised where Python cannot propagate it (a weakref callback or a
    finaliser, e.g. inside matplotlib) is dropped silently: the flag above stays set, and
    the procedure ends before its output folder is committed
    (:func:`calib.procedures.writes_output_folder`), with the one line of an interrupt
    rather than an "Exception ignored" traceback."""
    if not issubclass(info.exc_type, KeyboardInterrupt):
        sys.__unraisablehook__(info)


def main() -> None:
    def interrupt(signum, frame):
        global _INTERRUPTED
        _INTERRUPTED = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    sys.unraisablehook = _unraisable
    code = 0
    try:
        from calib.cli import main as run

        run()
    except KeyboardInterrupt:
        out = _out_argument(sys.argv[1:])
        sys.stderr.write("calib: interrupted" + (f"; {out} left as it was" if out else "") + "\n")
        code = 130
    except SystemExit as done:
        code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
        if not isinstance(done.code, (int, type(None))):
            sys.stderr.write(f"{done.code}\n")
    # Leave without the interpreter's teardown: the work is done and flushed, and a signal
    # arriving during finalisation (when Python has restored the default handlers) would
    # otherwise kill the process without a word.
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(code)
