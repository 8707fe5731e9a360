"""`calib check-joints` and `calib gravity` end to end, truth recovery and refusals."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from helpers import assert_refused, write_csv


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    from calib.procedures.check_joints import run_simulate_joints

    out = tmp_path_factory.mktemp("joints")
    run_simulate_joints(out, seed=3)
    return out


@pytest.fixture
def sweeps(sim):
    return pd.read_csv(sim / "sweeps.csv")


def _check(run_cli, tmp_path, frame, *extra):
    path = write_csv(tmp_path / "sweeps.csv", frame)
    return run_cli("check-joints", path, "--out", tmp_path / "out", *extra)


def test_gain_and_offset_are_recovered_within_their_standard_errors():
    """Without the unmodelled payload the readings are gain G + offset + band + noise:
    the fit recovers gain and offset within 4 standard errors, the band as hysteresis."""
    from calib.procedures.check_joints import CheckJointsRequest, run_check_joints
    from calib.synth import DEFAULT_JOINT_TRUTH, simulate_joint_sweeps

    for seed in (0, 1):
        frame, truth = simulate_joint_sweeps(seed=seed, payload=None)
        import tempfile
        from pathlib import Path

        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "s.csv"
            frame.to_csv(path, index=False)
            outcome = run_check_joints(CheckJointsRequest(path), out_dir=Path(folder) / "out", write_report=False)
            document = json.loads((Path(folder) / "out" / "result.json").read_text())
        assert outcome.exit_code in (0, 1)
        for joint in document["joints"]:
            gain, offset, band, _ = DEFAULT_JOINT_TRUTH[joint["name"]]
            assert abs(joint["gain"] - gain) < 4 * joint["gain_std"], joint
            assert abs(joint["offset_nm"] - offset) < 4 * joint["offset_std_nm"], joint
            noise = truth["joints"][joint["name"]]["noise_nm"]
            # Mean of ~20 differences of two readings each: sigma = noise sqrt(2 / 20).
            assert joint["hysteresis_nm"] == pytest.approx(band, abs=5 * noise * np.sqrt(2 / 15))


@pytest.mark.parametrize("band_nm", [0.0, 0.6])
def test_the_gains_95_percent_interval_covers_the_truth_with_a_hysteresis_band(band_nm):
    """A sweep of -90..90 deg both ways, readings 1.03 x model + 0.1 N m + direction x
    band / 2 + 0.02 N m of white noise, over 400 seeds: gain +- t(0.975, n - 3) x std
    holds 1.03 95 +- 3 % of the time, with the elbow's 0.6 N m band as without one (the
    band counted as scatter made the standard error 15 times too large), and the
    hysteresis is the band."""
    from scipy import stats

    from calib.joints import JointLimits, check_joint

    grid = np.arange(-90.0, 90.1, 5.0)
    angle = np.concatenate([grid, grid[::-1][1:]])
    direction = np.where(np.arange(len(angle)) < len(grid), 1.0, -1.0)
    model = 2.0 * np.sin(np.deg2rad(angle))
    quantile = stats.t.ppf(0.975, len(angle) - 3)
    inside, bands = [], []
    for seed in range(400):
        noise = 0.02 * np.random.default_rng(seed).standard_normal(len(angle))
        result = check_joint("elbow", angle, 1.03 * model + 0.1 + direction * band_nm / 2 + noise, model,
                             postures_deg=angle[:, None], direction=direction, limits=JointLimits(1.0))
        inside.append(abs(result.gain - 1.03) <= quantile * result.gain_std)
        bands.append(result.hysteresis_nm)
    assert 0.92 <= np.mean(inside) <= 0.98, np.mean(inside)
    # the mean of 36 up-down differences: sigma = 0.02 sqrt(2 / 36) per seed
    assert np.mean(bands) == pytest.approx(band_nm, abs=4 * 0.02 * np.sqrt(2 / 36) / np.sqrt(400))


def test_demo_like_sweep_fails_at_the_elbow_only(run_cli, sim, tmp_path):
    result = run_cli("check-joints", sim / "sweeps.csv", "--out", tmp_path / "out")
    assert result.exit_code == 1, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert document["schema"] == "calib.check-joints/1" and document["parameters"]["model"] == "iCubGenova04"
    rms_verdicts = {j["name"]: j["rms_pass"] for j in document["joints"]}
    assert rms_verdicts == {"shoulder_pitch": True, "shoulder_roll": True, "shoulder_yaw": True, "elbow": False}
    # the joint's verdict is both checks': shoulder yaw fails on its gain (the 0.12 kg payload, 9 %)
    verdicts = {j["name"]: j["pass"] for j in document["joints"]}
    assert verdicts == {"shoulder_pitch": True, "shoulder_roll": True, "shoulder_yaw": False, "elbow": False}
    yaw = next(j for j in document["joints"] if j["name"] == "shoulder_yaw")
    sigmas = (abs(yaw["gain"] - 1) - 0.05) / yaw["gain_std"]
    assert yaw["gain_excess_std_errors"] == pytest.approx(sigmas) and sigmas > 1
    assert (f"note: shoulder_yaw gain error {100 * abs(yaw['gain'] - 1):.3g} % (gain {yaw['gain']:.4g} +- "
            f"{yaw['gain_std']:.2g}) ABOVE its 5 % limit, by {sigmas:.3g} standard errors of the gain: more than its "
            "uncertainty") in result.stdout.splitlines()
    for joint in document["joints"]:
        for key in ("n", "rms_error_nm", "max_abs_error_nm", "r2", "gain", "gain_std", "offset_nm", "offset_std_nm",
                    "rms_after_correction_nm", "hysteresis_nm", "pass"):
            assert key in joint
    for name in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow"):
        assert (tmp_path / "out" / f"joint_{name}.png").is_file()
    html = (tmp_path / "out" / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 4
    assert html.count("FAIL: gain<") == 1 and html.count("FAIL: RMS, gain<") == 1  # shoulder yaw's and the elbow's verdict


def _joint(gain, gain_std, rms_nm=0.1):
    from calib.joints import JointCheck

    empty = np.zeros(3)
    return JointCheck(name="j", angle_deg=empty, measured_nm=empty, expected_nm=empty, direction=None,
                      rms_error_nm=rms_nm, max_abs_error_nm=rms_nm, r2=1.0, gain=gain, gain_std=gain_std,
                      offset_nm=0.0, offset_std_nm=0.0, rms_after_correction_nm=rms_nm, hysteresis_nm=None,
                      tolerance_nm=0.3, max_gain_error_pct=5.0)


def test_the_joint_verdict_and_figure_title_name_the_failing_check():
    """The figure's title is JointCheck.verdict(): it cannot say "within its limit" of a joint that fails on gain."""
    assert _joint(1.02, 0.01).verdict() == "PASS: RMS and gain within their limits"
    assert _joint(1.09, 0.01).verdict() == "FAIL: gain 9 % ABOVE its 5 % limit; RMS within its limit"
    assert _joint(1.0, 0.01, rms_nm=0.5).verdict() == "FAIL: RMS ABOVE its limit; gain within its limit"
    assert _joint(0.9, 0.01, rms_nm=0.5).verdict() == "FAIL: RMS ABOVE its limit; gain 10 % ABOVE its 5 % limit"


def test_a_failing_gain_says_whether_it_is_beyond_its_own_uncertainty():
    sure, unsure = _joint(1.09, 0.01), _joint(1.06, 0.02)
    assert sure.gain_excess_std_errors == pytest.approx(4.0) and unsure.gain_excess_std_errors == pytest.approx(0.5)
    assert sure.gain_verdict().endswith("ABOVE its 5 % limit, by 4 standard errors of the gain: more than its uncertainty")
    assert unsure.gain_verdict().endswith("by only 0.5 standard errors of the gain: within its uncertainty, more "
                                          "postures or a wider sweep would decide")
    assert _joint(1.02, 0.01).gain_verdict() == "gain error 2 % (gain 1.02 +- 0.01) within its 5 % limit"


def test_result_is_byte_identical(run_cli, sim, tmp_path):
    for name in ("a", "b"):
        run_cli("check-joints", sim / "sweeps.csv", "--out", tmp_path / name, "--no-report")
    assert (tmp_path / "a" / "result.json").read_bytes() == (tmp_path / "b" / "result.json").read_bytes()


def test_without_direction_there_is_no_hysteresis(run_cli, sweeps, tmp_path):
    result = _check(run_cli, tmp_path, sweeps.drop(columns=["direction"]), "--no-report")
    assert result.exit_code == 1
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert all(j["hysteresis_nm"] is None for j in document["joints"])


def test_gravity_command_single_posture_and_file(run_cli, tmp_path):
    single = run_cli("gravity", "--q", "shoulder_pitch=-30,shoulder_roll=20,shoulder_yaw=0,elbow=45", "--json")
    assert single.exit_code == 0, single.output
    document = json.loads(single.stdout)
    assert set(document) == {"model", "side", "q_deg", "torque_nm"}
    assert set(document["torque_nm"]) == {"shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_prosup",
                                          "wrist_pitch", "wrist_yaw"}
    postures = pd.DataFrame({"q_shoulder_pitch": [-30.0, 0.0], "q_shoulder_roll": [20.0, 10.0],
                             "q_shoulder_yaw": [0.0, 5.0], "q_elbow": [45.0, 90.0]})
    write_csv(tmp_path / "postures.csv", postures)
    result = run_cli("gravity", "--postures", tmp_path / "postures.csv", "--out", tmp_path / "torques.csv")
    assert result.exit_code == 0, result.output
    torques = pd.read_csv(tmp_path / "torques.csv")
    assert list(torques.columns[:4]) == list(postures.columns)
    for joint, value in document["torque_nm"].items():
        assert torques[f"tau_{joint}"].iloc[0] == pytest.approx(value, abs=1e-12)
    left = json.loads(run_cli("gravity", "--q", "elbow=45", "--side", "left", "--json").stdout)
    assert left["side"] == "left"


def test_gravity_option_flips_the_torques(run_cli):
    down = json.loads(run_cli("gravity", "--q", "elbow=45", "--json").stdout)["torque_nm"]
    up = json.loads(run_cli("gravity", "--q", "elbow=45", "--json", "--gravity", "0,0,9.81").stdout)["torque_nm"]
    for joint in down:
        assert up[joint] == pytest.approx(-down[joint], abs=1e-12)


# ---------------------------------------------------------------------------------------
# refusals


def test_unknown_joint_name(run_cli, sweeps, tmp_path):
    frame = sweeps.copy()
    frame.loc[4, "joint"] = "knee"
    assert_refused(_check(run_cli, tmp_path, frame), "row 5", "unknown joint 'knee'", "shoulder_pitch")


def test_unknown_model_lists_the_available_ones(run_cli, sweeps, tmp_path):
    assert_refused(_check(run_cli, tmp_path, sweeps, "--model", "iCubNowhere"), "unknown model 'iCubNowhere'",
                   "iCubGenova04")


def test_bad_urdf_and_urdf_without_arm(run_cli, sweeps, tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
                   "<child link='b'/></joint></robot>")
    assert_refused(_check(run_cli, tmp_path, sweeps, "--urdf", bad), "bad.urdf", "does not load")
    no_arm = tmp_path / "no_arm.urdf"
    no_arm.write_text("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='revolute'>"
                      "<parent link='a'/><child link='b'/><axis xyz='0 0 1'/>"
                      "<limit lower='-1' upper='1' effort='1' velocity='1'/></joint></robot>")
    # not an iCub: its own joint names are the columns, and the iCub's are not among them
    assert_refused(_check(run_cli, tmp_path, sweeps, "--urdf", no_arm), "no q_<joint> column of no_arm.urdf", "q_j")
    assert_refused(_check(run_cli, tmp_path, sweeps, "--urdf", tmp_path / "missing.urdf"), "does not exist")


def test_missing_column_nan_and_non_numeric(run_cli, sweeps, tmp_path):
    assert_refused(_check(run_cli, tmp_path, sweeps.drop(columns=["q_elbow"])), "missing column(s) q_elbow")
    frame = sweeps.copy()
    frame.loc[9, "tau_measured_nm"] = np.nan
    assert_refused(_check(run_cli, tmp_path, frame), "row 10", "tau_measured_nm", "NaN")
    frame = sweeps.astype({"q_shoulder_roll": object})
    frame.loc[2, "q_shoulder_roll"] = "ten"
    assert_refused(_check(run_cli, tmp_path, frame), "row 3", "q_shoulder_roll", "'ten'")


def test_out_of_range_postures_are_refused_unless_allowed(run_cli, sweeps, tmp_path):
    frame = sweeps.copy()
    frame.loc[0, "q_elbow"] = 170.0
    assert_refused(_check(run_cli, tmp_path, frame), "row 1 (line 2) elbow = 170 deg", "--allow-out-of-range")
    allowed = _check(run_cli, tmp_path, frame, "--allow-out-of-range", "--no-report")
    assert allowed.exit_code in (0, 1), allowed.output
    # measured angles may pass a limit by up to MEASURED_LIMIT_MARGIN_DEG (encoder zero, overshoot)
    from calib.robot import load_robot
    from calib.sources.limits import MEASURED_LIMIT_MARGIN_DEG

    arm = load_robot()
    upper_deg = float(np.rad2deg(arm.upper_rad[list(arm.joints).index("elbow")]))
    frame["q_elbow"] = frame["q_elbow"].astype(float)
    frame.loc[0, "q_elbow"] = upper_deg + 0.9 * MEASURED_LIMIT_MARGIN_DEG
    assert _check(run_cli, tmp_path, frame, "--no-report").exit_code in (0, 1)
    frame.loc[0, "q_elbow"] = upper_deg + 1.1 * MEASURED_LIMIT_MARGIN_DEG
    assert_refused(_check(run_cli, tmp_path, frame), "row 1 (line 2) elbow", f"by more than {MEASURED_LIMIT_MARGIN_DEG:g} deg")


def test_bad_direction_side_gravity_and_q(run_cli, sweeps, tmp_path):
    frame = sweeps.copy()
    frame.loc[6, "direction"] = 0
    assert_refused(_check(run_cli, tmp_path, frame), "row 7", "direction")
    assert_refused(_check(run_cli, tmp_path, sweeps, "--side", "middle"), "--side")
    assert_refused(_check(run_cli, tmp_path, sweeps, "--gravity", "0,0"), "--gravity")
    assert_refused(run_cli("gravity", "--q", "knee=3"), "unknown joint 'knee'")
    assert_refused(run_cli("gravity", "--q", "elbow=abc"), "not a number")
    assert_refused(run_cli("gravity"), "--q")


def test_a_gain_error_inside_the_rms_tolerance_fails_the_gain_check(run_cli, tmp_path):
    """The shipped sweeps: the shoulder yaw's torques are small, so its 9 % gain error (the
    unmodelled forearm payload) stays inside 0.3 N m RMS; the gain check catches it."""
    from calib.resources import datasets_dir

    out = tmp_path / "out"
    result = run_cli("check-joints", datasets_dir() / "joints" / "sweeps.csv", "--out", out, "--no-report")
    assert result.exit_code == 1
    checks = {c["name"]: c for c in json.loads((out / "result.json").read_text())["checks"]}
    assert checks["shoulder_yaw RMS error"]["pass"] and not checks["shoulder_yaw gain error"]["pass"]
    assert checks["shoulder_yaw gain error"]["value"] == pytest.approx(9.3, abs=0.3)
    assert checks["shoulder_roll gain error"]["pass"]
    relaxed = run_cli("check-joints", datasets_dir() / "joints" / "sweeps.csv", "--out", tmp_path / "r",
                      "--no-report", "--max-gain-error", "15", "--tolerance-nm", "0.4")  # the elbow's 13 %
    assert relaxed.exit_code == 0, relaxed.output


def test_gravity_checks_the_angles_against_the_urdf_limits_and_spots_radians(run_cli, tmp_path):
    refused = run_cli("gravity", "--q", "shoulder_pitch=-300")
    assert_refused(refused, "outside the URDF joint limits", "shoulder_pitch = -300 deg", "--allow-out-of-range")
    assert run_cli("gravity", "--q", "shoulder_pitch=-300", "--allow-out-of-range").exit_code == 0
    radians = run_cli("gravity", "--q", "shoulder_pitch=-0.52,shoulder_roll=0.35,shoulder_yaw=0.2")
    assert radians.exit_code == 0 and "these look like radians; angles are in degrees" in radians.stdout
    degrees = run_cli("gravity", "--q", "shoulder_pitch=-30,shoulder_roll=20,elbow=45")
    assert degrees.exit_code == 0 and "radians" not in degrees.stdout
    postures = tmp_path / "postures.csv"
    pd.DataFrame({"q_shoulder_pitch": [-30.0, -300.0], "q_elbow": [45.0, 45.0]}).to_csv(postures, index=False)
    assert_refused(run_cli("gravity", "--postures", postures, "--out", tmp_path / "t.csv"),
                   "postures file", "row 2 (line 3) shoulder_pitch = -300 deg")
