"""Benchmark of `calib ft-matrix` against the bare pandas read of the same raw CSV, and
the cost of the report on the shipped workbench archive.

Not a test: prints wall time and peak resident memory of each, and their ratios.
Goals: the whole command, report included, under 2x the bare read's time on 1,000,000
rows and under 3x its peak memory (issues 2 and 11); the report adds at most 1 s on the
demo data (issue 11). Each measurement is a fresh process (interpreter start-up and
imports included on both sides); the best of `--repeat` runs is kept. Memory is the
command's own process: the figure server (calib.drawing) is a separate process of about
150 MiB whose peak is not in that figure.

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

from _measure import best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    truss = load_truss(default_truss_path())
    calib_exe = str(Path(sys.executable).with_name("calib"))
    workdir = Path(tempfile.mkdtemp(prefix="bench_ft_"))
    try:
        truss.to_frame().to_csv(workdir / "loads.csv", index=False)
        print(f"{'dataset':<40} {'read s':>7} {'calib s':>8} {'ratio':>6} {'read MiB':>9} {'calib MiB':>10} {'ratio':>6}")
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
            read_t, read_m = best(read_cmd, args.repeat)
            for variant, extra in (("", []), (", --no-report", ["--no-report"])):
                calib_t, calib_m = best(calib_cmd + extra, args.repeat)
                name = f"{label}{variant}"
                print(f"{name:<40} {read_t:>7.2f} {calib_t:>8.2f} {calib_t / read_t:>6.2f} "
                      f"{read_m:>9.0f} {calib_m:>10.0f} {calib_m / read_m:>6.2f}")
                if per_case == 40_000 and not extra:
                    ratio_1m = calib_t / read_t
        archive = Path(default_truss_path()).parent / "workbench"
        demo_cmd = [calib_exe, "ft-matrix", "--workbench", str(archive), "--prior",
                    str(archive / "calibrationDataSIM.dat"), "--out", str(workdir / "demo")]
        with_report, _ = best(demo_cmd, args.repeat)
        without, _ = best(demo_cmd + ["--no-report"], args.repeat)
        print(f"demo archive (13 files): {with_report:.2f} s with the report, {without:.2f} s without: "
              f"the report adds {with_report - without:.2f} s (goal <= 1 s)")
        print(f"RATIO ft-matrix with report / bare pandas read, 1,000,000 rows: {ratio_1m:.2f} (goal <= 2)")
        print("goals: time ratio < 2, memory ratio < 3")
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
