"""Joint torque sensors against the gravity torques of the arm model (procedure 3).

Static postures: the sensor should read tau = G(q) (docs/procedures.md, joint torque sensors). Per joint the
comparison gives the error statistics, a least-squares gain and offset
(tau_measured = gain tau_gravity + offset) with their standard errors, and, when the
posture was reached from both directions, a stiction estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import DataError


@dataclass(frozen=True)
class JointCheck:
    """One joint's verdict. Torques in N m, angles in degrees."""

    name: str
    angle_deg: np.ndarray = field(repr=False)
    measured_nm: np.ndarray = field(repr=False)
    expected_nm: np.ndarray = field(repr=False)
    direction: np.ndarray | None = field(repr=False)
    rms_error_nm: float
    max_abs_error_nm: float
    r2: float
    gain: float
    gain_std: float
    offset_nm: float
    offset_std_nm: float
    rms_after_correction_nm: float
    hysteresis_nm: float | None
    tolerance_nm: float
    max_gain_error_pct: float = 5.0

    @property
    def n(self) -> int:
        return int(len(self.measured_nm))

    @property
    def rms_passed(self) -> bool:
        return bool(self.rms_error_nm <= self.tolerance_nm)

    @property
    def gain_error_pct(self) -> float:
        """|gain - 1| in %: a sensor inside the RMS tolerance can still read a wrong gain
        (small torques hide it), so the gain is judged on its own."""
        return 100.0 * abs(self.gain - 1.0)

    @property
    def gain_passed(self) -> bool:
        return bool(self.gain_error_pct <= self.max_gain_error_pct)

    @property
    def gain_excess_std_errors(self) -> float:
        """By how many of the gain's own standard errors its error exceeds the limit
        ((|gain - 1| - limit) / std(gain); negative when within the limit). Beyond 1 the
        failure is not the fit's scatter; within +-1 more postures would decide."""
        excess = self.gain_error_pct / 100.0 - self.max_gain_error_pct / 100.0
        if self.gain_std > 0:
            return float(excess / self.gain_std)
        return float("inf") if excess > 0 else float("-inf") if excess < 0 else 0.0

    @property
    def passed(self) -> bool:
        """The joint's verdict: both its RMS error and its gain within their limits."""
        return self.rms_passed and self.gain_passed

    def gain_verdict(self) -> str:
        """The gain check in words, with the gain's own uncertainty."""
        stated = f"gain error {self.gain_error_pct:.3g} % (gain {self.gain:.4g} +- {self.gain_std:.2g})"
        if self.gain_passed:
            return f"{stated} within its {self.max_gain_error_pct:g} % limit"
        sigmas = self.gain_excess_std_errors
        certainty = (f"by {sigmas:.3g} standard errors of the gain: more than its uncertainty" if sigmas > 1 else
                     f"by only {sigmas:.2g} standard errors of the gain: within its uncertainty, more postures or a "
                     "wider sweep would decide")
        return f"{stated} ABOVE its {self.max_gain_error_pct:g} % limit, {certainty}"

    def verdict(self) -> str:
        """One line agreeing with the checks: PASS, or FAIL naming what failed."""
        rms = f"RMS {'within' if self.rms_passed else 'ABOVE'} its limit"
        if self.passed:
            return "PASS: RMS and gain within their limits"
        failed = [text for text, ok in ((rms, self.rms_passed),
                                        (f"gain {self.gain_error_pct:.3g} % ABOVE its {self.max_gain_error_pct:g} % "
                                         "limit", self.gain_passed)) if not ok]
        passed = [text for text, ok in ((rms, self.rms_passed), ("gain within its limit", self.gain_passed)) if ok]
        return "FAIL: " + "; ".join(failed + passed)

    @property
    def error_nm(self) -> np.ndarray:
        return self.measured_nm - self.expected_nm

    def summary(self) -> dict:
        return {
            "name": self.name, "n": self.n, "rms_error_nm": self.rms_error_nm,
            "max_abs_error_nm": self.max_abs_error_nm, "r2": self.r2, "gain": self.gain, "gain_std": self.gain_std,
            "offset_nm": self.offset_nm, "offset_std_nm": self.offset_std_nm,
            "rms_after_correction_nm": self.rms_after_correction_nm, "hysteresis_nm": self.hysteresis_nm,
            "tolerance_nm": self.tolerance_nm, "rms_pass": self.rms_passed,
            "gain_error_pct": self.gain_error_pct, "max_gain_error_pct": self.max_gain_error_pct,
            "gain_excess_std_errors": self.gain_excess_std_errors, "gain_pass": self.gain_passed,
            "pass": self.passed,
        }


def hysteresis_band(postures_deg: np.ndarray, measured_nm: np.ndarray, direction: np.ndarray) -> float | None:
    """Mean over postures reached both ways of (mean reading moving +) - (mean reading moving -).

    Postures match when every joint angle agrees to 0.01 degree. None without both directions.
    """
    keys = np.round(np.asarray(postures_deg, dtype=float), 2)
    _, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.ravel()
    differences = []
    for g in np.unique(group):
        members = group == g
        up = members & (direction > 0)
        down = members & (direction < 0)
        if up.any() and down.any():
            differences.append(measured_nm[up].mean() - measured_nm[down].mean())
    return float(np.mean(differences)) if differences else None


def _design(expected_nm: np.ndarray, direction: np.ndarray | None) -> np.ndarray:
    """Columns of the regression of the readings: the expected torque, one, and the
    direction of motion when the sweep went both ways (a constant column otherwise)."""
    columns = [expected_nm, np.ones(len(expected_nm))]
    if both_ways(direction):
        columns.append(np.sign(np.asarray(direction, dtype=float)))
    return np.column_stack(columns)


def both_ways(direction: np.ndarray | None) -> bool:
    """Whether a sweep went both ways (then half its hysteresis band is fitted)."""
    return direction is not None and bool(np.any(direction > 0) and np.any(direction < 0))


@dataclass(frozen=True)
class JointLimits:
    """The pass limits of a joint's check: the RMS error (N m) and |gain - 1| (%)."""

    tolerance_nm: float
    max_gain_error_pct: float = 5.0


def check_joint(
    name: str,
    angle_deg: np.ndarray,
    measured_nm: np.ndarray,
    expected_nm: np.ndarray,
    *,
    postures_deg: np.ndarray,
    direction: np.ndarray | None,
    limits: JointLimits,
) -> JointCheck:
    """Compare a joint's readings with the expected gravity torques.

    Gain and offset by ordinary least squares of measured on expected, with, when the
    sweep went both ways (`direction` +1/-1 per sample), a third term: half the
    hysteresis band, h d, that stiction adds one way and subtracts the other
    (:func:`_design`). Their standard errors from the residual variance (n - p degrees of
    freedom), assuming independent errors of equal variance and an exact model: without
    the band term, the band itself would count as scatter and make the gain look
    uncertain when the sweep decides it. The offset is the middle of the band. R^2 is that
    of measured on expected alone (the squared correlation of the two). The verdict needs
    the RMS error within `limits.tolerance_nm` and the gain within
    `limits.max_gain_error_pct` % of 1.
    """
    measured = np.asarray(measured_nm, dtype=float)
    expected = np.asarray(expected_nm, dtype=float)
    n = len(measured)
    if n < 3:
        raise DataError(f"joint {name} has {n} sample(s); at least 3 postures are needed to fit a gain and an offset")
    if np.ptp(expected) <= 1e-9 * max(1.0, np.abs(expected).max()):
        raise DataError(f"joint {name}: the model's gravity torque does not change over these postures "
                        f"({expected.mean():.4g} N m); sweep the joint so that gravity loads it differently")
    error = measured - expected
    design = _design(expected, direction)
    coefficients, *_ = np.linalg.lstsq(design, measured, rcond=None)
    gain, offset = coefficients[:2]
    corrected = measured - (gain * expected + offset)
    left = measured - design @ coefficients
    dof = n - design.shape[1]
    sigma2 = float(left @ left / dof) if dof > 0 else float("nan")
    covariance = sigma2 * np.linalg.inv(design.T @ design)
    total = float(((measured - measured.mean()) ** 2).sum())
    r2 = float(np.corrcoef(measured, expected)[0, 1] ** 2) if total > 0 else float("nan")
    hysteresis = None
    if direction is not None:
        hysteresis = hysteresis_band(postures_deg, measured, direction)
    return JointCheck(
        name=name, angle_deg=np.asarray(angle_deg, dtype=float), measured_nm=measured, expected_nm=expected,
        direction=direction, rms_error_nm=float(np.sqrt(np.mean(error**2))), max_abs_error_nm=float(np.abs(error).max()),
        r2=r2, gain=float(gain), gain_std=float(np.sqrt(covariance[0, 0])), offset_nm=float(offset),
        offset_std_nm=float(np.sqrt(covariance[1, 1])), rms_after_correction_nm=float(np.sqrt(np.mean(corrected**2))),
        hysteresis_nm=hysteresis, tolerance_nm=limits.tolerance_nm, max_gain_error_pct=limits.max_gain_error_pct,
    )
