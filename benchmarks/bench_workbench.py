"""Benchmark of `calib ft-matrix --workbench` against reading the same 13 archive files
with pandas (and with numpy) alone.

Not a test: prints wall time and peak resident memory of each and their ratios. Goal
(issue 8): the command at most 2x the bare read. Each measurement is a fresh process
(interpreter start-up and imports on both sides); the best of `--repeat` runs is kept.

    python benchmarks/bench_workbench.py [--repeat 5] [--block-samples 1000]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from calib.procedures.ft_matrix import run_simulate_ft

from _measure import best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--block-samples", type=int, default=1000)
    args = parser.parse_args()
    calib_exe = str(Path(sys.executable).with_name("calib"))
    workdir = Path(tempfile.mkdtemp(prefix="bench_workbench_"))
    try:
        archive = workdir / "archive"
        run_simulate_ft(archive, seed=1, samples_per_case=args.block_samples, workbench=True)
        files = sorted(str(p) for p in archive.glob("output*.dat"))
        rows = sum(1 for f in files for _ in open(f))
        readers = {
            "pandas": f"import pandas as pd\nfor f in {files!r}: pd.read_csv(f, sep=r'\\s+', header=None)",
            "numpy": f"import numpy as np\nfor f in {files!r}: np.loadtxt(f)",
        }
        base = {name: best([sys.executable, "-c", code], args.repeat) for name, code in readers.items()}
        command = [calib_exe, "ft-matrix", "--workbench", str(archive), "--block-samples", str(args.block_samples),
                   "--prior", str(archive / "calibrationDataSIM.dat"), "--out", str(workdir / "out")]
        print(f"archive: 13 files, {rows} rows of 7 columns, blocks of {args.block_samples}")
        print(f"{'measurement':<34} {'s':>7} {'MiB':>7} {'x pandas':>9} {'x numpy':>8}")
        for name, (t, m) in base.items():
            print(f"{'bare read, ' + name:<34} {t:>7.3f} {m:>7.0f} {t / base['pandas'][0]:>9.2f} {t / base['numpy'][0]:>8.2f}")
        for label, extra in (("calib ft-matrix --no-report", ["--no-report"]), ("calib ft-matrix (with report)", [])):
            t, m = best(command + extra, args.repeat)
            print(f"{label:<34} {t:>7.3f} {m:>7.0f} {t / base['pandas'][0]:>9.2f} {t / base['numpy'][0]:>8.2f}")
        print("goal: calib ft-matrix --workbench at most 2x the bare pandas read")
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
