"""ft-insitu on logs the rigid-body model cannot fully explain: contacts, joints past
their limits, stretches excluded by hand, validation on other motions, validity beyond
the log. Ground truth: simulated logs with known matrices and known contacts."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from calib.firmware import format_matrix_txt

DT_S = 0.01  # the simulated arm log's sample period
END_TOLERANCE_S = 0.2


def _arm_log(tmp_path, seed, contact=None, rows=12000):
    """A simulated arm log (CSV, raw counts) with an optional contact (start_s, end_s,
    wrench): the sensor measures a wrench the model does not know."""
    from calib.synth import InsituLogSpec, simulate_insitu_log

    log, payload_text, prior, truth = simulate_insitu_log(InsituLogSpec(seed=seed, rows=rows))
    if contact is not None:
        start, end, wrench = contact
        inside = (log["time_s"] >= start) & (log["time_s"] <= end)
        counts = np.linalg.solve(np.array(truth["matrix"]), np.asarray(wrench, dtype=float))
        for c in range(6):
            log.loc[inside, f"ch{c}"] = np.rint(log.loc[inside, f"ch{c}"] + counts[c]).astype(int)
    folder = tmp_path / f"arm{seed}"
    folder.mkdir(exist_ok=True)
    log.to_csv(folder / "log.csv", index=False)
    (folder / "payloads.yaml").write_text(payload_text)
    (folder / "matrix_PRIOR.txt").write_text(format_matrix_txt(prior))
    return folder, truth, log


def _calibrate(folder, out, **options):
    from calib.procedures.ft_insitu import InsituOptions, InsituRequest, run_ft_insitu

    request = InsituRequest(log_path=folder / "log.csv", prior_path=folder / "matrix_PRIOR.txt",
                            payloads_path=folder / "payloads.yaml", options=InsituOptions(temperature=True, **options))
    outcome = run_ft_insitu(request, out_dir=out, write_report=False)
    return outcome, json.loads((out / "result.json").read_text())


def _matrix_error(document, truth) -> float:
    true = np.array(truth["matrix"])
    return float(np.linalg.norm(np.array(document["matrix"]) - true) / np.linalg.norm(true))


# Sizes from 10 to 100 times the force noise (about 0.13 N here), durations 1 to 12 s,
# forces and a torque, all inside one recording (0-30 s).
CONTACTS = [
    (4, (8.0, 20.0, (15.0, 0, 0, 0, 0, 0))),
    (5, (11.0, 14.0, (0, 0, -5.0, 0, 0, 0))),
    (6, (20.0, 21.0, (0, 1.5, 0, 0, 0, 0))),
    (7, (6.0, 9.0, (0, 0, 0, 0, 0.25, 0))),
]


@pytest.mark.parametrize("seed, contact", CONTACTS)
def test_a_contact_is_found_at_both_ends_and_kept_out_of_the_fit(tmp_path, seed, contact):
    folder, truth, _ = _arm_log(tmp_path, seed, contact)
    _, document = _calibrate(folder, tmp_path / "out")
    [found] = document["suspect_intervals"]
    start, end, wrench = contact
    assert abs(found["start_s"] - start) <= END_TOLERANCE_S and abs(found["end_s"] - end) <= END_TOLERANCE_S, found
    axis = ["fx", "fy", "fz", "tx", "ty", "tz"][int(np.flatnonzero(wrench)[0])]
    assert axis in found["axes"]
    # the residual is expected - reading: a contact pushing +F reads F more than the model
    assert found["shift"][axis] == pytest.approx(-np.sum(wrench), rel=0.1)
    # kept out, the contact costs the matrix nothing beyond the clean log's own noise
    (tmp_path / "clean").mkdir()
    clean_folder, _, _ = _arm_log(tmp_path / "clean", seed)
    _, clean = _calibrate(clean_folder, tmp_path / "clean_out")
    assert clean["suspect_intervals"] == []
    error, clean_error = _matrix_error(document, truth), _matrix_error(clean, truth)
    assert error <= 1.5 * clean_error + 1e-4, (error, clean_error)
    _, kept = _calibrate(folder, tmp_path / "kept", keep_suspect=True)
    if np.abs(wrench).max() >= 5:  # the mechanism the detector guards against: a contact bends the fit
        assert _matrix_error(kept, truth) > 3 * error


def test_the_default_fit_is_not_bent_by_a_12_s_contact(tmp_path):
    """The issue's case: +15 N on fx for 12 s, joints inside their limits."""
    folder, truth, _ = _arm_log(tmp_path, 4, (8.0, 20.0, (15.0, 0, 0, 0, 0, 0)))
    _, default = _calibrate(folder, tmp_path / "a")
    _, kept = _calibrate(folder, tmp_path / "b", keep_suspect=True)
    assert _matrix_error(default, truth) < 0.01 < 0.2 < _matrix_error(kept, truth)


def test_clean_logs_raise_no_false_alarm(tmp_path):
    """20 seeds of clean logs through the whole command: suspect time under 2 % of each
    log (in fact none at all). 3,000 rows each: 10 s per payload configuration."""
    shares = []
    for seed in range(20):
        folder, _, _ = _arm_log(tmp_path, 100 + seed, rows=3000)
        _, document = _calibrate(folder, tmp_path / f"out{seed}")
        shares.append(sum(i["samples"] for i in document["suspect_intervals"]) / document["n_rows"])
    assert max(shares) < 0.02, shares
    assert max(shares) == 0.0, shares


@pytest.fixture(scope="module")
def standing_with_a_hard_stop(tmp_path_factory):
    """A robot standing on l_sole, the free right leg's knee held 11 deg past its limit
    from 30 to 45 s with a 20 N push there (a hard stop), and a -8 N contact on fz
    from 60 to 63 s with every joint inside its limits."""
    from calib.synth import DumperLogSpec, simulate_dumper_log

    root = tmp_path_factory.mktemp("stop")
    truth = simulate_dumper_log(root, DumperLogSpec(seed=3, seconds=90.0, hold=("r_knee", 11.0, 30.0, 45.0),
                                contacts=[(30.0, 45.0, (20.0, 0, 0, 0, 0, 0)), (60.0, 63.0, (0, 0, -8.0, 0, 0, 0))]))
    clean = tmp_path_factory.mktemp("clean")
    simulate_dumper_log(clean, DumperLogSpec(seed=3, seconds=90.0))
    return root, clean, truth


def _leg(run_cli, root, out, *extra):
    return run_cli("ft-insitu", "--dumper", root, "--model", "iCubGenova04", "--sensor", "r_leg_ft", "--fixed-frame",
                   "l_sole", "--out", out, "--no-report", *extra)


def test_a_free_leg_past_its_limit_is_left_out_and_a_contact_found(run_cli, standing_with_a_hard_stop, tmp_path):
    root, clean, truth = standing_with_a_hard_stop
    result = _leg(run_cli, root, tmp_path / "a")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "a" / "result.json").read_text())
    [knee] = document["joints_out_of_range"]
    assert knee["joint"] == "r_knee" and knee["largest_excess_deg"] == pytest.approx(11.0, abs=0.01)
    [stop] = document["excluded_intervals"]
    assert abs(stop["start_s"] - 30.0) < 0.3 and abs(stop["end_s"] - 45.0) < 0.3  # times from the first sample
    [contact] = document["suspect_intervals"]
    assert abs(contact["start_s"] - 60.0) <= END_TOLERANCE_S + 0.15 and abs(contact["end_s"] - 63.0) <= 0.35
    assert contact["axes"] == ["fz"]
    assert "model iCubGenova04" in result.stdout.splitlines()[0]
    true = np.array(truth["secondary_matrix"])
    error = np.abs(np.array(document["matrix"]) - true).max()
    assert _leg(run_cli, clean, tmp_path / "c").exit_code == 0
    clean_document = json.loads((tmp_path / "c" / "result.json").read_text())
    assert clean_document["suspect_intervals"] == [] and clean_document["excluded_intervals"] == []
    clean_error = np.abs(np.array(clean_document["matrix"]) - true).max()
    assert error < 3 * clean_error + 0.01, (error, clean_error)
    assert _leg(run_cli, root, tmp_path / "b", "--allow-out-of-range", "--keep-suspect").exit_code in (0, 1)
    bent = np.abs(np.array(json.loads((tmp_path / "b" / "result.json").read_text())["matrix"]) - true).max()
    assert bent > 10 * error  # what the defaults guard against


def test_exclude_and_validate_window(run_cli, standing_with_a_hard_stop, tmp_path):
    import pyarrow.parquet as pq

    _, clean, _ = standing_with_a_hard_stop
    out = tmp_path / "out"
    result = _leg(run_cli, clean, out, "--exclude", "10:12", "--exclude", "50:51", "--validate-window", "70:85")
    assert result.exit_code == 0, result.output
    document = json.loads((out / "result.json").read_text())
    assert [(round(i["start_s"]), round(i["end_s"])) for i in document["excluded_intervals"]] == [(10, 12), (50, 51)]
    [validation] = document["validation"]
    assert validation["name"] == "--validate-window 70:85" and validation["rows"] > 1000
    for axis in ("fx", "fz", "ty"):
        assert validation["rms"]["new"][axis] < 0.2 * validation["rms"]["prior_offset"][axis]
    assert any("--validate-window 70:85" in c["name"] for c in document["checks"])
    samples = pq.read_table(out / "samples.parquet").to_pandas()
    lost = samples["log_row"].isna()  # every FT sample read is there, those left out on reading too
    dropped = document["dropped"]
    assert lost.sum() == dropped["stale FT samples"] + dropped["in a gap or outside right_leg stateExt:o"] > 0
    assert len(samples) == document["n_rows"] + lost.sum() and samples["time_s"].is_monotonic_increasing
    assert samples.loc[lost, "expected_fx"].isna().all() and (samples.loc[lost, "use"] == "excluded").all()
    counts = samples["use"].astype(str).value_counts()
    assert counts["train"] == document["n_train"] and counts["holdout"] == document["n_holdout"]
    assert counts["excluded"] == document["n_excluded"] + lost.sum()
    held = samples[samples["use"] == "holdout"]
    assert held["time_s"].between(70, 85).all()
    excluded = samples[(samples["use"] == "excluded") & ~lost]
    assert (excluded["reason"] == "excluded by hand").all()
    assert set(samples.loc[lost, "reason"]) == {"stale FT sample", "in a gap or outside right_leg stateExt:o"}
    # the new_* columns are the readings through the calibration written; the RMS on the window follows from them
    new = held[[f"new_{a}" for a in ("fx", "fy", "fz", "tx", "ty", "tz")]].to_numpy()
    expected = held[[f"expected_{a}" for a in ("fx", "fy", "fz", "tx", "ty", "tz")]].to_numpy()
    # the reported RMS comes from normal-equation sums (|y|^2 - 2 b.X^T y + b X^T X b): their
    # cancellation costs about eps |y|^2 / sse = 1e-16 (50 N)^2 / (0.01 N)^2, some 1e-9 relative
    np.testing.assert_allclose(np.sqrt(np.mean((new - expected) ** 2, axis=0)),
                               list(validation["rms"]["new"].values()), rtol=1e-7)
    prior = held[[f"prior_{a}" for a in ("fx", "fy", "fz", "tx", "ty", "tz")]].to_numpy()
    np.testing.assert_allclose(np.sqrt(np.mean((prior - expected) ** 2, axis=0)),
                               list(validation["rms"]["prior_offset"].values()), rtol=1e-7)


def test_validate_on_another_log_and_the_verdict(run_cli, standing_with_a_hard_stop, tmp_path):
    root, clean, _ = standing_with_a_hard_stop
    result = _leg(run_cli, clean, tmp_path / "a", "--validate-dumper", root)
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "a" / "result.json").read_text())
    [validation] = document["validation"]
    assert validation["name"].startswith("--validate-dumper") and validation["rows"] > 5000
    named = [i["name"] for i in document["inputs"]]
    assert "validation log icub/right_leg/analog:o/data.log" in named  # the other log's checksums too
    assert validation["rms"]["new"]["fz"] < 0.2 * validation["rms"]["prior_offset"]["fz"]
    # an absolute limit no fit meets: FAIL, nothing written; with --write-firmware-on-fail the XML says why
    failed = _leg(run_cli, clean, tmp_path / "b", "--tolerance-n", "0.001")
    assert failed.exit_code == 1 and not (tmp_path / "b" / "wholebodydynamics_r_leg_ft.xml").exists()
    _leg(run_cli, clean, tmp_path / "c", "--tolerance-n", "0.001", "--write-firmware-on-fail")
    xml = (tmp_path / "c" / "wholebodydynamics_r_leg_ft.xml").read_text()
    assert "WRITTEN DESPITE FAILED CHECKS" in xml and "new fit RMS fx (cross-validated)" in xml


def test_a_dumper_log_needs_its_model(run_cli, standing_with_a_hard_stop, tmp_path):
    from helpers import assert_refused

    root, _, _ = standing_with_a_hard_stop
    result = run_cli("ft-insitu", "--dumper", root, "--sensor", "r_leg_ft", "--out", tmp_path / "o")
    assert_refused(result, "--dumper needs the robot's model", "iCubGenova04", "--urdf FILE")


def test_validity_warns_where_the_log_does_not_determine_the_change():
    """Readings that barely vary along tz, a true matrix 40 % off the prior there:
    with lambda 0 the tz column is noise; its probe warns, strongly excited ones do not."""
    from calib import insitu

    rng = np.random.default_rng(1)
    n = 4000
    readings = rng.normal(0, 20.0, (n, 6))
    readings[:, 5] = rng.normal(0, 0.02, n)  # tz barely excited
    true = np.eye(6)
    true[5, 5] = 1.4
    expected = readings @ true.T + rng.normal(0, 0.05, (n, 6))
    rows = np.ones(n, bool)
    samples = insitu.Samples(readings, expected, None, 20.0, None, np.zeros(n, int))
    fit = insitu.fit_insitu(samples, rows, insitu.Prior(np.eye(6), np.zeros(6), None, "identity"),
                            insitu.FitSettings(lam=0.0, folds=0, noise_correction=False))
    assert fit.excitation.weak.sum() == 1
    probes = {p.axis: p for p in insitu.validity(fit, expected, np.eye(6)).probes}
    assert probes["tz"].warning is not None and probes["tz"].weak_share > 0.9
    assert all(probes[a].warning is None for a in ("fx", "fy", "fz", "tx", "ty"))
    assert np.all(np.abs(probes["fx"].change) < 3 * probes["fx"].std_error + 1e-9)  # no change that is not noise


def test_the_terminal_lists_at_most_five_stretches():
    from calib.procedures.insitu_outputs import _interval_lines
    from calib.screening import intervals

    mask = np.zeros(100, bool)
    mask[::10] = True
    lines = _interval_lines("suspect", intervals(mask, np.arange(100) * 0.1, "test"))
    assert len(lines) == 6 and lines[-1] == "suspect: and 5 more stretches (result.json, report)"


def test_messages_name_the_fix(run_cli, standing_with_a_hard_stop, tmp_path):
    from helpers import assert_refused

    _, clean, _ = standing_with_a_hard_stop
    assert_refused(_leg(run_cli, clean / "icub", tmp_path / "a"), "is the dumper's icub folder itself",
                   f"pass its parent, --dumper {clean}")
    assert_refused(_leg(run_cli, clean, tmp_path / "b", "--window", "500:600"), "no FT sample is left",
                   "the streams span 0 to 90.")
    payloads = tmp_path / "p.yaml"
    payloads.write_text("none: {mass_kg: 0.5, frame: r_hand, com_m: [0, 0, 0]}\n")
    folder, _, _ = _arm_log(tmp_path, 4, rows=2000)
    result = run_cli("ft-insitu", folder / "log.csv", "--prior", folder / "matrix_PRIOR.txt", "--payloads", payloads,
                     "--out", tmp_path / "c")
    assert_refused(result, "'none' is the label of the rows without a payload")


def test_a_long_log_is_screened_on_bin_means_to_the_same_ends():
    """Above COMPRESS_ABOVE rows the detectors run on bin means: the ends stay within
    0.2 s, the mask covers the rows of the stretch and nothing else."""
    from calib import screening

    rng = np.random.default_rng(5)
    n = screening.COMPRESS_ABOVE + 100_000
    time_s = np.arange(n) * DT_S
    residual = rng.normal(0, 0.1, (n, 6))
    inside = (time_s >= 1000.0) & (time_s <= 1010.0)
    residual[inside, 0] -= 5.0
    segment = np.zeros(n, dtype=np.int64)
    usable = np.ones(n, bool)
    shifts = screening.detect_shifts(residual, time_s, segment, usable)
    [found] = shifts.stretches
    assert abs(found.start_s - 1000.0) <= END_TOLERANCE_S and abs(found.end_s - 1010.0) <= END_TOLERANCE_S
    assert found.axes == ["fx"] and found.shift["fx"] == pytest.approx(-5.0, abs=0.05)
    assert shifts.mask.sum() == found.samples and shifts.mask[inside].mean() > 0.98
    stepped = screening.step_stretches(residual, time_s, segment, usable)
    assert abs(time_s[stepped].min() - 1000.0) <= END_TOLERANCE_S and abs(time_s[stepped].max() - 1010.0) <= 0.2


@pytest.fixture(scope="module")
def weakly_excited(tmp_path_factory):
    """Wrench readings (fx..tz) of the arm with the elbow and wrist fixed and no payload:
    the distal centre of mass never moves in the sensor frame, so three wrench
    directions are barely excited; the true secondary matrix is the identity."""
    from calib.robot import load_ft_sensor
    from calib.robot.icub import ARM_JOINTS
    from calib.synth import InsituLogSpec, simulate_insitu_log

    log, _, _, _ = simulate_insitu_log(InsituLogSpec(seed=2, rows=4000, payloads={}))
    model = load_ft_sensor(sensor="r_arm_ft", fixed_frame="root_link")
    log["q_elbow"] = 60.0
    log[["q_wrist_prosup", "q_wrist_pitch", "q_wrist_yaw"]] = 0.0
    columns = [f"q_{j[2:]}" if j[2:] in ARM_JOINTS else f"q_{j}" for j in model.joints]
    expected = model.expected_wrench(np.deg2rad(log[columns].to_numpy()))
    board = expected + np.random.default_rng(0).normal(0, [0.3] * 3 + [0.03] * 3, expected.shape)
    frame = log[columns + ["time_s"]].copy()
    for k, axis in enumerate(("fx", "fy", "fz", "tx", "ty", "tz")):
        frame[axis] = board[:, k]
    path = tmp_path_factory.mktemp("weak") / "log.csv"
    frame.to_csv(path, index=False)
    return path


def test_a_barely_excited_direction_leans_on_the_prior_or_warns(run_cli, weakly_excited, tmp_path):
    from helpers import assert_refused

    result = run_cli("ft-insitu", weakly_excited, "--out", tmp_path / "a", "--no-report")
    assert result.exit_code == 0, result.output
    # each axis's lambda is held to moves under 10 % along the barely excited directions
    assert "along those the result leans on the prior" in result.stdout
    assert re.search(r"moved by \d %, \d %, \d %\)", result.stdout), result.stdout
    assert "tx/L..tz/L are torques divided by the log's lever arm L = " in result.stdout
    assert "warning:" not in result.stdout
    assert "VALIDITY" not in (tmp_path / "a" / "wholebodydynamics_r_arm_ft.xml").read_text()
    # with the noise correction, lambda 0 leaves the barely excited directions with less
    # excitation than noise: the system is not positive definite, and the run says what to do
    refused = run_cli("ft-insitu", weakly_excited, "--lambda", "0", "--out", tmp_path / "c", "--no-report")
    assert_refused(refused, "not positive definite", "--lambda", "--no-noise-correction")
    # without it, lambda 0 lets noise move the matrix along the barely excited directions: the
    # validity probes warn; failed by a tolerance and written anyway, the file says both
    forced = run_cli("ft-insitu", weakly_excited, "--lambda", "0", "--no-noise-correction", "--tolerance-n", "1e-3",
                     "--write-firmware-on-fail", "--out", tmp_path / "b", "--no-report")
    assert forced.exit_code == 1
    assert "leans on the prior" not in forced.stdout and "the calibration moved along it by" in forced.stdout
    assert "warning: a load of" in forced.stdout and "check it before use under other loads" in forced.stdout
    document = json.loads((tmp_path / "b" / "result.json").read_text())
    assert document["validity"]["warnings"] and document["validity"]["advice"]
    xml = (tmp_path / "b" / "wholebodydynamics_r_arm_ft.xml").read_text()
    assert xml.count("VALIDITY WARNING") == len(document["validity"]["warnings"])
    assert "WRITTEN DESPITE FAILED CHECKS" in xml
    from calib.wbd import read_secondary

    np.testing.assert_array_equal(read_secondary(tmp_path / "b" / "wholebodydynamics_r_arm_ft.xml",
                                                 "r_arm_ft").matrix, document["matrix"])


def test_firmware_files_written_on_fail_name_the_failed_checks(tmp_path):
    folder, _, _ = _arm_log(tmp_path, 4, rows=3000)
    from calib.procedures.ft_insitu import InsituOptions, InsituRequest, run_ft_insitu

    request = InsituRequest(log_path=folder / "log.csv", prior_path=folder / "matrix_PRIOR.txt",
                            payloads_path=folder / "payloads.yaml", options=InsituOptions(tolerance_n=1e-3),
                            serial="SN7", write_firmware_on_fail=True)
    outcome = run_ft_insitu(request, out_dir=tmp_path / "out", write_report=False)
    assert outcome.exit_code == 1
    note = (tmp_path / "out" / "FAILED_CHECKS.txt").read_text()
    assert "written with --write-firmware-on-fail" in note and "prior + refitted offset RMS fx" not in note
    assert "new fit RMS fx (cross-validated)" in note
    assert (tmp_path / "out" / "matrix_SN7.txt").is_file()


@pytest.mark.parametrize("seed", range(4))
def test_median_is_numpys(seed):
    """screening.median gives np.median(axis=0)'s numbers exactly: odd and even counts,
    columns and 1-D values, ties, infinities, NaN, one or two values."""
    from calib import screening

    rng = np.random.default_rng(seed)
    cases = [rng.normal(size=(int(rng.integers(1, 2000)), 6)) * 100, rng.integers(-3, 4, (1001, 3)).astype(float),
             rng.normal(size=int(rng.integers(1, 5000))), np.array([[1.0, -np.inf], [np.inf, 2.0], [3.0, np.inf]]),
             np.array([[1.0, np.nan], [2.0, 3.0]]), np.array([5.0, 7.0]), np.array([[2.0, 1.0]])]
    for values in cases:
        np.testing.assert_array_equal(screening.median(values), np.median(values, axis=0))
    assert isinstance(screening.median(cases[2]), float)
