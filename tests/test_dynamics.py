"""Gravity torques: Pinocchio against iDynTree and against a closed form; the coupling."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from calib.robot.icub import PULLEY_RATIO, shoulder_coupling
from calib.robot import load_robot
from calib.robot.icub import ARM_JOINTS, model_path


@pytest.fixture(scope="module")
def arm():
    return load_robot("iCubGenova04", side="right")


@functools.lru_cache(maxsize=None)
def _idyntree(urdf: str):
    import idyntree.bindings as idt

    loader = idt.ModelLoader()
    assert loader.loadModelFromFile(urdf)
    model = loader.model().copy()
    kin_dyn = idt.KinDynComputations()
    assert kin_dyn.loadRobotModel(model)
    return model, kin_dyn


def _idyntree_gravity(urdf: str, joint_values: dict[str, float]) -> dict[str, float]:
    """Generalized gravity torques of the full URDF by iDynTree, base fixed at identity."""
    import idyntree.bindings as idt

    model, kin_dyn = _idyntree(urdf)
    n = model.getNrOfDOFs()
    names = [model.getJointName(k) for k in range(n)]
    q = np.array([joint_values.get(name, 0.0) for name in names])
    kin_dyn.setRobotState(np.eye(4), q, np.zeros(6), np.zeros(n), np.array([0.0, 0.0, -9.81]))
    torques = idt.FreeFloatingGeneralizedTorques(model)
    assert kin_dyn.generalizedGravityForces(torques)
    values = torques.jointTorques().toNumPy()
    return dict(zip(names, values))


@pytest.mark.parametrize("side", ["right", "left"])
def test_gravity_agrees_with_idyntree_at_100_random_postures(side):
    arm = load_robot("iCubGenova04", side=side)
    rng = np.random.default_rng(42)
    q = rng.uniform(arm.lower_rad, arm.upper_rad, size=(100, len(arm.joints)))
    torque = arm.gravity_torques(q)
    worst = 0.0
    for k in range(100):
        reference = _idyntree_gravity(str(arm.urdf), {arm.full_name(j): q[k, i] for i, j in enumerate(arm.joints)})
        expected = np.array([reference[arm.full_name(j)] for j in arm.joints])
        worst = max(worst, float(np.abs(torque[k] - expected).max()))
    assert worst < 1e-9, worst
    assert np.abs(torque).max() > 1.0  # the comparison is not between zeros


TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="upper"><inertial><origin xyz="{c1} 0 0"/><mass value="{m1}"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="roll_link"/>
  <link name="yaw_link"/>
  <link name="fore"><inertial><origin xyz="{c2} 0 0"/><mass value="{m2}"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>
  <joint name="r_shoulder_pitch" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="50" velocity="5"/></joint>
  <joint name="r_shoulder_roll" type="revolute"><parent link="upper"/><child link="roll_link"/>
    <axis xyz="1 0 0"/><limit lower="-3" upper="3" effort="50" velocity="5"/></joint>
  <joint name="r_shoulder_yaw" type="revolute"><parent link="roll_link"/><child link="yaw_link"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="50" velocity="5"/></joint>
  <joint name="r_elbow" type="revolute"><parent link="yaw_link"/><child link="fore"/>
    <origin xyz="{l1} 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="50" velocity="5"/></joint>
</robot>
"""


def test_two_link_arm_matches_the_closed_form(tmp_path):
    """Planar two-link arm about y, gravity -z: V = g sum m_i z_i and G = dV/dq with
    z_1 = -c1 sin q1, z_2 = -(l1 sin q1 + c2 sin(q1 + q2))."""
    m1, c1, m2, c2, l1, g = 1.15, 0.075, 1.25, 0.065, 0.15, 9.81
    path = tmp_path / "two_link.urdf"
    path.write_text(TWO_LINK_URDF.format(m1=m1, c1=c1, m2=m2, c2=c2, l1=l1))
    arm = load_robot(urdf=path)
    assert arm.joints == ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")
    rng = np.random.default_rng(1)
    q1, q2 = rng.uniform(-3, 3, 50), rng.uniform(-3, 3, 50)
    q = np.column_stack([q1, np.zeros(50), np.zeros(50), q2])
    torque = arm.gravity_torques(q)
    g1 = -g * (m1 * c1 * np.cos(q1) + m2 * (l1 * np.cos(q1) + c2 * np.cos(q1 + q2)))
    g2 = -g * m2 * c2 * np.cos(q1 + q2)
    np.testing.assert_allclose(torque[:, 0], g1, atol=1e-12)
    np.testing.assert_allclose(torque[:, 3], g2, atol=1e-12)
    # Gravity along x instead: the same arm, rotated; here z is horizontal so roll sees nothing.
    sideways = load_robot(urdf=path, gravity=(0.0, 0.0, 0.0))
    np.testing.assert_allclose(sideways.gravity_torques(q), 0.0, atol=1e-15)


def test_payload_adds_its_weight_torque(tmp_path):
    m1, c1, m2, c2, l1 = 1.0, 0.1, 1.0, 0.1, 0.2
    path = tmp_path / "two_link.urdf"
    path.write_text(TWO_LINK_URDF.format(m1=m1, c1=c1, m2=m2, c2=c2, l1=l1))
    bare = load_robot(urdf=path)
    loaded = load_robot(urdf=path, payloads=[("elbow", 0.5, (0.3, 0.0, 0.0))])
    q = np.array([[0.0, 0.0, 0.0, 0.0]])  # horizontal arm
    extra = loaded.gravity_torques(q) - bare.gravity_torques(q)
    np.testing.assert_allclose(extra[0, [0, 3]], [-9.81 * 0.5 * (0.2 + 0.3), -9.81 * 0.5 * 0.3], atol=1e-12)


def test_models_are_found_by_name_and_limits_are_read(arm):
    assert model_path("iCubGenova04").is_file()
    assert arm.joints == ARM_JOINTS
    assert np.all(arm.lower_rad < arm.upper_rad)


def test_coupling_identities():
    coupling = shoulder_coupling()
    r = PULLEY_RATIO
    np.testing.assert_allclose(coupling.T_transpose @ coupling.T_inverse_transpose, np.eye(3), atol=1e-14)
    # Computed, it is the closed form of docs/procedures.md (shoulder coupling) ...
    np.testing.assert_allclose(coupling.T_inverse_transpose, [[1, 1, 0], [0, r, r], [0, 0, -r]], atol=1e-14)
    # ... and not the thesis's printed equation 3.16 (second row with the opposite sign).
    printed = np.array([[1, 1, 0], [0, -r, -r], [0, 0, -r]])
    assert not np.allclose(coupling.T_transpose @ printed, np.eye(3))
    rng = np.random.default_rng(0)
    for _ in range(100):
        theta_dot, xi = rng.standard_normal(3), rng.standard_normal(3)
        phi_dot = coupling.motor_angles(theta_dot)
        tau = coupling.joint_torques(xi)
        assert np.dot(xi, phi_dot) == pytest.approx(np.dot(tau, theta_dot), abs=1e-12)  # virtual work
        np.testing.assert_allclose(coupling.motor_torques(tau), xi, atol=1e-12)
        theta = rng.standard_normal(3)
        np.testing.assert_allclose(coupling.joint_angles(coupling.motor_angles(theta)), theta, atol=1e-12)
        phi = coupling.motor_angles(theta)
        assert r * (phi[1] - phi[2]) == pytest.approx(theta[2], abs=1e-12)  # yaw from the encoders


def test_shoulder_coupling_command(run_cli):
    import json

    result = run_cli("shoulder-coupling", "--json")
    assert result.exit_code == 0
    document = json.loads(result.stdout)
    np.testing.assert_allclose(document["T_inverse_transpose"][1], [0, PULLEY_RATIO, PULLEY_RATIO])
    text = run_cli("shoulder-coupling")
    assert text.exit_code == 0 and "T^-T" in text.stdout and "-0.0" not in text.stdout
    from helpers import assert_refused

    assert_refused(run_cli("shoulder-coupling", "--r", "0"), "--r")
