"""Benchmark of `calib ft-matrix` against the bare pandas read of the same raw CSV, and
the cost of the report on the shipped workbench archive.

Not a test: prints wall time, CPU time (user + system) and peak resident memory of each,
and their ratios. Goal (issue 21): the whole command, report included (its figures drawn
in the command's own process), at most 3x the bare read's time and 3x its peak memory on
1,000,000 rows. Each measurement is a fresh process (interpreter start-up and imports
included on both sides); the best of `--repeat` runs is kept. On a shared machine the CPU
ratio is the steadier figure.

    python benchmarks/bench_ft.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import pandas as pd

from calib import CHANNELS
from calib.procedures.ft_matrix import default_truss_path
from calib.synth import simulate_ft_samples
from calib.truss import load_truss

from _measure import best, best_run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    truss = load_truss(default_truss_path())
    calib_exe = str(Path(sys.executable).with_name("calib"))
    workdir = Path(tempfile.mkdtemp(prefix="bench_ft_"))
    try:
        truss.to_frame().to_csv(workdir / "loads.csv", index=False)
        print(f"{'dataset':<40} {'read s':>7} {'calib s':>8} {'ratio':>6} {'read CPU':>9} {'calib CPU':>10} "
              f"{'ratio':>6} {'read MiB':>9} {'calib MiB':>10} {'ratio':>6}")
        for label, per_case in (("24 x 10,000 samples (250,000 rows)", 10_000), ("1,000,000 rows", 40_000)):
            synthetic = simulate_ft_samples(truss.cases, truss.wrench, samples_per_case=per_case, seed=1)
            raw = pd.DataFrame(synthetic.counts, columns=list(CHANNELS))
            raw.insert(0, "case", synthetic.cases)
            raw_path = workdir / "raw.csv"
            raw.to_csv(raw_path, index=False)
            del raw, synthetic
            read_cmd = [sys.executable, "-c", f"import pandas as pd; pd.read_csv({str(raw_path)!r})"]
            calib_cmd = [calib_exe, "ft-matrix", "--loads", str(workdir / "loads.csv"), "--raw", str(raw_path),
                         "--out", str(workdir / "out")]
            read = best_run(read_cmd, args.repeat)
            for variant, extra in (("", []), (", --no-report", ["--no-report"])):
                ours = best_run(calib_cmd + extra, args.repeat)
                name = f"{label}{variant}"
                print(f"{name:<40} {read.wall_s:>7.2f} {ours.wall_s:>8.2f} {ours.wall_s / read.wall_s:>6.2f} "
                      f"{read.cpu_s:>9.2f} {ours.cpu_s:>10.2f} {ours.cpu_s / read.cpu_s:>6.2f} "
                      f"{read.mib:>9.0f} {ours.mib:>10.0f} {ours.mib / read.mib:>6.2f}")
                if per_case == 40_000 and not extra:
                    ratios_1m = (ours.wall_s / read.wall_s, ours.cpu_s / read.cpu_s, ours.mib / read.mib)
        archive = Path(default_truss_path()).parent / "workbench"
        demo_cmd = [calib_exe, "ft-matrix", "--workbench", str(archive), "--prior",
                    str(archive / "calibrationDataSIM.dat"), "--out", str(workdir / "demo")]
        with_report, _ = best(demo_cmd, args.repeat)
        without, _ = best(demo_cmd + ["--no-report"], args.repeat)
        print(f"demo archive (13 files): {with_report:.2f} s with the report, {without:.2f} s without: "
              f"the report adds {with_report - without:.2f} s (goal <= 1 s)")
        print("RATIO ft-matrix with report / bare pandas read, 1,000,000 rows: time {:.2f}, CPU {:.2f}, "
              "peak memory {:.2f} (goal <= 3 each)".format(*ratios_1m))
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
