"""Benchmark of `calib fit-temperature` on a fleet of 1,000 half-bridge channels.

Not a test. Prints the time per channel beyond the read (goal, issue 21: at most 2 ms with
scipy's trust-region fit, including the Monte-Carlo of 2,000 toleranced builds; issue 18's
was 1 ms with a hand-written solver, issue 3's 5 ms) for the whole
command without figures (`--no-report`: a thousand PNGs are not a fleet report), beside
the bare pandas read of the same file measured in the same run, and the peak resident
memory of each. Every run is printed (the machine is shared: the best run is the figure
least disturbed), then the best.

    python benchmarks/bench_thermal.py [--channels 1000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from calib.synth import simulate_thermal_sweep

from _measure import measure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--channels", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="bench_thermal_"))
    try:
        channels = tuple((f"sensor{k // 6:04d}", f"ch{k % 6}") for k in range(args.channels))
        sweep, _ = simulate_thermal_sweep(seed=1, channels=channels, infeasible=None, hysteretic=None)
        path = workdir / "fleet.csv"
        sweep.to_csv(path, index=False)
        calib_exe = str(Path(sys.executable).with_name("calib"))
        print(f"{args.channels} channels, {len(sweep)} rows")
        best, reads, runs = None, [], []
        for run in range(1, args.repeat + 1):
            read_t, read_m = measure([sys.executable, "-c", f"import pandas as pd; pd.read_csv({str(path)!r})"])
            start_t, start_m = measure([calib_exe, "--version"])
            shutil.rmtree(workdir / "out", ignore_errors=True)
            run_t, run_m = measure([calib_exe, "fit-temperature", str(path), "--out", str(workdir / "out"), "--no-report"])
            per_channel_ms = (run_t - read_t) / args.channels * 1e3
            print(f"run {run}: bare pandas read {read_t:5.2f} s {read_m:4.0f} MiB; calib --version {start_t:5.2f} s; "
                  f"fit-temperature {run_t:5.2f} s {run_m:4.0f} MiB ({run_t / read_t:.1f}x the read); "
                  f"per channel beyond the read {per_channel_ms:.2f} ms")
            best = per_channel_ms if best is None else min(best, per_channel_ms)
            reads.append(read_t)
            runs.append(run_t)
        print(f"BEST run, per channel beyond the read: {best:.2f} ms (goal <= 2 ms)")
        print(f"fastest fit-temperature less fastest read, per channel: "
              f"{(min(runs) - min(reads)) / args.channels * 1e3:.2f} ms")
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
