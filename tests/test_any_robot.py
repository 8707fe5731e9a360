"""Any URDF: gravity torques and check-joints on robots that are not an iCub (UR5, Panda,
Talos from example-robot-data), against Pinocchio's full model."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from helpers import PANDA, TALOS, UR5, assert_refused, example_robot

from calib.robot import load_robot


def _pinocchio_gravity(urdf, values: dict[str, float]) -> dict[str, float]:
    """G(q) of the full (unreduced) model, every joint not in `values` at its neutral value."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf))
    q = pin.neutral(model)
    for name, value in values.items():
        q[model.idx_qs[model.getJointId(name)]] = value
    torque = pin.computeGeneralizedGravity(model, model.createData(), q)
    return {model.names[j]: float(torque[model.idx_vs[j]]) for j in range(1, model.njoints) if model.joints[j].nv == 1}


@pytest.mark.parametrize("robot", [UR5, PANDA, TALOS])
def test_gravity_of_every_actuated_joint_agrees_with_pinocchio_full_model(robot):
    urdf = example_robot(robot)
    arm = load_robot(urdf=urdf)
    assert not arm.icub
    rng = np.random.default_rng(3)
    lower = np.where(np.isfinite(arm.lower_rad), arm.lower_rad, -np.pi)
    upper = np.where(np.isfinite(arm.upper_rad), arm.upper_rad, np.pi)
    q = rng.uniform(lower, upper, size=(20, len(arm.joints)))
    torque = arm.gravity_torques(q)
    worst = 0.0
    for k in range(len(q)):
        reference = _pinocchio_gravity(urdf, dict(zip(arm.joints, q[k])))
        assert set(reference) == set(arm.joints)  # every actuated joint, no other
        worst = max(worst, float(np.abs(torque[k] - [reference[j] for j in arm.joints]).max()))
    assert worst < 1e-9, worst
    assert np.abs(torque).max() > 1.0


def test_gravity_json_keyed_by_urdf_joint_names(run_cli):
    urdf = example_robot(UR5)
    result = run_cli("gravity", "--urdf", urdf, "--q", "shoulder_lift_joint=-45,elbow_joint=30", "--json")
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    reference = _pinocchio_gravity(urdf, {"shoulder_lift_joint": np.deg2rad(-45), "elbow_joint": np.deg2rad(30)})
    assert set(document["torque_nm"]) == set(reference)
    for joint, value in reference.items():
        assert document["torque_nm"][joint] == pytest.approx(value, abs=1e-9)
    assert document["q_deg"]["shoulder_pan_joint"] == 0.0  # joints not given are 0
    assert abs(document["torque_nm"]["shoulder_lift_joint"]) > 1.0


def test_gravity_prismatic_joints_take_metres(run_cli):
    urdf = example_robot(PANDA)
    result = run_cli("gravity", "--urdf", urdf, "--q", "panda_joint2=40,panda_finger_joint1=0.03", "--json")
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    assert document["q_m"]["panda_finger_joint1"] == 0.03
    assert "panda_finger_joint1" in document["prismatic_joints"]
    reference = _pinocchio_gravity(urdf, {"panda_joint2": np.deg2rad(40), "panda_finger_joint1": 0.03,
                                          "panda_joint4": _middle_of_limits(urdf, "panda_joint4")})
    for joint, value in reference.items():
        assert document["torque_nm"][joint] == pytest.approx(value, abs=1e-9)
    refused = run_cli("gravity", "--urdf", urdf, "--q", "panda_finger_joint1=3")
    assert_refused(refused, "panda_finger_joint1", "metres")


def _middle_of_limits(urdf, joint: str) -> float:
    """The middle of a joint's <limit lower upper> (rad, m), read from the URDF's text."""
    import xml.etree.ElementTree as ET

    limit = next(j for j in ET.parse(urdf).getroot().iter("joint") if j.get("name") == joint).find("limit")
    return (float(limit.get("lower")) + float(limit.get("upper"))) / 2


def test_joints_left_out_of_q_take_a_position_inside_their_limits(run_cli, tmp_path):
    """Panda's joint 4 (-176..-4 deg) cannot be 0: left out, it takes the middle of its
    limits and the output says so; given at 0, it is refused (issue 24, item 14)."""
    urdf = example_robot(PANDA)
    middle = _middle_of_limits(urdf, "panda_joint4")
    result = run_cli("gravity", "--urdf", urdf, "--q", "panda_joint2=10")
    assert result.exit_code == 0, result.output
    notes = [line for line in result.stdout.splitlines() if line.startswith("note: joints not in --q")]
    assert len(notes) == 1, result.stdout
    assert f"panda_joint4 = {np.rad2deg(middle):.6g} deg" in notes[0] and "panda_joint1 = 0 deg" in notes[0]
    assert "panda_finger_joint1 = 0 m" in notes[0] and "panda_joint2 =" not in notes[0]
    document = json.loads(run_cli("gravity", "--urdf", urdf, "--q", "panda_joint2=10", "--json").stdout)
    assert document["q_deg"]["panda_joint4"] == pytest.approx(np.rad2deg(middle), abs=1e-9)
    reference = _pinocchio_gravity(urdf, {"panda_joint2": np.deg2rad(10), "panda_joint4": middle})
    for joint, value in reference.items():
        assert document["torque_nm"][joint] == pytest.approx(value, abs=1e-9)
    assert_refused(run_cli("gravity", "--urdf", urdf, "--q", "panda_joint4=0"), "panda_joint4 = 0 deg",
                   "outside the URDF joint limits")
    # a file of postures without a joint's column: the same default, the same note
    postures = tmp_path / "postures.csv"
    pd.DataFrame({"q_panda_joint2": [10.0]}).to_csv(postures, index=False)
    written = run_cli("gravity", "--urdf", urdf, "--postures", postures, "--out", tmp_path / "torques.csv")
    assert written.exit_code == 0, written.output
    assert f"panda_joint4 = {np.rad2deg(middle):.6g} deg" in written.stdout
    torques = pd.read_csv(tmp_path / "torques.csv")
    for joint, value in reference.items():
        assert torques[f"tau_{joint}"].iloc[0] == pytest.approx(value, abs=1e-9)


def test_a_joint_given_twice_in_q_is_refused(run_cli):
    """`elbow_joint=10,elbow_joint=80` used 80 without a word (issue 24, item 21); an
    iCub's short and URDF names are the same joint."""
    assert_refused(run_cli("gravity", "--urdf", example_robot(UR5), "--q", "elbow_joint=10,elbow_joint=80"),
                   "joint elbow_joint is given twice")
    assert_refused(run_cli("gravity", "--q", "elbow=45,r_elbow=80"), "joint elbow is given twice", "r_elbow")


def test_gravity_refuses_unknown_joint_naming_the_urdf_ones(run_cli):
    result = run_cli("gravity", "--urdf", example_robot(UR5), "--q", "r_shoulder_pitch=10")
    assert_refused(result, "r_shoulder_pitch", "shoulder_lift_joint")


def test_icub_short_names_and_urdf_names_are_aliases(run_cli):
    short = json.loads(run_cli("gravity", "--q", "shoulder_pitch=-30,elbow=45", "--json").stdout)
    full = json.loads(run_cli("gravity", "--q", "r_shoulder_pitch=-30,r_elbow=45", "--json").stdout)
    assert short == full
    assert "shoulder_pitch" in short["torque_nm"]


def _ur5_sweeps(tmp_path, gain=1.0, offset=0.0, noise=0.01, seed=0):
    urdf = example_robot(UR5)
    arm = load_robot(urdf=urdf)
    rng = np.random.default_rng(seed)
    rows = []
    for joint in ("shoulder_lift_joint", "elbow_joint", "wrist_1_joint"):
        k = arm.joints.index(joint)
        for angle in np.linspace(-150, 150, 25):
            q = np.zeros(len(arm.joints))
            q[arm.joints.index("shoulder_lift_joint")] = -40.0
            q[k] = angle
            tau = arm.gravity_torques(np.deg2rad(q)[None, :])[0, k]
            rows.append({"joint": joint, **{f"q_{j}": q[i] for i, j in enumerate(arm.joints)},
                         "tau_measured_nm": gain * tau + offset + rng.normal(0, noise)})
    path = tmp_path / "sweeps.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    return urdf, path


def test_check_joints_on_ur5_by_urdf_names(run_cli, tmp_path):
    urdf, sweeps = _ur5_sweeps(tmp_path, gain=1.03, offset=0.2)
    result = run_cli("check-joints", sweeps, "--urdf", urdf, "--out", tmp_path / "out", "--no-report",
                     "--tolerance-nm", "5", "--max-gain-error", "10")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    joints = {j["name"]: j for j in document["joints"]}
    assert set(joints) == {"shoulder_lift_joint", "elbow_joint", "wrist_1_joint"}
    for joint in joints.values():
        assert joint["gain"] == pytest.approx(1.03, abs=4 * joint["gain_std"] + 1e-6)
        assert joint["offset_nm"] == pytest.approx(0.2, abs=4 * joint["offset_std_nm"] + 1e-6)


def test_check_joints_joints_option_selects(run_cli, tmp_path):
    urdf, sweeps = _ur5_sweeps(tmp_path)
    result = run_cli("check-joints", sweeps, "--urdf", urdf, "--out", tmp_path / "out", "--no-report",
                     "--joints", "elbow_joint")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert [j["name"] for j in document["joints"]] == ["elbow_joint"]
    refused = run_cli("check-joints", sweeps, "--urdf", urdf, "--out", tmp_path / "out2", "--joints", "elbow")
    assert_refused(refused, "--joints", "elbow", "elbow_joint")


CONTINUOUS_URDF = """<?xml version="1.0"?>
<robot name="wheel_arm">
  <link name="base"/>
  <link name="a"><inertial><origin xyz="0.2 0 0.05"/><mass value="2.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="b"><inertial><origin xyz="0.1 0.02 0"/><mass value="0.7"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="turn" type="continuous"><parent link="base"/><child link="a"/><axis xyz="0 1 0"/></joint>
  <joint name="slide" type="prismatic"><parent link="a"/><child link="b"/><origin xyz="0.3 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-0.1" upper="0.2" effort="50" velocity="1"/></joint>
</robot>
"""


def test_continuous_and_prismatic_joints_against_a_closed_form(tmp_path):
    """G for a continuous joint about y carrying a slide along its x axis, by hand:
    with gravity -g z, G = -J^T (m g) (the torque or force that holds the posture):
    tau_turn = -g (m_a x_a(q) + m_b x_b(q)), x in the base frame; f_slide = -m_b g.axis."""
    urdf = tmp_path / "wheel_arm.urdf"
    urdf.write_text(CONTINUOUS_URDF)
    arm = load_robot(urdf=urdf)
    assert arm.joints == ("turn", "slide") and arm.unit("slide") == "m" and arm.unit("turn") == "deg"
    g = 9.81
    for angle_deg, slide in ((0.0, 0.0), (30.0, 0.1), (-120.0, -0.05), (200.0, 0.15)):
        q = np.radians(angle_deg)
        torque = arm.gravity_torques(arm.to_si([[angle_deg, slide]]))[0]
        c, s = np.cos(q), np.sin(q)
        # a rotation about y by q maps a point (x, y, z) of link a to (c x + s z, y, -s x + c z)
        def x_of(p):
            return c * p[0] + s * p[2]
        tau_turn = -g * (2.0 * x_of((0.2, 0, 0.05)) + 0.7 * x_of((0.3 + slide + 0.1, 0.02, 0)))
        force_slide = -0.7 * g * s  # gravity's component along the slide axis (c, 0, -s) is +0.7 g s
        np.testing.assert_allclose(torque, [tau_turn, force_slide], atol=1e-9)
