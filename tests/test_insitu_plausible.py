"""Results that cannot be confidently wrong (issue 22, items 1, 2 and 5): a mass missing
from the model is named, not absorbed into a matrix; an implausible matrix fails with
its reason; the validity probes are at the loads the sensor carries in service.

The arm logs are ROS 2 bags of a UR5 and a Panda written from known truth with the
`simulate payload` machinery (calib.synth.simulate_payload_log): the sensor's reading
is the URDF's links beyond it, plus a tool the URDF may not have, plus a bias and
white noise, through a sensor that may be miscalibrated."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import PANDA, UR5, example_robot, unwrapped

ORIGIN = 1_700_000_000_000_000_000
BIAS = np.array([1.5, -0.8, 3.2, 0.04, -0.06, 0.02])
# the UR5 as example-robot-data has it carries nothing beyond tool0: a 0.5 kg adapter is added
ADAPTER = """  <link name="adapter"><inertial><origin xyz="0.0 0.01 0.03" rpy="0 0 0"/><mass value="0.5"/>
    <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <joint name="adapter_joint" type="fixed"><parent link="tool0"/><child link="adapter"/>
    <origin xyz="0 0 0" rpy="0 0 0"/></joint>
</robot>"""
ROBOTS = {"ur5": (UR5, "tool0"), "panda": (PANDA, "panda_link8")}


def _urdf(tmp_path, robot: str):
    relative, frame = ROBOTS[robot]
    source = example_robot(relative)
    if robot != "ur5":
        return source, frame
    text = source.read_text()
    path = tmp_path / "ur5_with_adapter.urdf"
    path.write_text(text[: text.rindex("</robot>")] + ADAPTER)
    return path, frame


def _bag(tmp_path, robot: str, *, tool_kg: float, tool_com_m=(0.01, -0.02, 0.08), secondary=None, seed=0):
    """A bag of `robot` visiting 24 held postures with an unmodelled tool of `tool_kg`
    (0: none) on its sensor, read through a sensor whose wrench is `secondary`^-1 times
    the truth (None: a perfect sensor, so that the right secondary matrix is `secondary`)."""
    from calib.robot import load_ft_sensor
    from calib.sources.bag import write_bag
    from calib.synth import simulate_payload_log

    urdf, frame = _urdf(tmp_path, robot)
    sensor = load_ft_sensor(urdf=urdf, sensor=None, fixed_frame=None, sensor_frame=frame)
    log = simulate_payload_log(sensor, mass_kg=tool_kg, com_m=tool_com_m, bias=BIAS, n_poses=24, hold_s=2.0,
                               move_s=1.5, wrench_rate_hz=250.0, inertial_scale=0.0, seed=seed)
    wrench = log["wrench"] if secondary is None else log["wrench"] @ np.linalg.inv(secondary).T
    folder = tmp_path / f"{robot}-{tool_kg:g}-{seed}"
    bag = write_bag(folder / "bag", storage="mcap", frame_id=frame,
                    wrench_time_ns=ORIGIN + np.round(log["wrench_time_s"] * 1e9).astype(np.int64), wrench=wrench,
                    joint_names=list(sensor.joints),
                    joint_time_ns=ORIGIN + np.round(log["joint_time_s"] * 1e9).astype(np.int64),
                    position=sensor.to_si(log["q"]))
    return bag, urdf, frame, sensor


def _insitu(run_cli, bag, urdf, frame, out, *extra):
    result = run_cli("ft-insitu", "--bag", bag, "--urdf", urdf, "--sensor-frame", frame, "--out", out, "--no-report",
                     *extra)
    document = json.loads((out / "result.json").read_text()) if (out / "result.json").exists() else None
    return result, document


def _miscalibration(seed: int) -> np.ndarray:
    """A secondary matrix a real recalibration finds: diagonal within 8 % of one,
    couplings of a few per cent (forces from torques up to 0.3 N per N m)."""
    rng = np.random.default_rng(seed)
    matrix = np.eye(6) + rng.uniform(-0.03, 0.03, (6, 6))
    matrix[np.diag_indices(6)] = rng.uniform(0.92, 1.08, 6)
    matrix[:3, 3:] *= 10
    return matrix


@pytest.mark.parametrize("robot,tool_kg", [("ur5", 1.7), ("panda", 1.3)])
def test_an_unmodelled_tool_is_named_not_absorbed(run_cli, tmp_path, robot, tool_kg):
    """Issue 22: a perfect sensor and a tool the URDF does not have: not a PASS, the mass
    named within 5 % (and its centre of mass), the advice to add it; no file written."""
    bag, urdf, frame, _ = _bag(tmp_path, robot, tool_kg=tool_kg)
    result, document = _insitu(run_cli, bag, urdf, frame, tmp_path / "out")
    assert result.exit_code == 1, result.output
    found = document["unmodelled_mass"]
    assert found["flagged"] and found["mass_kg"] == pytest.approx(tool_kg, rel=0.05)
    assert np.allclose(found["com_m"], [0.01, -0.02, 0.08], atol=0.01)
    assert found["share_of_matrix_gain"] >= 0.8 and found["mass_z"] > 5
    verdict = unwrapped(result.stdout)
    assert "residual not explained by a mass missing from the model: NO" in verdict
    assert f"a mass of {found['mass_kg']:.3g} kg" in verdict and f"m in the {frame} frame" in verdict
    assert "add the tool to the URDF or to --payloads" in verdict
    assert not document["calibration_files"]


@pytest.mark.parametrize("robot,seed", [("ur5", 3), ("panda", 4)])
def test_a_miscalibrated_sensor_with_nothing_missing_is_recalibrated(run_cli, tmp_path, robot, seed):
    """The same robots with a genuinely miscalibrated sensor and no missing mass: the
    unmodelled-mass test does not fire, the change is plausible, the run passes and the
    new matrix is closer to the truth on the wrenches the log carries than the prior."""
    truth = _miscalibration(seed)
    bag, urdf, frame, sensor = _bag(tmp_path, robot, tool_kg=0.0, secondary=truth, seed=seed)
    result, document = _insitu(run_cli, bag, urdf, frame, tmp_path / "out")
    assert result.exit_code == 0, result.output
    found = document["unmodelled_mass"]
    assert found["tested"] and not found["flagged"] and found["share_of_matrix_gain"] < 0.8
    assert document["plausibility"]["plausible"]
    rng = np.random.default_rng(0)
    lower, upper = np.maximum(sensor.lower_rad, -np.pi), np.minimum(sensor.upper_rad, np.pi)
    q = rng.uniform(lower, upper, (200, len(sensor.joints)))  # other postures, within the limits
    carried = sensor.expected_wrench(q)
    readings = carried @ np.linalg.inv(truth).T
    new_error = np.abs(readings @ np.array(document["matrix"]).T - carried).max()
    prior_error = np.abs(readings - carried).max()
    assert new_error < 0.2 * prior_error


def test_a_perfect_model_and_sensor_is_not_flagged(run_cli, tmp_path):
    """Nothing missing, nothing to recalibrate: the best payload is noise (a few
    standard errors at most), the evaluation passes."""
    bag, urdf, frame, _ = _bag(tmp_path, "ur5", tool_kg=0.0, seed=5)
    result, document = _insitu(run_cli, bag, urdf, frame, tmp_path / "out", "--evaluate-only")
    assert result.exit_code == 0, result.output
    found = document["unmodelled_mass"]
    assert found["tested"] and not found["flagged"] and abs(found["mass_z"]) < 5
