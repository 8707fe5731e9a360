"""Time of each hostile-input refusal (issue 10: every one under 1 s), fresh processes.

Not a test: prints the wall time of each refusal and the largest, against the start-up
of `calib --version` (the floor any command pays), measured in the same run, and the CPU
time each used (a shared machine adds waits for a core to the wall time). Issue 24
(25) added a 9 MB URDF with a log that lacks a joint column (refused before the model is
built) and the same refusals with the report on and with --no-report (the report's
imports must not be paid before a refusal).

    python benchmarks/bench_refusals.py
"""

from __future__ import annotations

import resource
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
    ["payload", "{tmp}/missing.csv", "--urdf", "{tmp}/big.urdf", "--sensor-frame", "tool0", "--out", "{tmp}/o"],
    ["ft-insitu", "{tmp}/missing.csv", "--urdf", "{tmp}/big.urdf", "--sensor-frame", "tool0", "--fixed-frame", "base",
     "--out", "{tmp}/o"],
    ["payload", "{tmp}/missing.csv", "--urdf", "{tmp}/arm.urdf", "--sensor-frame", "tool0", "--out", "{tmp}/o"],
    ["payload", "{tmp}/missing.csv", "--urdf", "{tmp}/arm.urdf", "--sensor-frame", "tool0", "--out", "{tmp}/o",
     "--no-report"],
    ["ft-insitu", "{tmp}/missing.csv", "--urdf", "{tmp}/arm.urdf", "--sensor-frame", "tool0", "--fixed-frame", "base",
     "--out", "{tmp}/o"],
    ["ft-insitu", "{tmp}/missing.csv", "--urdf", "{tmp}/arm.urdf", "--sensor-frame", "tool0", "--fixed-frame", "base",
     "--out", "{tmp}/o", "--no-report"],
]

ARM_URDF = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/>
  <link name="a"><inertial><origin xyz="0.2 0 0.05"/><mass value="2.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="tool0"><inertial><origin xyz="0 0 0.05"/><mass value="0.5"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="50" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="tool0"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="1"/></joint>
PADDING</robot>
"""


def _robot_files(tmp_path: Path) -> None:
    """arm.urdf, big.urdf (the same arm padded to 9 MB with <gazebo> blocks) and
    missing.csv (a payload log of the arm without its q_j2 column)."""
    block = '<gazebo reference="a"><material>Gazebo/Grey</material><mu1>0.2</mu1></gazebo>\n'
    (tmp_path / "arm.urdf").write_text(ARM_URDF.replace("PADDING", ""))
    (tmp_path / "big.urdf").write_text(ARM_URDF.replace("PADDING", block * (9_000_000 // len(block))))
    rows = ["time_s,q_j1,fx,fy,fz,tx,ty,tz"] + [f"{k * 0.01:.2f},10,1,2,3,0.1,0.2,0.3" for k in range(500)]
    (tmp_path / "missing.csv").write_text("\n".join(rows) + "\n")


def _children_cpu_s() -> float:
    """CPU seconds (user + system) of the finished child processes: on a shared machine
    the wall time also counts the waits for a core."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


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
        _robot_files(tmp_path)
        values = {"tmp": tmp, "ft": data / "ft", "thermal": data / "thermal", "insitu": data / "insitu",
                  "joints": data / "joints"}
        start = time.perf_counter()
        subprocess.run([calib, "--version"], capture_output=True)
        floor = time.perf_counter() - start
        worst = 0.0
        print(f"calib --version (start-up floor): {floor:.3f} s")
        for case in CASES:
            args = [a.format(**values) for a in case]
            start, used = time.perf_counter(), _children_cpu_s()
            result = subprocess.run([calib, *args], capture_output=True, text=True)
            elapsed, cpu = time.perf_counter() - start, _children_cpu_s() - used
            worst = max(worst, elapsed)
            shown = " ".join(case)
            print(f"{elapsed:6.3f} s  {elapsed / floor:5.1f}x  cpu {cpu:6.3f} s  exit {result.returncode}  {shown[:100]}")
        print(f"largest refusal time {worst:.3f} s (goal < 1 s)")


if __name__ == "__main__":
    main()
