"""Shared by the benchmark scripts: run a command in a fresh process, return its wall time,
CPU time and peak resident memory (the child's own rusage from wait4)."""

from __future__ import annotations

import os
import subprocess
import time
from typing import NamedTuple


class Run(NamedTuple):
    wall_s: float
    mib: float  # peak RSS
    cpu_s: float  # user + system; steadier than wall time on a shared machine


def run(command: list[str], accepted_codes: tuple[int, ...] = (0, 1)) -> Run:
    """One child process; exits if it fails."""
    start = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(process.pid, 0)
    elapsed = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) not in accepted_codes:
        raise SystemExit(f"{command} failed: {process.stderr.read().decode()}")
    return Run(elapsed, usage.ru_maxrss / 1024.0, usage.ru_utime + usage.ru_stime)


def measure(command: list[str], accepted_codes: tuple[int, ...] = (0, 1)) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MiB) of one child process; exits if it fails."""
    done = run(command, accepted_codes)
    return done.wall_s, done.mib


def best(command: list[str], repeat: int, accepted_codes: tuple[int, ...] = (0, 1)) -> tuple[float, float]:
    """The shortest wall time (s) and the largest peak RSS (MiB) over `repeat` runs."""
    runs = [run(command, accepted_codes) for _ in range(repeat)]
    return min(r.wall_s for r in runs), max(r.mib for r in runs)


def best_run(command: list[str], repeat: int, accepted_codes: tuple[int, ...] = (0, 1)) -> Run:
    """The shortest wall and CPU times and the largest peak RSS over `repeat` runs."""
    runs = [run(command, accepted_codes) for _ in range(repeat)]
    return Run(min(r.wall_s for r in runs), max(r.mib for r in runs), min(r.cpu_s for r in runs))
