"""The in-situ fit of one log: the prior as given, the prior with its offset refitted and
the new calibration, each judged by blocked cross-validation over the whole log."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import AXES, progress
from ..errors import DataError
from .equations import (
    CentredRows,
    NormalEquations,
    Samples,
    check_rows,
    condition_number,
    deviation_scale,
    in_background,
    noise_counts,
    prior_coefficients,
    solve,
)
from .folds import blocked_folds, fold_sse, posture_folds
from .uncertainty import block_covariance, error_blocks, inverse_system, matrix_std, median_step
from .validity import Excitation, load_excitation, load_space

MODELS = ("prior", "prior_offset", "new")
MODEL_TITLES = {"prior": "prior as given", "prior_offset": "prior + refitted offset", "new": "new fit"}
BLOCK_BUFFER_S = 0.5  # rows this close to a judged block stay out of its training set
PRIOR_OFFSET = "prior_offset"  # the candidate of the verdict's yardstick: C = C_prior, only the offset refitted
KEPT = (PRIOR_OFFSET, None)  # the candidates that keep the prior's row (None: its temperature term refitted too)


def per_axis(values) -> dict[str, float]:
    """{fx: .., ..., tz: ..} of six numbers (N, N m)."""
    return {axis: float(v) for axis, v in zip(AXES, values)}


@dataclass(frozen=True)
class Prior:
    """What the fit is regularised towards: the matrix C_prior, its offset term b
    (f = C v + b), its temperature coefficients (or None), and how to name it."""

    matrix: np.ndarray
    offset_term: np.ndarray
    temperature: np.ndarray | None
    description: str


@dataclass(frozen=True)
class FitSettings:
    """lam: the regularisation of every axis (counts^2 or N^2; None: chosen per axis by
    cross-validation, an axis the log cannot improve keeping the prior's row); folds:
    cross-validation folds, by time and by posture (0: judged in-sample; None: DEFAULT_FOLDS,
    fewer on a log too short for blocks of MIN_FOLD_BLOCK_S); noise_correction:
    the errors-in-variables correction; evaluate_only: the result is the prior with its
    offset refitted (the new fit is then the yardstick)."""

    lam: float | None = None
    folds: int | None = None
    noise_correction: bool = True
    evaluate_only: bool = False


@dataclass(frozen=True)
class AxisChoice:
    """What one output axis of the new calibration is, and why: its lambda (None: the
    prior's row kept, offset refitted), the cross-validated RMS of the chosen model and of
    the prior + refitted offset over the folds by time and by posture (N or N m; None
    without folds), and the margin: how many standard errors of the paired fold-by-fold
    difference the chosen model beats the kept prior by (0 when kept, None when not chosen
    by cross-validation)."""

    axis: str
    lam: float | None
    rms_time: tuple[float, float] | None  # (chosen, prior + offset)
    rms_posture: tuple[float, float] | None
    margin: float | None
    temperature_refitted: bool = False  # a kept row whose temperature term was refitted

    @property
    def kept(self) -> bool:
        return self.lam is None

    def summary(self) -> dict:
        def pair(values):
            return None if values is None else {"new": values[0], "prior_offset": values[1]}
        return {"choice": "kept" if self.kept else "replaced", "lambda": self.lam,
                "temperature_refitted": self.temperature_refitted if self.kept else None,
                "cv_rms_by_time": pair(self.rms_time), "cv_rms_by_posture": pair(self.rms_posture),
                "standard_errors_better_than_prior": self.margin}


@dataclass(frozen=True)
class InsituFit:
    """The three models of the log and how well each explains it."""

    betas: dict  # prior, prior_offset, new: (p x 6) rows C^T, b, [k]
    axes: tuple  # AxisChoice per output axis (fx..tz)
    lambda_curve: list  # (lambda, (6,) cross-validated SSE / its best over the candidates, per axis)
    rms: dict  # per model: cross-validated RMS per axis (prior: over the fit rows)
    judged_on: str  # "cross-validated" or "in-sample"
    equations: NormalEquations  # of every fit row
    scale: np.ndarray
    noise: np.ndarray  # white-noise sigma of the readings, per channel
    noise_var: np.ndarray | None  # its square, when the fit corrects for it
    folds: int
    excitation: Excitation
    judged: str  # the model the result reports: "new", or "prior_offset" (evaluate_only)
    matrix_std: np.ndarray | None  # (6 x 6) standard errors of the new matrix (NaN rows: kept; None: evaluate_only)
    data_covariance: np.ndarray | None  # (6, p, p) unregularised block covariance of the new fit's coefficients
    condition: float  # the largest condition number of the systems solved for the new calibration (1: every axis kept)
    posture_folds: int = 0  # folds by posture (0: none)

    @property
    def evaluate_only(self) -> bool:
        return self.judged == "prior_offset"

    @property
    def lam(self) -> dict:
        """lambda per axis (None: kept)."""
        return {choice.axis: choice.lam for choice in self.axes}

    @property
    def beta(self) -> np.ndarray:
        """The coefficients of the model the result reports."""
        return self.betas[self.judged]

    @property
    def shown(self) -> tuple[str, ...]:
        """The models a result shows (not the yardstick of an evaluation)."""
        return tuple(name for name in self.rms if not (self.evaluate_only and name == "new"))

    def summary(self) -> dict:
        beta = self.beta
        temperature = beta.shape[0] > 7
        lam = None if self.evaluate_only else self.lam
        return {
            "matrix": beta[:6].T.tolist(),
            "matrix_std_error": None if self.matrix_std is None else self.matrix_std.tolist(),
            "temperature_coefficients": beta[7].tolist() if temperature else None,
            "temperature_coefficients_unit": "N/C, N m/C per axis" if temperature else None,
            "lambda": lam,
            "lambda_insitu_ft_analysis": None if lam is None else {
                axis: None if value is None else value / (6 * self.equations.n) for axis, value in lam.items()},
            "axes": None if self.evaluate_only else {choice.axis: choice.summary() for choice in self.axes},
            "lambda_curve": [{"lambda": a, "score": per_axis(b)} for a, b in self.lambda_curve] or None,
            "holdout_rms": {name: per_axis(self.rms[name]) for name in self.shown},
            "rms_meaning": (f"{self.judged_on} RMS over the fit rows ({self.folds} folds of contiguous blocks spread "
                            "through the log; axes: also by posture); prior: the prior as given over the fit rows"),
            "noise": self.noise.tolist(),
            "condition_number": self.condition,
            **self.excitation.summary(),
        }


MIN_FOLD_BLOCK_S = 5.0  # a judged block lasts at least 5 x the 1 s correlation of a slow model error
DEFAULT_FOLDS = 5


def fit_insitu(samples: Samples, rows: np.ndarray, prior: Prior, settings: FitSettings = FitSettings()) -> InsituFit:
    """The prior as given, the prior with its offset refitted and the new calibration on
    the rows `rows`, judged by cross-validation over the whole log (folds by time and by
    posture; in-sample with folds 0 or a log too short for two folds). Each axis chooses
    its own lambda (:func:`choose_per_axis`)."""
    check_rows(int(rows.sum()), samples.temperature_c is not None)
    scale = deviation_scale(samples.readings, samples.temperature_c, samples.t0_c)
    noise_job = in_background(_noise, samples, rows)  # alongside the accumulations
    centred = samples.centred(rows, scale)  # gathered, centred and scaled once for the four accumulations
    equations = centred.equations()
    p = len(scale)
    betas = {"prior": prior_coefficients(prior.matrix, prior.offset_term, p, prior.temperature),
             "prior_offset": solve(equations, prior.matrix, 0.0, offset_only=True)}
    space = load_space(np.ascontiguousarray(samples.expected) if rows.all() else samples.expected[rows])
    step_s = median_step(samples.time_s, centred.index)
    fold_sets = _fold_sets(centred, space[0], step_s, settings.folds)
    noise = noise_job.result()
    noise_var = noise**2 if settings.noise_correction else None

    def fitter(lam):
        if lam == PRIOR_OFFSET:
            return lambda train: solve(train, prior.matrix, 0.0, offset_only=True)
        if lam is None:  # the prior's row kept: its offset (and temperature term) refitted
            return lambda train: solve(train, prior.matrix, 0.0, matrix_fixed=True)
        return lambda train: solve(train, prior.matrix, lam, noise_var_counts=noise_var)

    grid_unit = equations.n * float(np.mean(samples.column_scale()[:6] ** 2))
    excited = load_excitation(*space)
    blocks = error_blocks(centred, step_s)
    del centred, space
    choice = choose_per_axis(fold_sets, fitter, settings.lam, grid_unit, p > 7,
                             _weak_direction_guard(equations, prior, noise_var, excited, blocks))
    kept = {PRIOR_OFFSET: betas["prior_offset"], None: solve(equations, prior.matrix, 0.0, matrix_fixed=True)}
    betas["new"], noise_var = _new_fit(equations, prior, choice.lams, kept, noise_var, settings.evaluate_only)
    rms = {"prior": equations.rms(betas["prior"])}
    if fold_sets:
        rms["prior_offset"], rms["new"] = choice.rms_time[:, 1], choice.rms_time[:, 0]
    else:
        rms["prior_offset"], rms["new"] = equations.rms(betas["prior_offset"]), equations.rms(betas["new"])
    std = data_covariance = None
    if not settings.evaluate_only:
        std = _matrix_std(blocks, betas["new"], equations, choice.lams, noise_var)
        data_covariance = block_covariance(blocks, betas["new"], inverse_system(equations, 0.0, noise_var, pseudo=True))
    conditions = [condition_number(equations, lam, noise_var) for lam in set(choice.lams) if lam not in KEPT]
    return InsituFit(betas, choice.axes, choice.curve, rms, "cross-validated" if fold_sets else "in-sample",
                     equations, scale, noise, noise_var, fold_sets[0].n_folds if fold_sets else 0,
                     excited, "prior_offset" if settings.evaluate_only else "new",
                     std, data_covariance, max(conditions) if conditions else 1.0,
                     fold_sets[1].n_folds if len(fold_sets) > 1 else 0)


def _noise(samples: Samples, rows: np.ndarray) -> np.ndarray:
    """:func:`.equations.noise_counts` of the rows `rows` (every row: the readings as they
    are, not a copy)."""
    if rows.all():
        return noise_counts(samples.readings, samples.recording)
    return noise_counts(samples.readings[rows], samples.recording[rows])


def _fold_sets(rows: CentredRows, points: np.ndarray, step_s: float, n_folds: int | None) -> tuple:
    """(folds by time, folds by posture) of the fit rows (`rows`; `points` their load
    space, :func:`.validity.load_space`; `step_s` their median sample step), or () with
    fewer than 2 folds (`n_folds` None: DEFAULT_FOLDS, or as many as the log has blocks of
    MIN_FOLD_BLOCK_S).
    The blocks by time last at least MIN_FOLD_BLOCK_S: a shorter block is predicted by its
    neighbours (slow model errors last about a second), and its error says little of
    postures the fit has not seen; folds that would cut shorter blocks are refused."""
    n_rows = len(rows)
    block_rows = max(20, int(np.ceil(MIN_FOLD_BLOCK_S / step_s - 1e-6)))
    if n_folds is None:
        n_folds = min(DEFAULT_FOLDS, n_rows // block_rows)
    if n_folds < 2:
        return ()
    if n_rows < n_folds * block_rows:
        most = n_rows // block_rows
        raise DataError(f"{n_folds} folds cut the {n_rows * step_s:.3g} s of fitted samples into blocks of "
                        f"{n_rows * step_s / n_folds:.2g} s, shorter than {MIN_FOLD_BLOCK_S:g} s: a block that short "
                        "is predicted by its neighbours, and the cross-validation would judge the fit on its own data; "
                        + (f"pass --folds {most} or fewer" if most >= 2 else
                           f"record at least {2 * MIN_FOLD_BLOCK_S:g} s of usable samples"))
    by_time = blocked_folds(rows, n_folds, buffer_rows=buffer_rows(step_s), min_block_rows=block_rows)
    by_posture = posture_folds(rows, n_folds, points)
    return (by_time,) if by_posture is None else (by_time, by_posture)


def _matrix_std(blocks, beta, equations, lams, noise_var) -> np.ndarray:
    """(6 x 6) standard errors of the new matrix, each row from the system its axis solved
    (NaN: a kept row, the prior's, which the log does not estimate)."""
    std = np.full((6, 6), np.nan)
    for lam in set(lams):
        if lam in KEPT:
            continue
        rows = np.array([value == lam for value in lams])
        std[rows] = matrix_std(block_covariance(blocks, beta, inverse_system(equations, lam, noise_var)))[rows]
    return std


def _new_fit(equations, prior: Prior, lams: tuple, kept: dict, noise_var, evaluate_only: bool):
    """The new calibration: per axis, the fit at its lambda, or the prior's row with its
    offset (and temperature term) refitted (`kept`: PRIOR_OFFSET and None, the columns of
    such an axis); and the noise variance it corrected for. A system
    that is not positive definite is refused (a saddle point is no calibration), except
    for an evaluation's yardstick, which is then the plain least-squares fit (no noise
    correction): the prior is judged, and a refusal would tell the user nothing of it."""
    beta = np.array(kept[PRIOR_OFFSET], dtype=float)
    for lam in set(lams):
        columns = np.array([value == lam for value in lams])
        if lam in KEPT:
            beta[:, columns] = kept[lam][:, columns]
            beta[:6, columns] = np.asarray(prior.matrix, dtype=float).T[:, columns]  # exactly, not through the scaling
            continue
        solved, noise_var = _solve_or_refuse(equations, prior, lam, noise_var, evaluate_only)
        beta[:, columns] = solved[:, columns]
    return beta, noise_var


def _solve_or_refuse(equations, prior: Prior, lam: float, noise_var, evaluate_only: bool):
    try:
        return solve(equations, prior.matrix, lam, noise_var_counts=noise_var), noise_var
    except np.linalg.LinAlgError:
        if evaluate_only and noise_var is not None:
            try:
                return solve(equations, prior.matrix, lam), None
            except np.linalg.LinAlgError:
                pass
        raise DataError(f"the system of the fit is not positive definite at lambda = {lam:.3g}: the log does not "
                        "determine the matrix along some direction"
                        + (", or excites it less than the readings' noise that the fit corrects for" if noise_var
                           is not None else "")
                        + "; pass a larger --lambda (or --lambda-sweep) so that the prior fills the gaps"
                        + (", or --no-noise-correction" if noise_var is not None else "")) from None


def buffer_rows(step_s: float) -> int:
    """Rows in BLOCK_BUFFER_S at the log's median sample step (s, :func:`.uncertainty.median_step`)."""
    return int(np.clip(round(BLOCK_BUFFER_S / step_s), 1, 10_000))


@dataclass(frozen=True)
class PerAxisChoice:
    """The choice of :func:`choose_per_axis`: per axis its lambda (None: kept) and
    AxisChoice, the cross-validated RMS by time of the chosen model and of the prior +
    offset (6 x 2; None without folds), and the lambda curve."""

    lams: tuple
    axes: tuple
    rms_time: np.ndarray | None
    curve: list


def choose_per_axis(fold_sets: tuple, fitter, given: float | None, grid_unit: float,
                    temperature: bool = False, allowed=None) -> PerAxisChoice:
    """Each axis's lambda, chosen to hold beyond the log.

    Candidates: the prior's row with its offset refitted (`fitter(PRIOR_OFFSET)`, the
    verdict's yardstick), with `temperature` also with its temperature term refitted
    (`fitter(None)`, the limit of an infinite lambda), and the fit at
    every lambda of a grid (zero and 21 values from 1e-8 to 1e2 times `grid_unit`, n times
    the mean square reading). Each is judged per axis on every fold of both fold sets (by
    time: blocks spread through the log; by posture: regions of load space the fit has not
    seen); a lambda is a candidate only where it is not worse than the verdict's yardstick,
    the prior with its offset refitted, on either fold set, and where `allowed(axis index,
    lambda)` (when given) allows it. The rule is the
    one-standard-error rule (Hastie, Tibshirani and Friedman, The
    Elements of Statistical Learning, 7.10), on the paired fold-by-fold differences: the
    candidate of least error is the best; the chosen one is the most conservative
    candidate (the prior kept first, then the largest lambda) whose summed error exceeds
    the best's by at most one standard error of that sum (sqrt(folds) times the standard
    deviation of the fold-by-fold differences). An axis replaces the prior only where the
    log shows, beyond its own scatter, that the new row predicts unseen samples better.
    `given` (a lambda for every axis) or no folds: no choice (0 without either)."""
    if given is not None or not fold_sets:
        lam = given if given is not None else 0.0
        rms_time = None
        if fold_sets:
            folds = fold_sets[0]
            n = _judged_rows(folds)
            rms_time = np.sqrt(np.column_stack([fold_sse(folds, fitter(lam)).sum(axis=0),
                                                fold_sse(folds, fitter(PRIOR_OFFSET)).sum(axis=0)]) / n)
        axes = tuple(AxisChoice(axis, lam, None if rms_time is None else tuple(map(float, rms_time[k])), None, None)
                     for k, axis in enumerate(AXES))
        return PerAxisChoice((lam,) * 6, axes, rms_time, [])
    kept = [PRIOR_OFFSET] + ([None] if temperature else [])
    grid = kept + list(grid_unit * np.logspace(2, -8, 21)) + [0.0]  # the most conservative first
    errors = {}
    for candidate in progress.track(grid, "Choosing lambda per axis by cross-validation"):
        errors[candidate] = [fold_sse(folds, fitter(candidate)) for folds in fold_sets]
    return _one_standard_error(errors, fold_sets, grid, allowed or (lambda k, lam: True))


def _weak_direction_guard(equations, prior: Prior, noise_var, excited: Excitation, blocks):
    """allowed(axis index, lambda) for :func:`choose_per_axis`: False where the fit of
    every row at that lambda moves the axis's output along a barely excited wrench
    direction d by more than PROBE_CHANGE_SHARE of |d| (in (f, tau / L) space, as the
    validity probes measure it) while the log does not determine that move (within
    PROBE_Z block standard errors of zero: the one judgement of
    :func:`.validity.undetermined_components`). Held-out samples barely contain such a
    direction either, so the cross-validation cannot judge a change along it: a row the
    log does not determine there is a guess, and the prior's is the better one."""
    from .validity import PROBE_CHANGE_SHARE, PROBE_Z

    if excited.identifiable:
        return None
    weights = np.array([1, 1, 1, 1 / excited.lever_m, 1 / excited.lever_m, 1 / excited.lever_m])
    try:
        readings = [np.linalg.solve(prior.matrix, d / weights) for d in excited.directions[excited.weak]]
    except np.linalg.LinAlgError:
        return None
    unregularised = inverse_system(equations, 0.0, noise_var, pseudo=True)
    solved = {}

    def allowed(k: int, lam: float) -> bool:
        if lam not in solved:
            try:
                beta = solve(equations, prior.matrix, lam, noise_var_counts=noise_var)
                solved[lam] = (beta, block_covariance(blocks, beta, unregularised)[:, :6, :6])
            except np.linalg.LinAlgError:
                solved[lam] = None
        if solved[lam] is None:
            return False
        beta, covariance = solved[lam]
        change = beta[:6, k] - np.asarray(prior.matrix)[k]
        for v in readings:
            moved = abs(change @ v)
            with np.errstate(over="ignore", invalid="ignore"):
                std = float(np.sqrt(max(v @ covariance[k] @ v, 0.0)))
            if moved * weights[k] > PROBE_CHANGE_SHARE and moved <= PROBE_Z * std:
                return False
        return True

    return allowed


def _judged_rows(folds) -> int:
    return int(sum(folds.train_test(k)[1].n for k in range(folds.n_folds)))


def _one_standard_error(errors: dict, fold_sets: tuple, grid: list, allowed) -> PerAxisChoice:
    """The one-standard-error choice of :func:`choose_per_axis` from the per-fold errors
    (candidate -> per fold set, folds x 6)."""
    stacked = {c: np.vstack(per_fold) for c, per_fold in errors.items()}  # (all folds x 6)
    counts = [_judged_rows(folds) for folds in fold_sets]
    lams, axes, rms_time = [], [], np.zeros((6, 2))
    for k, axis in enumerate(AXES):
        finite = [c for c in grid if c == PRIOR_OFFSET or np.all(np.isfinite(stacked[c][:, k])) and all(
            errors[c][s][:, k].sum() <= errors[PRIOR_OFFSET][s][:, k].sum() for s in range(len(fold_sets)))
            and (c in KEPT or allowed(k, c))]
        total = {c: float(stacked[c][:, k].sum()) for c in finite}
        best = min(finite, key=lambda c: (total[c], finite.index(c)))
        chosen = next(c for c in finite if total[c] - total[best] <= _sum_std(stacked[c][:, k] - stacked[best][:, k]))
        keep_diff = stacked[PRIOR_OFFSET][:, k] - stacked[chosen][:, k]
        margin = 0.0 if chosen in KEPT else float(keep_diff.sum() / max(_sum_std(keep_diff), 1e-300))
        rms = [tuple(float(np.sqrt(errors[c][s][:, k].sum() / counts[s])) for c in (chosen, PRIOR_OFFSET))
               for s in range(len(fold_sets))]
        lams.append(chosen)
        axes.append(AxisChoice(axis, None if chosen in KEPT else float(chosen), rms[0],
                               rms[1] if len(rms) > 1 else None, margin, chosen is None))
        rms_time[k] = rms[0]
    baseline = {k: max(min(float(stacked[c][:, k].sum()) for c in grid if np.all(np.isfinite(stacked[c][:, k]))),
                       1e-300) for k in range(6)}
    curve = [(float(c), np.array([float(stacked[c][:, k].sum()) / baseline[k] for k in range(6)]))
             for c in grid if c not in KEPT]
    return PerAxisChoice(tuple(lams), tuple(axes), rms_time, curve)


def _sum_std(differences: np.ndarray) -> float:
    """Standard error of the sum of per-fold differences: sqrt(folds) x their standard
    deviation (0 for a candidate against itself)."""
    if len(differences) < 2 or not np.any(differences):
        return 0.0
    return float(np.sqrt(len(differences)) * np.std(differences, ddof=1))


@dataclass(frozen=True)
class Validation:
    """RMS (N, N m per axis) of each model on motions left out of the fit."""

    name: str
    rows: int
    rms: dict
    paths: tuple = ()  # the files of another log, for the inputs' checksums

    def summary(self) -> dict:
        return {"name": self.name, "rows": self.rows, "rms": {m: per_axis(v) for m, v in self.rms.items()}}


def evaluate(name: str, samples: Samples, rows: np.ndarray, fit: InsituFit) -> Validation:
    """RMS of the fit's three models on the rows `rows` of `samples`."""
    equations = samples.equations(rows, fit.scale)
    return Validation(name, int(rows.sum()), {model: equations.rms(beta) for model, beta in fit.betas.items()})
