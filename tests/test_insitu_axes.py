"""ft-insitu per axis: each axis chooses its own lambda to hold beyond the log (or keeps
the prior's row), options that would make the cross-validation meaningless, samples.parquet
against the log, and one judgement of "determined by the log"."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from helpers import assert_refused
from calib.firmware import format_matrix_txt, quantize

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A simulated arm log: 12000 rows at 100 Hz (120 s), four payload recordings, counts
    from a known matrix, 4 counts of noise, a temperature drift of 6 C."""
    from calib.procedures.ft_insitu import InsituSimulation, run_simulate_insitu

    out = tmp_path_factory.mktemp("axes")
    run_simulate_insitu(InsituSimulation(seed=4, rows=12000), out_dir=out)
    truth = json.loads((out / "truth.json").read_text())
    return out, np.array(truth["matrix"]), pd.read_csv(out / "log.csv")


def _add_wrench(log: pd.DataFrame, matrix: np.ndarray, wrench: np.ndarray) -> pd.DataFrame:
    """The log with `wrench` (rows x 6, N and N m) added to what the sensor measures."""
    frame = log.copy()
    channels = [f"ch{c}" for c in range(6)]
    frame[channels] = np.rint(frame[channels].to_numpy() + np.linalg.solve(matrix, wrench.T).T).astype(int)
    return frame


def _prior_off_on(matrix: np.ndarray, rows, path, relative: float = 0.03, seed: int = 11) -> np.ndarray:
    """A firmware prior equal to the truth except on `rows` (entries off by `relative`,
    random); written to `path`, returned as read back (quantised)."""
    from calib.firmware import read_firmware_file

    rng = np.random.default_rng(seed)
    prior = matrix.copy()
    prior[list(rows)] *= 1 + relative * rng.standard_normal((len(rows), 6))
    path.write_text(format_matrix_txt(quantize(prior)))
    return read_firmware_file(path).matrix


def _run(run_cli, folder, log_name, prior, out, *extra):
    result = run_cli("ft-insitu", folder / log_name, "--prior", prior, "--payloads", folder / "payloads.yaml",
                     "--temperature", "--no-report", "--out", out, *extra)
    document = json.loads((out / "result.json").read_text()) if (out / "result.json").exists() else None
    return result, document


def _row_error(matrix, truth) -> np.ndarray:
    """Per row: |C_row - C_true_row| / |C_true_row|."""
    return np.linalg.norm(np.asarray(matrix) - truth, axis=1) / np.linalg.norm(truth, axis=1)


def test_a_recalibration_replaces_the_axes_the_log_improves_and_keeps_the_others(run_cli, sim, tmp_path):
    """The prior is right on every axis but fy and fz (3 % off); fx, ty and tz carry a slow
    model error (AR(1) over 2 s: 0.3 N, 0.03 and 0.02 N m) that a free fit chases. One
    lambda for the six axes (--lambda 0, what the total error chose before) makes fx, ty
    and tz worse than the prior with its offset refitted and fails; per axis, fy and fz are
    replaced (their matrix rows 3x nearer the truth), fx, ty and tz keep the prior's row
    exactly, and the run passes."""
    from scipy.signal import lfilter

    folder, truth, log = sim
    rng = np.random.default_rng(11)
    rho = np.exp(-0.01 / 2.0)
    error = np.zeros((len(log), 6))
    for k, amplitude in ((0, 0.3), (4, 0.03), (5, 0.02)):
        error[:, k] = amplitude * lfilter([np.sqrt(1 - rho**2)], [1, -rho], rng.standard_normal(len(log)))
    _add_wrench(log, truth, error).to_csv(tmp_path / "log.csv", index=False)
    (tmp_path / "payloads.yaml").write_text((folder / "payloads.yaml").read_text())
    prior = _prior_off_on(truth, (1, 2), tmp_path / "prior.txt")

    result, document = _run(run_cli, tmp_path, "log.csv", tmp_path / "prior.txt", tmp_path / "axes")
    assert result.exit_code == 0, result.output
    axes = document["axes"]
    assert [axes[a]["choice"] for a in ("fx", "fy", "fz", "ty", "tz")] == ["kept", "replaced", "replaced", "kept",
                                                                           "kept"], axes
    assert all(axes[a]["pass"] for a in AXES)
    matrix = np.array(document["matrix"])
    for k in (0, 4, 5):
        np.testing.assert_array_equal(matrix[k], prior[k])  # the prior's row, exactly
        assert document["lambda"][AXES[k]] is None and axes[AXES[k]]["standard_errors_better_than_prior"] == 0
    for k in (1, 2):
        assert _row_error(matrix, truth)[k] < _row_error(prior, truth)[k] / 3
        new, reference = axes[AXES[k]]["cv_rms_by_time"]["new"], axes[AXES[k]]["cv_rms_by_time"]["prior_offset"]
        assert new < reference / 2 and axes[AXES[k]]["standard_errors_better_than_prior"] > 1
        assert axes[AXES[k]]["cv_rms_by_posture"]["new"] < axes[AXES[k]]["cv_rms_by_posture"]["prior_offset"] / 2
    assert "per axis: fx kept" in result.stdout

    result, single = _run(run_cli, tmp_path, "log.csv", tmp_path / "prior.txt", tmp_path / "one", "--lambda", "0")
    assert result.exit_code == 1, result.output
    failed = {c["name"].split()[3] for c in single["checks"] if not c["pass"]}
    assert failed == {"fx", "ty", "tz"}, single["checks"]
    assert {a for a in AXES if not single["axes"][a]["pass"]} == {"fx", "ty", "tz"}


def test_a_posture_dependent_model_error_does_not_bend_the_matrix_beyond_the_log(run_cli, sim, tmp_path):
    """An unmodelled cable force growing with the shoulder pitch (0 to 2 N on fx and 0.1
    N m on tz across its range); the prior 3 % off on fy and fz only. Calibrated on the
    postures below the median shoulder pitch, judged (--validate-log) on those above: no
    axis is worse there than the prior with its offset refitted by more than 15 %, and
    the matrix is no farther from the truth than the prior. One lambda of 0 for every
    axis absorbs the cable into the matrix, which then lies farther from the truth than
    the prior (the test's teeth)."""
    folder, truth, log = sim
    pitch = log["q_shoulder_pitch"].to_numpy()
    share = (pitch - pitch.min()) / np.ptp(pitch)
    cable = np.zeros((len(log), 6))
    cable[:, 0], cable[:, 5] = 2.0 * share, 0.1 * share
    frame = _add_wrench(log, truth, cable)
    low = pitch < np.median(pitch)
    frame[low].to_csv(tmp_path / "low.csv", index=False)
    frame[~low].to_csv(tmp_path / "high.csv", index=False)
    (tmp_path / "payloads.yaml").write_text((folder / "payloads.yaml").read_text())
    prior = _prior_off_on(truth, (1, 2), tmp_path / "prior.txt")
    scale = np.abs(truth).max(axis=1, keepdims=True)

    def matrix_error(document):
        return float(np.linalg.norm((np.array(document["matrix"]) - truth) / scale))

    prior_error = float(np.linalg.norm((prior - truth) / scale))
    result, document = _run(run_cli, tmp_path, "low.csv", tmp_path / "prior.txt", tmp_path / "a", "--validate-log",
                            tmp_path / "high.csv")
    [judged] = document["validation"]
    ratio = {a: judged["rms"]["new"][a] / judged["rms"]["prior_offset"][a] for a in AXES}
    assert max(ratio.values()) <= 1.15, ratio
    assert matrix_error(document) <= prior_error, (matrix_error(document), prior_error)
    assert document["axes"]["fy"]["choice"] == document["axes"]["fz"]["choice"] == "replaced"
    _, single = _run(run_cli, tmp_path, "low.csv", tmp_path / "prior.txt", tmp_path / "b", "--lambda", "0",
                     "--validate-log", tmp_path / "high.csv")
    assert matrix_error(single) > 2 * prior_error


def test_folds_0_needs_a_lambda_and_cannot_pass_without_a_validation(run_cli, sim, tmp_path):
    """--folds 0 judges in-sample, where a new matrix always beats the prior: without
    --lambda it is refused; with it the run fails unless a validation judges it."""
    folder, _, _ = sim
    prior = folder / "matrix_PRIOR.txt"
    result, _ = _run(run_cli, folder, "log.csv", prior, tmp_path / "a", "--folds", "0")
    assert_refused(result, "--folds 0", "--lambda")
    assert not (tmp_path / "a").exists()
    result, document = _run(run_cli, folder, "log.csv", prior, tmp_path / "b", "--folds", "0", "--lambda", "0")
    assert result.exit_code == 1, result.output
    assert "new fit judged on samples it has not seen: NO" in result.stdout
    assert not list((tmp_path / "b").glob("matrix_*.txt"))  # a failed run writes no file to flash
    result, document = _run(run_cli, folder, "log.csv", prior, tmp_path / "c", "--folds", "0", "--lambda", "0",
                            "--validate-window", "60:90")
    names = [c["name"] for c in document["checks"]]
    assert "new fit judged on samples it has not seen" in names and all(
        c["pass"] for c in document["checks"] if c["name"] == "new fit judged on samples it has not seen")
    assert any("--validate-window 60:90" in name for name in names)
    assert not any("(in-sample)" in name for name in names)  # in-sample comparisons are no checks


def test_folds_that_cut_blocks_shorter_than_five_seconds_are_refused(run_cli, sim, tmp_path):
    """50 folds of a 120 s log are blocks of 2.4 s, each predicted by its neighbours."""
    folder, _, _ = sim
    result, _ = _run(run_cli, folder, "log.csv", folder / "matrix_PRIOR.txt", tmp_path / "a", "--folds", "50")
    assert_refused(result, "50 folds", "shorter than 5 s", "pass --folds 24 or fewer")
    assert not (tmp_path / "a").exists()


def test_kept_suspect_stretches_fail_the_run(run_cli, sim, tmp_path):
    """A 12 s contact of +15 N on fx kept by --keep-suspect: the matrix absorbs it and no
    check can validate that, so the run fails, names why, and writes no file to flash;
    left out (the default), the run passes."""
    folder, truth, log = sim
    contact = np.zeros((len(log), 6))
    contact[((log["time_s"] >= 8.0) & (log["time_s"] <= 20.0)).to_numpy(), 0] = 15.0
    _add_wrench(log, truth, contact).to_csv(tmp_path / "log.csv", index=False)
    (tmp_path / "payloads.yaml").write_text((folder / "payloads.yaml").read_text())
    prior = folder / "matrix_PRIOR.txt"
    result, document = _run(run_cli, tmp_path, "log.csv", prior, tmp_path / "kept", "--keep-suspect")
    assert result.exit_code == 1, result.output
    [verdict] = [line for line in result.stdout.splitlines() if line.startswith("FAIL")]
    assert "suspect samples kept in the fit (--keep-suspect)" in verdict, verdict
    assert not list((tmp_path / "kept").glob("matrix_*.txt"))
    result, document = _run(run_cli, tmp_path, "log.csv", prior, tmp_path / "default")
    assert result.exit_code == 0, result.output
    assert document["suspect_intervals"] and list((tmp_path / "default").glob("matrix_*.txt"))


def test_samples_parquet_carries_the_raw_readings_and_joint_angles_of_the_log(run_cli, sim, tmp_path):
    """Every row of samples.parquet holds the log's own counts, temperature and joint
    angles (in rad; the log's are degrees), so an exclusion can be checked from the file:
    the rows left out for a joint past its limit show that joint past its limit."""
    import pyarrow.parquet as pq
    from calib.robot import load_ft_sensor

    folder, _, log = sim
    model = load_ft_sensor(sensor="r_arm_ft", fixed_frame="root_link")
    k = list(model.joints).index("r_shoulder_pitch")
    frame = log.copy()
    frame.loc[400:449, "q_shoulder_pitch"] = np.rad2deg(model.lower_rad[k]) - 12.0
    frame.to_csv(tmp_path / "log.csv", index=False)
    (tmp_path / "payloads.yaml").write_text((folder / "payloads.yaml").read_text())
    result, _ = _run(run_cli, tmp_path, "log.csv", folder / "matrix_PRIOR.txt", tmp_path / "out")
    assert result.exit_code in (0, 1), result.output
    table = pq.read_table(tmp_path / "out" / "samples.parquet").to_pandas()
    assert len(table) == len(frame) and table["log_row"].tolist() == list(range(len(frame)))
    for c in range(6):
        np.testing.assert_array_equal(table[f"ch{c}_counts"], frame[f"ch{c}"])
    np.testing.assert_array_equal(table["temperature_c"], frame["temperature_c"])
    short = {"r_shoulder_pitch": "q_shoulder_pitch", "r_elbow": "q_elbow", "torso_pitch": "q_torso_pitch"}
    for joint, column in short.items():
        # float32: within half a unit in the last place of the log's angle in rad
        np.testing.assert_allclose(table[f"q_{joint}_rad"], np.deg2rad(frame[column]), rtol=6e-8, atol=1e-12)
    past = table["reason"].astype(str).str.startswith("joint past its URDF limits")
    outside = table["q_r_shoulder_pitch_rad"] < model.lower_rad[k] - np.deg2rad(5)
    assert outside.sum() == 50 and past[outside].all()  # every sample past the limit is left out for it


def test_samples_parquet_of_a_dumper_log_carries_the_board_wrench(run_cli, tmp_path):
    """A dumper log's readings are the board's wrench: board_fx_n..board_tz_nm, equal to
    the log's analog:o values; the joint angles are the interpolated positions in rad."""
    import pyarrow.parquet as pq
    from calib.robot import load_ft_sensor
    from calib.sources.dumper import PortMap, read_dumper_log
    from calib.synth import DumperLogSpec, simulate_dumper_log

    simulate_dumper_log(tmp_path / "dump", DumperLogSpec(seed=1, seconds=30.0))
    result = run_cli("ft-insitu", "--dumper", tmp_path / "dump", "--model", "iCubGenova04", "--sensor", "r_leg_ft",
                     "--fixed-frame", "l_sole", "--no-report", "--out", tmp_path / "out")
    assert result.exit_code in (0, 1), result.output
    table = pq.read_table(tmp_path / "out" / "samples.parquet").to_pandas()
    model = load_ft_sensor("iCubGenova04", sensor="r_leg_ft", fixed_frame="l_sole")
    aligned = read_dumper_log(tmp_path / "dump", model.joints, model.revolute, PortMap(), "r_leg_ft")
    read = table[table["log_row"].notna()]
    names = ["board_fx_n", "board_fy_n", "board_fz_n", "board_tx_nm", "board_ty_nm", "board_tz_nm"]
    np.testing.assert_array_equal(read[names].to_numpy(), aligned.readings)
    np.testing.assert_array_equal(read[f"q_{model.joints[0]}_rad"].to_numpy(), aligned.position[:, 0].astype(np.float32))
    assert table[table["log_row"].isna()][f"q_{model.joints[0]}_rad"].isna().all()


def test_posture_folds_hold_out_regions_of_load_space():
    """Every fit row is judged by exactly one posture fold, the training set of a fold is
    every other fit row, and the same log gives the same folds."""
    from calib import insitu

    rng = np.random.default_rng(5)
    n = 3000
    wrench = np.concatenate([rng.normal(centre, 1.0, (n // 3, 6)) for centre in (-10.0, 0.0, 10.0)])
    readings = wrench + rng.normal(0, 0.1, wrench.shape)
    samples = insitu.Samples(readings, wrench, None, 20.0, None, np.zeros(n, int))
    rows = np.ones(n, bool)
    rows[:10] = False
    scale = insitu.column_scale(readings, None, 20.0)
    folds = insitu.posture_folds(samples.centred(rows, scale), 3)
    assert folds.n_folds == 3 and set(folds.fold_of_row[~rows]) == {-1}
    for k in range(3):
        train, test = folds.train_test(k)
        assert test.n == np.sum(folds.fold_of_row == k) and train.n + test.n == rows.sum()
        judged = folds.fold_of_row == k
        assert np.ptp(np.round(wrench[judged].mean(axis=1) / 10)) == 0  # one cluster of the three
        np.testing.assert_allclose(test.xtx, insitu.accumulate(readings, None, 20.0, wrench, judged, scale).xtx)
    again = insitu.posture_folds(samples.centred(rows, scale), 3)
    np.testing.assert_array_equal(again.fold_of_row, folds.fold_of_row)


@pytest.mark.parametrize("seed, true_tz", [(1, 1.4), (2, 1.4), (3, 1.0), (4, 1.15), (5, 2.0)])
def test_determined_and_not_determined_never_meet_on_the_same_quantity(seed, true_tz):
    """tz barely excited (readings 0.02 against 20 on the others), the true tz gain from 1
    to 2 against a prior of 1, lambda 0: the identifiability sentence about the tz
    direction and the tz probe's warning judge the change by the same standard errors,
    so one never says "determined by the log" while the other says "the log does not
    determine that change"."""
    from calib import insitu

    rng = np.random.default_rng(seed)
    n = 4000
    readings = rng.normal(0, 20.0, (n, 6))
    readings[:, 5] = rng.normal(0, 0.02, n)
    true = np.eye(6)
    true[5, 5] = true_tz
    expected = readings @ true.T + rng.normal(0, 0.05 * seed, (n, 6))
    samples = insitu.Samples(readings, expected, None, 20.0, None, np.zeros(n, int))
    prior = insitu.Prior(np.eye(6), np.zeros(6), None, "identity")
    fit = insitu.fit_insitu(samples, np.ones(n, bool), prior, insitu.FitSettings(lam=0.0, folds=0,
                                                                                 noise_correction=False))
    sentence = insitu.identifiability(fit, prior)
    warning = {p.axis: p.warning or "" for p in insitu.validity(fit, expected, np.eye(6)).probes}["tz"]
    assert "tz/L" in sentence
    assert not ("determined by the log despite" in sentence and "does not determine" in warning), (sentence, warning)
    assert not ("not determined by the log" in sentence and "the log determines that change" in warning)
    moves = insitu.weak_direction_moves(fit.betas["new"], prior.matrix, fit.data_covariance, fit.excitation)
    [(moved, z, determined)] = moves
    assert determined == (z > insitu.PROBE_Z) or moved < insitu.PROBE_CHANGE_SHARE


def test_a_change_spread_over_components_is_judged_as_a_whole():
    """Six components of 0.05 each (none over the 10 % of a unit probe alone, 12.2 % as a
    whole): with standard errors of 1 the move is 0.122 standard errors long, so the log
    does not determine it (every component within two standard errors is named); with
    0.001 it is 122 standard errors long and determined; an unknown error determines
    nothing; a single large component keeps the per-component rule."""
    from calib.insitu.validity import move_z, undetermined_components

    weights = np.ones(6)
    spread = np.full(6, 0.05)
    assert move_z(spread, np.ones(6), weights) == pytest.approx(np.sqrt(6) * 0.05)
    assert undetermined_components(spread, np.ones(6), weights, 1.0).all()
    assert move_z(spread, np.full(6, 1e-3), weights) == pytest.approx(np.sqrt(6) * 50)
    assert not undetermined_components(spread, np.full(6, 1e-3), weights, 1.0).any()
    assert undetermined_components(spread, np.full(6, np.nan), weights, 1.0).all()
    single = np.array([0.5, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(undetermined_components(single, np.ones(6), weights, 1.0), [1, 0, 0, 0, 0, 0])
    assert not undetermined_components(single, np.full(6, 0.01), weights, 1.0).any()
    # below the 10 % counted as a change nothing is undetermined, whatever the errors
    assert not undetermined_components(np.full(6, 0.03), np.ones(6), weights, 1.0).any()
