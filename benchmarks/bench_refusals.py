"""Time of each hostile-input refusal (issue 10: every one under 1 s), fresh processes.

Not a test: prints the wall time of each refusal and the largest, against the start-up
of `calib --version` (the floor any command pays), measured in the same run.

    python benchmarks/bench_refusals.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from calib.resources import datasets_dir

CASES = [
    ["fit-temperature", "{thermal}/sweep.csv", "--seed", "-1", "--out", "{tmp}/o"],
    ["fit-temperature", "{thermal}/sweep.csv", "--draws", "1000000000000", "--out", "{tmp}/o"],
    ["simulate", "ft", "--out", "{tmp}/s", "--samples-per-case", "1000000000000"],
    ["ft-insitu", "{insitu}/log.csv", "--prior", "{insitu}/matrix_PRIOR.txt", "--gravity", "0,0,0", "--out", "{tmp}/o"],
    ["check-joints", "{joints}/sweeps.csv", "--gravity", "0,0,-1e308", "--out", "{tmp}/o"],
    ["truss-loads", "{tmp}/bomb.yaml"],
    ["truss-loads", "{tmp}/deep.yaml"],
    ["firmware", "show", "{tmp}/huge.txt"],
    ["ft-matrix", "--truss", "{ft}/truss_icub_v3.yaml", "--raw", "{ft}/raw.csv", "--max-loo-pct", "inf", "--out", "{tmp}/o"],
    ["ft-matrix", "--bogus"],
]


def main() -> None:
    calib = str(Path(sys.executable).with_name("calib"))
    data = datasets_dir()
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        (tmp_path / "bomb.yaml").write_text("a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
            f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi")) + "cases: [*i]\n")
        (tmp_path / "deep.yaml").write_text("cases: " + "[" * 200000 + "]" * 200000 + "\n")
        with open(tmp_path / "huge.txt", "wb") as handle:
            handle.truncate(1 << 30)
        values = {"tmp": tmp, "ft": data / "ft", "thermal": data / "thermal", "insitu": data / "insitu",
                  "joints": data / "joints"}
        start = time.perf_counter()
        subprocess.run([calib, "--version"], capture_output=True)
        floor = time.perf_counter() - start
        worst = 0.0
        print(f"calib --version (start-up floor): {floor:.3f} s")
        for case in CASES:
            args = [a.format(**values) for a in case]
            start = time.perf_counter()
            result = subprocess.run([calib, *args], capture_output=True, text=True)
            elapsed = time.perf_counter() - start
            worst = max(worst, elapsed)
            print(f"{elapsed:6.3f} s  {elapsed / floor:5.1f}x  exit {result.returncode}  {' '.join(case)[:70]}")
        print(f"largest refusal time {worst:.3f} s (goal < 1 s)")


if __name__ == "__main__":
    main()
