"""In-situ calibration of the mounted arm FT sensor from the arm's own weight.

Model per wrench component i (docs/procedures.md, in-situ calibration):

    f_i = C_i . v + b_i + k_i (T - T0),

v the six raw channels (counts), b_i = -C_i . o the offset term (o the offset in counts)
and k_i a temperature coefficient (optional). The expected wrenches f come from the arm
model (:mod:`calib.robot`). The fit is a linear least squares regularised towards the
prior (workbench) matrix, offset and temperature terms not penalised:

    min  sum_rows |f_expected - f|^2 + lambda |C - C_prior|^2.

It is solved from normal equations accumulated chunk by chunk (X^T X is p x p, p = 7 or
8), so a log of millions of rows never becomes a giant regressor, with the columns scaled
to order one for conditioning. The same sums over the held-out rows give the held-out
error of any coefficients without a second pass over the data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import DataError

CHUNK_ROWS = 65536
MODELS = ("prior", "prior_offset", "new")
MODEL_TITLES = {"prior": "prior as given", "prior_offset": "prior + refitted offset", "new": "new fit"}
WEAK_DIRECTION_RATIO = 0.05  # a wrench direction excited below 5 % of the strongest is "barely excited"


@dataclass
class NormalEquations:
    """Running sums X^T X, X^T Y, Y^T Y (diagonal) and the row count, in scaled columns."""

    xtx: np.ndarray
    xty: np.ndarray
    yty: np.ndarray
    n: int
    scale: np.ndarray

    @classmethod
    def empty(cls, scale: np.ndarray) -> "NormalEquations":
        p = len(scale)
        return cls(np.zeros((p, p)), np.zeros((p, 6)), np.zeros(6), 0, np.asarray(scale, dtype=float))

    def add(self, x: np.ndarray, y: np.ndarray) -> None:
        xs = x / self.scale
        self.xtx += xs.T @ xs
        self.xty += xs.T @ y
        self.yty += np.einsum("ij,ij->j", y, y)
        self.n += len(x)

    def sse(self, beta: np.ndarray) -> np.ndarray:
        """Sum of squared errors per component of coefficients `beta` (p x 6, unscaled)."""
        bs = beta * self.scale[:, None]
        return self.yty - 2 * np.einsum("pi,pi->i", bs, self.xty) + np.einsum("pi,pq,qi->i", bs, self.xtx, bs)

    def rms(self, beta: np.ndarray) -> np.ndarray:
        return np.sqrt(np.maximum(self.sse(beta), 0.0) / self.n) if self.n else np.full(6, np.nan)

    def __add__(self, other: "NormalEquations") -> "NormalEquations":
        return NormalEquations(self.xtx + other.xtx, self.xty + other.xty, self.yty + other.yty, self.n + other.n,
                               self.scale)

    def __sub__(self, other: "NormalEquations") -> "NormalEquations":
        return NormalEquations(self.xtx - other.xtx, self.xty - other.xty, self.yty - other.yty, self.n - other.n,
                               self.scale)


def regressor(counts: np.ndarray, temperature_c: np.ndarray | None, t0_c: float) -> np.ndarray:
    """Rows [v_0..v_5, 1, (T - T0)] (the last column only with a temperature)."""
    columns = [np.asarray(counts, dtype=float), np.ones((len(counts), 1))]
    if temperature_c is not None:
        columns.append((np.asarray(temperature_c, dtype=float) - t0_c)[:, None])
    return np.hstack(columns)


def accumulate(counts, temperature_c, t0_c, wrench, rows: np.ndarray, scale: np.ndarray) -> NormalEquations:
    """Normal equations of the selected rows (boolean mask), accumulated in chunks."""
    equations = NormalEquations.empty(scale)
    index = np.flatnonzero(rows)
    for start in range(0, len(index), CHUNK_ROWS):
        chunk = index[start : start + CHUNK_ROWS]
        temperature = None if temperature_c is None else temperature_c[chunk]
        equations.add(regressor(counts[chunk], temperature, t0_c), wrench[chunk])
    return equations


def accumulate_ranges(counts, temperature_c, t0_c, wrench, index: np.ndarray, bounds: np.ndarray,
                      scale: np.ndarray) -> list[NormalEquations]:
    """Normal equations of consecutive pieces of the rows `index`: piece k holds
    index[bounds[k]:bounds[k + 1]]. One pass over the data."""
    pieces = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        equations = NormalEquations.empty(scale)
        for start in range(a, b, CHUNK_ROWS):
            chunk = index[start : min(start + CHUNK_ROWS, b)]
            temperature = None if temperature_c is None else temperature_c[chunk]
            equations.add(regressor(counts[chunk], temperature, t0_c), wrench[chunk])
        pieces.append(equations)
    return pieces


def column_scale(counts: np.ndarray, temperature_c: np.ndarray | None, t0_c: float) -> np.ndarray:
    """RMS of each regressor column (1 where a column is all zeros), over at most about
    100,000 regularly spaced rows: the scale only conditions the normal equations."""
    step = max(1, len(counts) // 100_000)
    rms = [np.sqrt(np.mean(np.asarray(counts[::step], dtype=float) ** 2, axis=0)), np.ones(1)]
    if temperature_c is not None:
        rms.append(np.atleast_1d(np.sqrt(np.mean((np.asarray(temperature_c[::step]) - t0_c) ** 2))))
    scale = np.concatenate(rms)
    return np.where(scale > 0, scale, 1.0)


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
    counts = np.asarray(counts, dtype=float)
    if len(counts) < 3:
        return np.zeros(counts.shape[1])
    same = (recording[2:] == recording[1:-1]) & (recording[1:-1] == recording[:-2])
    d2 = (counts[2:] - 2 * counts[1:-1] + counts[:-2])[same]
    if len(d2) == 0:
        return np.zeros(counts.shape[1])
    # A robust scale first (the median absolute deviation), then the variance of the
    # differences within 5 of those scales: precise on integer counts, blind to jumps.
    sample = d2[:: max(1, len(d2) // 200_000)]  # the threshold only needs a robust scale, not every row
    robust = 1.4826 * np.median(np.abs(sample - np.median(sample, axis=0)), axis=0)
    inside = np.abs(d2) <= 5 * np.maximum(robust, 1.0)
    variance = np.array([np.mean(d2[inside[:, k], k] ** 2) if inside[:, k].any() else 0.0 for k in range(d2.shape[1])])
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
          noise_var_counts: np.ndarray | None = None) -> np.ndarray:
    """Regularised least squares; returns beta (p x 6, unscaled): rows C^T, b, [k].

    lambda (counts^2) weighs |C - C_prior|^2 against the squared wrench errors, per
    component and in that component's unit, so one value serves forces and torques.
    `offset_only` keeps C = C_prior (and k = 0) and fits only the offset term b.
    `noise_var_counts` (6,) corrects for the noise of the counts (see :func:`_lhs`).
    """
    s = equations.scale
    p = len(s)
    prior_scaled = np.zeros((p, 6))
    prior_scaled[:6] = np.asarray(prior_matrix).T * s[:6, None]
    if offset_only:
        free = np.array([6])
        fixed = np.array([k for k in range(p) if k != 6])
        rhs = equations.xty[free] - equations.xtx[np.ix_(free, fixed)] @ prior_scaled[fixed]
        beta_scaled = prior_scaled.copy()
        beta_scaled[free] = np.linalg.solve(equations.xtx[np.ix_(free, free)], rhs)
    else:
        penalty = np.zeros(p)
        penalty[:6] = lam / s[:6] ** 2
        rhs = equations.xty + penalty[:, None] * prior_scaled
        beta_scaled = np.linalg.solve(_lhs(equations, lam, noise_var_counts), rhs)
    return beta_scaled / s[:, None]


def coefficient_std(equations: NormalEquations, beta: np.ndarray, lam: float,
                    noise_var_counts: np.ndarray | None = None) -> np.ndarray:
    """Standard errors (p x 6) of the unregularised part of the fit: sigma_i^2 (X^T X + L)^-1.

    Exact for lambda = 0 (ordinary least squares with independent, equal-variance row
    errors); with lambda > 0 it is the usual ridge approximation, smaller than the truth
    where the prior dominates.
    """
    s = equations.scale
    p = len(s)
    inverse = np.linalg.inv(_lhs(equations, lam, noise_var_counts))
    dof = max(equations.n - p, 1)
    sigma2 = np.maximum(equations.sse(beta), 0.0) / dof
    # a direction the noise correction leaves indefinite is not determined: infinite error
    variance = np.where(np.diag(inverse)[:, None] > 0, np.outer(np.abs(np.diag(inverse)), sigma2), np.inf)
    return np.sqrt(variance) / s[:, None]


@dataclass(frozen=True)
class Excitation:
    """How much of wrench space the log covers.

    Singular values of the centred expected wrenches with torques divided by the log's
    characteristic lever arm L = RMS|tau| / RMS|f| (so all six are in N and commensurate),
    divided by sqrt(rows): the RMS excursion along each principal direction. A direction
    below 5 % of the strongest is "barely excited": the fit learns little about how the
    sensor responds along it, and leans on the prior there.
    """

    singular_values_n: np.ndarray
    directions: np.ndarray  # rows: unit directions in (f, tau / L) space
    lever_m: float
    weak: np.ndarray
    weak_wrench_directions: tuple[str, ...]

    @property
    def identifiable(self) -> bool:
        return not bool(self.weak.any())


def excitation(wrench: np.ndarray) -> Excitation:
    from .ft import describe_directions

    wrench = np.asarray(wrench, dtype=float)
    force_rms = float(np.sqrt(np.mean(np.sum(wrench[:, :3] ** 2, axis=1))))
    torque_rms = float(np.sqrt(np.mean(np.sum(wrench[:, 3:] ** 2, axis=1))))
    lever = torque_rms / force_rms if force_rms > 0 and torque_rms > 0 else 1.0
    scaled = wrench * np.array([1, 1, 1, 1 / lever, 1 / lever, 1 / lever])
    centred = scaled - scaled.mean(axis=0)
    gram = np.zeros((6, 6))
    for start in range(0, len(centred), CHUNK_ROWS):
        chunk = centred[start : start + CHUNK_ROWS]
        gram += chunk.T @ chunk
    eigenvalues, vectors = np.linalg.eigh(gram)
    order = np.argsort(eigenvalues)[::-1]
    singular = np.sqrt(np.maximum(eigenvalues[order], 0.0) / max(len(centred), 1))
    directions = vectors[:, order].T
    weak = singular < WEAK_DIRECTION_RATIO * singular[0] if singular[0] > 0 else np.ones(6, bool)
    names = ["fx", "fy", "fz", "tx/L", "ty/L", "tz/L"]
    return Excitation(singular, directions, lever, weak, tuple(describe_directions(directions[weak], names)))


@dataclass(frozen=True)
class BlockedFolds:
    """Blocked cross-validation over the whole log.

    The fit rows, in time order, are cut into `n_folds` x `blocks_per_fold` contiguous
    blocks of equal size; block b belongs to fold b mod n_folds, so every fold holds
    blocks spread from the start to the end of the log (not only its tail). Fold k is
    judged on its blocks by a fit to the other blocks, less `buffer_rows` rows on each
    side of the judged blocks: neighbouring samples of a trajectory are nearly copies,
    and training on them would judge the fit on its own data.
    """

    n_folds: int
    fold_of_row: np.ndarray  # per row: the fold that judges it, -1 for rows outside the fit
    pieces: tuple  # NormalEquations per piece: (left edge, core, right edge) of each block
    blocks_per_fold: int

    def train_test(self, k: int) -> tuple[NormalEquations, NormalEquations]:
        """Training and test normal equations of fold k."""
        n_blocks = len(self.pieces) // 3
        fold = [b % self.n_folds for b in range(n_blocks)]
        test = train = None
        for b in range(n_blocks):
            left, core, right = self.pieces[3 * b : 3 * b + 3]
            if fold[b] == k:
                whole = left + core + right
                test = whole if test is None else test + whole
                continue
            part = core
            if not (b > 0 and fold[b - 1] == k):
                part = part + left
            if not (b + 1 < n_blocks and fold[b + 1] == k):
                part = part + right
            train = part if train is None else train + part
        return train, test


def blocked_folds(counts, temperature_c, t0_c, wrench, fit_rows: np.ndarray, scale: np.ndarray, n_folds: int,
                  blocks_per_fold: int = 2, buffer_rows: int = 50) -> BlockedFolds:
    """Cut the fit rows into blocks and accumulate their normal equations (see
    :class:`BlockedFolds`). Fewer blocks when the log is short (at least 20 rows each)."""
    index = np.flatnonzero(fit_rows)
    n_blocks = max(n_folds, min(n_folds * blocks_per_fold, len(index) // 20))
    n_blocks -= n_blocks % n_folds
    block_bounds = np.linspace(0, len(index), n_blocks + 1).astype(int)
    bounds = []
    for a, b in zip(block_bounds[:-1], block_bounds[1:]):
        edge = min(buffer_rows, (b - a) // 10)
        bounds += [a, a + edge, b - edge]
    bounds.append(len(index))
    pieces = accumulate_ranges(counts, temperature_c, t0_c, wrench, index, np.array(bounds), scale)
    fold_of_row = np.full(len(fit_rows), -1, dtype=np.int64)
    for b, (a, e) in enumerate(zip(block_bounds[:-1], block_bounds[1:])):
        fold_of_row[index[a:e]] = b % n_folds
    return BlockedFolds(n_folds, fold_of_row, tuple(pieces), n_blocks // n_folds)


def cross_validated_sse(folds: BlockedFolds, fit) -> np.ndarray:
    """Sum over the folds of the test SSE per component of `fit(train equations)` (a
    function returning beta); NaN where a fold cannot be fitted."""
    total = np.zeros(6)
    for k in range(folds.n_folds):
        train, test = folds.train_test(k)
        try:
            total += test.sse(fit(train))
        except np.linalg.LinAlgError:
            return np.full(6, np.nan)
    return total


def recordings(labels: np.ndarray, time_s: np.ndarray | None, runs: np.ndarray | None = None) -> np.ndarray:
    """Recording id per row: a recording is a contiguous run of rows with the same
    payload label (and the same `runs` id, when given: a dumper's FT stream gaps), split
    further where time goes backwards or jumps by more than 10x the median step (no
    smoothing window of the screening straddles two)."""
    n = len(labels)
    labels = np.asarray(labels)
    boundary = np.zeros(n, dtype=bool)
    if n:
        boundary[0] = True
    if n > 1:
        boundary[1:] |= labels[1:] != labels[:-1]
        if runs is not None:
            boundary[1:] |= np.asarray(runs)[1:] != np.asarray(runs)[:-1]
        if time_s is not None:
            step = np.diff(np.asarray(time_s, dtype=float))
            positive = step[step > 0]
            typical = np.median(positive) if positive.size else 0.0
            boundary[1:] |= (step <= 0) | (step > 10 * typical if typical > 0 else False)
    return np.cumsum(boundary) - 1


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



def unregularised_covariance(equations: NormalEquations, noise_var_counts: np.ndarray | None) -> np.ndarray:
    """(X^T X - n Sigma_noise)^-1 in unscaled columns (p x p): times sigma_i^2, the
    covariance of component i's coefficients as the data alone determine them.

    Without a penalty, a direction the log barely excites has a huge variance here (not
    the prior's small one); with the noise of the readings corrected for, a direction
    excited less than the noise itself has none left to determine it (its eigenvalue is
    zero or negative): its variance is taken as infinite (1e300).
    """
    s = equations.scale
    eigenvalues, vectors = np.linalg.eigh(_lhs(equations, 0.0, noise_var_counts))
    determined = eigenvalues > max(float(eigenvalues.max()), 0.0) * 1e-12
    inverse_values = np.where(determined, 1.0 / np.where(determined, eigenvalues, 1.0), 1e300)
    return ((vectors * inverse_values) @ vectors.T) / np.outer(s, s)


PROBE_RANGE_FACTOR = 3.0  # validity probes reach 3x the largest expected load of each axis
PROBE_CHANGE_SHARE = 0.10  # a change above 10 % of the probe is worth a warning when undetermined
PROBE_Z = 2.0  # "determined" = more than two standard errors from zero
PROBE_WEAK_SHARE = 0.5  # a probe lying mostly (over half its squared norm) along weak directions


@dataclass(frozen=True)
class Probe:
    """The new calibration's output change from the prior's for one probe load."""

    axis: str
    load: float  # N or N m, on `axis` alone
    change: np.ndarray  # (6,), N and N m
    std_error: np.ndarray  # (6,)
    relative_change: float  # |change| / |load|, torques divided by the lever arm
    weak_share: float  # share of the probe's squared norm along barely excited directions
    warning: str | None

    def summary(self) -> dict:
        from . import AXES

        return {"axis": self.axis, "load": self.load,
                "change": {a: float(v) for a, v in zip(AXES, self.change)},
                "std_error": {a: float(v) for a, v in zip(AXES, self.std_error)},
                "relative_change": self.relative_change, "weak_share": self.weak_share, "warning": self.warning}


def validity_probes(expected: np.ndarray, new_beta: np.ndarray, prior_matrix: np.ndarray,
                    equations: NormalEquations, noise_var_counts, excitation_: Excitation) -> list[Probe]:
    """What the new calibration changes beyond the log, per axis.

    For a probe load w = a e_k (a = 3 x the largest |expected| of axis k in the log), the
    reading that the prior maps to w is v = C_prior^-1 w, and the new calibration outputs
    C_new v for it: the change is (C_new - C_prior) v (offsets excluded: they are fitted
    and do not extrapolate). Its standard error per component i is
    sigma_i sqrt(v^T Cov_i v) from the unregularised covariance. A probe gets a warning
    when the change exceeds 10 % of the probe while the log does not determine it:
    within two standard errors of zero on every component that moved by more than 10 %,
    or with the probe lying mostly along directions the log barely excites.
    """
    from . import AXES

    new_matrix = new_beta[:6].T
    covariance = unregularised_covariance(equations, noise_var_counts)[:6, :6]
    dof = max(equations.n - len(equations.scale), 1)
    sigma2 = np.maximum(equations.sse(new_beta), 0.0) / dof
    lever = excitation_.lever_m
    weights = np.array([1, 1, 1, 1 / lever, 1 / lever, 1 / lever])
    weak_directions = excitation_.directions[excitation_.weak]
    probes = []
    for k, axis in enumerate(AXES):
        load = PROBE_RANGE_FACTOR * float(np.abs(expected[:, k]).max()) if len(expected) else 0.0
        if load == 0:
            continue
        w = np.zeros(6)
        w[k] = load
        try:
            v = np.linalg.solve(prior_matrix, w)
        except np.linalg.LinAlgError:
            continue
        change = (new_matrix - prior_matrix) @ v
        std = np.sqrt(sigma2 * max(float(v @ covariance @ v), 0.0))
        relative = float(np.linalg.norm(change * weights) / np.linalg.norm(w * weights))
        unit = w * weights / np.linalg.norm(w * weights)
        weak_share = float(np.sum((weak_directions @ unit) ** 2)) if len(weak_directions) else 0.0
        large = np.abs(change * weights) > PROBE_CHANGE_SHARE * load * weights[k]
        undetermined = large & (np.abs(change) <= PROBE_Z * std)
        warning = None
        if relative > PROBE_CHANGE_SHARE and (undetermined.any() or weak_share > PROBE_WEAK_SHARE):
            why = ("within two standard errors of zero on " + ", ".join(a for a, u in zip(AXES, undetermined) if u)
                   if undetermined.any() else f"{100 * weak_share:.0f} % along directions the log barely excites")
            warning = (f"a load of {load:.3g} {'N' if k < 3 else 'N m'} on {axis} alone would read "
                       f"{100 * relative:.0f} % differently from the prior, and the log does not determine that "
                       f"change ({why})")
        probes.append(Probe(axis, load, change, std, relative, weak_share, warning))
    return probes


def weak_direction_moves(new_beta: np.ndarray, prior_matrix: np.ndarray, equations: NormalEquations,
                         noise_var_counts, excitation_: Excitation) -> list[tuple[float, float]]:
    """How much the calibration moved along each barely excited wrench direction d (in
    (f, tau / L) space), and how many standard errors: (|(C_new - C_prior) C_prior^-1 d|
    / |d| in that space, the largest |change_i| / std_error_i over the components)."""
    lever = excitation_.lever_m
    weights = np.array([1, 1, 1, 1 / lever, 1 / lever, 1 / lever])
    covariance = unregularised_covariance(equations, noise_var_counts)[:6, :6]
    sigma2 = np.maximum(equations.sse(new_beta), 0.0) / max(equations.n - len(equations.scale), 1)
    moves = []
    for d in excitation_.directions[excitation_.weak]:
        try:
            v = np.linalg.solve(prior_matrix, d / weights)
        except np.linalg.LinAlgError:
            moves.append((float("nan"), float("nan")))
            continue
        change = (new_beta[:6].T - prior_matrix) @ v
        std = np.sqrt(sigma2 * max(float(v @ covariance @ v), 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            z = float(np.nanmax(np.where(std > 0, np.abs(change) / std, np.inf)))
        moves.append((float(np.linalg.norm(change * weights) / np.linalg.norm(d)), z))
    return moves


TUKEY_C = 4.685  # idem; rows beyond c robust scales get no weight at all
ROBUST_MAX_ROWS = 50_000


def robust_fit(counts, temperature_c, t0_c, wrench, rows: np.ndarray, scale: np.ndarray, prior_matrix: np.ndarray,
               start: np.ndarray, lam: float, iterations: int = 8) -> np.ndarray:
    """beta (p x 6) by iteratively reweighted least squares that a stretch the model
    cannot explain (a contact, a cable) does not bend.

    A row's weight comes from its largest residual across the six components, each in
    units of that component's robust scale (1.4826 MAD), so that a contact on one axis
    takes the whole row out. Tukey's biweight: rows beyond c robust scales weigh nothing,
    with c from 4 x TUKEY_C down to TUKEY_C over the first iterations, so that a poor
    start (a stale prior) does not reject good rows. (Huber weights, tried first, let a
    contact of 10 % of the log bend the fit: each row's influence is bounded, but a
    thousand bounded influences in one direction are not.) At
    most ROBUST_MAX_ROWS regularly spaced rows are used: the result only serves to
    find such stretches (see :mod:`calib.screening`), the final fit is ordinary least
    squares without them.
    """
    index = np.flatnonzero(rows)
    index = index[:: max(1, len(index) // ROBUST_MAX_ROWS)]
    temperature = None if temperature_c is None else temperature_c[index]
    xs = regressor(counts[index], temperature, t0_c) / scale
    y = np.asarray(wrench, dtype=float)[index]
    p = len(scale)
    prior_scaled = np.zeros((p, 6))
    prior_scaled[:6] = np.asarray(prior_matrix).T * scale[:6, None]
    penalty = np.zeros(p)
    penalty[:6] = lam * len(index) / max(len(np.flatnonzero(rows)), 1) / scale[:6] ** 2
    beta_scaled = np.asarray(start) * scale[:, None]
    for iteration in range(iterations):
        residual = y - xs @ beta_scaled
        centre = np.median(residual, axis=0)
        spread = 1.4826 * np.median(np.abs(residual - centre), axis=0)
        z = np.max(np.abs(residual - centre) / np.maximum(spread, 1e-12), axis=1)
        c = TUKEY_C * max(1.0, 4.0 / 2**iteration)
        weight = np.where(z < c, (1 - (z / c) ** 2) ** 2, 0.0)
        weighted = xs * weight[:, None]
        try:
            beta_scaled = np.linalg.solve(weighted.T @ xs + np.diag(penalty),
                                          weighted.T @ y + penalty[:, None] * prior_scaled)
        except np.linalg.LinAlgError:
            break
    return beta_scaled / scale[:, None]
