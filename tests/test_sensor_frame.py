"""FT sensors declared by a frame (--sensor-frame) on plain URDFs: against Pinocchio's
joint wrenches, against the same sensor declared by an iDynTree <sensor> tag, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import TALOS, UR5, example_robot

from calib.robot import load_ft_sensor, require_carried_load
from calib.errors import DataError, OptionError


def _rnea_joint_wrench(urdf, joint: str, values: dict[str, float]) -> np.ndarray:
    """Static wrench that the subtree beyond `joint` exerts on its parent, in the joint's
    (child) frame: minus the spatial force Pinocchio's RNEA transmits through the joint."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    q = pin.neutral(model)
    for name, value in values.items():
        q[model.idx_qs[model.getJointId(name)]] = value
    pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv))
    force = data.f[model.getJointId(joint)]
    return -np.concatenate([force.linear, force.angular])


def test_frame_below_a_revolute_joint_agrees_with_pinocchio_rnea():
    urdf = example_robot(UR5)
    sensor = load_ft_sensor(urdf=urdf, sensor=None, fixed_frame=None, sensor_frame="wrist_3_link")
    assert sensor.free_side == "child" and sensor.total_mass_kg > 0
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, size=(15, len(sensor.joints)))
    expected = sensor.expected_wrench(q)
    for k in range(len(q)):
        reference = _rnea_joint_wrench(urdf, "wrist_3_joint", dict(zip(sensor.joints, q[k])))
        assert np.abs(expected[k] - reference).max() < 1e-9
    assert np.abs(expected).max() > 0.5


def test_tool_frame_with_a_payload_reads_its_weight():
    urdf = example_robot(UR5)
    sensor = load_ft_sensor(urdf=urdf, sensor=None, fixed_frame=None, sensor_frame="tool0")
    assert sensor.total_mass_kg == 0  # nothing beyond the flange in the URDF
    payload = sensor.point_mass_in_sensor_frame(1.5, [0.01, -0.02, 0.08])
    rng = np.random.default_rng(1)
    q = rng.uniform(-np.pi, np.pi, size=(10, len(sensor.joints)))
    wrench = sensor.expected_wrench(q, [[payload]] * len(q))
    g = sensor.gravity_in_sensor(q)
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 9.81, atol=1e-12)
    np.testing.assert_allclose(wrench[:, :3], 1.5 * g, atol=1e-12)
    np.testing.assert_allclose(wrench[:, 3:], np.cross([0.01, -0.02, 0.08], 1.5 * g), atol=1e-12)
    with pytest.raises(DataError, match="carries no mass"):
        require_carried_load(sensor, {"none": []})
    require_carried_load(sensor, {"none": [], "tool": [payload]})


def test_talos_wrist_frame_equals_the_same_sensor_declared_by_an_idyntree_tag(tmp_path):
    urdf = example_robot(TALOS)
    text = urdf.read_text()
    tag = ('<sensor name="left_wrist_ft" type="force_torque"><parent joint="wrist_left_ft_joint"/>'
           '<force_torque><frame>child</frame><measure_direction>child_to_parent</measure_direction>'
           '</force_torque></sensor>')
    tagged = tmp_path / "talos_tagged.urdf"
    tagged.write_text(text.replace("</robot>", tag + "</robot>"))
    by_frame = load_ft_sensor(urdf=urdf, sensor=None, fixed_frame="base_link", sensor_frame="wrist_left_ft_link")
    by_tag = load_ft_sensor(urdf=tagged, sensor="left_wrist_ft", fixed_frame="base_link")
    assert by_frame.joints == by_tag.joints
    rng = np.random.default_rng(2)
    q = rng.uniform(by_frame.lower_rad, by_frame.upper_rad, size=(10, len(by_frame.joints)))
    np.testing.assert_allclose(by_frame.expected_wrench(q), by_tag.expected_wrench(q), atol=1e-12)
    assert by_frame.total_mass_kg > 0.5  # the gripper


def test_unknown_or_root_frame_refused():
    urdf = example_robot(UR5)
    with pytest.raises(OptionError, match="neither a link nor a joint"):
        load_ft_sensor(urdf=urdf, sensor=None, fixed_frame=None, sensor_frame="flange_x")
    with pytest.raises(OptionError, match="root link"):
        load_ft_sensor(urdf=urdf, sensor=None, fixed_frame=None, sensor_frame="world")


def test_prismatic_fingers_beyond_the_panda_wrist_agree_with_pinocchio_rnea():
    from helpers import PANDA

    urdf = example_robot(PANDA)
    sensor = load_ft_sensor(urdf=urdf, sensor=None, fixed_frame=None, sensor_frame="panda_link7")
    assert "panda_finger_joint1" in sensor.joints
    rng = np.random.default_rng(4)
    q = rng.uniform(sensor.lower_rad, sensor.upper_rad, size=(10, len(sensor.joints)))
    expected = sensor.expected_wrench(q)
    for k in range(len(q)):
        reference = _rnea_joint_wrench(urdf, "panda_joint7", dict(zip(sensor.joints, q[k])))
        assert np.abs(expected[k] - reference).max() < 1e-9
    given = np.asfortranarray(rng.uniform(-200, 200, size=(5, len(sensor.joints))))
    si = sensor.to_si(given)
    # angles as np.deg2rad makes them, to the bit; the fingers' metres as given; the input untouched
    assert np.array_equal(si[:, :-2], np.deg2rad(given[:, :-2])) and np.array_equal(si[:, -2:], given[:, -2:])
    assert sensor.to_si(given[0]).tolist() == si[0].tolist() and not np.shares_memory(si, given)


def _ur5_wrench_log(tmp_path, with_payload: bool):
    urdf = example_robot(UR5)
    sensor = load_ft_sensor(urdf=urdf, sensor=None, fixed_frame=None, sensor_frame="tool0")
    rng = np.random.default_rng(5)
    q_deg = rng.uniform(-170, 170, size=(400, len(sensor.joints)))
    payload = sensor.point_mass_in_sensor_frame(2.0, [0.0, 0.01, 0.06])
    wrench = sensor.expected_wrench(np.deg2rad(q_deg), [[payload]] * len(q_deg)) + [1.0, -2.0, 0.5, 0.1, 0.0, -0.05]
    wrench += rng.normal(0, 0.01, wrench.shape)
    import pandas as pd

    frame = pd.DataFrame(q_deg, columns=[f"q_{j}" for j in sensor.joints])
    frame[["fx", "fy", "fz", "tx", "ty", "tz"]] = wrench
    frame["time_s"] = np.arange(len(frame)) * 0.01
    if with_payload:
        frame["payload"] = "gripper"
    frame.to_csv(tmp_path / "log.csv", index=False)
    (tmp_path / "payloads.yaml").write_text("gripper: {mass_kg: 2.0, frame: tool0, com_m: [0.0, 0.01, 0.06]}\n")
    return urdf


def test_ft_insitu_on_a_plain_urdf_with_a_sensor_frame(run_cli, tmp_path):
    import json

    from helpers import assert_refused

    urdf = _ur5_wrench_log(tmp_path, with_payload=True)
    result = run_cli("ft-insitu", tmp_path / "log.csv", "--urdf", urdf, "--sensor-frame", "tool0",
                     "--payloads", tmp_path / "payloads.yaml", "--evaluate-only", "--out", tmp_path / "out",
                     "--no-report")
    assert result.exit_code == 0, result.output
    assert "RuntimeWarning" not in result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert document["pass"]
    refused = run_cli("ft-insitu", tmp_path / "log.csv", "--urdf", urdf, "--sensor-frame", "tool0", "--out",
                      tmp_path / "out2")
    assert_refused(refused, "tool0", "carries no mass", "--payloads")
