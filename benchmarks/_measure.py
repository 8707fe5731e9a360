"""Shared by the benchmark scripts: run a command in a fresh process, return its wall time
and peak resident memory (the child's own ru_maxrss from wait4)."""

from __future__ import annotations

import os
import subprocess
import time


def measure(command: list[str], accepted_codes: tuple[int, ...] = (0, 1)) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MiB) of one child process; exits if it fails."""
    start = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(process.pid, 0)
    elapsed = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) not in accepted_codes:
        raise SystemExit(f"{command} failed: {process.stderr.read().decode()}")
    return elapsed, usage.ru_maxrss / 1024.0


def best(command: list[str], repeat: int, accepted_codes: tuple[int, ...] = (0, 1)) -> tuple[float, float]:
    """The shortest wall time (s) and the largest peak RSS (MiB) over `repeat` runs."""
    runs = [measure(command, accepted_codes) for _ in range(repeat)]
    return min(r[0] for r in runs), max(r[1] for r in runs)
