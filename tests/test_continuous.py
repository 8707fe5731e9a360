"""A URDF joint of type `continuous` (an angle without limits: the last wrist joint of many
arms) in every model and command: a UR5 whose wrist_3_joint is continuous, against the
same UR5 with the joint revolute and against Pinocchio's own kinematics."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from helpers import UR5, example_robot

from calib.robot import load_ft_sensor, load_robot
from calib.robot.kinematics import batch_joint_placements


@pytest.fixture(scope="module")
def continuous_ur5(tmp_path_factory):
    text = example_robot(UR5).read_text()
    marker = '<joint name="wrist_3_joint" type="revolute">'
    assert marker in text
    path = tmp_path_factory.mktemp("urdf") / "ur5_continuous.urdf"
    path.write_text(text.replace(marker, '<joint name="wrist_3_joint" type="continuous">'))
    return path


def test_the_continuous_wrist_reads_as_the_revolute_one(continuous_ur5):
    """The same postures give the same expected wrench and gravity in the sensor frame; an
    angle past +-360 deg is the angle modulo a turn."""
    plain = load_ft_sensor(urdf=example_robot(UR5), sensor=None, fixed_frame=None, sensor_frame="tool0")
    turning = load_ft_sensor(urdf=continuous_ur5, sensor=None, fixed_frame=None, sensor_frame="tool0")
    assert turning.joints == plain.joints and turning.kinds[-1] == "continuous"
    assert turning.model.nq == plain.model.nq + 1 and np.isinf(turning.upper_rad[-1])
    rng = np.random.default_rng(3)
    q = rng.uniform(-np.pi, np.pi, (50, len(plain.joints)))
    payload = plain.point_mass_in_sensor_frame(1.5, [0.01, 0.0, 0.05])
    expected = plain.expected_wrench(q, [[payload]] * len(q))
    turned = q.copy()
    turned[:, -1] += 2 * np.pi * rng.integers(-3, 4, len(q))
    got = turning.expected_wrench(turned, [[turning.point_mass_in_sensor_frame(1.5, [0.01, 0.0, 0.05])]] * len(q))
    np.testing.assert_allclose(got, expected, atol=1e-9)
    np.testing.assert_allclose(turning.gravity_in_sensor(turned), plain.gravity_in_sensor(q), atol=1e-12)


def test_batch_kinematics_of_a_continuous_joint_agree_with_pinocchio(continuous_ur5):
    import pinocchio as pin

    robot = load_robot(urdf=continuous_ur5)
    assert robot.kinds[-1] == "continuous"
    q = np.random.default_rng(4).uniform(-3, 3, (5, len(robot.joints)))
    rotations, translations = batch_joint_placements(robot, q)
    data = robot.model.createData()
    for k, configuration in enumerate(robot.configuration(q)):
        pin.forwardKinematics(robot.model, data, configuration)
        for j in range(1, robot.model.njoints):
            np.testing.assert_allclose(rotations[k, j], data.oMi[j].rotation, atol=1e-12)
            np.testing.assert_allclose(translations[k, j], data.oMi[j].translation, atol=1e-12)


@pytest.mark.parametrize("storage", ["mcap", "csv"])
def test_simulate_payload_then_payload_on_a_continuous_wrist(run_cli, tmp_path, continuous_ur5, storage):
    result = run_cli("simulate", "payload", "--urdf", continuous_ur5, "--sensor-frame", "tool0", "--storage", storage,
                     "--out", tmp_path / "sim")
    assert result.exit_code == 0, result.output
    source = ["--bag", tmp_path / "sim" / "bag"] if storage != "csv" else [tmp_path / "sim" / "log.csv"]
    result = run_cli("payload", *source, "--urdf", continuous_ur5, "--sensor-frame", "tool0", "--out",
                     tmp_path / "tool", "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "tool" / "result.json").read_text())
    truth = json.loads((tmp_path / "sim" / "truth.json").read_text())
    assert abs(document["mass_kg"] - truth["mass_kg"]) <= 4 * document["std"]["mass_kg"]
    for key in ("com_m", "force_bias_n", "torque_bias_nm"):
        np.testing.assert_array_less(np.abs(np.subtract(document[key], truth[key])), 4 * np.array(document["std"][key]))


def test_ft_insitu_on_a_continuous_wrist_past_a_full_turn(run_cli, tmp_path, continuous_ur5):
    """The wrist turns through +-500 deg: no sample is past a limit, and the prior (the
    identity, the log generated without error) passes --evaluate-only."""
    sensor = load_ft_sensor(urdf=continuous_ur5, sensor=None, fixed_frame=None, sensor_frame="tool0")
    rng = np.random.default_rng(5)
    q_deg = rng.uniform(-170, 170, size=(400, len(sensor.joints)))
    q_deg[:, -1] = np.linspace(-500, 500, len(q_deg))
    payload = sensor.point_mass_in_sensor_frame(2.0, [0.0, 0.01, 0.06])
    wrench = sensor.expected_wrench(np.deg2rad(q_deg), [[payload]] * len(q_deg)) + [1.0, -2.0, 0.5, 0.1, 0.0, -0.05]
    wrench += rng.normal(0, 0.01, wrench.shape)
    frame = pd.DataFrame(q_deg, columns=[f"q_{j}" for j in sensor.joints])
    frame[["fx", "fy", "fz", "tx", "ty", "tz"]] = wrench
    frame["time_s"] = np.arange(len(frame)) * 0.01
    frame["payload"] = "gripper"
    frame.to_csv(tmp_path / "log.csv", index=False)
    (tmp_path / "payloads.yaml").write_text("gripper: {mass_kg: 2.0, frame: tool0, com_m: [0.0, 0.01, 0.06]}\n")
    result = run_cli("ft-insitu", tmp_path / "log.csv", "--urdf", continuous_ur5, "--sensor-frame", "tool0",
                     "--payloads", tmp_path / "payloads.yaml", "--evaluate-only", "--out", tmp_path / "out",
                     "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert document["pass"]
    assert document["joints_out_of_range"] == []
