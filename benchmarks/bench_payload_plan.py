"""Benchmark of `calib payload --plan` (issue 24, item 20: `--plan 150` of 20,000 candidates
ran for minutes). Not a test: prints wall and CPU time.

1. `calib payload --plan N --candidates FILE` of K random gravity directions, a fresh
   process (reading, choosing, writing): the figure a user sees.
2. The choice alone, calib's plan_poses against the original algorithm (every trial's log
   det of the summed 10 x 10 information, in Python loops) on a size the original
   finishes (`--slow-candidates`, `--slow-n`): the ratio, measured in this run, and
   whether both choose the same rows.

    python benchmarks/bench_payload_plan.py [--candidates 20000] [--n 150] [--slow-candidates 2000] [--slow-n 15]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from _measure import run


def original_plan(g: np.ndarray, n: int, noise_n: float = 0.1, noise_nm: float = 0.005) -> list[int]:
    """The plan of calib before issue 24 (its greedy and exchange loops as they were)."""
    from calib.payload_plan import information_matrix

    blocks = np.stack([information_matrix(row[None, :], noise_n, noise_nm) for row in g])
    ridge = 1e-9 * np.trace(blocks.sum(axis=0)) / 10 * np.eye(10)

    def log_det(indices) -> float:
        sign, value = np.linalg.slogdet(blocks[list(indices)].sum(axis=0) + ridge)
        return float(value) if sign > 0 else -np.inf

    chosen: list[int] = []
    for _ in range(n):
        chosen.append(-max((log_det(chosen + [c]), -c) for c in range(len(g)) if c not in chosen)[1])
    best, improved = log_det(chosen), True
    while improved:
        improved = False
        for position in range(n):
            for candidate in range(len(g)):
                if candidate not in chosen:
                    trial = chosen.copy()
                    trial[position] = candidate
                    if (value := log_det(trial)) > best + 1e-9:
                        chosen, best, improved = trial, value, True
    return chosen


def _directions(k: int, seed: int) -> np.ndarray:
    g = np.random.default_rng(seed).normal(size=(k, 3))
    return 9.81 * g / np.linalg.norm(g, axis=1)[:, None]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--candidates", type=int, default=20_000)
    parser.add_argument("--n", type=int, default=150)
    parser.add_argument("--slow-candidates", type=int, default=2_000)
    parser.add_argument("--slow-n", type=int, default=15)
    args = parser.parse_args()
    from calib.payload_plan import plan_poses

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "candidates.csv"
        pd.DataFrame(_directions(args.candidates, 0), columns=["gx", "gy", "gz"]).to_csv(path, index=False)
        calib = str(Path(sys.executable).parent / "calib")  # the console script of this environment
        done = run([calib, "payload", "--plan", str(args.n), "--candidates", str(path), "--out",
                    str(Path(folder) / "plan")], accepted_codes=(0,))
        print(f"calib payload --plan {args.n} of {args.candidates} candidates: {done.wall_s:.2f} s wall, "
              f"{done.cpu_s:.2f} s CPU, {done.mib:.0f} MiB")
    rng = np.random.default_rng(1)  # gravity norms that differ: no two gains tie, so both must agree row by row
    g = rng.normal(size=(args.slow_candidates, 3)) * rng.uniform(5, 15, size=(args.slow_candidates, 1))
    start = time.process_time()
    fast = plan_poses(g, args.slow_n)
    fast_s = time.process_time() - start
    start = time.process_time()
    slow = original_plan(g, args.slow_n)
    slow_s = time.process_time() - start
    print(f"choice of {args.slow_n} of {args.slow_candidates}: calib {fast_s:.3f} s CPU, the original "
          f"{slow_s:.2f} s CPU, ratio {slow_s / fast_s:.0f}x; same rows in the same order: "
          f"{list(fast.chosen) == slow}")


if __name__ == "__main__":
    main()
