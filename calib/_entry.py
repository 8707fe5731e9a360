"""The `calib` console script: installs the interrupt handling before anything heavy is
imported, so that Ctrl-C or SIGTERM at any moment ends in exit 130 and one line."""

from __future__ import annotations

import signal
import sys


def _out_argument(argv: list[str]) -> str | None:
    for k, arg in enumerate(argv):
        if arg == "--out" and k + 1 < len(argv):
            return argv[k + 1]
        if arg.startswith("--out="):
            return arg.split("=", 1)[1]
    return None


def main() -> None:
    def terminate(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminate)
    try:
        from calib.cli import main as run

        run()
    except KeyboardInterrupt:
        out = _out_argument(sys.argv[1:])
        sys.stderr.write("calib: interrupted" + (f"; {out} left as it was" if out else "") + "\n")
        sys.exit(130)
