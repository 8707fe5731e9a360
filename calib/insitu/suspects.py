"""Suspect stretches: a robust provisional fit, and the stretches its residual shows."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..screening import Binned, Shifts, detect_shifts, median, step_stretches
from .equations import Samples, in_background, regressor, solve

TUKEY_C = 4.685  # Tukey's biweight constant; rows beyond c robust scales get no weight at all
ROBUST_MAX_ROWS = 50_000
POSTURE_CELLS = 200  # the robust fit keeps one row per cell of 1/POSTURE_CELLS of each axis' expected range


def distinct_postures(expected: np.ndarray, rows: np.ndarray, limit: int | None = ROBUST_MAX_ROWS) -> np.ndarray:
    """The rows of `rows` (a mask) that the robust fit judges: one per cell of the
    expected wrench (N, N m; cells 1/POSTURE_CELLS of each axis' range over `rows`), the
    first row of each cell in time order; at most `limit`, regularly spaced.

    The robust fit weighs postures, not samples: a robot standing still repeats one
    posture, six equations however long it stands. Counted sample by sample, 30 s of
    double support at two still postures outweigh a minute of motion, and the matrix
    that fits them exactly (one that maps the extra foot's push to nothing) wins the
    reweighting; counted once per posture, they are two rows among thousands."""
    import pandas as pd

    index = np.flatnonzero(rows)
    if not len(index):
        return index
    expected = np.asarray(expected, dtype=float)
    key = np.zeros(len(index), dtype=np.int64)  # one integer per cell
    cell = np.empty(len(index))
    for k in range(expected.shape[1]):  # axis by axis, in place: no (rows x 6) temporaries
        values = expected[:, k] if len(index) == len(expected) else expected[index, k]
        low = values.min()
        span = values.max() - low
        np.subtract(values, low, out=cell)
        np.floor(np.divide(cell, span / POSTURE_CELLS if span > 0 else 1.0, out=cell), out=cell)
        key += cell.astype(np.int64) * (POSTURE_CELLS + 1) ** k
    index = index[~pd.Series(key).duplicated().to_numpy()]  # by hashing: no sort of the keys
    return index if limit is None else index[:: max(1, len(index) // limit)]


def robust_fit(samples: Samples, rows: np.ndarray, scale: np.ndarray, prior_matrix: np.ndarray, start: np.ndarray,
               lam: float, iterations: int = 8) -> np.ndarray:
    """beta (p x 6) by iteratively reweighted least squares on the rows `rows` of
    `samples`, which a stretch the model cannot explain (a contact, a cable) does not bend.

    A row's weight comes from its largest residual across the six components, each in
    units of that component's robust scale (1.4826 MAD), so that a contact on one axis
    takes the whole row out. Tukey's biweight: rows beyond c robust scales weigh nothing,
    with c from 4 x TUKEY_C down to TUKEY_C over the first iterations, so that a poor
    start (a stale prior) does not reject good rows. (Huber weights, tried first, let a
    contact of 10 % of the log bend the fit: each row's influence is bounded, but a
    thousand bounded influences in one direction are not.) Only one row per posture is
    used (:func:`distinct_postures`): the result only serves to find such stretches
    (see :mod:`calib.screening`), the final fit is ordinary least squares without them.
    """
    index = distinct_postures(samples.expected, rows)
    temperature = None if samples.temperature_c is None else samples.temperature_c[index]
    xs = regressor(samples.readings[index], temperature, samples.t0_c) / scale
    y = np.asarray(samples.expected, dtype=float)[index]
    p = len(scale)
    prior_scaled = np.zeros((p, 6))
    prior_scaled[:6] = np.asarray(prior_matrix).T * scale[:6, None]
    penalty = np.zeros(p)
    penalty[:6] = lam * len(index) / max(len(np.flatnonzero(rows)), 1) / scale[:6] ** 2
    beta_scaled = np.asarray(start) * scale[:, None]
    for iteration in range(iterations):
        residual = y - np.einsum("ij,jk->ik", xs, beta_scaled)  # OpenBLAS's gemm is slow for (n x 8) @ (8 x 6)
        by_axis = np.ascontiguousarray(residual.T)  # (6 x rows): long inner loops, the same numbers
        deviation = np.abs(by_axis - median(residual)[:, None])
        z = np.max(deviation / np.maximum(1.4826 * median(deviation.T), 1e-12)[:, None], axis=0)
        c = TUKEY_C * max(1.0, 4.0 / 2**iteration)
        weight = np.where(z < c, (1 - (z / c) ** 2) ** 2, 0.0)
        weighted = xs * weight[:, None]
        try:
            beta_scaled = np.linalg.solve(weighted.T @ xs + np.diag(penalty),
                                          weighted.T @ y + penalty[:, None] * prior_scaled)
        except np.linalg.LinAlgError:
            break
    return beta_scaled / scale[:, None]



SUSPECT_ITERATIONS = 4
OUTLIER_SPREADS = 10.0  # a watched row (a joint past its limit) is left out beyond this many robust spreads
TRUSTED_SHARE = 0.1  # the fits that judge the watched rows leave them out, unless fewer than this share remain


@dataclass(frozen=True)
class Suspects:
    """What :func:`find_suspects` found: the stretches where the residual stays shifted,
    and the watched rows (joints past their URDF limits) whose own residual lies more
    than OUTLIER_SPREADS robust spreads off on some axis: the model fails there."""

    shifts: Shifts
    watched: np.ndarray


def find_suspects(samples: Samples, candidates: np.ndarray, fit_rows: np.ndarray, prior_matrix: np.ndarray,
                  watch: np.ndarray | None = None) -> Suspects:
    """Suspect stretches of `samples` among the rows
    `candidates`: a robust provisional fit (:func:`robust_fit`) to the rows `fit_rows`,
    refitted without the pieces its residual's steps set apart (contact changes,
    :func:`calib.screening.step_stretches`); then the stretches where the residual of
    that fit stays shifted (:func:`calib.screening.detect_shifts`), refitted without them
    until the set no longer changes. Rows of `watch` (evidence that the model may fail
    there: a joint past its URDF limit) take no part in these fits (unless nearly every
    row is watched) and are judged by them: as stretches like any other row, and one by
    one, against the raw residual's robust spread over the rows not suspect: a posture
    that the kinematics get wrong, or a hard stop, shows at once; one the model explains
    is kept."""
    n = len(candidates)
    watch = np.zeros(n, bool) if watch is None else np.asarray(watch, dtype=bool)
    if fit_rows.sum() < 8:
        return Suspects(Shifts(np.zeros(n, bool), (), np.zeros(6), 0), np.zeros(n, bool))
    trusted = fit_rows & ~watch
    if trusted.sum() < TRUSTED_SHARE * fit_rows.sum():
        trusted = fit_rows  # nearly every row is watched: they are all the evidence there is
    fit_rows = trusted
    postures = in_background(distinct_postures, samples.expected, candidates, None)  # alongside the equations
    scale = samples.column_scale()
    equations = samples.equations(fit_rows, scale)
    tiny = 1e-6 * equations.n * float(np.mean(scale[:6] ** 2))
    start = solve(equations, prior_matrix, 0.0, offset_only=True)
    if samples.temperature_c is not None and start.shape[0] > 7:
        start[7] = 0.0
    counted = np.zeros(n, dtype=bool)  # one row per posture
    counted[postures.result()] = True
    beta = robust_fit(samples, fit_rows & counted if (fit_rows & counted).sum() >= 8 else fit_rows, scale,
                      prior_matrix, start, tiny)
    residual, binned = _residual(samples, beta, candidates)
    stepped = step_stretches(residual, samples.time_s, samples.recording, candidates, counted=counted, binned=binned)
    fresh = not stepped.any()  # the residual is still that of beta
    if stepped.any():
        beta = solve(samples.equations(fit_rows & ~stepped, scale), prior_matrix, tiny)
    suspect = None
    for _ in range(SUSPECT_ITERATIONS):
        if not fresh:
            residual, binned = _residual(samples, beta, candidates, binned)
        fresh = False
        shifts = detect_shifts(residual, samples.time_s, samples.recording, candidates, reference=~stepped,
                               binned=binned)
        if (suspect is not None and np.array_equal(shifts.mask, suspect)) or (
                suspect is None and not stepped.any() and not shifts.mask.any()):
            break  # stable, or a clean log whose robust fit is already the least-squares one
        suspect = shifts.mask
        rows = fit_rows & ~suspect
        if rows.sum() < 8:
            break
        try:
            beta = solve(samples.equations(rows, scale), prior_matrix, tiny)
        except np.linalg.LinAlgError:
            break
    return Suspects(shifts, _outliers(residual, candidates & watch, trusted & ~shifts.mask))


def _residual(samples: Samples, beta: np.ndarray, usable: np.ndarray, previous: Binned | None = None
              ) -> tuple[np.ndarray, Binned | None]:
    """expected - predicted (N, N m) of every row, in one array, and its bin means over the
    rows `usable` for both detectors (None for a log judged row by row; the bins of
    `previous` reused)."""
    predicted = samples.predict(beta)
    residual = np.subtract(samples.expected, predicted, out=predicted)
    return residual, Binned.of(residual, samples.time_s, samples.recording, usable,
                               None if previous is None else previous.bins)


def _outliers(residual: np.ndarray, watched: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Rows of `watched` whose residual lies more than OUTLIER_SPREADS robust spreads
    (1.4826 MAD over the `reference` rows) from the reference median on some axis."""
    if not watched.any() or reference.sum() < 8:
        return np.zeros(len(watched), bool)
    centre = median(residual[reference])
    spread = np.maximum(1.4826 * median(np.abs(residual[reference] - centre)), 1e-12)
    far = np.max(np.abs(residual - centre) / spread, axis=1) > OUTLIER_SPREADS
    return far & watched
