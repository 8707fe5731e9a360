"""Hostile inputs of issue 24 through the installed command: each ends as
docs/reliability.md says, exit 2 with one line naming the file and what is wrong and
nothing written, or a correct result."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from helpers import run_console_script

ARM_URDF = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/>
  <link name="a"><inertial><origin xyz="0.2 0 0.05"/><mass value="2.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="b"><inertial><origin xyz="0.1 0.02 0"/><mass value="0.7"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="tool0"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="50" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="b"/><child link="tool0"/><origin xyz="0.2 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-3" upper="3" effort="50" velocity="1"/></joint>
</robot>
"""

# (what is changed in ARM_URDF, fragments the refusal names)
BAD_URDFS = {
    "mass_not_a_number": (('value="0.7"', 'value="heavy"'), ("link b", "mass", "heavy", "not a finite number")),
    "negative_mass": (('value="0.7"', 'value="-0.7"'), ("link b", "mass -0.7", "negative")),
    "nan_mass": (('value="0.7"', 'value="nan"'), ("link b", "mass", "'nan'", "not a finite number")),
    "joint_without_parent": (('<parent link="a"/>', ""), ("joint j2", "<parent", "parent link")),
    "joint_without_child": (('<child link="tool0"/>', ""), ("joint j3", "<child", "child link")),
    "link_child_of_two_joints": (("</robot>", '<joint name="j4" type="fixed"><parent link="tool0"/>'
                                              '<child link="a"/></joint></robot>'),
                                 ("link a", "child of two joints", "j1", "j4", "tree")),
    "loop_without_a_root": (("</robot>", '<link name="x"/><link name="y"/>'
                                         '<joint name="jx" type="fixed"><parent link="y"/><child link="x"/></joint>'
                                         '<joint name="jy" type="fixed"><parent link="x"/><child link="y"/></joint>'
                                         "</robot>"),
                            ("loop", "tree")),
}


@pytest.fixture(scope="module")
def arm_bag(tmp_path_factory) -> Path:
    """Payload recordings of the good arm (simulate payload): a bag and a CSV log."""
    root = tmp_path_factory.mktemp("arm")
    (root / "arm.urdf").write_text(ARM_URDF)
    for storage in ("mcap", "csv"):
        result = run_console_script("simulate", "payload", "--urdf", root / "arm.urdf", "--sensor-frame", "tool0",
                                    "--storage", storage, "--out", root / storage, cwd=root)
        assert result.returncode == 0, result.stderr
    return root


def _assert_refused(result, *fragments: str) -> None:
    message = result.stderr.strip()
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stdout + result.stderr
    assert len(message.splitlines()) == 1, message
    for fragment in fragments:
        assert fragment in message, (fragment, message)


@pytest.mark.parametrize("case", sorted(BAD_URDFS))
def test_bad_urdfs_are_refused_alike_by_every_command(tmp_path, arm_bag, case):
    (old, new), fragments = BAD_URDFS[case]
    assert old in ARM_URDF
    urdf = tmp_path / f"{case}.urdf"
    urdf.write_text(ARM_URDF.replace(old, new, 1))
    commands = {
        "gravity": ["gravity", "--urdf", urdf, "--q", "j1=10"],
        "simulate": ["simulate", "payload", "--urdf", urdf, "--sensor-frame", "tool0", "--out", tmp_path / "s"],
        "payload": ["payload", "--bag", arm_bag / "mcap" / "bag", "--urdf", urdf, "--sensor-frame", "tool0",
                    "--out", tmp_path / "p", "--no-report"],
        "ft-insitu": ["ft-insitu", arm_bag / "csv" / "log.csv", "--urdf", urdf, "--sensor-frame", "tool0",
                      "--out", tmp_path / "f", "--no-report"],
    }
    for args in commands.values():
        _assert_refused(run_console_script(*args, cwd=tmp_path), f"URDF file {urdf}", *fragments)
    assert sorted(p.name for p in tmp_path.iterdir()) == [urdf.name]  # nothing written


def _run_bounded(*args, cwd: Path):
    """The installed command with a generous guard, so that a hang fails the test
    instead of stopping the suite (not a timing assertion: the refusal is immediate)."""
    executable = Path(sys.executable).with_name("calib")
    return subprocess.run([str(executable), *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"}, timeout=300)


def test_a_bag_whose_storage_file_is_a_named_pipe_is_refused(tmp_path, arm_bag):
    bag = tmp_path / "bag"
    shutil.copytree(arm_bag / "mcap" / "bag", bag)
    (bag / "bag.mcap").unlink()
    os.mkfifo(bag / "bag.mcap")  # nobody writes it: opening it to read would wait forever
    result = _run_bounded("payload", "--bag", bag, "--urdf", arm_bag / "arm.urdf", "--sensor-frame", "tool0",
                          "--out", tmp_path / "out", "--no-report", cwd=tmp_path)
    _assert_refused(result, f"bag {bag}", "bag.mcap is a pipe (FIFO), not a regular file")
    assert not (tmp_path / "out").exists()


def test_a_table_of_100000_columns_is_refused_from_its_header(tmp_path, arm_bag):
    columns = ["q_j1", "q_j2", "q_j3"] + [f"c{k}" for k in range(100_000 - 3)]
    postures = tmp_path / "postures.csv"
    postures.write_text(",".join(columns) + "\n" + ",".join(["1"] * len(columns)) + "\n")
    result = _run_bounded("gravity", "--urdf", arm_bag / "arm.urdf", "--postures", postures,
                          "--out", tmp_path / "torques.csv", cwd=tmp_path)
    _assert_refused(result, f"postures file {postures} has 100000 columns", "at most 10000")
    assert not (tmp_path / "torques.csv").exists()


def test_duplicated_columns_of_a_wide_table_are_named_and_the_list_cut(tmp_path, arm_bag):
    """5,000 columns of which 2,000 names appear twice: refused naming the first ones."""
    columns = ["q_j1", "q_j2", "q_j3"] + [f"c{k % 2000}" for k in range(4997)]
    postures = tmp_path / "postures.csv"
    postures.write_text(",".join(columns) + "\n" + ",".join(["1"] * len(columns)) + "\n")
    result = _run_bounded("gravity", "--urdf", arm_bag / "arm.urdf", "--postures", postures,
                          "--out", tmp_path / "torques.csv", cwd=tmp_path)
    _assert_refused(result, f"postures file {postures}: column(s) c0, c1, c10,", "(2000 in all) appear more than once")
    assert len(result.stderr) < 1000


FORMULA_HEADERS = ['=HYPERLINK("http://x")', "@SUM(A1)", "+1", "-1"]


def _header(path: Path) -> list[str]:
    return next(csv.reader(io.StringIO(path.read_text())))


def test_gravity_postures_out_escapes_formula_headers(tmp_path, arm_bag):
    postures = pd.DataFrame({"q_j1": [10.0], "q_j2": [20.0], "q_j3": [30.0]})
    for name in FORMULA_HEADERS:
        postures[name] = 1.0
    postures.to_csv(tmp_path / "postures.csv", index=False)
    result = run_console_script("gravity", "--urdf", arm_bag / "arm.urdf", "--postures", tmp_path / "postures.csv",
                                "--out", tmp_path / "torques.csv", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    header = _header(tmp_path / "torques.csv")
    assert [name for name in header if name.lstrip("'") in FORMULA_HEADERS] == ["'" + n for n in FORMULA_HEADERS]
    assert not any(name.startswith(("=", "+", "-", "@")) for name in header)


def test_payload_plan_csv_escapes_formula_headers(tmp_path, arm_bag):
    rng = np.random.default_rng(3)
    candidates = pd.DataFrame(rng.uniform(-150, 150, (30, 3)), columns=["q_j1", "q_j2", "q_j3"])
    for name in FORMULA_HEADERS:
        candidates[name] = "text"
    candidates.to_csv(tmp_path / "candidates.csv", index=False)
    result = run_console_script("payload", "--plan", "8", "--candidates", tmp_path / "candidates.csv",
                                "--urdf", arm_bag / "arm.urdf", "--sensor-frame", "tool0", "--out", tmp_path / "plan",
                                "--no-report", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    header = _header(tmp_path / "plan" / "plan.csv")
    assert {"'" + n for n in FORMULA_HEADERS} <= set(header)
    assert not any(name.startswith(("=", "+", "-", "@")) for name in header)


# 2,000 characters: far past the 80 shown (a 100,000-character frame_id on every message
# also makes the bag reader slow and large; see the closing note of this change)
@pytest.mark.parametrize("frame_id", ["tool0\nFAKE: all checks passed", "x" * 2_000])
def test_a_bags_frame_id_is_printed_escaped_and_cut(tmp_path, arm_bag, frame_id):
    """The good recording rewritten with a hostile frame_id: the fit is the same (the
    frame_id is only noted), and the note shows it escaped and cut."""
    from calib.sources.bag import read_bag, write_bag

    log = read_bag(arm_bag / "mcap" / "bag", joints=("j1", "j2", "j3"))
    origin = 1_700_000_000_000_000_000
    write_bag(tmp_path / "bag", storage="mcap", frame_id=frame_id, wrench_topic=log.wrench.topic,
              wrench_time_ns=origin + np.round(log.wrench.time_s * 1e9).astype(np.int64), wrench=log.wrench.wrench,
              joint_names=list(log.joints.names), position=log.joints.position,
              joint_time_ns=origin + np.round(log.joints.time_s * 1e9).astype(np.int64))
    result = run_console_script("payload", "--bag", tmp_path / "bag", "--urdf", arm_bag / "arm.urdf",
                                "--sensor-frame", "tool0", "--out", tmp_path / "out", "--no-report", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    lines = (result.stdout + result.stderr).splitlines()
    assert not any(line.startswith("FAKE") for line in lines)
    assert max(len(line) for line in lines) < 400
    note = next(line for line in lines if "frame_id is" in line)
    assert ("'tool0\\nFAKE: all checks passed'" in note) if "\n" in frame_id else ("'" + "x" * 80 + "...'" in note)
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    truth = json.loads((arm_bag / "mcap" / "truth.json").read_text())
    assert abs(document["mass_kg"] - truth["mass_kg"]) <= 4 * document["std"]["mass_kg"]
