"""In-situ FT calibration: expected wrench, truth recovery, regularisation limits, hold-out."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from helpers import assert_refused, write_csv
from calib import insitu
from calib.robot import load_ft_sensor, load_robot
from calib.robot.kinematics import batch_joint_placements
from calib.firmware import format_matrix_txt


@pytest.fixture(scope="module")
def arm():
    return load_robot()


@pytest.fixture(scope="module")
def load():
    """The right arm FT sensor, robot on a pole (root_link fixed): torso and arm joints move."""
    return load_ft_sensor(sensor="r_arm_ft", fixed_frame="root_link")


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    from calib.procedures.ft_insitu import InsituSimulation, run_simulate_insitu

    out = tmp_path_factory.mktemp("insitu")
    run_simulate_insitu(InsituSimulation(seed=4, rows=12000), out_dir=out)
    return out


def test_batch_kinematics_equal_pinocchio(arm):
    import pinocchio as pin

    rng = np.random.default_rng(0)
    q = rng.uniform(arm.lower_rad, arm.upper_rad, (30, len(arm.joints)))
    rotations, translations = batch_joint_placements(arm, q)
    for k in range(30):
        pin.forwardKinematics(arm.model, arm.data, arm.configuration(q[k : k + 1])[0])
        for j in range(1, arm.model.njoints):
            np.testing.assert_allclose(rotations[k, j], arm.data.oMi[j].rotation, atol=1e-13)
            np.testing.assert_allclose(translations[k, j], arm.data.oMi[j].translation, atol=1e-13)


def test_expected_wrench_agrees_with_idyntree_kinematics_and_link_inertias(load):
    """Independent computation: iDynTree's link placements and the URDF link inertias
    (iDynTree keeps every link, fixed joints included) summed over the links below the
    sensor's child link; weight in the sensor (= child link) frame, torque about its origin."""
    import idyntree.bindings as idt

    rng = np.random.default_rng(7)
    q = rng.uniform(load.lower_rad, load.upper_rad, (25, len(load.joints)))
    ours = load.expected_wrench(q)
    loader = idt.ModelLoader()
    assert loader.loadModelFromFile(str(load.urdf))
    model = loader.model().copy()
    kin_dyn = idt.KinDynComputations()
    kin_dyn.loadRobotModel(model)
    traversal = idt.Traversal()
    model.computeFullTreeTraversal(traversal)
    child = model.getLinkIndex("r_upper_arm")

    def below(link):
        while True:
            if link == child:
                return True
            parent = traversal.getParentLinkFromLinkIndex(link)
            if parent is None:
                return False
            link = parent.getIndex()

    distal = [i for i in range(model.getNrOfLinks()) if below(i)]
    n = model.getNrOfDOFs()
    names = [model.getJointName(k) for k in range(n)]
    g = np.array([0.0, 0.0, -9.81])
    for k in range(25):
        joints = np.zeros(n)
        for i, name in enumerate(load.joints):
            joints[names.index(name)] = q[k, i]
        kin_dyn.setRobotState(np.eye(4), joints, np.zeros(6), np.zeros(n), g)
        sensor = kin_dyn.getWorldTransform("r_upper_arm").asHomogeneousTransform().toNumPy()
        force, torque = np.zeros(3), np.zeros(3)
        for link in distal:
            inertia = model.getLink(link).getInertia()
            transform = kin_dyn.getWorldTransform(link).asHomogeneousTransform().toNumPy()
            com = transform[:3, :3] @ inertia.getCenterOfMass().toNumPy() + transform[:3, 3]
            force += inertia.getMass() * g
            torque += np.cross(com - sensor[:3, 3], inertia.getMass() * g)
        reference = np.concatenate([sensor[:3, :3].T @ force, sensor[:3, :3].T @ torque])
        np.testing.assert_allclose(ours[k], reference, atol=1e-12)
    assert np.linalg.norm(ours[0, :3]) == pytest.approx(load.total_mass_kg * 9.81, rel=1e-12)


def test_payload_adds_its_weight(load):
    q = np.zeros((1, len(load.joints)))
    payload = load.point_mass_in_frame("r_hand", 0.7, (0.0, 0.0, 0.0))
    difference = load.expected_wrench(q, [[payload]]) - load.expected_wrench(q)
    assert np.linalg.norm(difference[0, :3]) == pytest.approx(0.7 * 9.81, rel=1e-12)


def test_payloads_grouped_by_row_give_each_rows_own_wrench(load):
    """ft-insitu passes the payloads as groups of rows (RowPayloads: a label's point
    masses and, per row, its label), a million rows costing no list per row. Each row's
    wrench must be exactly that of its own payload computed alone, across the chunks of
    the two-thread path (more rows than WRENCH_CHUNK_ROWS, not a multiple of it), the same
    as with a list per row; an empty payload adds nothing."""
    from calib.robot.ft_sensor import RowPayloads
    from calib.robot.kinematics import WRENCH_CHUNK_ROWS

    rng = np.random.default_rng(3)
    n = WRENCH_CHUNK_ROWS + 1234
    q = rng.uniform(-0.6, 0.6, (n, len(load.joints)))
    masses = ([], [load.point_mass_in_frame("r_hand", 0.7, (0.01, 0.0, 0.02))],
              [load.point_mass_in_frame("r_hand", 1.2, (0.0, 0.03, 0.0)),
               load.point_mass_in_frame("r_forearm", 0.3, (0.0, 0.0, 0.05))])
    index = rng.integers(0, len(masses), n)
    grouped = load.expected_wrench(q, RowPayloads(masses, index))
    assert np.array_equal(grouped, load.expected_wrench(q, [masses[k] for k in index]))
    for k, points in enumerate(masses):
        rows = np.flatnonzero(index == k)[:5000]
        alone = load.expected_wrench(q[rows], [points] * len(rows)) if points else load.expected_wrench(q[rows])
        assert np.array_equal(grouped[rows], alone)
    with pytest.raises(ValueError, match="rows of payloads"):
        load.expected_wrench(q[:10], RowPayloads(masses, index[:9]))


def _fit(sim, tmp_path, **options):
    from calib.procedures.ft_insitu import InsituOptions, InsituRequest, run_ft_insitu

    request = InsituRequest(log_path=sim / "log.csv", prior_path=sim / "matrix_PRIOR.txt",
                            payloads_path=sim / "payloads.yaml", options=InsituOptions(**options))
    outcome = run_ft_insitu(request, out_dir=tmp_path / "out", write_report=False)
    return outcome, json.loads((tmp_path / "out" / "result.json").read_text())


def test_recovers_matrix_offset_and_temperature_terms(sim, tmp_path):
    outcome, result = _fit(sim, tmp_path, temperature=True, lam=0.0)
    truth = json.loads((sim / "truth.json").read_text())
    true_matrix = np.array(truth["matrix"])
    z = (np.array(result["matrix"]) - true_matrix) / np.array(result["matrix_std_error"])
    assert np.abs(z).max() < 4.5, np.abs(z).max()  # 36 entries; the noise correction removes the dilution bias
    np.testing.assert_allclose(result["temperature_coefficients"], truth["temperature_coefficients"],
                               atol=0.01, rtol=0.1)
    np.testing.assert_allclose(result["offset"], truth["offset"], atol=1.5)  # counts; noise 4 per row
    np.testing.assert_allclose(result["noise"], np.sqrt(truth["noise_lsb"] ** 2 + 1 / 12), rtol=0.05)
    assert result["identifiable"] is True and outcome.exit_code == 0


def test_without_noise_correction_the_matrix_is_diluted(sim, tmp_path):
    _, corrected = _fit(sim, tmp_path, temperature=True, lam=0.0)
    _, plain = _fit(sim, tmp_path, temperature=True, lam=0.0, noise_correction=False)
    truth = np.array(json.loads((sim / "truth.json").read_text())["matrix"])
    error = lambda r: np.abs(np.array(r["matrix"]) - truth).sum()  # noqa: E731
    assert error(corrected) < 0.5 * error(plain)


def _equations(seed=0, n=3000):
    rng = np.random.default_rng(seed)
    counts = rng.normal(0, 3000, (n, 6)) + 500
    temperature = rng.uniform(20, 40, n)
    wrench = counts @ rng.normal(0, 0.01, (6, 6)).T + rng.normal(0, 0.1, (n, 6))
    scale = insitu.column_scale(counts, temperature, 20.0)
    equations = insitu.accumulate(counts, temperature, 20.0, wrench, np.ones(n, bool), scale)
    return counts, temperature, wrench, equations


def test_lambda_zero_is_ordinary_least_squares():
    counts, temperature, wrench, equations = _equations()
    prior = np.random.default_rng(1).normal(0, 0.01, (6, 6))
    beta = insitu.solve(equations, prior, 0.0)
    x = insitu.regressor(counts, temperature, 20.0)
    reference, *_ = np.linalg.lstsq(x, wrench, rcond=None)
    np.testing.assert_allclose(beta, reference, rtol=1e-8, atol=1e-12)


def _offset_log(seed=5, n=20000, offset_counts=3e4, offset_n=1e4, sigma_n=1e-3):
    """Readings with large offsets (counts about `offset_counts`, wrenches about
    `offset_n` N) that vary by about 100 counts and 1 N, a known matrix and offset term,
    and white wrench noise `sigma_n` (N)."""
    rng = np.random.default_rng(seed)
    counts = offset_counts + rng.normal(0, 100, (n, 6))
    matrix = 0.01 * np.eye(6) + rng.normal(0, 1e-4, (6, 6))
    offset_term = offset_n - counts.mean(axis=0) @ matrix.T
    wrench = counts @ matrix.T + offset_term + rng.normal(0, sigma_n, (n, 6))
    return counts, wrench, matrix, offset_term


def test_the_residual_sum_of_squares_keeps_its_digits_with_large_offsets():
    """Sums about zero would cancel 14 of 16 digits here (wrench^2 about 1e8 N^2 per row
    against a residual of 1e-6 N^2): accumulated about a reference row, the RMS of the
    true coefficients matches the RMS of the residuals computed row by row to 1e-6, and
    the solve recovers the matrix and offset within their noise."""
    counts, wrench, matrix, offset_term = _offset_log()
    n = len(counts)
    scale = insitu.deviation_scale(counts, None, 20.0)
    equations = insitu.accumulate(counts, None, 20.0, wrench, np.ones(n, bool), scale)
    truth = np.vstack([matrix.T, offset_term])
    direct = np.sqrt(np.mean((wrench - counts @ matrix.T - offset_term) ** 2, axis=0))
    np.testing.assert_allclose(equations.rms(truth), direct, rtol=1e-6)
    beta = insitu.solve(equations, np.eye(6) * 0.01, 0.0)
    # standard errors: 1e-3 N / (sqrt(n) 100 counts) = 7e-8 per count on C; b through C v_mean
    np.testing.assert_allclose(beta[:6].T, matrix, atol=1e-6)
    np.testing.assert_allclose(beta[6], offset_term, atol=0.05)
    np.testing.assert_allclose(equations.rms(beta), direct, rtol=1e-3)  # the fit is as good as the truth


def test_a_noise_correction_that_leaves_the_system_indefinite_fails_loudly():
    """Channel 5 varies by 0.5 counts while its noise is said to be 2 counts: the
    corrected system X^T X - n Sigma is indefinite and the Cholesky solve refuses it
    (a plain solve would return a saddle point); with a penalty larger than the
    correction it is positive definite again and channel 5's column stays the prior's."""
    rng = np.random.default_rng(8)
    n = 5000
    counts = rng.normal(0, 100, (n, 6))
    counts[:, 5] = rng.normal(0, 0.5, n)
    prior = 0.01 * np.eye(6)
    wrench = counts @ prior.T + rng.normal(0, 0.01, (n, 6))
    scale = insitu.deviation_scale(counts, None, 20.0)
    equations = insitu.accumulate(counts, None, 20.0, wrench, np.ones(n, bool), scale)
    noise_var = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 4.0])
    with pytest.raises(np.linalg.LinAlgError):
        insitu.solve(equations, prior, 0.0, noise_var_counts=noise_var)
    beta = insitu.solve(equations, prior, 1e4 * n * 4.0, noise_var_counts=noise_var)
    # the penalty outweighs the over-correction 1e4:1, so the column is the prior's to 1e-4 relative
    np.testing.assert_allclose(beta[5], prior[:, 5], atol=1e-5)


def test_the_reported_condition_number_is_that_of_the_system_solved():
    """The fit's condition number is the 2-norm condition of the penalised, noise-corrected
    system in its scaled columns about the reference row, built here row by row; it is
    the log's (offsets of 3e4 counts change it by under 1 %), unlike that of the raw
    normal equations X^T X (which the offsets make about 1e6 times larger)."""
    rng = np.random.default_rng(9)
    n, lam = 5000, 1e3
    t = np.arange(n) * 0.01
    # smooth readings (sines of distinct periods) with 0.5 counts of white noise: the
    # noise estimate from second differences sees the noise, not the motion
    counts = 3e4 + 100 * np.sin(2 * np.pi * np.outer(t, [0.11, 0.17, 0.23, 0.31, 0.37, 0.43]) + rng.uniform(0, 6, 6))
    counts += rng.normal(0, 0.5, counts.shape)
    matrix = 0.01 * np.eye(6) + rng.normal(0, 1e-4, (6, 6))
    wrench = counts @ matrix.T + rng.normal(0, 1e-3, (n, 6))

    def fitted(c):
        samples = insitu.Samples(c, wrench, None, 20.0, t, np.zeros(n, int))
        return insitu.fit_insitu(samples, np.ones(n, bool), insitu.Prior(matrix, np.zeros(6), None, "truth"),
                                 insitu.FitSettings(lam=lam, folds=0))

    fit = fitted(counts)
    assert 0.3 < fit.noise.mean() < 0.7  # the correction is part of the system
    x_ref, _ = insitu.reference_row(counts, None, 20.0, wrench)
    x = (insitu.regressor(counts, None, 20.0) - x_ref) / fit.scale
    penalty = np.zeros(7)
    penalty[:6] = (lam - n * fit.noise**2) / fit.scale[:6] ** 2
    assert fit.condition == pytest.approx(np.linalg.cond(x.T @ x + np.diag(penalty)), rel=1e-6)
    assert fitted(counts - 3e4).condition == pytest.approx(fit.condition, rel=0.01)
    raw = insitu.regressor(counts, None, 20.0)
    assert np.linalg.cond(raw.T @ raw) > 1e6 * fit.condition


def _coverage(correlation_s: float, seeds: int = 100, seconds: float = 1200.0, dt_s: float = 0.1) -> float:
    """Share of the 36 matrix entries whose 95 % interval (1.96 reported standard errors)
    holds the truth, over `seeds` logs: slow smooth postures (readings as sums of sines of
    periods from 20 to 200 s) and wrench errors of 0.05 N, white or AR(1) with
    correlation time `correlation_s` (the slow model error of a real log)."""
    n = int(seconds / dt_s)
    t = np.arange(n) * dt_s
    covered = []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        periods = rng.uniform(20, 200, (3, 6))
        readings = sum(100 * np.sin(2 * np.pi * t[:, None] / periods[k] + rng.uniform(0, 6, 6)) for k in range(3))
        truth = 0.01 * np.eye(6) + rng.normal(0, 1e-3, (6, 6))
        white = rng.normal(0, 0.05, (n, 6))
        if correlation_s > 0:  # AR(1): e_t = rho e_(t-1) + sqrt(1 - rho^2) w_t, stationary with the same variance
            rho = np.exp(-dt_s / correlation_s)
            from scipy.signal import lfilter

            white = lfilter([np.sqrt(1 - rho**2)], [1, -rho], white, axis=0)
        wrench = readings @ truth.T + 2.0 + white
        samples = insitu.Samples(readings, wrench, None, 20.0, t, np.zeros(n, int))
        fit = insitu.fit_insitu(samples, np.ones(n, bool), insitu.Prior(np.eye(6) * 0.01, np.zeros(6), None, "p"),
                                insitu.FitSettings(lam=0.0, folds=0, noise_correction=False))
        covered.append(np.abs(fit.beta[:6].T - truth) <= 1.96 * fit.matrix_std)
    return float(np.mean(covered))


@pytest.mark.parametrize("correlation_s", [0.0, 1.0])
def test_the_95_percent_intervals_of_the_matrix_cover_the_truth_with_correlated_errors(correlation_s):
    """On white errors and on AR(1) errors correlated over 1 s (where the errors of
    independent rows, sigma^2 (X^T X)^-1, cover about a third of the entries at 10 Hz and
    less at higher rates), the reported standard errors give 95 +- 3 % coverage
    over 100 logs of 20 minutes x 36 entries."""
    assert _coverage(correlation_s) == pytest.approx(0.95, abs=0.03)


def test_lambda_to_infinity_returns_the_prior():
    counts, temperature, wrench, equations = _equations()
    prior = np.random.default_rng(1).normal(0, 0.01, (6, 6))
    beta = insitu.solve(equations, prior, 1e20)
    np.testing.assert_allclose(beta[:6].T, prior, rtol=1e-6, atol=1e-12)
    # Offset and temperature are not penalised: they are the least squares with C = C_prior.
    rest = np.column_stack([np.ones(len(counts)), temperature - 20.0])
    reference, *_ = np.linalg.lstsq(rest, wrench - counts @ prior.T, rcond=None)
    np.testing.assert_allclose(beta[6:], reference, rtol=1e-5, atol=1e-6)


def test_recordings_split_at_payload_changes_and_time_gaps():
    labels = np.array(["a"] * 10 + ["b"] * 5 + ["a"] * 5)
    assert insitu.recordings(labels, None).tolist() == [0] * 10 + [1] * 5 + [2] * 5
    time = np.concatenate([np.arange(10) * 0.01, 100 + np.arange(10) * 0.01])
    assert insitu.recordings(np.array(["a"] * 20), time).tolist() == [0] * 10 + [1] * 10
    time[15] = time[14] - 1  # time going backwards starts another recording
    assert insitu.recordings(np.array(["a"] * 20), time).max() == 3
    time = np.repeat(np.arange(10) * 0.01, 2)  # two samples per stamp: one recording
    assert insitu.recordings(np.array(["a"] * 20), time).max() == 0


def test_centred_rows_kept_or_centred_per_pass_give_the_same_sums():
    """The fit's rows centred once and kept, or centred chunk by chunk on every pass (a log
    longer than KEEP_CENTRED_ROWS): the same normal equations to the last bit, for pieces
    in time order and reordered (the posture folds), and those of an accumulation of the
    same rows' regressor from scratch (closed form, to rounding)."""
    rng = np.random.default_rng(4)
    n = 3 * insitu.CHUNK_ROWS // 2
    counts = rng.normal(size=(n, 6)) * 300 + 2000
    wrench, temperature = rng.normal(size=(n, 6)) + 50, rng.normal(30, 2, n)
    rows = rng.random(n) < 0.8
    rows[: n // 2] = True  # consecutive rows (read as a view) and scattered ones (gathered)
    samples = insitu.Samples(counts, wrench, temperature, 20.0, None, np.zeros(n, int))
    scale = insitu.deviation_scale(counts, temperature, 20.0)
    kept, passed = samples.centred(rows, scale), samples.centred(rows, scale, keep=False)
    assert kept.xs is not None and passed.xs is None
    m = int(rows.sum())
    bounds, order = np.array([0, 1000, m // 2, m]), rng.permutation(m)
    for a, b in [(kept.pieces(bounds), passed.pieces(bounds)), (kept.pieces(bounds, order), passed.pieces(bounds, order))]:
        for x, y in zip(a, b):
            for name in ("xtx", "xty", "yty"):
                np.testing.assert_array_equal(getattr(x, name), getattr(y, name))
            assert x.n == y.n
    whole = kept.equations()
    x = (np.column_stack([counts[rows], np.ones(m), temperature[rows] - 20.0]) - whole.x_ref) / scale
    np.testing.assert_allclose(whole.xtx, x.T @ x, rtol=1e-10, atol=1e-6 * m)
    np.testing.assert_allclose(whole.xty, x.T @ (wrench[rows] - whole.y_ref), rtol=1e-10, atol=1e-6 * m)


def test_blocked_folds_spread_through_the_log_and_buffer_the_judged_blocks():
    """Each fold's blocks span the log; the training equations of a fold are those of
    every other row less `buffer_rows` on each side of its blocks (checked against an
    accumulation of exactly those rows)."""
    rng = np.random.default_rng(3)
    n = 1000
    counts, wrench = rng.normal(size=(n, 6)), rng.normal(size=(n, 6))
    rows = np.ones(n, bool)
    rows[500:520] = False  # rows outside the fit are in no fold
    scale = insitu.column_scale(counts, None, 20.0)
    samples = insitu.Samples(counts, wrench, None, 20.0, None, np.zeros(n, int))
    folds = insitu.blocked_folds(samples.centred(rows, scale), n_folds=5, buffer_rows=7)
    assert set(folds.fold_of_row[~rows]) == {-1}
    for k in range(5):
        judged = np.flatnonzero(folds.fold_of_row == k)
        assert judged.min() < n // 2 < judged.max()  # blocks in both halves of the log, not only the tail
        fit_index = np.flatnonzero(rows)
        position = np.searchsorted(fit_index, judged)
        assert np.count_nonzero(np.diff(position) > 1) == 1  # two contiguous blocks of the fit rows
        train, test = folds.train_test(k)
        expected_test = insitu.accumulate(counts, None, 20.0, wrench, folds.fold_of_row == k, scale)
        np.testing.assert_allclose(test.xtx, expected_test.xtx)
        near = np.zeros(len(fit_index), bool)
        for p in position:
            near[max(p - 7, 0): p + 8] = True
        train_rows = np.zeros(n, bool)
        train_rows[fit_index[~near]] = True
        train_rows[judged] = False
        assert train.n == train_rows.sum()
        np.testing.assert_allclose(train.xty, insitu.accumulate(counts, None, 20.0, wrench, train_rows, scale).xty)


def test_a_log_that_only_moves_the_shoulder_cannot_identify_every_direction(load):
    """Elbow and wrist fixed, no payload: the distal centre of mass is fixed in the sensor
    frame, so the torque c x f never has a component along c."""
    rng = np.random.default_rng(2)
    q = np.zeros((2000, len(load.joints)))
    shoulder = [load.joints.index(f"r_shoulder_{j}") for j in ("pitch", "roll", "yaw")]
    q[:, shoulder] = rng.uniform(load.lower_rad[shoulder], load.upper_rad[shoulder], (2000, 3))
    q[:, load.joints.index("r_elbow")] = np.deg2rad(60.0)
    result = insitu.excitation(load.expected_wrench(q))
    assert not result.identifiable and result.weak.sum() >= 1


def test_evaluate_only_passes_with_the_true_matrix_and_fails_with_the_perturbed_one(run_cli, sim, tmp_path):
    from calib.firmware import quantize

    truth = json.loads((sim / "truth.json").read_text())
    (tmp_path / "matrix_TRUE.txt").write_text(format_matrix_txt(quantize(np.array(truth["matrix"]))))
    common = ["--payloads", sim / "payloads.yaml", "--evaluate-only", "--no-report", "--tolerance-n", "0.5",
              "--tolerance-nm", "0.05"]
    good = run_cli("ft-insitu", sim / "log.csv", "--prior", tmp_path / "matrix_TRUE.txt", *common, "--out", tmp_path / "a")
    assert good.exit_code == 0, good.output
    bad = run_cli("ft-insitu", sim / "log.csv", "--prior", sim / "matrix_PRIOR.txt", *common, "--out", tmp_path / "b")
    assert bad.exit_code == 1, bad.output
    assert not any((tmp_path / "b").glob("matrix_*.txt"))  # nothing to flash when only evaluating


def test_cli_outputs_and_determinism(run_cli, sim, tmp_path):
    for name in ("a", "b"):
        result = run_cli("ft-insitu", sim / "log.csv", "--prior", sim / "matrix_PRIOR.txt", "--payloads",
                         sim / "payloads.yaml", "--temperature", "--lambda-sweep", "--serial", "SN7",
                         "--out", tmp_path / name, *(["--no-report"] if name == "b" else []))
        assert result.exit_code == 0, result.output
    assert (tmp_path / "a" / "result.json").read_bytes() == (tmp_path / "b" / "result.json").read_bytes()
    document = json.loads((tmp_path / "a" / "result.json").read_text())
    assert document["schema"] == "calib.ft-insitu/1"
    for key in ("matrix", "offset", "temperature_coefficients", "lambda", "holdout_rms", "singular_values", "inputs"):
        assert key in document
    assert set(document["holdout_rms"]) == {"prior", "prior_offset", "new"}
    for axis in ("fx", "tz"):
        assert document["holdout_rms"]["new"][axis] < document["holdout_rms"]["prior_offset"][axis]
    assert not (tmp_path / "a" / "calibrationDataSN7.dat").exists()  # no register file given: no .dat
    assert any("calibrationDataSN7.dat not written" in text for text in document["calibration_withheld"])
    for name in ("matrix_SN7.txt", "report.html", "insitu_timeseries.png",
                 "insitu_errors.png", "insitu_force_space.png", "insitu_lambda.png"):
        assert (tmp_path / "a" / name).is_file(), name


# ---------------------------------------------------------------------------------------
# refusals


@pytest.fixture
def log(sim):
    return pd.read_csv(sim / "log.csv")


def _insitu(run_cli, sim, tmp_path, frame, *extra):
    path = write_csv(tmp_path / "log.csv", frame)
    return run_cli("ft-insitu", path, "--prior", sim / "matrix_PRIOR.txt", "--payloads", sim / "payloads.yaml",
                   "--out", tmp_path / "out", "--no-report", *extra)


def test_unknown_payload_label(run_cli, sim, tmp_path, log):
    frame = log.copy()
    frame.loc[20, "payload"] = "anvil"
    assert_refused(_insitu(run_cli, sim, tmp_path, frame), "row 21", "unknown payload 'anvil'")


def test_a_log_without_times_is_calibrated_and_says_what_it_assumed(run_cli, sim, tmp_path, log):
    result = _insitu(run_cli, sim, tmp_path, log.drop(columns=["time_s"]))
    assert result.exit_code in (0, 1), result.output
    assert "the log has no time_s: the detector assumed 100 samples per second" in result.stdout
    assert json.loads((tmp_path / "out" / "result.json").read_text())["n_rows"] == len(log)


def test_a_time_column_that_never_advances_or_runs_backwards_is_refused(run_cli, sim, tmp_path, log):
    constant = log.assign(time_s=5.0)
    assert_refused(_insitu(run_cli, sim, tmp_path, constant), "column time_s", "time never advances (5 s on every row)")
    backwards = log.assign(time_s=log.time_s.to_numpy()[::-1])
    assert_refused(_insitu(run_cli, sim, tmp_path, backwards), "row 2 (line 3), column time_s",
                   f"time goes back at {len(log) - 1} of {len(log)} rows", "give the rows in time order")
    joined = log.assign(time_s=np.concatenate([log.time_s[:6000], log.time_s[6000:] - log.time_s[6000]]))
    result = _insitu(run_cli, sim, tmp_path, joined)  # two recordings, each with its own clock: accepted
    assert result.exit_code in (0, 1), result.output


def test_payload_frame_not_in_the_model(run_cli, sim, tmp_path, log):
    payloads = tmp_path / "p.yaml"
    payloads.write_text("bottle: {mass_kg: 0.5, frame: r_tentacle, com_m: [0, 0, 0]}\n")
    path = write_csv(tmp_path / "log.csv", log)
    result = run_cli("ft-insitu", path, "--prior", sim / "matrix_PRIOR.txt", "--payloads", payloads, "--out", tmp_path / "o")
    assert_refused(result, "payload bottle", "'r_tentacle' is not a frame")
    payloads.write_text("bottle: {mass_kg: 0.5, frame: l_hand, com_m: [0, 0, 0]}\n")
    result = run_cli("ft-insitu", path, "--prior", sim / "matrix_PRIOR.txt", "--payloads", payloads, "--out", tmp_path / "o")
    assert_refused(result, "not on the free side of r_arm_ft")


def test_missing_columns_nan_and_saturation(run_cli, sim, tmp_path, log):
    assert_refused(_insitu(run_cli, sim, tmp_path, log.drop(columns=["ch4"])), "missing column(s) ch4")
    assert_refused(_insitu(run_cli, sim, tmp_path, log.drop(columns=["temperature_c"]), "--temperature"),
                   "missing column(s) temperature_c")
    frame = log.copy()
    frame.loc[33, "q_elbow"] = np.nan
    assert_refused(_insitu(run_cli, sim, tmp_path, frame), "row 34", "q_elbow", "NaN")
    frame = log.copy()
    frame.loc[[5, 6], "ch2"] = 32767
    assert_refused(_insitu(run_cli, sim, tmp_path, frame), "saturated", "row 6 (line 7) ch2", "--allow-saturated")


def test_bad_prior_and_too_few_rows(run_cli, sim, tmp_path, log):
    bad = tmp_path / "prior.txt"
    bad.write_text("nonsense\n")
    path = write_csv(tmp_path / "log.csv", log)
    assert_refused(run_cli("ft-insitu", path, "--prior", bad, "--payloads", sim / "payloads.yaml"), "prior.txt")
    assert_refused(_insitu(run_cli, sim, tmp_path, log.iloc[:7], "--temperature", "--folds", "0", "--lambda", "0"),
                   "only 7 training row(s)", "at least 8")


def test_bad_options(run_cli, sim, tmp_path, log):
    assert_refused(_insitu(run_cli, sim, tmp_path, log, "--folds", "1"), "--folds")
    assert_refused(_insitu(run_cli, sim, tmp_path, log, "--lambda", "-1"), "--lambda")
    assert_refused(_insitu(run_cli, sim, tmp_path, log, "--lambda-sweep", "--folds", "0"), "--folds")


def test_samples_past_the_joint_limits_are_left_out_and_reported(run_cli, sim, tmp_path, log, load):
    """Measured angles may pass a URDF limit by up to MEASURED_LIMIT_MARGIN_DEG (encoder
    zeros, overshoot); beyond it the sample is outside the model: left out of the fit
    and reported per joint (count, largest excess, intervals), unless --allow-out-of-range."""
    from calib.sources.limits import MEASURED_LIMIT_MARGIN_DEG
    from calib.screening import GUARD_S

    k = list(load.joints).index("r_shoulder_pitch")
    lower_deg = float(np.rad2deg(load.lower_rad[k]))
    frame = log.copy()
    frame.loc[40:44, "q_shoulder_pitch"] = lower_deg - 11.0
    result = _insitu(run_cli, sim, tmp_path, frame)
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    [joint] = document["joints_out_of_range"]
    assert joint["joint"] == "r_shoulder_pitch" and joint["samples"] == 5
    assert joint["largest_excess_deg"] == pytest.approx(11.0, abs=1e-3)
    [interval] = document["excluded_intervals"]
    assert interval["start_row"] == 40 and interval["end_row"] == 44 and "r_shoulder_pitch" in interval["reason"]
    assert interval["start_s"] == pytest.approx(frame["time_s"][40])
    guard = round(GUARD_S / 0.01)  # the transients are left out too: GUARD_S on each side
    assert document["n_excluded"] == 5 + 2 * guard
    assert "excluded: " in result.stdout and "r_shoulder_pitch past its URDF limits" in result.stdout
    kept = _insitu(run_cli, sim, tmp_path, frame, "--allow-out-of-range")
    assert json.loads((tmp_path / "out" / "result.json").read_text())["n_excluded"] == 0, kept.output
    frame.loc[40:44, "q_shoulder_pitch"] = lower_deg - 0.9 * MEASURED_LIMIT_MARGIN_DEG  # inside the margin
    assert _insitu(run_cli, sim, tmp_path, frame).exit_code == 0
    assert json.loads((tmp_path / "out" / "result.json").read_text())["n_excluded"] == 0
    frame.loc[40:44, "q_shoulder_pitch"] = lower_deg - 1.1 * MEASURED_LIMIT_MARGIN_DEG
    assert _insitu(run_cli, sim, tmp_path, frame).exit_code == 0
    assert json.loads((tmp_path / "out" / "result.json").read_text())["n_excluded"] == 5 + 2 * guard


def test_angles_in_the_wrong_unit_or_order_are_refused_with_the_evidence(run_cli, sim, tmp_path, log):
    frame = log.copy()
    angles = [c for c in frame.columns if c.startswith("q_")]
    frame[angles] = np.deg2rad(frame[angles])
    assert_refused(_insitu(run_cli, sim, tmp_path, frame), "every angle is within +-3.15",
                   "these look like radians; angles are in degrees")
    frame = log.copy()
    frame["q_shoulder_pitch"] = -300.0 + frame["q_shoulder_pitch"]  # most samples far outside: wrong zero or joint
    assert_refused(_insitu(run_cli, sim, tmp_path, frame), "r_shoulder_pitch is more than 30 deg past its URDF limits",
                   "% of the samples", "check the units, the joint order and the model")


def test_a_log_whose_rows_are_all_identical_is_refused(run_cli, sim, tmp_path, log):
    frame = pd.concat([log.iloc[[100]]] * 500, ignore_index=True).assign(time_s=np.arange(500) * 0.01)
    assert_refused(_insitu(run_cli, sim, tmp_path, frame), "the log's postures never change over its 500 rows",
                   "record the robot moving")


def test_the_evaluation_report_shows_no_new_matrix(run_cli, sim, tmp_path):
    import pyarrow.parquet as pq

    result = run_cli("ft-insitu", sim / "log.csv", "--prior", sim / "matrix_PRIOR.txt", "--payloads",
                     sim / "payloads.yaml", "--evaluate-only", "--out", tmp_path / "e")
    assert result.exit_code in (0, 1), result.output
    html = (tmp_path / "e" / "report.html").read_text()
    assert "New matrix" not in html and "Change from the prior" not in html and "Offset" in html
    assert "temperature coefficient [N/C or N m/C]" in html
    assert "new_fx" not in pq.read_schema(tmp_path / "e" / "samples.parquet").names
