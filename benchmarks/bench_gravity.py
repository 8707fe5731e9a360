"""Benchmark of `calib gravity --postures` on 100,000 postures.

Not a test. Baseline, measured in the same run: a bare script that reads the same CSV
with pandas, loads the full iCubGenova04 model with Pinocchio and loops
computeGeneralizedGravity over the postures. Prints both times, their ratio (goal,
issue 4: within 1.5x), and peak resident memory against the posture table's size.

    python benchmarks/bench_gravity.py [--postures 100000]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from _measure import measure

BARE_LOOP = """
import sys, numpy as np, pandas as pd, pinocchio as pin, icub_models
frame = pd.read_csv(sys.argv[1])
model = pin.buildModelFromUrdf(str(icub_models.get_model_file("iCubGenova04")))
data = model.createData()
names = ["shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow"]
idx_q = [model.idx_qs[model.getJointId("r_" + n)] for n in names]
idx_v = [model.idx_vs[model.getJointId("r_" + n)] for n in names]
q = np.zeros((len(frame), model.nq))
q[:, idx_q] = np.deg2rad(frame[["q_" + n for n in names]].to_numpy())
out = np.empty((len(frame), 4))
for k in range(len(frame)):
    out[k] = pin.computeGeneralizedGravity(model, data, q[k])[idx_v]
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--postures", type=int, default=100_000)
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="bench_gravity_"))
    try:
        rng = np.random.default_rng(0)
        low, high = np.array([-95, 0, -37, 15]), np.array([10, 160, 80, 106])
        calib_exe = str(Path(sys.executable).with_name("calib"))
        sizes, tables, memories, bare_memories = [], [], [], []
        for n in (args.postures, 4 * args.postures):
            frame = pd.DataFrame(rng.uniform(low, high, (n, 4)),
                                 columns=["q_shoulder_pitch", "q_shoulder_roll", "q_shoulder_yaw", "q_elbow"])
            path = workdir / "postures.csv"
            frame.to_csv(path, index=False)
            table_mib = frame.memory_usage(deep=True).sum() / 2**20
            bare_t, bare_m = measure([sys.executable, "-c", BARE_LOOP, str(path)])
            calib_t, calib_m = measure([calib_exe, "gravity", "--postures", str(path), "--out", str(workdir / "t.csv")])
            print(f"{n:,} postures ({table_mib:.1f} MiB as a table)")
            print(f"  bare read + Pinocchio loop: {bare_t:6.2f} s  {bare_m:6.0f} MiB")
            print(f"  calib gravity --postures:   {calib_t:6.2f} s  {calib_m:6.0f} MiB  (also writes the torques CSV)")
            print(f"  time ratio {calib_t / bare_t:.2f} (goal <= 1.5); memory ratio {calib_m / bare_m:.2f}")
            sizes.append(n), tables.append(table_mib), memories.append(calib_m), bare_memories.append(bare_m)
        growth = (memories[1] - memories[0]) / (tables[1] - tables[0])
        bare_growth = (bare_memories[1] - bare_memories[0]) / (tables[1] - tables[0])
        print(f"peak memory growth per MiB of posture table: calib {growth:.1f} MiB, bare loop {bare_growth:.1f} MiB "
              "(both dominated by parsing the CSV text, about 2.6x the table's bytes)")
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
