"""Is a new calibration one that a sensor in service could need?

A fit regularised towards the prior can still end far from any real sensor: a free
foot's sensor whose readings swing while the model predicts almost nothing "fits" best
with its outputs scaled to zero (singular values 0.56, 0.09, 0.03, 0, 0, 0 on a real
log), and an unmodelled mass is absorbed as a gain. Such a matrix must not pass,
whatever its cross-validated error.

The change judged is the new calibration relative to the prior, as a matrix acting on
wrenches:

    S = C_new C_prior^-1,

the secondary matrix that would turn the prior's output into the new one (for wrench
readings with no prior, C_new itself). Its diagonal is unit-free; its singular values
are taken in (f, tau / L) space, torques divided by the log's lever arm L (as the
excitation of :mod:`.validity`), so that a coupling from a torque in N m to a force in N
counts as much as the torque it moves.

Reference: the in-service secondary matrices of iCub arm and leg sensors (the
wholeBodyDynamics configurations of the robots in use) have diagonals from 0.48 to 1.02
and singular values from 0.19 to 3.7; the reference in-situ tool's own foot matrices in
service are rank 3, which no tool guards against. The limits below are that range
widened by a margin for an honest recalibration of a sensor far from its workbench
matrix (below by about a fifth; above up to a sensor that reads 30 % low, 1.45, as the
far secondary matrix of the dumper simulator, whose largest diagonal is 1.41): anything
beyond them is a matrix no sensor in service shows, and an axis amplified 1.5 times
fails.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import AXES
from ..checks import Check

MIN_DIAGONAL = 0.40  # in service from 0.48: below, the calibration scales that axis towards zero
MAX_DIAGONAL = 1.45  # in service up to 1.02; room for a sensor reading 30 % low (a workbench matrix far off)
MIN_SINGULAR = 0.15  # in service from 0.19: below, a direction of wrench space is nearly switched off
MAX_SINGULAR = 4.5  # in service up to 3.7


@dataclass(frozen=True)
class Plausibility:
    """The change S of a calibration from its prior and what is implausible in it.

    `diagonal` (6,) and `singular_values` (6, largest first, in (f, tau / L) space) of S;
    `reasons` one sentence per implausible feature (empty: plausible)."""

    diagonal: np.ndarray
    singular_values: np.ndarray
    lever_m: float
    reasons: tuple[str, ...]

    @property
    def plausible(self) -> bool:
        return not self.reasons

    def summary(self) -> dict:
        return {"change_diagonal": {a: float(v) for a, v in zip(AXES, self.diagonal)},
                "change_singular_values": [float(v) for v in self.singular_values],
                "lever_m": self.lever_m, "plausible": self.plausible, "reasons": list(self.reasons),
                "limits": {"diagonal": [MIN_DIAGONAL, MAX_DIAGONAL], "singular_values": [MIN_SINGULAR, MAX_SINGULAR]},
                "meaning": "S = C_new C_prior^-1, the change of the calibration from the prior acting on wrenches; "
                           "singular values with torques divided by lever_m"}

    def check(self) -> Check:
        """The verdict's yes/no check, its detail the reasons (or the values)."""
        return Check("new calibration plausible (its change from the prior within what sensors show in service)",
                     1.0 if self.plausible else 0.0, 1.0, "", self.plausible, self.detail(), comparison=">=")

    def detail(self) -> str:
        """One line for the verdict: the reasons, or the values within the limits."""
        if self.reasons:
            return "; ".join(self.reasons)
        return (f"change from the prior: diagonal {self.diagonal.min():.3g}..{self.diagonal.max():.3g} (limits "
                f"{MIN_DIAGONAL:g}..{MAX_DIAGONAL:g}), singular values {self.singular_values.min():.3g}.."
                f"{self.singular_values.max():.3g} (limits {MIN_SINGULAR:g}..{MAX_SINGULAR:g})")


def plausibility(new_matrix: np.ndarray, prior_matrix: np.ndarray, lever_m: float) -> Plausibility:
    """Judge S = C_new C_prior^-1 (see the module docstring) against the in-service
    limits: a diagonal entry below MIN_DIAGONAL (negative: the axis is inverted) or above
    MAX_DIAGONAL, a singular value below MIN_SINGULAR or above MAX_SINGULAR. A prior
    that cannot be inverted leaves C_new judged as it is."""
    new_matrix = np.asarray(new_matrix, dtype=float)
    try:
        change = new_matrix @ np.linalg.inv(np.asarray(prior_matrix, dtype=float))
    except np.linalg.LinAlgError:
        change = new_matrix
    lever = float(lever_m) if np.isfinite(lever_m) and lever_m > 0 else 1.0
    weights = np.array([1.0, 1.0, 1.0, lever, lever, lever])
    scaled = change * weights[None, :] / weights[:, None]  # D^-1 S D, D = diag(1, 1, 1, L, L, L)
    singular = np.linalg.svd(scaled, compute_uv=False) if np.all(np.isfinite(scaled)) else np.zeros(6)
    diagonal = np.diag(change).copy()
    reasons = []
    for axis, value in zip(AXES, diagonal):
        if value < 0:
            reasons.append(f"it inverts {axis} (diagonal of the change from the prior {value:.3g} < 0)")
        elif value < MIN_DIAGONAL:
            reasons.append(f"it scales {axis} towards zero (diagonal of the change from the prior {value:.3g} < "
                           f"{MIN_DIAGONAL:g}; in service 0.48 at least)")
        elif value > MAX_DIAGONAL:
            reasons.append(f"it amplifies {axis} {value:.3g} times (diagonal of the change from the prior > "
                           f"{MAX_DIAGONAL:g}; in service 1.02 at most)")
    if singular[-1] < MIN_SINGULAR:
        switched = int(np.sum(singular < MIN_SINGULAR))
        reasons.append(f"it nearly switches off {switched} direction{'s' if switched > 1 else ''} of wrench space "
                       f"(smallest singular value of the change {singular[-1]:.3g} < {MIN_SINGULAR:g}; in service "
                       "0.19 at least)")
    if singular[0] > MAX_SINGULAR:
        reasons.append(f"it amplifies a direction of wrench space {singular[0]:.3g} times (largest singular value "
                       f"of the change > {MAX_SINGULAR:g}; in service 3.7 at most)")
    return Plausibility(diagonal, singular, lever, tuple(reasons))
