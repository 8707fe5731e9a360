"""Benchmark of `calib payload --bag` (read, match joints by name, find the static
stretches, average, fit, write the files) against iterating and deserialising the same
messages with rosbags alone.

Not a test: prints the wall time and peak resident memory of each and their ratios. Goal
(issue 16): a one-hour 1 kHz bag (3.6 M WrenchStamped and 3.6 M JointState messages of a
six-joint UR5) in at most 1.5x the time of the bare deserialisation. The bag is written
here (mcap by default), its messages built from one serialised template with the stamps
and values patched in, which writes ~7 M messages in a minute. Each measurement is a
fresh process; best of `--repeat`.

    python benchmarks/bench_payload.py [--seconds 3600] [--storage mcap|sqlite3] [--repeat 1]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _measure import best

BARE = r"""
import sys
from pathlib import Path
from rosbags.highlevel import AnyReader
with AnyReader([Path(sys.argv[1])]) as reader:
    connections = [c for c in reader.connections if c.topic in ("/ft_sensor/wrench", "/joint_states")]
    deserialize = reader.deserialize
    for connection, timestamp, raw in reader.messages(connections=connections):
        deserialize(raw, connection.msgtype)
"""

JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
          "wrist_3_joint")


def _template(typestore, msgtype: str, message) -> bytes:
    return bytes(typestore.serialize_cdr(message, msgtype))


def write_bag(path: Path, seconds: float, storage: str) -> dict:
    """A UR5 holding 12 s still, then moving 3 s, at 1 kHz on both topics (the joint
    stamps 0.37 ms after the wrench stamps); the tool weighs 1.7 kg."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from helpers import UR5, example_robot
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from calib.robot import load_ft_sensor

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    types = typestore.types
    header, stamp_type = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    vector = types["geometry_msgs/msg/Vector3"]
    markers = np.array([101.5, 102.5, 103.5, 104.5, 105.5, 106.5])  # found in the bytes: the values' offsets
    wrench_message = types["geometry_msgs/msg/WrenchStamped"](
        header=header(stamp=stamp_type(sec=0, nanosec=0), frame_id="tool0"),
        wrench=types["geometry_msgs/msg/Wrench"](force=vector(x=101.5, y=102.5, z=103.5),
                                                  torque=vector(x=104.5, y=105.5, z=106.5)))
    joint_message = types["sensor_msgs/msg/JointState"](
        header=header(stamp=stamp_type(sec=0, nanosec=0), frame_id=""), name=list(JOINTS),
        position=markers.copy(), velocity=np.zeros(6), effort=np.zeros(6))
    wrench_template = np.frombuffer(_template(typestore, "geometry_msgs/msg/WrenchStamped", wrench_message), np.uint8)
    joint_template = np.frombuffer(_template(typestore, "sensor_msgs/msg/JointState", joint_message), np.uint8)
    pattern = markers.astype("<f8").tobytes()
    wrench_values = wrench_template.tobytes().index(pattern)
    joint_position = joint_template.tobytes().index(pattern)

    urdf = example_robot(UR5)
    sensor = load_ft_sensor(urdf=urdf, sensor=None, fixed_frame=None, sensor_frame="tool0")
    rng = np.random.default_rng(0)
    n = int(seconds * 1000)
    t = np.arange(n) / 1000.0
    period, hold = 15.0, 12.0
    poses = rng.uniform(-np.pi, np.pi, size=(int(seconds // period) + 2, 6))
    index = (t // period).astype(int)
    phase = t - index * period
    blend = np.where(phase > hold, 0.5 - 0.5 * np.cos(np.pi * (phase - hold) / (period - hold)), 0.0)
    q = poses[index] + blend[:, None] * (poses[index + 1] - poses[index])
    payload = sensor.point_mass_in_sensor_frame(1.7, [0.01, -0.02, 0.09])
    wrench = np.empty((n, 6))
    for start in range(0, n, 200_000):
        rows = slice(start, start + 200_000)
        wrench[rows] = sensor.expected_wrench(q[rows], [[payload]] * len(q[rows]))
    wrench += np.array([0.8, -1.5, 2.0, 0.05, -0.03, 0.01]) + rng.normal(0, 1, (n, 6)) * np.array([0.05] * 3 + [0.003] * 3)
    origin = 1_750_000_000_000_000_000
    wrench_ns = origin + np.arange(n, dtype=np.int64) * 1_000_000
    joint_ns = wrench_ns + 370_000

    def messages(template, ns, values, offset):
        data = np.tile(template, (len(ns), 1))
        data[:, 4:8] = (ns // 1_000_000_000).astype("<i4").view(np.uint8).reshape(-1, 4)
        data[:, 8:12] = (ns % 1_000_000_000).astype("<u4").view(np.uint8).reshape(-1, 4)
        data[:, offset: offset + 48] = np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(-1, 48)
        return data

    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        wrench_connection = writer.add_connection("/ft_sensor/wrench", "geometry_msgs/msg/WrenchStamped",
                                                  typestore=typestore)
        joint_connection = writer.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=typestore)
        for start in range(0, n, 100_000):
            rows = slice(start, start + 100_000)
            w = messages(wrench_template, wrench_ns[rows], wrench[rows], wrench_values)
            j = messages(joint_template, joint_ns[rows], q[rows], joint_position)
            for k in range(len(w)):
                writer.write(wrench_connection, int(wrench_ns[start + k]) + 500_000, w[k].tobytes())
                writer.write(joint_connection, int(joint_ns[start + k]) + 500_000, j[k].tobytes())
    first = typestore.deserialize_cdr(j[0].tobytes(), "sensor_msgs/msg/JointState")
    assert np.array_equal(first.position, q[n - len(j)]), "the JointState template offsets are wrong"
    last = typestore.deserialize_cdr(w[-1].tobytes(), "geometry_msgs/msg/WrenchStamped")
    assert last.wrench.torque.z == wrench[-1, 5] and last.header.stamp.nanosec == int(wrench_ns[-1] % 10**9)
    return {"urdf": urdf, "messages": 2 * n, "poses": int(seconds // period)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3600.0)
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_payload_"))
    try:
        bag = work / "bag"
        start = time.perf_counter()
        info = write_bag(bag, args.seconds, args.storage)
        size = sum(p.stat().st_size for p in bag.iterdir()) / 2**20
        print(f"wrote {info['messages']} messages ({size:.0f} MiB, {args.storage}) in {time.perf_counter() - start:.0f} s")
        calib = str(Path(sys.executable).with_name("calib"))
        bare_s, bare_mib = best([sys.executable, "-c", BARE, str(bag)], args.repeat)
        ours_s, ours_mib = best([calib, "payload", "--bag", str(bag), "--urdf", str(info["urdf"]), "--sensor-frame",
                                 "tool0", "--out", str(work / "out"), "--no-report"], args.repeat)
        shutil.rmtree(work / "out", ignore_errors=True)
        print(f"rosbags iterate + deserialise: {bare_s:8.2f} s  {bare_mib:7.0f} MiB")
        print(f"calib payload --bag:           {ours_s:8.2f} s  {ours_mib:7.0f} MiB")
        print(f"ratio time {ours_s / bare_s:.2f}x (goal <= 1.5x), memory {ours_mib / bare_mib:.2f}x")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
