"""Hostile inputs of issue 24 through the installed command: each ends as
docs/reliability.md says, exit 2 with one line naming the file and what is wrong and
nothing written, or a correct result."""

from __future__ import annotations

import os
from pathlib import Path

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
