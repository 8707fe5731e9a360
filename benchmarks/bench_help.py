"""Benchmark of `calib --help` and of a subcommand's `--help` against a bare `import typer`
(issue 21: at most 1.5x and 2.5x; the help is built with typer's public API only).

Not a test: prints the best wall time of each over `--repeat` fresh processes and their
ratio. Both sides pay the same interpreter start-up (and the site hooks of the installed
packages); the help must not import rich, numpy, pandas, matplotlib or pinocchio.

    python benchmarks/bench_help.py [--repeat 20]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from _measure import measure


def best(command: list[str], repeat: int) -> float:
    return min(measure(command)[0] for _ in range(repeat))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    calib_exe = str(Path(sys.executable).with_name("calib"))
    rows = [("python -c pass", [sys.executable, "-c", "pass"]),
            ("python -c 'import typer'", [sys.executable, "-c", "import typer"]),
            ("calib --help", [calib_exe, "--help"]),
            ("calib ft-matrix --help", [calib_exe, "ft-matrix", "--help"])]
    times = {label: best(command, args.repeat) for label, command in rows}
    baseline = times["python -c 'import typer'"]
    print(f"{'command':<28} {'best s':>7} {'ratio to import typer':>22}")
    for label, seconds in times.items():
        print(f"{label:<28} {seconds:>7.3f} {seconds / baseline:>22.2f}")
    print(f"RATIO calib --help / import typer: {times['calib --help'] / baseline:.2f} (goal <= 1.5)")
    print(f"RATIO calib ft-matrix --help / import typer: {times['calib ft-matrix --help'] / baseline:.2f} "
          "(goal <= 2.5)")


if __name__ == "__main__":
    main()
