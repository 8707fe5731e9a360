"""How much of wrench space the log covers, and what the new calibration changes beyond it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import AXES
from .equations import CHUNK_ROWS
from .uncertainty import along

WEAK_DIRECTION_RATIO = 0.05  # a wrench direction excited below 5 % of the strongest is "barely excited"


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

    def summary(self) -> dict:
        return {"singular_values": self.singular_values_n.tolist(), "excitation_lever_m": self.lever_m,
                "weak_directions": list(self.weak_wrench_directions), "identifiable": self.identifiable}


def excitation(wrench: np.ndarray) -> Excitation:
    from ..ft import describe_directions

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
        return {"axis": self.axis, "load": self.load,
                "change": {a: float(v) for a, v in zip(AXES, self.change)},
                "std_error": {a: float(v) for a, v in zip(AXES, self.std_error)},
                "relative_change": self.relative_change, "weak_share": self.weak_share, "warning": self.warning}


def validity_probes(expected: np.ndarray, new_beta: np.ndarray, prior_matrix: np.ndarray, covariance: np.ndarray,
                    excitation_: Excitation) -> list[Probe]:
    """What the new calibration changes beyond the log, per axis.

    For a probe load w = a e_k (a = 3 x the largest |expected| of axis k in the log), the
    reading that the prior maps to w is v = C_prior^-1 w, and the new calibration outputs
    C_new v for it: the change is (C_new - C_prior) v (offsets excluded: they are fitted
    and do not extrapolate). Its standard error per component i is sqrt(v^T Cov_i v),
    `covariance` (6, p, p) the unregularised block covariance of the coefficients
    (:mod:`.uncertainty`: what the data alone determine, with the residuals' correlation).
    A probe gets a warning
    when the change exceeds 10 % of the probe while the log does not determine it:
    within two standard errors of zero on every component that moved by more than 10 %,
    or with the probe lying mostly along directions the log barely excites.
    """
    new_matrix = new_beta[:6].T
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
        std = along(covariance, v)
        relative = float(np.linalg.norm(change * weights) / np.linalg.norm(w * weights))
        unit = w * weights / np.linalg.norm(w * weights)
        weak_share = float(np.sum((weak_directions @ unit) ** 2)) if len(weak_directions) else 0.0
        undetermined = undetermined_components(change, std, weights, load * weights[k])
        warning = None
        if relative > PROBE_CHANGE_SHARE and (undetermined.any() or weak_share > PROBE_WEAK_SHARE):
            start = (f"a load of {load:.3g} {'N' if k < 3 else 'N m'} on {axis} alone would read "
                     f"{100 * relative:.0f} % differently from the prior")
            if undetermined.any():
                warning = (f"{start}, and the log does not determine that change (within two standard errors of zero "
                           "on " + ", ".join(a for a, u in zip(AXES, undetermined) if u) + ")")
            else:  # determined by its standard errors (the one judgement): a caution, not a contradiction
                warning = (f"{start}, {100 * weak_share:.0f} % along directions the log barely excites: the log "
                           "determines that change (more than two standard errors), from few samples")
        probes.append(Probe(axis, load, change, std, relative, weak_share, warning))
    return probes


def undetermined_components(change: np.ndarray, std: np.ndarray, weights: np.ndarray, size: float) -> np.ndarray:
    """The one judgement of "determined by the log", for a probe and for a weak direction
    alike: per component, True where the change moved by more than PROBE_CHANGE_SHARE of
    the quantity's `size` (in (f, tau / L) space, `weights` the per-axis factors) while
    lying within PROBE_Z standard errors of zero."""
    large = np.abs(change * weights) > PROBE_CHANGE_SHARE * size
    return large & (np.abs(change) <= PROBE_Z * std)


def weak_direction_moves(new_beta: np.ndarray, prior_matrix: np.ndarray, covariance: np.ndarray,
                         excitation_: Excitation) -> list[tuple[float, float, bool]]:
    """How much the calibration moved along each barely excited wrench direction d (in
    (f, tau / L) space), how many standard errors, and whether the log determines it:
    (|(C_new - C_prior) C_prior^-1 d| / |d| in that space, the smallest |change_i| /
    std_error_i over the components that moved by more than PROBE_CHANGE_SHARE (the
    largest when none did), no component undetermined by :func:`undetermined_components`)."""
    lever = excitation_.lever_m
    weights = np.array([1, 1, 1, 1 / lever, 1 / lever, 1 / lever])
    moves = []
    for d in excitation_.directions[excitation_.weak]:
        try:
            v = np.linalg.solve(prior_matrix, d / weights)
        except np.linalg.LinAlgError:
            moves.append((float("nan"), float("nan"), False))
            continue
        change = (new_beta[:6].T - prior_matrix) @ v
        std = along(covariance, v)
        size = float(np.linalg.norm(d))
        large = np.abs(change * weights) > PROBE_CHANGE_SHARE * size
        with np.errstate(divide="ignore", invalid="ignore"):
            z_all = np.where(std > 0, np.abs(change) / std, np.inf)
        z = float(np.min(z_all[large])) if large.any() else float(np.nanmax(z_all))
        moves.append((float(np.linalg.norm(change * weights) / size), z,
                      not undetermined_components(change, std, weights, size).any()))
    return moves




VALIDITY_ADVICE = ("the calibration holds for loads like those in the log; check it before use under other loads "
                   "(a leg in stance carries many times the free leg's weight)")


@dataclass(frozen=True)
class Validity:
    """The range of the expected wrench over the fit rows (N, N m per axis) and the
    probes beyond it (none for an evaluation, which changes no matrix)."""

    range: dict
    probes: tuple[Probe, ...]

    @property
    def warnings(self) -> list[str]:
        return [p.warning for p in self.probes if p.warning]

    def summary(self) -> dict:
        return {"range": self.range, "probes": [p.summary() for p in self.probes], "warnings": self.warnings,
                "advice": VALIDITY_ADVICE if self.warnings else None}


def validity(fit, expected: np.ndarray, prior_matrix: np.ndarray) -> Validity:
    """The validity of `fit` (an :class:`calib.insitu.fit.InsituFit`) beyond the log
    whose fit rows' expected wrench is `expected`: see :func:`validity_probes`."""
    expected_range = {axis: [float(expected[:, k].min()), float(expected[:, k].max())] for k, axis in enumerate(AXES)}
    if fit.evaluate_only:
        return Validity(expected_range, ())
    return Validity(expected_range, tuple(validity_probes(expected, fit.betas["new"], prior_matrix,
                                                          fit.data_covariance, fit.excitation)))


def identifiability(fit, prior) -> str:
    """Which wrench directions the log barely excites and, for each, how much the new
    calibration of `fit` moved along it from `prior` (an :class:`calib.insitu.fit.Prior`):
    "leans on the prior" only when it did not move."""
    excitation_ = fit.excitation
    lever = f"tx/L..tz/L are torques divided by the log's lever arm L = {excitation_.lever_m:.3g} m"
    if excitation_.identifiable:
        return "the log excites every wrench direction"
    named = "; ".join(excitation_.weak_wrench_directions)
    if fit.evaluate_only:
        return f"the log barely excites {named} ({lever}): there the prior is hardly tested"
    moves = weak_direction_moves(fit.betas["new"], prior.matrix, fit.data_covariance, excitation_)
    moved = ", ".join(f"{100 * m:.0f} %" for m, _, _ in moves)
    if all(m < PROBE_CHANGE_SHARE for m, _, _ in moves):
        return (f"the log barely excites {named} ({lever}): along those the result leans on the prior "
                f"({prior.description}; moved by {moved})")
    parts = [f"{100 * m:.0f} % ({f'{z:.3g}' if z >= 0.01 else 'under 0.01'} standard errors: "
             + ("determined by the log despite the weak excitation)" if determined else
                "not determined by the log; see the validity probes)") for m, z, determined in moves]
    return f"the log barely excites {named} ({lever}); the calibration moved along it by " + "; ".join(parts)
