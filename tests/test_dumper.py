"""In-situ calibration from yarpdatadumper logs: any FT sensor with any fixed frame
(against iDynTree), the dumper format (real sample lines, two clocks, gaps, stale runs),
the wholeBodyDynamics secondary calibration, and check-joints from static segments."""

from __future__ import annotations

import html
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from helpers import DUMPER_SAMPLE, assert_refused

ROBOTS = ("iCubGenova02", "iCubGenova04")
FIXED_FRAMES = ("root_link", "l_sole", "r_sole")


def _idyntree_expected(urdf: str, fixed: str, q_by_name: list[dict[str, float]]) -> list[dict[str, np.ndarray]]:
    """iDynTree's computeExpectedFTSensorsMeasurements with a full-wrench contact at `fixed`."""
    import idyntree.bindings as idt

    estimator = idt.ExtWrenchesAndJointTorquesEstimator()
    assert estimator.loadModelAndSensorsFromFile(urdf)
    model, sensors = estimator.model(), estimator.sensors()
    names = [model.getJointName(i) for i in range(model.getNrOfDOFs())]
    frame = model.getFrameIndex(fixed)
    gravity = idt.Vector3()
    gravity.setVal(2, -9.81)
    out = []
    for posture in q_by_name:
        q = idt.JointPosDoubleArray(model)
        for i, name in enumerate(names):
            q.setVal(i, posture.get(name, 0.0))
        dq, ddq = idt.JointDOFsDoubleArray(model), idt.JointDOFsDoubleArray(model)
        dq.zero()
        ddq.zero()
        assert estimator.updateKinematicsFromFixedBase(q, dq, ddq, frame, gravity)
        unknowns = idt.LinkUnknownWrenchContacts(model)
        unknowns.clear()
        unknowns.addNewContactInFrame(model, frame, idt.UnknownWrenchContact(idt.FULL_WRENCH, idt.Position.Zero()))
        measurements = idt.SensorsMeasurements(sensors)
        assert estimator.computeExpectedFTSensorsMeasurements(unknowns, measurements, idt.LinkContactWrenches(model),
                                                              idt.JointDOFsDoubleArray(model))
        found = {}
        for k in range(sensors.getNrOfSensors(idt.SIX_AXIS_FORCE_TORQUE)):
            wrench = idt.Wrench()
            measurements.getMeasurement(idt.SIX_AXIS_FORCE_TORQUE, k, wrench)
            found[sensors.getSixAxisForceTorqueSensor(k).getName()] = wrench.toNumPy()
        out.append(found)
    return out


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("fixed", FIXED_FRAMES)
def test_every_ft_sensor_agrees_with_idyntree(robot, fixed):
    from calib.robot import load_ft_sensor
    from calib.robot.urdf import ft_sensor_names

    sensors = ft_sensor_names(robot)
    assert set(sensors) == {"l_arm_ft", "r_arm_ft", "l_leg_ft", "r_leg_ft", "l_foot_ft", "r_foot_ft"}
    models = {name: load_ft_sensor(robot, sensor=name, fixed_frame=fixed) for name in sensors}
    rng = np.random.default_rng(len(robot) + len(fixed))
    every_joint = sorted({j for m in models.values() for j in m.joints})
    limits = {}
    for m in models.values():
        for j, lo, hi in zip(m.joints, m.lower_rad, m.upper_rad):
            limits[j] = (lo, hi)
    postures = [{j: rng.uniform(*limits[j]) for j in every_joint} for _ in range(20)]
    reference = _idyntree_expected(str(next(iter(models.values())).urdf), fixed, postures)
    for name, model in models.items():
        q = np.array([[posture[j] for j in model.joints] for posture in postures])
        ours = model.expected_wrench(q)
        theirs = np.array([r[name] for r in reference])
        np.testing.assert_allclose(ours, theirs, atol=1e-9, rtol=0)
    # which joints each measurement needs (docs/procedures.md, in-situ): standing on l_sole, the free right leg's sensors
    # need the two legs and nothing else; the supporting leg's sensors need every joint
    if fixed == "l_sole":
        legs = {j for j in every_joint if j[2:].startswith(("hip", "knee", "ankle"))}
        assert set(models["r_leg_ft"].joints) == legs and models["r_leg_ft"].free_side == "child"
        assert models["l_foot_ft"].free_side == "parent" and len(models["l_foot_ft"].joints) == len(every_joint)


def _copy_sample(root):
    """The real sample lines (tests/data) laid out as a real dump (port names keep their colon)."""
    for folder, (part, port) in {"right_leg_analog_o": ("right_leg", "analog:o"),
                                 "right_leg_stateExt_o": ("right_leg", "stateExt:o"),
                                 "torso_stateExt_o": ("torso", "stateExt:o")}.items():
        target = root / "icub" / part / port
        target.mkdir(parents=True)
        for name in ("data.log", "info.log"):
            shutil.copy(DUMPER_SAMPLE / folder / name, target / name)
    return root


def test_the_real_sample_lines_are_read_exactly(tmp_path):
    from calib.sources.dumper import read_analog, read_state

    root = _copy_sample(tmp_path / "dump")
    ft = read_analog(root / "icub/right_leg/analog:o/data.log")
    first = (DUMPER_SAMPLE / "right_leg_analog_o/data.log").read_text().splitlines()[0].split()
    np.testing.assert_array_equal(ft.values[0], [float(v) for v in first[2:]])
    assert ft.time_s[0] == float(first[1]) and ft.values.shape == (3, 6)
    state = read_state(root / "icub/right_leg/stateExt:o/data.log", 6, groups=("q", "dq", "torque"))
    line = (DUMPER_SAMPLE / "right_leg_stateExt_o/data.log").read_text().splitlines()[2]
    groups = [g.split(")")[0].split() for g in line.split("(")[1:]]
    np.testing.assert_array_equal(state.groups["q"][2], [float(v) for v in groups[0]])
    np.testing.assert_array_equal(state.groups["dq"][2], [float(v) for v in groups[1]])
    np.testing.assert_array_equal(state.groups["torque"][2], [float(v) for v in groups[6]])
    torso = read_state(root / "icub/torso/stateExt:o/data.log", 3)
    assert torso.values.shape == (3, 3) and torso.values[0, 2] == -9.99209


def test_the_real_sample_is_refused_because_its_streams_do_not_overlap(run_cli, tmp_path):
    root = _copy_sample(tmp_path / "dump")
    # 30 ms of FT samples start after the 20 ms of right-leg states end
    result = run_cli("ft-insitu", "--dumper", root, "--model", "iCubGenova04", "--sensor", "r_leg_ft", "--out", tmp_path / "o")
    assert_refused(result, "do not overlap")


@pytest.fixture(scope="module")
def standing(tmp_path_factory):
    """A robot standing on l_sole, right leg free: 90 s, two clocks, a gap, a stale run."""
    from calib.synth import DumperLogSpec, simulate_dumper_log

    root = tmp_path_factory.mktemp("standing")
    truth = simulate_dumper_log(root, DumperLogSpec(seed=3, seconds=90.0))
    return root, truth


def _fit(run_cli, root, out, *extra):
    return run_cli("ft-insitu", "--dumper", root, "--model", "iCubGenova04", "--sensor", "r_leg_ft", "--fixed-frame",
                   "l_sole", "--out", out, *extra)


def test_a_standing_robot_modelled_as_hung_from_its_pelvis_fails_and_says_which_frame_to_hold(
        run_cli, standing, tmp_path):
    """Without --fixed-frame (root_link: a robot on a pole) the standing robot's leg
    sensor is not calibrated, and the terminal and the report name the soles."""
    root, _ = standing
    result = run_cli("ft-insitu", "--dumper", root, "--model", "iCubGenova04", "--sensor", "r_leg_ft",
                     "--out", tmp_path / "out")
    assert result.exit_code == 1, result.output
    note = "hold it there: --fixed-frame l_sole or r_sole, the foot on the ground"
    assert note in result.stdout
    assert note in html.unescape((tmp_path / "out" / "report.html").read_text())
    assert not list((tmp_path / "out").glob("wholebodydynamics_*.xml"))


def test_a_standing_robot_recovers_the_free_legs_secondary_matrix(run_cli, standing, tmp_path):
    root, truth = standing
    out = tmp_path / "out"
    result = _fit(run_cli, root, out)
    assert result.exit_code == 0, result.output
    document = json.loads((out / "result.json").read_text())
    true_matrix = np.array(truth["secondary_matrix"])
    assert np.abs(true_matrix - np.eye(6)).max() > 0.35  # far from identity: the prior is stale
    matrix = np.array(document["matrix"])
    z = (matrix - true_matrix) / np.array(document["matrix_std_error"])
    assert np.abs(z).max() < 5, np.abs(z).max()
    assert np.abs(matrix - true_matrix).max() < 0.01
    np.testing.assert_allclose(document["offset"], truth["offset"], atol=0.02)
    # what was dropped: the stale run and the FT samples inside the right leg's 0.6 s gap
    assert document["dropped"]["stale FT samples"] == truth["n_stale"]
    assert document["dropped"]["in a gap or outside right_leg stateExt:o"] >= truth["n_in_gap"] > 30
    # the 36 values of the XML are result.json's matrix, and applying it reproduces the held-out RMS
    from calib.wbd import read_secondary

    xml = out / "wholebodydynamics_r_leg_ft.xml"
    calibration = read_secondary(xml, "r_leg_ft")
    np.testing.assert_array_equal(calibration.matrix, matrix)
    np.testing.assert_array_equal(calibration.offset, document["offset"])
    assert document["holdout_rms"]["new"]["fz"] < 0.1 < document["holdout_rms"]["prior_offset"]["fz"]
    html = (out / "report.html").read_text()
    assert "What was dropped" in html and "wholebodydynamics_r_leg_ft.xml" in html


def test_the_xml_offset_has_the_sign_wholebodydynamics_applies(run_cli, standing, tmp_path):
    """f = C2 f_board - o on the log's own samples gives the model's wrench."""
    from calib.sources.dumper import PortMap, read_dumper_log
    from calib.robot import load_ft_sensor
    from calib.wbd import read_secondary

    root, truth = standing
    out = tmp_path / "out"
    # in-sample (--folds 0) a run cannot pass without a validation: the file is written on request
    assert _fit(run_cli, root, out, "--folds", "0", "--lambda", "0", "--write-firmware-on-fail",
                "--no-report").exit_code == 1
    model = load_ft_sensor("iCubGenova04", sensor="r_leg_ft", fixed_frame="l_sole")
    aligned = read_dumper_log(root, model.joints, model.revolute, PortMap(), "r_leg_ft")
    expected = model.expected_wrench(aligned.position)
    applied = read_secondary(out / "wholebodydynamics_r_leg_ft.xml", "r_leg_ft").apply(aligned.readings)
    rms = np.sqrt(np.mean((applied - expected) ** 2, axis=0))
    document = json.loads((out / "result.json").read_text())
    np.testing.assert_allclose(rms, list(document["holdout_rms"]["new"].values()), rtol=1e-6)
    assert np.all(rms < 3 * np.array(truth["noise"]) * 4)  # noise of f_board through C2, plus interpolation
    wrong_sign = aligned.readings @ np.array(document["matrix"]).T + np.array(document["offset"])
    assert np.sqrt(np.mean((wrong_sign - expected) ** 2)) > 10 * rms.max()


def test_the_prior_is_read_from_a_wholebodydynamics_xml(run_cli, standing, tmp_path):
    root, truth = standing
    xml = tmp_path / "wbd.xml"
    true_matrix = np.array(truth["secondary_matrix"])
    xml.write_text('<?xml version="1.0"?>\n<device name="wholebodydynamics">\n'
                   '  <group name="FT_SECONDARY_CALIBRATION">\n'
                   '    <param name="l_leg_ft">(' + " ".join(["1.0", *["0.0"] * 35]) + ')</param>\n'
                   '    <param name="r_leg_ft">(' + ",".join(repr(float(v)) for v in true_matrix.ravel()) + ')</param>\n'
                   '  </group>\n'
                   '  <group name="FT_OFFSET"><param name="r_leg_ft">(' + " ".join(map(repr, truth["offset"]))
                   + ')</param></group>\n</device>\n')
    out = tmp_path / "eval"
    result = _fit(run_cli, root, out, "--prior", xml, "--evaluate-only", "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((out / "result.json").read_text())
    assert document["holdout_rms"]["prior"]["fz"] < 0.1  # the true prior as given explains the log
    bomb = tmp_path / "bomb.xml"
    bomb.write_text('<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "aaaa"><!ENTITY b "&a;&a;&a;">]>'
                    '<x><group name="FT_SECONDARY_CALIBRATION"><param name="r_leg_ft">&b;</param></group></x>')
    assert_refused(_fit(run_cli, root, tmp_path / "b", "--prior", bomb), "bomb.xml", "entity")
    assert_refused(_fit(run_cli, root, tmp_path / "c", "--prior", tmp_path / "missing.xml"), "does not exist")


def test_window_keeps_the_seconds_asked(run_cli, standing, tmp_path):
    root, _ = standing
    out = tmp_path / "out"
    assert _fit(run_cli, root, out, "--window", "10:40", "--no-report").exit_code == 0
    document = json.loads((out / "result.json").read_text())
    assert 2800 < document["n_rows"] < 3100  # 30 s at about 100 Hz
    assert document["dropped"]["outside --window"] > 5000


def _write(path, lines):
    path.write_text("\n".join(lines) + "\n")


def test_dumper_refusals_name_the_port_file_line_or_joint(run_cli, standing, tmp_path):
    root, _ = standing
    copy = tmp_path / "dump"
    shutil.copytree(root, copy)
    state = copy / "icub" / "left_leg" / "stateExt:o"
    shutil.move(state, tmp_path / "moved")
    assert_refused(_fit(run_cli, copy, tmp_path / "o"), "icub/left_leg/stateExt:o", "missing",
                   "l_hip_pitch", "part left_leg")
    shutil.move(tmp_path / "moved", state)
    lines = (state / "data.log").read_text().splitlines()
    broken = lines.copy()
    broken[41] = broken[41].replace("(", "[", 1)
    _write(state / "data.log", broken)
    assert_refused(_fit(run_cli, copy, tmp_path / "o"), "left_leg/stateExt:o/data.log, line 42")
    broken = lines.copy()
    broken[9] = broken[9].replace(")", " 1.0)", 1)
    _write(state / "data.log", broken)
    assert_refused(_fit(run_cli, copy, tmp_path / "o"), "line 10", "7 values where the first line has 6")
    _write(state / "data.log", lines)
    analog = copy / "icub" / "right_leg" / "analog:o" / "data.log"
    ft_lines = analog.read_text().splitlines()
    _write(analog, ft_lines[:100] + [ft_lines[100] + " 7.0"] + ft_lines[101:])
    assert_refused(_fit(run_cli, copy, tmp_path / "o"), "analog:o/data.log, line 101", "9 values where the first line has 8")
    _write(analog, ft_lines[:100] + [ft_lines[100] + " 7.0 8.0"] + ft_lines[101:])
    assert_refused(_fit(run_cli, copy, tmp_path / "o"), "analog:o/data.log, line 101", "10 values, expected 8")
    _write(analog, ft_lines)
    ports = tmp_path / "ports.yaml"
    ports.write_text("parts:\n  left_leg: [l_hip_pitch, l_hip_roll, null, l_knee, l_ankle_pitch, l_ankle_roll]\n")
    assert_refused(_fit(run_cli, copy, tmp_path / "o", "--ports", ports), "joint l_hip_yaw", "in no port")
    assert_refused(_fit(run_cli, copy, tmp_path / "o", "--window", "50:10"), "--window")
    assert_refused(run_cli("ft-insitu", "--dumper", copy, "--model", "iCubGenova04", "--sensor", "r_knee_ft", "--out", tmp_path / "o"),
                   "r_knee_ft", "is not a six-axis FT sensor", "r_foot_ft")
    assert_refused(_fit(run_cli, copy, tmp_path / "o", "--prior", copy / "truth.json"), "wholeBodyDynamics XML")


def test_a_port_map_covers_another_layout(run_cli, standing, tmp_path):
    root, _ = standing
    other = tmp_path / "robot"
    (other / "ergo").mkdir(parents=True)
    for part, new in (("left_leg", "leg_L"), ("right_leg", "leg_R")):
        shutil.copytree(root / "icub" / part, other / "ergo" / new)
        (other / "ergo" / new / "stateExt:o").rename(other / "ergo" / new / "state")
    shutil.copytree(root / "icub" / "right_leg" / "analog:o", other / "ergo" / "leg_R" / "ft")
    legs = {"leg_L": "l", "leg_R": "r"}
    ports = tmp_path / "ports.yaml"
    ports.write_text("prefix: ergo\nstate_port: state\nparts:\n" + "".join(
        f"  {part}: [{', '.join(f'{p}_{j}' for j in ('hip_pitch', 'hip_roll', 'hip_yaw', 'knee', 'ankle_pitch', 'ankle_roll'))}]\n"
        for part, p in legs.items()) + "sensors:\n  r_leg_ft: {part: leg_R, port: ft}\n")
    a, b = tmp_path / "a", tmp_path / "b"
    assert _fit(run_cli, root, a, "--no-report").exit_code == 0
    assert _fit(run_cli, other, b, "--no-report", "--ports", ports).exit_code == 0
    assert json.loads((a / "result.json").read_text())["matrix"] == json.loads((b / "result.json").read_text())["matrix"]


def test_csv_wrench_input_fits_the_secondary_matrix(run_cli, standing, tmp_path):
    from calib.sources.dumper import PortMap, read_dumper_log
    from calib.robot import load_ft_sensor

    root, truth = standing
    model = load_ft_sensor("iCubGenova04", sensor="r_leg_ft", fixed_frame="l_sole")
    aligned = read_dumper_log(root, model.joints, model.revolute, PortMap(), "r_leg_ft")
    frame = pd.DataFrame(model.from_si(aligned.position), columns=[f"q_{j}" for j in model.joints])
    for k, axis in enumerate(("fx", "fy", "fz", "tx", "ty", "tz")):
        frame[axis] = aligned.readings[:, k]
    frame["time_s"] = aligned.time_s
    path = tmp_path / "log.csv"
    frame.to_csv(path, index=False)
    out = tmp_path / "csv"
    result = run_cli("ft-insitu", path, "--sensor", "r_leg_ft", "--fixed-frame", "l_sole", "--out", out, "--no-report")
    assert result.exit_code == 0, result.output
    matrix = np.array(json.loads((out / "result.json").read_text())["matrix"])
    assert np.abs(matrix - np.array(truth["secondary_matrix"])).max() < 0.01
    assert (out / "wholebodydynamics_r_leg_ft.xml").is_file() and not list(out.glob("matrix_*.txt"))
    assert_refused(run_cli("ft-insitu", path, "--sensor", "r_leg_ft", "--fixed-frame", "l_sole", "--out", out,
                           "--prior", tmp_path / "matrix_X.txt"), "wholeBodyDynamics XML")
    frame.drop(columns=["q_r_knee"]).to_csv(path, index=False)
    assert_refused(run_cli("ft-insitu", path, "--sensor", "r_leg_ft", "--fixed-frame", "l_sole", "--out", out),
                   "missing column q_r_knee", "joint r_knee", "l_sole")


def test_check_joints_takes_static_postures_from_a_dumper_log(run_cli, tmp_path):
    from calib.synth import ArmStaticSpec, simulate_arm_static_dumper

    truth = simulate_arm_static_dumper(tmp_path / "dump", ArmStaticSpec(seed=2, postures=25, gain=1.04, offset_nm=0.03))
    out = tmp_path / "out"
    result = run_cli("check-joints", "--dumper", tmp_path / "dump", "--out", out, "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((out / "result.json").read_text())
    assert document["parameters"]["static_postures"] == 25
    for joint in document["joints"]:
        # noise 0.02 N m per sample, 250 samples per posture: gain and offset within 4 standard errors
        assert abs(joint["gain"] - truth["gain"]) < 4 * joint["gain_std"] + 1e-4, joint
        assert abs(joint["offset_nm"] - truth["offset_nm"]) < 4 * joint["offset_std_nm"] + 1e-4, joint
    assert_refused(run_cli("check-joints", "--dumper", tmp_path / "dump", "--static-min-s", "5", "--out", out),
                   "no static segment")
    assert_refused(run_cli("check-joints", "--dumper", tmp_path / "dump", "--side", "left", "--out", out),
                   "left_arm/stateExt:o", "missing")


def test_dumps_with_the_senders_time_are_read(run_cli, standing, tmp_path):
    """yarpdatadumper --txTime writes `<seq> <receive time> <sender time> ...`."""
    root, _ = standing
    copy = tmp_path / "dump"
    shutil.copytree(root, copy)
    for data in copy.rglob("data.log"):
        lines = data.read_text().splitlines()
        data.write_text("\n".join(f"{line.split(' ', 2)[0]} {line.split(' ', 2)[1]} {float(line.split(' ', 2)[1]) - 0.002:.6f} "
                                  f"{line.split(' ', 2)[2]}" for line in lines) + "\n")
    a, b = tmp_path / "a", tmp_path / "b"
    assert _fit(run_cli, root, a, "--no-report").exit_code == 0
    assert _fit(run_cli, copy, b, "--no-report").exit_code == 0
    assert json.loads((a / "result.json").read_text())["matrix"] == json.loads((b / "result.json").read_text())["matrix"]


def test_a_real_style_wholebodydynamics_configuration_is_read(tmp_path):
    """A yarprobotinterface file with its DOCTYPE, nested device and the sensor joint's name."""
    from calib.wbd import read_secondary

    matrix = np.arange(36, dtype=float).reshape(6, 6) / 10
    rows = ",\n".join(",".join(repr(float(v)) for v in row) for row in matrix)
    xml = tmp_path / "wholebodydynamics.xml"
    xml.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n'
                   '<!DOCTYPE devices PUBLIC "-//YARP//DTD yarprobotinterface 3.0//EN" '
                   '"http://www.yarp.it/DTD/yarprobotinterfaceV3.0.dtd">\n'
                   '<devices robot="iCubGenova04"><device name="wholebodydynamics" type="wholebodydynamics">\n'
                   '<param name="axesNames">(torso_pitch,torso_roll)</param>\n'
                   f'<group name="FT_SECONDARY_CALIBRATION"><param name="r_leg_ft_sensor">({rows})</param></group>\n'
                   '<group name="FT_TEMPERATURE_COEFFICIENTS"><param name="r_leg_ft">(1 2 3 4 5 6 25)</param></group>\n'
                   '</device></devices>\n')
    calibration = read_secondary(xml, "r_leg_ft")
    np.testing.assert_array_equal(calibration.matrix, matrix)
    np.testing.assert_array_equal(calibration.offset, np.zeros(6))
    assert calibration.t0_c == 25.0 and calibration.temperature_coefficients.tolist() == [1, 2, 3, 4, 5, 6]


def test_an_extra_reading_is_not_taken_for_a_sender_time(tmp_path):
    """Seven readings per line (a port that adds one) must not be read as --txTime lines."""
    from calib.sources.dumper import read_analog
    from calib.errors import InputFileError

    path = tmp_path / "data.log"
    path.write_text("".join(f"{k} {1457614036 + 0.01 * k:.6f} 1 2 3 4 5 6 7\n" for k in range(20)))
    with pytest.raises(InputFileError, match="not a sender time"):
        read_analog(path)


def test_the_secondary_report_labels_each_block_and_leaves_out_a_tare_laden_prior(run_cli, standing, tmp_path):
    """Issue 24.8 and 24.10. The rows of C2 are in N per N on the force columns and N per
    N m on the torque columns (and the reverse for torque rows). Without an FT_OFFSET the
    prior as given keeps the board's tare (5 N on fz here): not shown, with a note; an
    XML whose FT_OFFSET removes it makes it a fair comparison again, shown."""
    import html
    import re

    root, truth = standing
    out = tmp_path / "out"
    result = _fit(run_cli, root, out, "--validate-window", "60:80")
    assert result.exit_code == 0, result.output
    document = json.loads((out / "result.json").read_text())
    assert np.abs(truth["offset"]).max() > 1 and set(document["holdout_rms"]["prior"]) == set("fx fy fz tx ty tz".split())
    text = html.unescape((out / "report.html").read_text())
    rows = re.findall(r'<tr><td class="text">([ft][xyz] \[[^<]*\])</td>', text.split("<h2>New matrix C2 (secondary)</h2>")[1])
    assert rows[:6] == ["fx [N/N | N/(N m)]", "fy [N/N | N/(N m)]", "fz [N/N | N/(N m)]",
                        "tx [N m/N | N m/(N m)]", "ty [N m/N | N m/(N m)]", "tz [N m/N | N m/(N m)]"], rows
    assert ("Each row's unit per block: on the force columns (fx..fz), then on the torque columns (tx..tz); "
            "N/(N m) is 1/m and N m/N is m.") in text
    note = ("the prior as given is not shown: it removes no offset (wrench readings keep the board's tare, and the "
            "prior has no FT_OFFSET), so its error holds that offset and says little of the matrix")
    assert note[0].upper() + note[1:] in text
    assert "<th>prior as given</th>" not in text and "prior as given" not in result.stdout.replace(note, "")
    assert f"note: {note}; it is in result.json, and the prior with its offset refitted is the comparison" \
        in result.stdout.splitlines()
    models = [line[2:29].strip() for line in result.stdout.splitlines() if line.startswith("  ")]
    assert models == ["prior + refitted offset", "new fit"] * 2, result.stdout  # the fit's and the window's RMS

    xml = tmp_path / "wbd.xml"  # the identity with the true tare as FT_OFFSET
    xml.write_text('<?xml version="1.0"?>\n<device name="wholebodydynamics">\n'
                   '  <group name="FT_SECONDARY_CALIBRATION"><param name="r_leg_ft">('
                   + " ".join(["1.0" if i % 7 == 0 else "0.0" for i in range(36)]) + ')</param></group>\n'
                   '  <group name="FT_OFFSET"><param name="r_leg_ft">(' + " ".join(map(repr, truth["offset"]))
                   + ')</param></group>\n</device>\n')
    shown = _fit(run_cli, root, tmp_path / "with-offset", "--prior", xml, "--no-report")
    assert shown.exit_code == 0, shown.output
    assert any(line.startswith("  prior as given") for line in shown.stdout.splitlines()), shown.stdout
    assert "not shown" not in shown.stdout


def test_a_half_written_last_line_is_left_out_with_a_note(run_cli, standing, tmp_path):
    """A dumper killed while writing leaves its last line half-written (issue 24, item 13):
    that line is left out, said so, and the fit is the one of the log without it; a bad
    line before the last still refuses the log."""
    root, _ = standing
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    shutil.copytree(root, whole)
    shutil.copytree(root, cut)
    analog = Path("icub") / "right_leg" / "analog:o" / "data.log"
    state = Path("icub") / "left_leg" / "stateExt:o" / "data.log"
    for name in (analog, state):
        lines = (root / name).read_text().splitlines()
        _write(whole / name, lines[:-1])
        (cut / name).write_text("\n".join(lines[:-1] + [lines[-1][:30]]))  # inside the first group, no newline
    a, b = tmp_path / "a", tmp_path / "b"
    assert _fit(run_cli, whole, a, "--no-report").exit_code == 0
    result = _fit(run_cli, cut, b, "--no-report")
    assert result.exit_code == 0, result.output
    assert "1 half-written last line of icub/right_leg/analog:o/data.log" in result.stdout
    assert "1 half-written last line of icub/left_leg/stateExt:o/data.log" in result.stdout
    first, second = (json.loads((out / "result.json").read_text()) for out in (a, b))
    assert first["matrix"] == second["matrix"] and first["n_rows"] == second["n_rows"]
    assert second["dropped"]["half-written last line of icub/right_leg/analog:o/data.log"] == 1
    # a half-written line before the last is not a killed dumper: refused, by line
    lines = (root / analog).read_text().splitlines()
    _write(cut / analog, lines[:4999] + [lines[4999][:30]] + lines[5000:-1] + [lines[-1][:30]])
    assert_refused(_fit(run_cli, cut, tmp_path / "c"), "analog:o/data.log, line 5000", "expected 8")
    shutil.copy(root / analog, cut / analog)
    lines = (root / state).read_text().splitlines()
    _write(cut / state, lines[:99] + [lines[99][:30]] + lines[100:])
    assert_refused(_fit(run_cli, cut, tmp_path / "d"), "stateExt:o/data.log, line 100")
