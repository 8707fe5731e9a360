"""Normal equations of the in-situ model, accumulated chunk by chunk, and their solves.

See :mod:`calib.insitu` for the model and the objective."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import DataError

CHUNK_ROWS = 65536


@dataclass
class NormalEquations:
    """Running sums X'^T X', X'^T Y', Y'^T Y' (diagonal) and the row count, in scaled
    columns, of the rows taken about a reference row: X' = (X - x_ref) / scale (x_ref is
    zero in the constant column) and Y' = Y - y_ref.

    The model is the same about any reference: y - y_ref = C (v - v_ref) + k (T - T_ref)
    + b', with b' = b + C v_ref + k (T_ref - T0) - y_ref, so only the offset term moves
    (:meth:`shifted`). About a row of the data, the sums hold the data's variation rather
    than its offsets, and the residual sum of squares, a small difference of large sums,
    keeps its digits: with sensor offsets of 10^4 counts and 10^2 N, sums about zero
    lose about 8 of the 16 digits before the first difference is taken.
    """

    xtx: np.ndarray
    xty: np.ndarray
    yty: np.ndarray
    n: int
    scale: np.ndarray
    x_ref: np.ndarray
    y_ref: np.ndarray

    @classmethod
    def empty(cls, scale: np.ndarray, x_ref: np.ndarray | None = None, y_ref: np.ndarray | None = None
              ) -> "NormalEquations":
        p = len(scale)
        return cls(np.zeros((p, p)), np.zeros((p, 6)), np.zeros(6), 0, np.asarray(scale, dtype=float),
                   np.zeros(p) if x_ref is None else np.asarray(x_ref, dtype=float),
                   np.zeros(6) if y_ref is None else np.asarray(y_ref, dtype=float))

    def add(self, x: np.ndarray, y: np.ndarray) -> None:
        """Add rows x (regressor, unscaled) and y (wrench)."""
        self.add_centred((x - self.x_ref) / self.scale, y - self.y_ref)

    def add_centred(self, xs: np.ndarray, y: np.ndarray) -> None:
        """Add rows already taken about the reference and scaled: xs = (x - x_ref) / scale,
        y = y - y_ref (C-contiguous: the products are then those of :meth:`add`)."""
        self.xtx += xs.T @ xs
        self.xty += xs.T @ y
        self.yty += np.einsum("ij,ij->j", y, y)
        self.n += len(xs)

    def shifted(self, beta: np.ndarray) -> np.ndarray:
        """Coefficients (p x 6) about the reference row: the offset term b' (see above)."""
        out = np.array(beta, dtype=float)
        out[6] = beta[6] + self.x_ref @ beta - self.y_ref
        return out

    def unshifted(self, beta_shifted: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`shifted`."""
        out = np.array(beta_shifted, dtype=float)
        out[6] = beta_shifted[6] - self.x_ref @ beta_shifted + self.y_ref
        return out

    def sse(self, beta: np.ndarray) -> np.ndarray:
        """Sum of squared errors per component of coefficients `beta` (p x 6, unscaled)."""
        bs = self.shifted(beta) * self.scale[:, None]
        return self.yty - 2 * np.einsum("pi,pi->i", bs, self.xty) + np.einsum("pi,pq,qi->i", bs, self.xtx, bs)

    def rms(self, beta: np.ndarray) -> np.ndarray:
        return np.sqrt(np.maximum(self.sse(beta), 0.0) / self.n) if self.n else np.full(6, np.nan)

    def _same_basis(self, other: "NormalEquations") -> None:
        def same(a: np.ndarray, b: np.ndarray) -> bool:
            return a is b or np.array_equal(a, b)  # the pieces of one pass share their arrays

        if not (same(self.scale, other.scale) and same(self.x_ref, other.x_ref) and same(self.y_ref, other.y_ref)):
            raise ValueError("normal equations about different references or scales cannot be combined")

    def __add__(self, other: "NormalEquations") -> "NormalEquations":
        self._same_basis(other)
        return NormalEquations(self.xtx + other.xtx, self.xty + other.xty, self.yty + other.yty, self.n + other.n,
                               self.scale, self.x_ref, self.y_ref)

    def __sub__(self, other: "NormalEquations") -> "NormalEquations":
        self._same_basis(other)
        return NormalEquations(self.xtx - other.xtx, self.xty - other.xty, self.yty - other.yty, self.n - other.n,
                               self.scale, self.x_ref, self.y_ref)


REFERENCE_ROWS = 1000  # the reference row is the mean of at most this many regularly spaced rows


def reference_row(counts, temperature_c, t0_c: float, wrench) -> tuple[np.ndarray, np.ndarray]:
    """The row the normal equations are accumulated about: the mean regressor (zero in the
    constant column) and mean wrench of at most REFERENCE_ROWS regularly spaced rows of
    the whole log, so that every set of normal equations of one log shares it."""
    p = 7 + (temperature_c is not None)
    if not len(counts):
        return np.zeros(p), np.zeros(6)
    step = max(1, len(counts) // REFERENCE_ROWS)
    temperature = None if temperature_c is None else temperature_c[::step]
    x_ref = np.nan_to_num(np.mean(regressor(counts[::step], temperature, t0_c), axis=0))
    x_ref[6] = 0.0
    return x_ref, np.nan_to_num(np.mean(np.asarray(wrench[::step], dtype=float), axis=0))


def regressor(counts: np.ndarray, temperature_c: np.ndarray | None, t0_c: float) -> np.ndarray:
    """Rows [v_0..v_5, 1, (T - T0)] (the last column only with a temperature)."""
    columns = [np.asarray(counts, dtype=float), np.ones((len(counts), 1))]
    if temperature_c is not None:
        columns.append((np.asarray(temperature_c, dtype=float) - t0_c)[:, None])
    return np.hstack(columns)


def accumulate(counts, temperature_c, t0_c, wrench, rows: np.ndarray, scale: np.ndarray) -> NormalEquations:
    """Normal equations of the selected rows (boolean mask), accumulated in chunks about
    the log's reference row (:func:`reference_row`)."""
    samples = Samples(counts, wrench, temperature_c, t0_c, None, None)
    return CentredRows.of(samples, np.flatnonzero(rows), scale, keep=False).equations()


KEEP_CENTRED_ROWS = 2_000_000  # up to this many rows (112 bytes each with a temperature), centred rows are kept


@dataclass(frozen=True)
class CentredRows:
    """The rows `index` of `samples` as every set of normal equations of one log
    accumulates them: X' = (X - x_ref) / scale and Y' = Y - y_ref, about the log's
    reference row (:func:`reference_row`).

    The in-situ fit accumulates the same rows four times (all of them, the folds by time,
    by posture and the error blocks); kept (`xs`, `y`: at most KEEP_CENTRED_ROWS rows),
    they are gathered, centred and scaled once instead of on every pass. Longer logs are
    centred chunk by chunk on each pass, so that millions of rows never become a giant
    regressor. The numbers are the same either way: the same elementwise operations on
    the same values, and the same chunks multiplied."""

    samples: Samples
    index: np.ndarray  # rows of samples
    scale: np.ndarray
    x_ref: np.ndarray
    y_ref: np.ndarray
    xs: np.ndarray | None  # (len(index) x p), kept
    y: np.ndarray | None  # (len(index) x 6), kept

    @classmethod
    def of(cls, samples: Samples, index: np.ndarray, scale: np.ndarray, keep: bool = True) -> "CentredRows":
        x_ref, y_ref = reference_row(samples.readings, samples.temperature_c, samples.t0_c, samples.expected)
        rows = cls(samples, np.asarray(index), np.asarray(scale, dtype=float), x_ref, y_ref, None, None)
        if not (keep and len(index) <= KEEP_CENTRED_ROWS):
            return rows
        xs, y = np.empty((len(index), len(x_ref))), np.empty((len(index), 6))
        for start in range(0, len(index), CHUNK_ROWS):
            chunk = slice(start, start + CHUNK_ROWS)
            rows._centre(chunk, xs[chunk], y[chunk])
        return replace(rows, xs=xs, y=y)

    def __len__(self) -> int:
        return len(self.index)

    def _centre(self, positions, xs: np.ndarray, y: np.ndarray) -> None:
        """Fill xs and y with the centred rows index[positions] (a slice or an array)."""
        chunk = self.index[positions]
        if isinstance(positions, slice) and len(chunk) and chunk[-1] - chunk[0] == len(chunk) - 1:
            chunk = slice(int(chunk[0]), int(chunk[-1]) + 1)  # consecutive rows: a view, not a gather
        s = self.samples
        xs[:, :6] = s.readings[chunk]
        xs[:, 6] = 1.0
        if s.temperature_c is not None:
            np.subtract(np.asarray(s.temperature_c, dtype=float)[chunk], s.t0_c, out=xs[:, 7])
        np.subtract(xs, self.x_ref, out=xs)
        np.divide(xs, self.scale, out=xs)
        np.subtract(s.expected[chunk], self.y_ref, out=y)

    def equations(self) -> NormalEquations:
        """Normal equations of every row."""
        return self.pieces(np.array([0, len(self.index)]))[0]

    def pieces(self, bounds: np.ndarray, order: np.ndarray | None = None) -> list[NormalEquations]:
        """Normal equations of consecutive pieces of the rows (of the rows in `order`,
        positions into `index`, when given): piece k holds positions bounds[k]:bounds[k + 1],
        each accumulated in chunks of at most CHUNK_ROWS rows. One pass."""
        size = int(min(CHUNK_ROWS, max(np.max(np.diff(bounds), initial=0), 1)))
        buffers = None if self.xs is not None else (np.empty((size, len(self.x_ref))), np.empty((size, 6)))
        pieces = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            equations = NormalEquations.empty(self.scale, self.x_ref, self.y_ref)
            for start in range(a, b, CHUNK_ROWS):
                positions = slice(start, min(start + CHUNK_ROWS, b))
                if order is not None:
                    positions = order[positions]
                equations.add_centred(*self._chunk(positions, buffers))
            pieces.append(equations)
        return pieces

    def _chunk(self, positions, buffers) -> tuple[np.ndarray, np.ndarray]:
        """The centred rows at `positions` (C-contiguous): kept, or centred into `buffers`."""
        if buffers is None:
            return self.xs[positions], self.y[positions]
        length = len(self.index[positions])
        xs, y = buffers[0][:length], buffers[1][:length]
        self._centre(positions, xs, y)
        return xs, y


def in_background(function, *args):
    """`function(*args)` in a thread of its own, as a Future: for numpy work that releases
    the GIL (elementwise loops, partitions, products), alongside the caller's own on a
    second core. The same numbers as called in line."""
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(1, thread_name_prefix="calib-insitu")
    try:
        return pool.submit(function, *args)
    finally:
        pool.shutdown(wait=False)


def column_scale(counts: np.ndarray, temperature_c: np.ndarray | None, t0_c: float) -> np.ndarray:
    """RMS of each regressor column (1 where a column is all zeros), over at most about
    100,000 regularly spaced rows: the scale only conditions the normal equations."""
    step = max(1, len(counts) // 100_000)
    rms = [np.sqrt(np.mean(np.asarray(counts[::step], dtype=float) ** 2, axis=0)), np.ones(1)]
    if temperature_c is not None:
        rms.append(np.atleast_1d(np.sqrt(np.mean((np.asarray(temperature_c[::step]) - t0_c) ** 2))))
    scale = np.concatenate(rms)
    return np.where(scale > 0, scale, 1.0)


def deviation_scale(counts: np.ndarray, temperature_c: np.ndarray | None, t0_c: float) -> np.ndarray:
    """RMS of each regressor column about the reference row (:func:`reference_row`; 1 for
    the constant column and for a column that never changes), over at most about 100,000
    regularly spaced rows: the columns of the normal equations are then of order one
    whatever the sensor's offsets, and their condition number is that of the log's
    excitation, not of its offsets."""
    step = max(1, len(counts) // 100_000)
    temperature = None if temperature_c is None else np.asarray(temperature_c)[::step]
    x_ref, _ = reference_row(counts, temperature_c, t0_c, np.zeros((len(counts), 6)))
    deviation = regressor(np.asarray(counts)[::step], temperature, t0_c) - x_ref
    scale = np.sqrt(np.mean(deviation**2, axis=0))
    scale[6] = 1.0
    return np.where(scale > 0, scale, 1.0)


def predict(readings: np.ndarray, temperature_c: np.ndarray | None, t0_c: float, beta: np.ndarray) -> np.ndarray:
    """f = C v + b [+ k (T - T0)] for every row (beta rows C^T, b, [k])."""
    # einsum: OpenBLAS's gemm is several times slower for (n x 6) @ (6 x 6)
    wrench = np.einsum("ij,jk->ik", np.asarray(readings, dtype=float), beta[:6])
    wrench += beta[6]
    if beta.shape[0] == 8 and temperature_c is not None:
        difference = np.asarray(temperature_c, dtype=float) - t0_c
        for start in range(0, len(wrench), CHUNK_ROWS):  # in chunks: no (n x 6) temporary
            rows = slice(start, start + CHUNK_ROWS)
            wrench[rows] += difference[rows, None] * beta[7][None, :]
    return wrench


@dataclass(frozen=True)
class Samples:
    """The rows of one log as the fit sees them: six readings (raw counts, or a board's
    wrench), the model's expected wrench (N, N m), the temperature (C, optional) and its
    reference T0, the time (s, optional) and the recording of each row."""

    readings: np.ndarray
    expected: np.ndarray
    temperature_c: np.ndarray | None
    t0_c: float
    time_s: np.ndarray | None
    recording: np.ndarray

    def __len__(self) -> int:
        return len(self.readings)

    def column_scale(self) -> np.ndarray:
        return column_scale(self.readings, self.temperature_c, self.t0_c)

    def equations(self, rows: np.ndarray, scale: np.ndarray) -> NormalEquations:
        """Normal equations of the rows `rows` (boolean mask)."""
        return self.centred(rows, scale, keep=False).equations()

    def centred(self, rows: np.ndarray, scale: np.ndarray, keep: bool = True) -> "CentredRows":
        """The rows `rows` (boolean mask) centred and scaled, for several accumulations."""
        return CentredRows.of(self, np.flatnonzero(rows), scale, keep)

    def predict(self, beta: np.ndarray) -> np.ndarray:
        return predict(self.readings, self.temperature_c, self.t0_c, beta)


def prior_coefficients(prior_matrix: np.ndarray, prior_offset_term: np.ndarray, p: int,
                       prior_temperature: np.ndarray | None = None) -> np.ndarray:
    """beta (p x 6) of the prior: C_prior, its offset term b (f = C v + b), and its
    temperature coefficients when the model has them (zero otherwise)."""
    beta = np.zeros((p, 6))
    beta[:6] = np.asarray(prior_matrix).T
    beta[6] = np.asarray(prior_offset_term, dtype=float)
    if p > 7 and prior_temperature is not None:
        beta[7] = prior_temperature
    return beta


def noise_counts(counts: np.ndarray, recording: np.ndarray) -> np.ndarray:
    """Per-channel white-noise sigma (counts) from second differences within recordings.

    For white noise, d2 = v[t+1] - 2 v[t] + v[t-1] has variance 6 sigma^2; a smooth
    trajectory adds little to d2 when sampled fast (a log sampled slowly during fast
    motion overestimates the noise: then pass --no-noise-correction).
    """
    from ..screening import median

    counts = np.asarray(counts, dtype=float)
    if len(counts) < 3:
        return np.zeros(counts.shape[1])
    same = (recording[2:] == recording[1:-1]) & (recording[1:-1] == recording[:-2])
    if not same.any():
        return np.zeros(counts.shape[1])
    every = bool(same.all())
    variance = np.zeros(counts.shape[1])
    d2 = np.empty(len(counts) - 2)
    for k, channel in enumerate(np.ascontiguousarray(counts.T)):  # channel by channel, each contiguous
        np.subtract(channel[2:], 2 * channel[1:-1], out=d2)
        np.add(d2, channel[:-2], out=d2)
        within = d2 if every else d2[same]
        # A robust scale first (the median absolute deviation), then the variance of the
        # differences within 5 of those scales: precise on integer counts, blind to jumps.
        sample = within[:: max(1, len(within) // 200_000)]  # the threshold only needs a robust scale, not every row
        robust = 1.4826 * median(np.abs(sample - median(sample)))
        inside = within[np.abs(within) <= 5 * max(robust, 1.0)]
        variance[k] = np.mean(inside**2) if len(inside) else 0.0
    return np.sqrt(variance / 6.0)


def _lhs(equations: NormalEquations, lam: float, noise_var_counts: np.ndarray | None) -> np.ndarray:
    """X^T X + lambda-penalty - n Sigma_noise, in scaled columns.

    Subtracting the noise covariance of the counts is the corrected least squares for
    errors in the regressor: without it, per-row noise shrinks C by about
    sigma^2 / var(v) along each direction (regression dilution).
    """
    s = equations.scale
    p = len(s)
    diagonal = np.zeros(p)
    diagonal[:6] = lam / s[:6] ** 2
    if noise_var_counts is not None:
        diagonal[:6] -= equations.n * np.asarray(noise_var_counts) / s[:6] ** 2
    return equations.xtx + np.diag(diagonal)


def solve(equations: NormalEquations, prior_matrix: np.ndarray, lam: float, offset_only: bool = False,
          noise_var_counts: np.ndarray | None = None, matrix_fixed: bool = False) -> np.ndarray:
    """Regularised least squares; returns beta (p x 6, unscaled): rows C^T, b, [k].

    lambda (counts^2) weighs |C - C_prior|^2 against the squared wrench errors, per
    component and in that component's unit, so one value serves forces and torques.
    `offset_only` keeps C = C_prior (and k = 0) and fits only the offset term b;
    `matrix_fixed` keeps C = C_prior and fits b and k (the limit lambda -> infinity).
    `noise_var_counts` (6,) corrects for the noise of the counts (see :func:`_lhs`).
    The system is solved by Cholesky factorisation: one that is not positive definite
    (lambda = 0 on a log that leaves a direction undetermined, or a noise correction
    larger than what the log excites along some direction) raises LinAlgError instead
    of returning a saddle point.
    """
    from scipy.linalg import cho_factor, cho_solve

    s = equations.scale
    p = len(s)
    prior_scaled = np.zeros((p, 6))
    prior_scaled[:6] = np.asarray(prior_matrix).T * s[:6, None]
    if offset_only or matrix_fixed:
        free = np.array([6]) if offset_only else np.arange(6, p)
        fixed = np.array([k for k in range(p) if k != 6])
        rhs = equations.xty[free] - equations.xtx[np.ix_(free, fixed)] @ prior_scaled[fixed]
        beta_scaled = prior_scaled.copy()
        beta_scaled[free] = np.linalg.solve(equations.xtx[np.ix_(free, free)], rhs)
    else:
        penalty = np.zeros(p)
        penalty[:6] = lam / s[:6] ** 2
        rhs = equations.xty + penalty[:, None] * prior_scaled
        beta_scaled = cho_solve(cho_factor(_lhs(equations, lam, noise_var_counts)), rhs)
    return equations.unshifted(beta_scaled / s[:, None])


def condition_number(equations: NormalEquations, lam: float, noise_var_counts: np.ndarray | None = None) -> float:
    """The 2-norm condition number of the system :func:`solve` factorises (scaled
    columns, about the reference row, with the penalty and the noise correction)."""
    return float(np.linalg.cond(_lhs(equations, lam, noise_var_counts)))


def check_rows(n_train: int, with_temperature: bool) -> None:
    """Refuse a training set with fewer rows than unknowns per component."""
    needed = 8 if with_temperature else 7
    if n_train < needed:
        raise DataError(f"only {n_train} training row(s): at least {needed} are needed for the "
                        f"{needed} unknowns per component (6 matrix entries, offset{', temperature' if with_temperature else ''})")


def offset_counts(beta: np.ndarray) -> np.ndarray:
    """o = -C^-1 b from beta rows C^T and b."""
    matrix = beta[:6].T
    return np.linalg.solve(matrix, -beta[6])
