"""The in-situ fit of one log: the prior as given, the prior with its offset refitted and
the new calibration, each judged by blocked cross-validation over the whole log."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import AXES, progress
from ..errors import DataError
from .equations import (
    NormalEquations,
    Samples,
    check_rows,
    condition_number,
    deviation_scale,
    noise_counts,
    prior_coefficients,
    solve,
)
from .folds import BlockedFolds, blocked_folds, cross_validated_sse
from .uncertainty import block_covariance, error_blocks, inverse_system, matrix_std
from .validity import Excitation, excitation

MODELS = ("prior", "prior_offset", "new")
MODEL_TITLES = {"prior": "prior as given", "prior_offset": "prior + refitted offset", "new": "new fit"}
BLOCK_BUFFER_S = 0.5  # rows this close to a judged block stay out of its training set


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
    """lam: the regularisation (counts^2 or N^2; None: chosen by cross-validation);
    folds: blocked cross-validation folds (0: judged in-sample); noise_correction: the
    errors-in-variables correction; evaluate_only: the result is the prior with its
    offset refitted (the new fit is then the yardstick)."""

    lam: float | None = None
    folds: int = 5
    noise_correction: bool = True
    evaluate_only: bool = False


@dataclass(frozen=True)
class InsituFit:
    """The three models of the log and how well each explains it."""

    betas: dict  # prior, prior_offset, new: (p x 6) rows C^T, b, [k]
    lam: float | None
    lambda_curve: list
    rms: dict  # per model: cross-validated RMS per axis (prior: over the fit rows)
    judged_on: str  # "cross-validated" or "in-sample"
    equations: NormalEquations  # of every fit row
    scale: np.ndarray
    noise: np.ndarray  # white-noise sigma of the readings, per channel
    noise_var: np.ndarray | None  # its square, when the fit corrects for it
    folds: int
    excitation: Excitation
    judged: str  # the model the result reports: "new", or "prior_offset" (evaluate_only)
    matrix_std: np.ndarray | None  # (6 x 6) standard errors of the new matrix (None: evaluate_only)
    data_covariance: np.ndarray | None  # (6, p, p) unregularised block covariance of the new fit's coefficients
    condition: float  # condition number of the system solved for the new calibration

    @property
    def evaluate_only(self) -> bool:
        return self.judged == "prior_offset"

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
        return {
            "matrix": beta[:6].T.tolist(),
            "matrix_std_error": None if self.matrix_std is None else self.matrix_std.tolist(),
            "temperature_coefficients": beta[7].tolist() if temperature else None,
            "temperature_coefficients_unit": "N/C, N m/C per axis" if temperature else None,
            "lambda": None if self.evaluate_only else self.lam,
            "lambda_insitu_ft_analysis": (None if self.evaluate_only or self.lam is None
                                          else self.lam / (6 * self.equations.n)),
            "lambda_curve": [{"lambda": a, "score": b} for a, b in self.lambda_curve] or None,
            "holdout_rms": {name: per_axis(self.rms[name]) for name in self.shown},
            "rms_meaning": (f"{self.judged_on} RMS over the fit rows ({self.folds} folds of contiguous blocks spread "
                            "through the log); prior: the prior as given over the fit rows"),
            "noise": self.noise.tolist(),
            "condition_number": self.condition,
            **self.excitation.summary(),
        }


def fit_insitu(samples: Samples, rows: np.ndarray, prior: Prior, settings: FitSettings = FitSettings()) -> InsituFit:
    """The prior as given, the prior with its offset refitted and the new calibration on
    the rows `rows`, judged by blocked cross-validation over the whole log (in-sample
    with folds 0 or fewer than 20 rows per fold)."""
    check_rows(int(rows.sum()), samples.temperature_c is not None)
    scale = deviation_scale(samples.readings, samples.temperature_c, samples.t0_c)
    equations = samples.equations(rows, scale)
    noise = noise_counts(samples.readings[rows], samples.recording[rows])
    noise_var = noise**2 if settings.noise_correction else None
    p = len(scale)
    betas = {"prior": prior_coefficients(prior.matrix, prior.offset_term, p, prior.temperature),
             "prior_offset": solve(equations, prior.matrix, 0.0, offset_only=True)}
    folds = None
    if settings.folds >= 2 and rows.sum() >= 20 * settings.folds:
        folds = blocked_folds(samples, rows, scale, settings.folds, buffer_rows=buffer_rows(samples.time_s, rows))

    def fitter(lam):
        return lambda train: solve(train, prior.matrix, lam, noise_var_counts=noise_var)

    grid_unit = equations.n * float(np.mean(samples.column_scale()[:6] ** 2))
    lam, curve = choose_lambda(folds, fitter, settings.lam, grid_unit)
    betas["new"], noise_var = _new_fit(equations, prior, lam, noise_var, settings.evaluate_only)
    rms = {"prior": equations.rms(betas["prior"])}
    if folds is not None:
        offset_fit = lambda train: solve(train, prior.matrix, 0.0, offset_only=True)  # noqa: E731
        rms["prior_offset"] = np.sqrt(cross_validated_sse(folds, offset_fit) / equations.n)
        rms["new"] = np.sqrt(cross_validated_sse(folds, fitter(lam)) / equations.n)
    else:
        rms["prior_offset"], rms["new"] = equations.rms(betas["prior_offset"]), equations.rms(betas["new"])
    std = data_covariance = None
    if not settings.evaluate_only:
        blocks = error_blocks(samples, rows, scale)
        std = matrix_std(block_covariance(blocks, betas["new"], inverse_system(equations, lam, noise_var)))
        data_covariance = block_covariance(blocks, betas["new"], inverse_system(equations, 0.0, noise_var, pseudo=True))
    return InsituFit(betas, lam, curve, rms, "cross-validated" if folds is not None else "in-sample", equations,
                     scale, noise, noise_var, folds.n_folds if folds is not None else 0,
                     excitation(samples.expected[rows]), "prior_offset" if settings.evaluate_only else "new",
                     std, data_covariance, condition_number(equations, lam, noise_var))


def _new_fit(equations, prior: Prior, lam: float, noise_var, evaluate_only: bool):
    """The new calibration at `lam`, and the noise variance it corrected for. A system
    that is not positive definite is refused (a saddle point is no calibration), except
    for an evaluation's yardstick, which is then the plain least-squares fit (no noise
    correction): the prior is judged, and a refusal would tell the user nothing of it."""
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


def buffer_rows(time_s: np.ndarray | None, rows: np.ndarray) -> int:
    """Rows in BLOCK_BUFFER_S at the log's sample rate (50 without time)."""
    if time_s is None:
        return 50
    steps = np.diff(time_s[rows])
    steps = steps[steps > 0]
    return int(np.clip(round(BLOCK_BUFFER_S / float(np.median(steps))), 1, 10_000)) if steps.size else 50


def choose_lambda(folds: BlockedFolds | None, fitter, given: float | None, grid_unit: float) -> tuple[float, list]:
    """`given` when given; else the lambda of the smallest cross-validated error (among
    scores within 1e-9 of it, the smallest lambda: the one that leans least on the
    prior), over zero and a grid of 21 values from 1e-8 to 1e2 times `grid_unit` (n
    times the mean square reading, counts^2 or N^2); 0 without folds. A lambda at which
    a fold's system is not positive definite is no candidate. The curve: per lambda,
    the mean over the axes of the cross-validated SSE divided by its smallest value over
    the grid."""
    if given is not None or folds is None:
        return (given if given is not None else 0.0), []
    grid = [0.0] + list(grid_unit * np.logspace(-8, 2, 21))
    sse = {}
    for candidate in progress.track(grid, "Choosing lambda by cross-validation"):
        values = cross_validated_sse(folds, fitter(candidate))
        if np.all(np.isfinite(values)):
            sse[candidate] = values
    if not sse:
        raise DataError("the log does not determine the matrix at any lambda; record more postures")
    baseline = np.maximum(np.min(np.array(list(sse.values())), axis=0), 1e-300)
    curve = [(candidate, float(np.mean(values / baseline))) for candidate, values in sse.items()]
    best = min(score for _, score in curve)
    return min(lam for lam, score in curve if score <= best * (1 + 1e-9)), curve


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
