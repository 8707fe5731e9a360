"""`calib payload`: the linear fit against closed forms and over seeds, refusals, the
mounting-rotation fit, the D-optimal plan, simulated UR5/Panda logs (CSV and both bag
storages) with moving stretches, and the ros2 ft_tools / kth force_torque_tools files."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import yaml

from helpers import PANDA, UR5, assert_refused, example_robot

from calib.errors import DataError
from calib.payload import fit_payload, fit_payload_with_rotation, predicted_wrench, rotation_matrix
from calib.payload_plan import information_matrix, plan_poses

TRUE = np.array([1.7, 1.7 * 0.01, 1.7 * -0.02, 1.7 * 0.09, 0.8, -1.5, 2.0, 0.05, -0.03, 0.01])  # [m, m c, f0, t0]
BIAS = [0.8, -1.5, 2.0, 0.05, -0.03, 0.01]


def _directions(k: int, rng) -> np.ndarray:
    g = rng.normal(size=(k, 3))
    return 9.81 * g / np.linalg.norm(g, axis=1)[:, None]


def test_noise_free_poses_give_the_parameters_exactly():
    g = _directions(8, np.random.default_rng(0))
    fit = fit_payload(g, predicted_wrench(TRUE, g))
    np.testing.assert_allclose(fit.params, TRUE, atol=1e-12)
    assert fit.mass_kg == pytest.approx(1.7)
    np.testing.assert_allclose(fit.com_m, [0.01, -0.02, 0.09], atol=1e-12)
    assert fit.force_rms_n < 1e-12 and fit.condition_number > 1


def test_standard_errors_cover_the_truth_over_seeds():
    """95 % intervals (1.96 sigma) should hold the truth about 94 % of the time (the
    t distribution with 3k - 4 or 3k - 6 degrees of freedom is a little wider)."""
    inside, total = 0, 0
    for seed in range(300):
        rng = np.random.default_rng(seed)
        g = _directions(10, rng)
        wrench = predicted_wrench(TRUE, g) + rng.normal(size=(10, 6)) * [0.2, 0.2, 0.2, 0.01, 0.01, 0.01]
        fit = fit_payload(g, wrench)
        std = np.sqrt(np.diag(fit.covariance))
        inside += int((np.abs(fit.params - TRUE) <= 1.96 * std).sum())
        total += 10
    assert 0.91 <= inside / total <= 0.97, inside / total


def test_too_few_coplanar_or_colinear_poses_are_refused_naming_what_is_missing():
    g = _directions(2, np.random.default_rng(1))
    with pytest.raises(DataError, match="2 static pose"):
        fit_payload(g, predicted_wrench(TRUE, g))
    angles = np.linspace(0, 2 * np.pi, 9)[:-1]  # gravity turning in the sensor's x-z plane only
    g = 9.81 * np.column_stack([np.cos(angles), np.zeros_like(angles), np.sin(angles)])
    with pytest.raises(DataError, match=r"one plane .*normal \(\+0\.000, [+-]1\.000, \+0\.000\)"):
        fit_payload(g, predicted_wrench(TRUE, g))
    g = np.array([[0, 0, -9.81]] * 5 + [[0, 0, 9.81]] * 2, dtype=float)
    with pytest.raises(DataError, match="one axis"):
        fit_payload(g, predicted_wrench(TRUE, g))


def test_mounting_rotation_is_recovered():
    rng = np.random.default_rng(2)
    g = _directions(15, rng)
    rotation = np.deg2rad([1.5, -2.0, 3.0])
    wrench = predicted_wrench(TRUE, g @ rotation_matrix(rotation)) + rng.normal(size=(15, 6)) * 1e-3
    plain = fit_payload(g, wrench)
    fit = fit_payload_with_rotation(g, wrench)
    np.testing.assert_allclose(fit.rotation_rad, rotation, atol=5 * fit.rotation_std_rad.max() + 1e-6)
    assert abs(fit.mass_kg - 1.7) < abs(plain.mass_kg - 1.7) + 1e-9
    assert fit.force_rms_n < 0.1 * plain.force_rms_n


def test_plan_beats_random_choices_and_predicts_the_spread():
    rng = np.random.default_rng(3)
    candidates = _directions(60, rng)
    plan = plan_poses(candidates, 8, noise_n=0.2, noise_nm=0.01)
    for _ in range(50):
        subset = rng.choice(60, 8, replace=False)
        sign, value = np.linalg.slogdet(information_matrix(candidates[subset], 0.2, 0.01))
        assert sign <= 0 or value <= plan.log_det + 1e-6
    g = candidates[plan.chosen]
    masses = []
    for seed in range(400):
        noise = np.random.default_rng(1000 + seed).normal(size=(8, 6)) * [0.2, 0.2, 0.2, 0.01, 0.01, 0.01]
        masses.append(fit_payload(g, predicted_wrench(TRUE, g) + noise).mass_kg)
    assert np.std(masses) == pytest.approx(plan.predicted_std[0], rel=0.12)


# --------------------------------------------------------------------------------------
# simulated robots, end to end


def _simulate(robot: str, frame: str, seed: int = 0, **kwargs):
    from calib.robot import load_ft_sensor
    from calib.synth import PayloadLogSpec, simulate_payload_log

    urdf = example_robot(robot)
    sensor = load_ft_sensor(urdf=urdf, sensor=None, fixed_frame=None, sensor_frame=frame)
    log = simulate_payload_log(sensor, PayloadLogSpec(mass_kg=1.7, com_m=[0.01, -0.02, 0.09], bias=BIAS, seed=seed, **kwargs))
    return urdf, sensor, log


def _csv(path, sensor, log):
    """One table: the joint rows and the wrench rows merged on time (NaN-free: the joint
    positions are written at the wrench stamps by the test's own linear interpolation)."""
    columns = {"time_s": log["wrench_time_s"]}
    for k, joint in enumerate(sensor.joints):
        columns[f"q_{joint}"] = np.interp(log["wrench_time_s"], log["joint_time_s"], log["q"][:, k])
    for k, axis in enumerate(["fx", "fy", "fz", "tx", "ty", "tz"]):
        columns[axis] = log["wrench"][:, k]
    pd.DataFrame(columns).to_csv(path, index=False)
    return path


def _check_truth(document, log, k: float = 4.0):
    truth = log["truth"]
    assert abs(document["mass_kg"] - truth["mass_kg"]) <= k * document["std"]["mass_kg"] + 1e-9
    for key in ("com_m", "force_bias_n", "torque_bias_nm"):
        np.testing.assert_array_less(np.abs(np.subtract(document[key], truth[key])),
                                     k * np.array(document["std"][key]) + 1e-9)


def test_ur5_csv_log_with_moving_stretches(run_cli, tmp_path):
    urdf, sensor, log = _simulate(UR5, "tool0")
    path = _csv(tmp_path / "log.csv", sensor, log)
    result = run_cli("payload", path, "--urdf", urdf, "--sensor-frame", "tool0", "--out", tmp_path / "out",
                     "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert document["n_poses"] == 12
    _check_truth(document, log)
    assert document["std"]["mass_kg"] < 0.01
    # every averaged stretch lies inside one of the simulation's holds (3 s every 5 s): no moving sample
    for pose in document["poses"]:
        hold = int(pose["start_s"] // 5.0)
        assert hold * 5.0 <= pose["start_s"] and pose["end_s"] <= hold * 5.0 + 3.0, pose
        assert pose["samples"] >= 0.9 * 500 * (3.0 - 0.25 - 0.2)


def test_panda_log_subtracts_the_hand_beyond_the_sensor(run_cli, tmp_path):
    urdf, sensor, log = _simulate(PANDA, "panda_link8", seed=1)
    assert sensor.total_mass_kg > 0.5  # the hand and fingers are in the URDF
    path = _csv(tmp_path / "log.csv", sensor, log)
    result = run_cli("payload", path, "--urdf", urdf, "--sensor-frame", "panda_link8", "--out", tmp_path / "out",
                     "--no-report")
    assert result.exit_code == 0, result.output
    _check_truth(json.loads((tmp_path / "out" / "result.json").read_text()), log)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
@pytest.mark.parametrize("robot, frame", [(UR5, "tool0"), (PANDA, "panda_link8")])
def test_bags_in_both_storages(run_cli, tmp_path, storage, robot, frame):
    from calib.sources.bag import BagSpec, write_bag

    urdf, sensor, log = _simulate(robot, frame, seed=2, hold_s=2.0, move_s=1.0)
    origin = 1_750_000_000_000_000_000
    bag = write_bag(tmp_path / "bag", BagSpec(storage=storage,
                    wrench_time_ns=origin + np.round(log["wrench_time_s"] * 1e9).astype(np.int64),
                    wrench=log["wrench"], joint_names=list(reversed(sensor.joints)),
                    joint_time_ns=origin + np.round(log["joint_time_s"] * 1e9).astype(np.int64),
                    position=sensor.to_si(log["q"])[:, ::-1]))  # rad (m for the fingers), in another order
    result = run_cli("payload", "--bag", bag, "--urdf", urdf, "--sensor-frame", frame, "--out", tmp_path / "out",
                     "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert document["n_poses"] == 12
    _check_truth(document, log)
    assert any(storage in i["name"] or i["name"].endswith(("db3", "mcap")) for i in document["inputs"])


def test_orientation_tables_without_a_urdf(run_cli, tmp_path):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(4)
    rotations = Rotation.random(10, random_state=5)
    gravity_s = rotations.inv().apply([0, 0, -9.81])
    wrench = predicted_wrench(TRUE, gravity_s) + rng.normal(size=(10, 6)) * np.array([0.05] * 3 + [0.002] * 3)
    frame = pd.DataFrame(rotations.as_quat(), columns=["qx", "qy", "qz", "qw"])
    frame[["fx", "fy", "fz", "tx", "ty", "tz"]] = wrench
    frame.to_csv(tmp_path / "q.csv", index=False)
    result = run_cli("payload", tmp_path / "q.csv", "--out", tmp_path / "out_q", "--no-report")
    assert result.exit_code == 0, result.output
    by_quaternion = json.loads((tmp_path / "out_q" / "result.json").read_text())
    table = pd.DataFrame(gravity_s, columns=["gx", "gy", "gz"])
    table[["fx", "fy", "fz", "tx", "ty", "tz"]] = wrench
    table.to_csv(tmp_path / "g.csv", index=False)
    result = run_cli("payload", tmp_path / "g.csv", "--out", tmp_path / "out_g", "--no-report")
    assert result.exit_code == 0, result.output
    by_gravity = json.loads((tmp_path / "out_g" / "result.json").read_text())
    assert by_quaternion["mass_kg"] == pytest.approx(by_gravity["mass_kg"], abs=1e-9)
    assert by_quaternion["mass_kg"] == pytest.approx(1.7, abs=4 * by_quaternion["std"]["mass_kg"])


def test_opposite_sign_driver_is_refused_then_read_with_flip_sign(run_cli, tmp_path):
    g = _directions(6, np.random.default_rng(6))
    frame = pd.DataFrame(g, columns=["gx", "gy", "gz"])
    frame[["fx", "fy", "fz", "tx", "ty", "tz"]] = -predicted_wrench(TRUE, g)
    frame.to_csv(tmp_path / "g.csv", index=False)
    assert_refused(run_cli("payload", tmp_path / "g.csv", "--out", tmp_path / "a"), "not positive", "--flip-sign")
    result = run_cli("payload", tmp_path / "g.csv", "--flip-sign", "--out", tmp_path / "b", "--no-report")
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "b" / "result.json").read_text())["mass_kg"] == pytest.approx(1.7)


def test_flip_sign_on_a_log_of_the_right_sign_is_refused_saying_to_remove_it(run_cli, tmp_path):
    """Readings of the right sign read negated give a negative mass: the advice is to
    remove --flip-sign, never to pass the option already given."""
    g = _directions(6, np.random.default_rng(6))
    frame = pd.DataFrame(g, columns=["gx", "gy", "gz"])
    frame[["fx", "fy", "fz", "tx", "ty", "tz"]] = predicted_wrench(TRUE, g)
    frame.to_csv(tmp_path / "g.csv", index=False)
    result = run_cli("payload", tmp_path / "g.csv", "--flip-sign", "--out", tmp_path / "a")
    assert_refused(result, "not positive", "remove --flip-sign")
    assert "pass --flip-sign" not in result.stderr
    assert not (tmp_path / "a").exists()


def test_coplanar_log_refused_on_the_command_line(run_cli, tmp_path):
    angles = np.linspace(0.2, 2.5, 6)
    g = 9.81 * np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    frame = pd.DataFrame(g, columns=["gx", "gy", "gz"])
    frame[["fx", "fy", "fz", "tx", "ty", "tz"]] = predicted_wrench(TRUE, g)
    frame.to_csv(tmp_path / "g.csv", index=False)
    assert_refused(run_cli("payload", tmp_path / "g.csv", "--out", tmp_path / "a"), "one plane", "normal")


def _ft_tools_load(path):
    """What ros2 ft_tools' FtParameters::from_yaml requires: mass >= 0 and three 3-vectors."""
    document = yaml.safe_load(path.read_text())
    assert float(document["mass"]) >= 0
    vectors = [np.array(document[key], dtype=float) for key in ("sensor_frame_to_com", "force_offset", "torque_offset")]
    assert all(v.shape == (3,) for v in vectors)
    return float(document["mass"]), *vectors


def _kth_load(path):
    """What kth force_torque_tools' gravity_compensation node requires: bias of 6,
    gripper_mass >= 0, the two frame ids and a gripper_com_pose of 6."""
    document = yaml.safe_load(path.read_text())
    bias = np.array(document["bias"], dtype=float)
    pose = np.array(document["gripper_com_pose"], dtype=float)
    assert bias.shape == (6,) and pose.shape == (6,) and float(document["gripper_mass"]) >= 0
    assert isinstance(document["gripper_com_frame_id"], str) and isinstance(document["gripper_com_child_frame_id"], str)
    return float(document["gripper_mass"]), pose[:3], bias


def test_parameter_files_read_back_and_compensate_the_weight(run_cli, tmp_path):
    urdf, sensor, log = _simulate(UR5, "tool0", seed=3)
    path = _csv(tmp_path / "log.csv", sensor, log)
    assert run_cli("payload", path, "--urdf", urdf, "--sensor-frame", "tool0", "--out", tmp_path / "out",
                   "--no-report").exit_code == 0
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    mass, com, force_offset, torque_offset = _ft_tools_load(tmp_path / "out" / "ft_tools_calibration.yaml")
    assert mass == document["mass_kg"] and com.tolist() == document["com_m"]  # exact read-back
    kth_mass, kth_com, kth_bias = _kth_load(tmp_path / "out" / "force_torque_tools_calibration.yaml")
    assert kth_mass == mass and kth_com.tolist() == com.tolist()
    assert kth_bias.tolist() == force_offset.tolist() + torque_offset.tolist()
    # both tools' compensation (reading - bias - weight) leaves only noise on the static poses
    poses = pd.read_csv(tmp_path / "out" / "poses.csv")
    g = poses[["gx", "gy", "gz"]].to_numpy()
    reading = poses[["fx", "fy", "fz", "tx", "ty", "tz"]].to_numpy()
    weight = mass * g
    compensated = reading - np.hstack([weight + force_offset, np.cross(com, weight) + torque_offset])
    assert np.abs(compensated[:, :3]).max() < 0.05 and np.abs(compensated[:, 3:]).max() < 0.005


def test_plan_on_the_command_line(run_cli, tmp_path):
    rng = np.random.default_rng(7)
    urdf = example_robot(UR5)
    frame = pd.DataFrame(rng.uniform(-180, 180, size=(40, 6)),
                         columns=[f"q_{j}" for j in ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                                                     "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")])
    frame.to_csv(tmp_path / "candidates.csv", index=False)
    result = run_cli("payload", "--plan", "6", "--candidates", tmp_path / "candidates.csv", "--urdf", urdf,
                     "--sensor-frame", "tool0", "--out", tmp_path / "plan")
    assert result.exit_code == 0, result.output
    assert "mass" in result.stdout and "kg" in result.stdout
    chosen = pd.read_csv(tmp_path / "plan" / "plan.csv")
    assert len(chosen) == 6 and chosen["candidate_row"].is_unique


def test_plan_names_each_missing_columns_unit(run_cli, tmp_path):
    """Panda's finger joints are prismatic: their columns are metres, not degrees (issue 24,
    item 15); with them given in metres the plan is made."""
    urdf = example_robot(PANDA)
    arm = [f"q_panda_joint{k}" for k in range(1, 8)]
    fingers = ["q_panda_finger_joint1", "q_panda_finger_joint2"]
    pd.DataFrame({"q_panda_joint1": [0.0]}).to_csv(tmp_path / "c.csv", index=False)
    assert_refused(run_cli("payload", "--plan", "6", "--candidates", tmp_path / "c.csv", "--urdf", urdf,
                           "--sensor-frame", "panda_hand", "--out", tmp_path / "p"),
                   f"missing column(s) {', '.join(arm[1:])} (degrees); {', '.join(fingers)} (metres, prismatic)")
    rng = np.random.default_rng(3)
    frame = pd.DataFrame(rng.uniform(-60, 60, size=(30, 7)), columns=arm)
    frame["q_panda_joint4"] = rng.uniform(-170, -10, size=30)
    frame["q_panda_joint6"] = rng.uniform(0, 200, size=30)
    for finger in fingers:
        frame[finger] = rng.uniform(0.0, 0.04, size=30)
    frame.to_csv(tmp_path / "candidates.csv", index=False)
    result = run_cli("payload", "--plan", "6", "--candidates", tmp_path / "candidates.csv", "--urdf", urdf,
                     "--sensor-frame", "panda_hand", "--out", tmp_path / "plan")
    assert result.exit_code == 0, result.output
    assert len(pd.read_csv(tmp_path / "plan" / "plan.csv")) == 6


def test_result_matches_its_schema_and_the_report_is_written(run_cli, tmp_path):
    import jsonschema

    from calib.resources import schema_path

    urdf, sensor, log = _simulate(UR5, "tool0", seed=5, n_poses=6)
    path = _csv(tmp_path / "log.csv", sensor, log)
    result = run_cli("payload", path, "--urdf", urdf, "--sensor-frame", "tool0", "--out", tmp_path / "out",
                     "--fit-rotation")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    schema = json.loads(schema_path("payload").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(document, schema, cls=jsonschema.Draft202012Validator)
    html = (tmp_path / "out" / "report.html").read_text()
    assert "Tool payload" in html and html.count("data:image/png;base64") == 2
    assert "log.csv" in html and "rotation" in html
    broken = dict(document, com_m=[0.0, 0.0])
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, schema, cls=jsonschema.Draft202012Validator)


@pytest.mark.parametrize("storage", ["mcap", "csv"])
def test_the_readme_flow_simulate_then_identify(run_cli, tmp_path, storage):
    urdf = example_robot(UR5)
    result = run_cli("simulate", "payload", "--urdf", urdf, "--sensor-frame", "tool0", "--storage", storage,
                     "--out", tmp_path / "sim")
    assert result.exit_code == 0, result.output
    source = ["--bag", tmp_path / "sim" / "bag"] if storage != "csv" else [tmp_path / "sim" / "log.csv"]
    result = run_cli("payload", *source, "--urdf", urdf, "--sensor-frame", "tool0", "--out", tmp_path / "tool",
                     "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "tool" / "result.json").read_text())
    truth = json.loads((tmp_path / "sim" / "truth.json").read_text())
    _check_truth(document, {"truth": truth})


def test_icub_dumper_log_the_forearm_subtracted(run_cli, tmp_path):
    """An iCub arm sensor's far side (forearm, hand) is in the URDF; a 0.5 kg load is not:
    payload finds the load and the board's offset from a yarpdatadumper log."""
    from helpers import arm_payload_dump

    offset = (3.0, -2.0, 5.0, 0.2, -0.1, 0.05)
    arm_payload_dump(tmp_path / "dump", offset)
    assert_refused(run_cli("payload", "--dumper", tmp_path / "dump", "--sensor", "r_arm_ft", "--out", tmp_path / "o"),
                   "--dumper needs the robot's model", "iCubGenova04")
    result = run_cli("payload", "--dumper", tmp_path / "dump", "--model", "iCubGenova04", "--sensor", "r_arm_ft",
                     "--fixed-frame", "root_link", "--out", tmp_path / "out", "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert document["n_poses"] >= 9 and document["parameters"]["model_mass_beyond_sensor_kg"] > 0.5
    _check_truth(document, {"truth": {"mass_kg": 0.5, "com_m": [0.01, 0.0, -0.05], "force_bias_n": list(offset[:3]),
                                      "torque_bias_nm": list(offset[3:])}})


def test_gravity_option_sets_another_gravity(run_cli, tmp_path):
    from scipy.spatial.transform import Rotation

    rotations = Rotation.random(8, random_state=12)
    moon = np.array([0.0, 0.0, -1.62])
    frame = pd.DataFrame(rotations.as_quat(), columns=["qx", "qy", "qz", "qw"])
    frame[["fx", "fy", "fz", "tx", "ty", "tz"]] = predicted_wrench(TRUE, rotations.inv().apply(moon))
    frame.to_csv(tmp_path / "q.csv", index=False)
    result = run_cli("payload", tmp_path / "q.csv", "--gravity", "0,0,-1.62", "--out", tmp_path / "moon", "--no-report")
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "moon" / "result.json").read_text())["mass_kg"] == pytest.approx(1.7, abs=1e-9)
    earth = run_cli("payload", tmp_path / "q.csv", "--out", tmp_path / "earth", "--no-report")
    assert earth.exit_code == 0, earth.output
    assert json.loads((tmp_path / "earth" / "result.json").read_text())["mass_kg"] == pytest.approx(1.7 * 1.62 / 9.81)


def test_joint_stream_gap_ends_a_stretch_and_stale_wrench_samples_are_dropped(run_cli, tmp_path):
    from calib.sources.bag import BagSpec, write_bag

    urdf, sensor, log = _simulate(UR5, "tool0", seed=13, hold_s=4.0, move_s=1.0, n_poses=8)
    origin = 1_750_000_000_000_000_000
    joint_t, q = log["joint_time_s"], log["q"]
    gap = (joint_t > 1.5) & (joint_t < 2.0)  # half a second missing inside the first hold (0 .. 4 s)
    wrench = log["wrench"].copy()
    stale = (log["wrench_time_s"] > 11.0) & (log["wrench_time_s"] < 11.5)  # a frozen driver in the third hold
    wrench[stale] = wrench[np.flatnonzero(stale)[0] - 1]
    bag = write_bag(tmp_path / "bag", BagSpec(storage="mcap",
                    wrench_time_ns=origin + np.round(log["wrench_time_s"] * 1e9).astype(np.int64), wrench=wrench,
                    joint_names=list(sensor.joints),
                    joint_time_ns=origin + np.round(joint_t[~gap] * 1e9).astype(np.int64),
                    position=np.deg2rad(q[~gap])))
    result = run_cli("payload", "--bag", bag, "--urdf", urdf, "--sensor-frame", "tool0", "--out", tmp_path / "out",
                     "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert document["dropped"]["stale wrench samples"] == int(stale.sum())
    first_hold = [p for p in document["poses"] if p["end_s"] < 4.0]
    # the gap splits the first hold in two poses, neither covering it; the second settles after it
    assert len(first_hold) == 2 and first_hold[0]["end_s"] < 1.5 and first_hold[1]["start_s"] >= 2.0 + 0.25 - 0.01
    _check_truth(document, log)


def test_a_pose_with_a_contact_fails_the_residual_check(run_cli, tmp_path):
    g = _directions(10, np.random.default_rng(14))
    wrench = predicted_wrench(TRUE, g)
    wrench[4, :3] += [15.0, 0.0, -10.0]  # something pushed on the tool in pose 5
    frame = pd.DataFrame(g, columns=["gx", "gy", "gz"])
    frame[["fx", "fy", "fz", "tx", "ty", "tz"]] = wrench
    frame.to_csv(tmp_path / "g.csv", index=False)
    result = run_cli("payload", tmp_path / "g.csv", "--out", tmp_path / "out", "--no-report")
    assert result.exit_code == 1, result.output
    assert "FAIL" in result.stdout and "force residual RMS" in result.stdout
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    worst = max(document["poses"], key=lambda p: p["residual_force_n"])
    assert worst["pose"] == 5 and not document["pass"]
    # a failed check withholds the consumer files (issue 24 item 21), this one as any other
    assert not (tmp_path / "out" / "ft_tools_calibration.yaml").exists()
    assert "ft_tools_calibration.yaml not written: a check failed" in result.stdout


def test_a_log_merging_two_streams_on_their_own_stamps(run_cli, tmp_path):
    """Joint rows and wrench rows interleaved by time, the other stream's cells empty."""
    urdf, sensor, log = _simulate(UR5, "tool0", seed=15)
    joints = pd.DataFrame(log["q"], columns=[f"q_{j}" for j in sensor.joints])
    joints.insert(0, "time_s", log["joint_time_s"])
    wrench = pd.DataFrame(log["wrench"], columns=["fx", "fy", "fz", "tx", "ty", "tz"])
    wrench.insert(0, "time_s", log["wrench_time_s"])
    merged = pd.concat([joints, wrench]).sort_values("time_s", kind="stable")
    merged.to_csv(tmp_path / "merged.csv", index=False)
    assert merged.isna().any(axis=None)
    result = run_cli("payload", tmp_path / "merged.csv", "--urdf", urdf, "--sensor-frame", "tool0", "--out",
                     tmp_path / "out", "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert document["n_poses"] == 12
    _check_truth(document, log)
    half = merged.copy()
    half.iloc[7, 2] = np.nan  # one joint cell missing in a joint row
    half.to_csv(tmp_path / "half.csv", index=False)
    assert_refused(run_cli("payload", tmp_path / "half.csv", "--urdf", urdf, "--sensor-frame", "tool0", "--out",
                           tmp_path / "out2"), "row 8", "missing value")


def test_a_humanoid_wrist_sensor_talos(run_cli, tmp_path):
    from helpers import TALOS

    urdf, sensor, log = _simulate(TALOS, "wrist_left_ft_link", seed=16)
    assert sensor.total_mass_kg > 0.5  # the gripper beyond the sensor is the URDF's
    path = _csv(tmp_path / "log.csv", sensor, log)
    result = run_cli("payload", path, "--urdf", urdf, "--sensor-frame", "wrist_left_ft_link", "--out",
                     tmp_path / "out", "--no-report")
    assert result.exit_code == 0, result.output
    _check_truth(json.loads((tmp_path / "out" / "result.json").read_text()), log)


def test_user_text_is_escaped_in_the_report(run_cli, tmp_path):
    g = _directions(6, np.random.default_rng(17))
    frame = pd.DataFrame(g, columns=["gx", "gy", "gz"])
    frame[["fx", "fy", "fz", "tx", "ty", "tz"]] = predicted_wrench(TRUE, g)
    path = tmp_path / "<script>poses&.csv"
    frame.to_csv(path, index=False)
    result = run_cli("payload", path, "--out", tmp_path / "out")
    assert result.exit_code == 0, result.output
    html = (tmp_path / "out" / "report.html").read_text()
    assert "&lt;script&gt;poses&amp;.csv" in html and "<script>poses" not in html


def test_the_console_script_as_the_readme_runs_it(tmp_path):
    """The installed `calib` (console entry and all) on the README's 'Your robot' flow."""
    from helpers import run_console_script

    urdf = example_robot(UR5)
    done = run_console_script("simulate", "payload", "--urdf", urdf, "--sensor-frame", "tool0", "--out", "sim",
                              cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    done = run_console_script("payload", "--bag", "sim/bag", "--urdf", urdf, "--sensor-frame", "tool0", "--out",
                              "tool", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert {p.name for p in (tmp_path / "tool").iterdir()} >= {
        "result.json", "ft_tools_calibration.yaml", "force_torque_tools_calibration.yaml", "report.html",
        "payload_residuals.png", "payload_sphere.png", "poses.csv"}
    assert "PASS" in done.stdout
