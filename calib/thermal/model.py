"""The compensation network and the bridge (conventions in :mod:`calib.thermal`), and the
closed-form resistors for linear gauges."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gauges import GaugeFit

TOPOLOGIES = ("shunt-series", "series-shunt")
OBJECTIVES = ("match", "drift")
UV = 1e6  # V/V -> microvolt per volt


def effective_resistance(r_ohm: np.ndarray, rs_ohm, gp_siemens, topology: str) -> np.ndarray:
    """Resistance of the compensated arm (broadcasts over gauges and resistor draws)."""
    r = np.asarray(r_ohm, dtype=float)
    if topology == "shunt-series":
        return rs_ohm + r / (1.0 + r * gp_siemens)
    if topology == "series-shunt":
        branch = r + rs_ohm
        return branch / (1.0 + branch * gp_siemens)
    raise ValueError(f"unknown topology {topology!r}")


def bridge_output(r_upper_ohm: np.ndarray, r_lower_ohm: np.ndarray) -> np.ndarray:
    """Half-bridge output Vout/Vex = (R_L - R_U) / (2 (R_U + R_L)) (V/V)."""
    return (r_lower_ohm - r_upper_ohm) / (2.0 * (r_upper_ohm + r_lower_ohm))


def drift_slope(temperature_c: np.ndarray, output: np.ndarray) -> np.ndarray:
    """Least-squares slope of output against temperature along the last axis (per C).

    Temperatures (..., n) broadcast against the outputs: one sweep for many outputs, or
    one sweep per channel (rows) with its outputs (rows, ..., n)."""
    t = np.asarray(temperature_c, dtype=float)
    centred = t - t.mean(axis=-1, keepdims=True)
    return (np.asarray(output) * centred).sum(axis=-1) / (centred**2).sum(axis=-1)


@dataclass(frozen=True)
class ClosedForm:
    """Closed-form resistors for linear gauges at T0 (docs/procedures.md, thermal compensation, *derived*)."""

    rs_ohm: float
    gp_siemens: float
    k: float
    feasible: bool
    reason: str

    @property
    def rp_ohm(self) -> float | None:
        return None if self.gp_siemens == 0 else 1.0 / self.gp_siemens


def closed_form(a: GaugeFit, b: GaugeFit, topology: str, objective: str) -> ClosedForm:
    """Resistors making gauge A's arm track gauge B (match) or B's relative slope (drift).

    match:  k^2 = (alpha_B R_B) / (alpha_A R_A); shunt-series Rs = R_B - k R_A,
            series-shunt Rs = R_B / k - R_A and Rp = R_B / (1 - k);
            feasible (k <= 1, Rs >= 0) iff alpha_A/alpha_B >= max(R_A/R_B, R_B/R_A).
    drift:  k = alpha_B / alpha_A (equal relative slopes, Rs = 0), feasible iff 0 < k <= 1.
    Here k = Rp / (R_A + Rp) (shunt-series) or Rp / (R_A + Rs + Rp) (series-shunt).
    """
    ra, rb, aa, ab = a.r0_ohm, b.r0_ohm, a.alpha_per_c, b.alpha_per_c
    if aa == 0 or ab / aa <= 0:
        return ClosedForm(0.0, 0.0, np.nan, False,
                          f"gauges {a.name} and {b.name} drift in opposite directions (alpha {aa:.3g} and {ab:.3g} per C): "
                          "a resistor network can scale a slope but not reverse it")
    if objective == "drift":
        k = ab / aa
        if k > 1:
            return ClosedForm(0.0, 0.0, k, False, f"gauge {a.name} has the smaller relative slope: a shunt can only reduce it")
        gp = 0.0 if k == 1 else (1 - k) / (k * ra)
        return ClosedForm(0.0, gp, k, True, "")
    k2 = (ab * rb) / (aa * ra)
    k = float(np.sqrt(k2))
    if k > 1:
        return ClosedForm(0.0, 0.0, k, False, f"gauge {a.name} has the smaller slope alpha R0: a shunt can only reduce it")
    if topology == "shunt-series":
        rs = rb - k * ra
        gp = 0.0 if k == 1 else (1 - k) / (k * ra)
    else:
        rs = rb / k - ra
        gp = 0.0 if k == 1 else (1 - k) / rb
    if rs < 0:
        ratio_alpha, ratio_r = aa / ab, max(ra / rb, rb / ra)
        return ClosedForm(rs, gp, k, False,
                          f"the shunt that equalises the slopes leaves gauge {a.name}'s arm {-rs:.4g} ohm above gauge "
                          f"{b.name} (it would need Rs = {rs:.4g} ohm < 0): alpha ratio {ratio_alpha:.4g} is below the "
                          f"resistance ratio {ratio_r:.4g}")
    return ClosedForm(float(rs), float(gp), k, True, "")
