"""FT calibration matrix: recovery of known truth, independent solvers, leave-one-out."""

from __future__ import annotations

import numpy as np
import pytest

from calib.ft import fit_ft_matrix, reduce_samples
from calib.synth import simulate_ft_samples, three_spoke_matrix
from calib.truss import load_truss


def _fit(synthetic, truss, weights=None, offset_mode="tare"):
    means = reduce_samples(synthetic.cases, synthetic.counts.astype(float))
    (tare,) = means.tares
    return means, fit_ft_matrix(means.cases, truss.wrench, means.mean_counts, offset_mode=offset_mode,
                                tare_counts=tare.mean_counts, tare_std_error_counts=tare.std_error_counts,
                                weights=weights)


@pytest.fixture(scope="module")
def truss(truss_path):
    return load_truss(truss_path)


def test_recovers_the_true_matrix_within_its_standard_errors(truss):
    synthetic = simulate_ft_samples(truss.cases, truss.wrench, samples_per_case=1000, noise_lsb=4.0, seed=11)
    means, fit = _fit(synthetic, truss)
    z = (fit.matrix - synthetic.true_matrix) / fit.matrix_std_error
    # 36 roughly normal z-scores: beyond 4 has a probability of about 0.2 % for the whole set.
    assert np.abs(z).max() < 4.0, z
    np.testing.assert_allclose(fit.offset_counts, synthetic.true_offset_counts, atol=4 * 4.0 / np.sqrt(1000))
    # The pooled sample noise is what was injected (rounding adds 1/12 count^2).
    np.testing.assert_allclose(means.pooled_noise_counts, np.sqrt(16 + 1 / 12), rtol=0.02)


def test_standard_errors_follow_from_the_injected_noise(truss):
    """The residual scatter of component i is sigma/sqrt(n) propagated through row i of C.

    Unweighted fit (equal error per case in F-space) with the offset fitted, so that the
    tare block's own error (common to every case) does not enter: the case errors are then
    independent as the standard errors assume. With 17 degrees of freedom, sigma_hat/sigma
    lies in [0.58, 1.45] with 99 % probability (chi-square quantiles).
    """
    n, noise = 500, 5.0
    synthetic = simulate_ft_samples(truss.cases, truss.wrench, samples_per_case=n, noise_lsb=noise, seed=5)
    _, fit = _fit(synthetic, truss, offset_mode="fit")
    sigma_counts = np.sqrt(noise**2 + 1 / 12) / np.sqrt(n)
    predicted_sigma = sigma_counts * np.linalg.norm(synthetic.true_matrix, axis=1)
    ratio = fit.residual_sigma / predicted_sigma
    assert np.all((ratio > 0.55) & (ratio < 1.5)), ratio


def test_noise_free_data_recover_the_matrix_to_the_rounding_of_the_counts(truss):
    synthetic = simulate_ft_samples(truss.cases, truss.wrench, samples_per_case=1, noise_lsb=0.0, seed=0)
    _, fit = _fit(synthetic, truss)
    # Counts are rounded to integers: relative error about 0.5 / typical count (~5000).
    relative = np.abs(fit.matrix - synthetic.true_matrix) / np.abs(synthetic.true_matrix).max(axis=1, keepdims=True)
    assert relative.max() < 1e-3


def test_pseudoinverse_agrees_with_numpy_lstsq(truss):
    synthetic = simulate_ft_samples(truss.cases, truss.wrench, samples_per_case=50, noise_lsb=6.0, seed=2)
    _, fit = _fit(synthetic, truss, weights=truss.weights)
    sqrt_w = np.sqrt(truss.weights)[:, None]
    solution, *_ = np.linalg.lstsq(fit.counts * sqrt_w, truss.wrench * sqrt_w, rcond=None)
    np.testing.assert_allclose(fit.matrix, solution.T, rtol=1e-9, atol=1e-15)


def test_leave_one_out_closed_form_equals_refitting_without_each_case(truss):
    synthetic = simulate_ft_samples(truss.cases, truss.wrench, samples_per_case=50, noise_lsb=6.0, seed=4)
    for weights, mode in ((None, "tare"), (truss.weights, "tare"), (truss.weights, "fit")):
        means, fit = _fit(synthetic, truss, weights=weights, offset_mode=mode)
        w = np.ones(24) if weights is None else weights
        for k in range(24):
            keep = np.arange(24) != k
            x = fit.counts if mode == "tare" else np.hstack([means.mean_counts, np.ones((24, 1))])
            sqrt_w = np.sqrt(w[keep])[:, None]
            beta, *_ = np.linalg.lstsq(x[keep] * sqrt_w, truss.wrench[keep] * sqrt_w, rcond=None)
            refit_residual = x[k] @ beta - truss.wrench[k]
            np.testing.assert_allclose(fit.loo_residual[k], refit_residual, rtol=1e-7, atol=1e-10)


def test_standard_errors_are_the_leave_one_out_changes_of_the_matrix(truss):
    """HC3: Var(C_ij) = sum_k (C_ij - C_ij without case k)^2, each refit by numpy's lstsq."""
    synthetic = simulate_ft_samples(truss.cases, truss.wrench, samples_per_case=50, noise_lsb=6.0, seed=4)
    for weights, mode in ((None, "tare"), (truss.weights, "tare"), (truss.weights, "fit")):
        means, fit = _fit(synthetic, truss, weights=weights, offset_mode=mode)
        w = np.ones(24) if weights is None else weights
        x = fit.counts if mode == "tare" else np.hstack([means.mean_counts, np.ones((24, 1))])
        change_sq = np.zeros((6, 6))
        for k in range(24):
            keep = np.arange(24) != k
            sqrt_w = np.sqrt(w[keep])[:, None]
            beta, *_ = np.linalg.lstsq(x[keep] * sqrt_w, truss.wrench[keep] * sqrt_w, rcond=None)
            change_sq += (fit.matrix - beta[:6].T) ** 2
        np.testing.assert_allclose(fit.matrix_std_error, np.sqrt(change_sq), rtol=1e-6)


def test_an_entry_that_one_case_alone_fixes_has_no_standard_error():
    """Seven cases: channels 2-5 each loaded by one case only (leverage 1: its residual is
    zero whatever its error), channels 0 and 1 by three. The columns of C for channels 2-5
    have no standard error (NaN, shown as a dash), those of channels 0 and 1 keep theirs."""
    counts = np.vstack([np.eye(6) * 1000.0, np.eye(6)[0] * 500 + np.eye(6)[1] * 500])
    loads = counts @ (0.02 * np.eye(6)).T + 0.01 * np.random.default_rng(0).standard_normal((7, 6))
    fit = fit_ft_matrix([f"c{k}" for k in range(7)], loads, counts, offset_mode="none")
    np.testing.assert_allclose(fit.leverage[2:6], 1.0)
    assert np.isnan(fit.matrix_std_error[:, 2:]).all()
    assert np.isfinite(fit.matrix_std_error[:, :2]).all() and (fit.matrix_std_error[:, :2] > 0).all()


def _truss_geometry(truss_path):
    """Mass (kg), unit direction, point (m) of each case of the truss file, and g."""
    import yaml

    doc = yaml.safe_load(truss_path.read_text())
    direction = np.array([case["direction"] for case in doc["cases"]], dtype=float)
    return (np.array([case["mass_kg"] for case in doc["cases"]], dtype=float),
            direction / np.linalg.norm(direction, axis=1)[:, None],
            np.array([case["point_m"] for case in doc["cases"]], dtype=float), float(doc.get("g", 9.81)))


@pytest.mark.parametrize("tilt_mrad", [0.0, 5.0])
def test_the_95_percent_intervals_of_the_matrix_cover_the_truth(truss, truss_path, tilt_mrad):
    """Over 250 seeds, C +- t(0.975, dof) x std error holds the true matrix 95 +- 3 % of the
    time: with the ADC noise alone, and with each case's weight hung a few mrad off its
    nominal direction (the wrench the truss file states is then wrong by up to 1.2 N on
    the 247 N cases, an error that grows with the load; the textbook sigma^2 (X^T X)^-1
    covered 88 % there, one entry 59 %)."""
    from scipy import stats

    from calib.truss import hung_weight_wrench

    mass, direction, point, g = _truss_geometry(truss_path)
    np.testing.assert_allclose(hung_weight_wrench(mass, direction, point, g), truss.wrench, atol=1e-9)
    inside = []
    for seed in range(250):
        tilt = tilt_mrad * 1e-3 * np.random.default_rng(50_000 + seed).standard_normal(direction.shape)
        applied = hung_weight_wrench(mass, direction + np.cross(tilt, direction), point, g)
        synthetic = simulate_ft_samples(truss.cases, applied, samples_per_case=1000, noise_lsb=4.0, seed=seed)
        _, fit = _fit(synthetic, truss)  # with the nominal loads of the truss file
        quantile = stats.t.ppf(0.975, fit.dof)
        inside.append(np.abs(fit.matrix - synthetic.true_matrix) <= quantile * fit.matrix_std_error)
    coverage = np.mean(inside)
    assert 0.92 <= coverage <= 0.98, coverage


def test_fitted_offset_recovers_the_true_offset_without_a_tare(truss):
    synthetic = simulate_ft_samples(truss.cases, truss.wrench, samples_per_case=1000, noise_lsb=4.0, seed=9)
    means, fit = _fit(synthetic, truss, offset_mode="fit")
    _, tared = _fit(synthetic, truss, offset_mode="tare")
    # The fitted offset is pinned by 24 loaded cases; it must agree with the truth to a few counts.
    np.testing.assert_allclose(fit.offset_counts, synthetic.true_offset_counts, atol=3.0)
    np.testing.assert_allclose(fit.matrix, tared.matrix, rtol=0, atol=5 * np.abs(tared.matrix_std_error).max())
    assert fit.dof == 24 - 7


def test_default_synthetic_matrix_looks_like_a_real_icub_sensor():
    matrix = three_spoke_matrix()
    # iCub sensors: forces about 0.02 N per count, torques 1e-4..4e-4 N m per count, cond ~ 90.
    assert 0.015 < np.abs(matrix[:3]).max() < 0.03
    assert 1e-4 < np.abs(matrix[3:]).max() < 5e-4
    assert 50 < np.linalg.cond(matrix) < 200
