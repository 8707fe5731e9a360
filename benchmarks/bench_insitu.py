"""Benchmark of `calib ft-insitu` on a 1,000,000-row log.

Not a test. Prints, measured in the same run:
- the expected-wrench computation and the solve (normal equations accumulated in chunks,
  the lambda sweep over the folds by time and by posture, the noise estimate), timed in
  this process;
- the whole command (a fresh process, report included) against reading the file alone
  with pandas (a fresh process), in time and peak resident memory.
Each time is the best of `--repeat` (the read and the command taken in turns, so that a
change of the machine's load weighs on both; on a shared machine one run of each moved
the ratio by 0.8).
Goals (issue 5): the solve under 1 s; the whole command under 3x the bare read plus the
expected-wrench time; peak memory under 3x the bare read's.

    python benchmarks/bench_insitu.py [--rows 1000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _measure import run


def main() -> None:
    from calib.robot import load_ft_sensor
    from calib.robot.icub import ARM_JOINTS
    from calib.firmware import format_matrix_txt
    from calib.io import write_csv
    from calib.synth import InsituLogSpec, simulate_insitu_log

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="bench_insitu_"))
    try:
        log, payload_text, prior, _ = simulate_insitu_log(InsituLogSpec(seed=1, rows=args.rows))
        path = workdir / "log.csv"
        write_csv(path, log)
        (workdir / "payloads.yaml").write_text(payload_text)
        (workdir / "matrix_PRIOR.txt").write_text(format_matrix_txt(prior))
        print(f"{len(log):,} rows, {path.stat().st_size / 2**20:.0f} MiB of CSV")

        load = load_ft_sensor(sensor="r_arm_ft", fixed_frame="root_link")
        columns = [f"q_{j[2:]}" if j[2:] in ARM_JOINTS else f"q_{j}" for j in load.joints]
        q = np.deg2rad(log[columns].to_numpy())
        wrench_s = np.inf
        for _ in range(args.repeat):
            start = time.perf_counter()
            wrench = load.expected_wrench(q)
            wrench_s = min(wrench_s, time.perf_counter() - start)
        counts = log[[f"ch{k}" for k in range(6)]].to_numpy(dtype=float)
        temperature = log["temperature_c"].to_numpy()
        solve_s = min(_solve_s(log, counts, wrench, temperature, prior.matrix) for _ in range(args.repeat))
        del log, q, wrench, counts

        calib_exe = str(Path(sys.executable).with_name("calib"))
        read = [sys.executable, "-c", f"import pandas as pd; pd.read_csv({str(path)!r})"]
        command = [calib_exe, "ft-insitu", str(path), "--prior", str(workdir / "matrix_PRIOR.txt"),
                   "--payloads", str(workdir / "payloads.yaml"), "--temperature", "--out", str(workdir / "out")]
        reads, runs = [], []
        for _ in range(args.repeat):
            reads.append(run(read))
            shutil.rmtree(workdir / "out", ignore_errors=True)
            runs.append(run(command))
        read_t, read_m = min(r.wall_s for r in reads), max(r.mib for r in reads)
        run_t, run_m = min(r.wall_s for r in runs), max(r.mib for r in runs)
        print(f"expected wrench (in process): {wrench_s:6.2f} s")
        print(f"solve with the cross-validated lambda sweep (in process): {solve_s:6.2f} s (goal < 1 s)")
        print(f"bare pandas read: {read_t:6.2f} s  {read_m:6.0f} MiB")
        print(f"calib ft-insitu:  {run_t:6.2f} s  {run_m:6.0f} MiB")
        print(f"time ratio against read + expected wrench: {run_t / (read_t + wrench_s):.2f} (goal < 3); "
              f"memory ratio against the read: {run_m / read_m:.2f} (goal < 3)")
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


def _solve_s(log, counts, wrench, temperature, prior_matrix) -> float:
    """Seconds of the solve: the normal equations accumulated, the folds by time and by
    posture, the lambda sweep over both and the noise estimate (the libraries the solve
    imports on first use, scipy's, count in the whole command, not here: the best of
    several runs)."""
    from calib import insitu

    start = time.perf_counter()
    recording = insitu.recordings(log["payload"].to_numpy(), log["time_s"].to_numpy())
    noise = insitu.noise_counts(counts, recording)
    scale = insitu.column_scale(counts, temperature, 20.0)
    rows = np.ones(len(counts), bool)
    samples = insitu.Samples(counts, wrench, temperature, 20.0, None, recording)
    centred = samples.centred(rows, scale)
    fold_sets = [insitu.blocked_folds(centred, 5), insitu.posture_folds(centred, 5)]
    for lam in [0.0, *np.logspace(3, 13, 21)]:
        for folds in fold_sets:
            insitu.cross_validated_sse(folds, lambda train: insitu.solve(train, prior_matrix, lam,
                                                                         noise_var_counts=noise**2))
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
