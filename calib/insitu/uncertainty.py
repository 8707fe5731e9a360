"""Standard errors of the in-situ fit that hold when the residuals are correlated.

Slow model errors (a cable, a mass or centre of mass slightly off, a posture-dependent
bias) make the residuals of neighbouring rows alike over seconds; the textbook
sigma^2 (X^T X)^-1 then treats thousands of nearly repeated rows as independent and
gives errors many times too small. Here the covariance is the block (cluster-robust)
sandwich over contiguous blocks of ERROR_BLOCK_S seconds of the fit rows
(:func:`error_blocks`):

    Cov(beta_i) = A^-1 (G / (G - p) sum_b g_bi g_bi^T) A^-1,   g_bi = X_b^T (y_bi - X_b beta_i),

A the system solved (penalised and noise-corrected, see :func:`.equations.solve`), g_bi
the score of block b for component i, G the number of blocks, p the coefficients per
component (G / (G - p): the scores are of fitted residuals, which the fit has pulled
towards zero by about p / G, as n / (n - p) for independent rows). It holds for any residual
correlation shorter than a block, and on white noise it is the usual estimate; the
blocks' normal equations come from one more pass over the data.
"""

from __future__ import annotations

import numpy as np

from .equations import CentredRows, NormalEquations, _lhs

ERROR_BLOCK_S = 20.0  # blocks of the error estimate: 20 times a slow model error's correlation time of 1 s
BLOCKS_PER_COEFFICIENT = 4  # ... or shorter, so that a short log still has 4 blocks per coefficient
MAX_ERROR_BLOCKS = 1000
MIN_BLOCK_ROWS = 20
ASSUMED_DT_S = 0.01  # a log without time: 100 Hz


def error_blocks(rows: CentredRows, dt_s: float) -> tuple[NormalEquations, ...]:
    """Normal equations of contiguous blocks of the fit rows (`rows`,
    :meth:`.equations.Samples.centred`), each about ERROR_BLOCK_S long at the log's median
    sample step `dt_s` (:func:`median_step`), shorter in a log too short for
    BLOCKS_PER_COEFFICIENT blocks per coefficient (at least MIN_BLOCK_ROWS rows and 2
    blocks, at most MAX_ERROR_BLOCKS blocks)."""
    n_rows, p = len(rows), len(rows.scale)
    per_block = max(MIN_BLOCK_ROWS, min(int(round(ERROR_BLOCK_S / dt_s)), n_rows // (BLOCKS_PER_COEFFICIENT * p)))
    n_blocks = int(np.clip(n_rows // per_block, 2, MAX_ERROR_BLOCKS))
    return tuple(rows.pieces(np.linspace(0, n_rows, n_blocks + 1).astype(int)))


def median_step(time_s: np.ndarray | None, index: np.ndarray) -> float:
    """The median positive step between the rows `index` (s; ASSUMED_DT_S without time
    or steps): the sample step the blocks of the folds and of the errors are cut by."""
    from ..screening import median

    if time_s is None or len(index) < 2:
        return ASSUMED_DT_S
    steps = np.diff(np.asarray(time_s, dtype=float)[index])
    steps = steps[steps > 0]
    return float(median(steps)) if steps.size else ASSUMED_DT_S


def inverse_system(equations: NormalEquations, lam: float, noise_var_counts, pseudo: bool = False) -> np.ndarray:
    """A^-1 of the system :func:`.equations.solve` factorises (scaled columns). With
    `pseudo` (the unregularised system, lam 0), directions the data do not determine
    (eigenvalue at most 1e-12 of the largest: zero or made negative by the noise
    correction) get 1e150 instead of their inverse, so that their variance is huge."""
    system = _lhs(equations, lam, noise_var_counts)
    if not pseudo:
        return np.linalg.inv(system)
    eigenvalues, vectors = np.linalg.eigh(system)
    determined = eigenvalues > max(float(eigenvalues.max()), 0.0) * 1e-12
    inverse_values = np.where(determined, 1.0 / np.where(determined, eigenvalues, 1.0), 1e150)
    return (vectors * inverse_values) @ vectors.T


def block_covariance(blocks: tuple[NormalEquations, ...], beta: np.ndarray, inverse: np.ndarray) -> np.ndarray:
    """(6, p, p): per output component, the covariance of its coefficients (unscaled
    columns) by the block sandwich (module docstring), `inverse` the scaled A^-1."""
    n_blocks = len(blocks)
    s = blocks[0].scale
    coefficients = blocks[0].shifted(beta) * s[:, None]
    scores = np.stack([block.xty - block.xtx @ coefficients for block in blocks])  # (G, p, 6)
    meat = np.einsum("gpi,gqi->ipq", scores, scores) * (n_blocks / max(n_blocks - len(s), 1))
    with np.errstate(over="ignore"):
        covariance = np.einsum("pq,iqr,sr->ips", inverse, meat, inverse)
    return covariance / np.outer(s, s)[None]


def matrix_std(covariance: np.ndarray) -> np.ndarray:
    """(6 x 6) standard errors of C (rows: components, columns: channels)."""
    return np.sqrt(np.maximum(np.einsum("ijj->ij", covariance[:, :6, :6]), 0.0))


def along(covariance: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(6,) standard errors of the components of (C - C_prior) v."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.sqrt(np.maximum(np.einsum("j,ijk,k->i", v, covariance[:, :6, :6], v), 0.0))
