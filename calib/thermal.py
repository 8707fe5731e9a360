"""Temperature compensation of strain-gauge half bridges (procedure 1, docs/procedures.md, thermal compensation).

Conventions (stated in every report):

- Gauge model: R(T) = R0 (1 + alpha (T - T0)), fitted by linear least squares per gauge.
- Linearity and hysteresis are expressed as the temperature error they equal:
  a resistance residual e is e / (alpha R0) degrees C.
- Half bridge with fixed completion (Vex/2 reference), upper arm U and lower arm L:
  Vout / Vex = (R_L - R_U) / (2 (R_U + R_L)). The gauge whose name sorts first is the
  upper arm. Drift is the least-squares slope of Vout/Vex against T, in microvolt per
  volt per degree C.
- Topologies for the compensated gauge A (resistors assumed temperature-independent):
  ``shunt-series``: Rp across A, Rs in series with the pair:  Reff = Rs + R Rp / (R + Rp);
  ``series-shunt``: Rs in series with A, Rp across both:     Reff = (R + Rs) Rp / (R + Rs + Rp).
  Both are written with the shunt conductance Gp = 1/Rp (Gp = 0: no shunt).
- Objectives: ``match`` makes Reff(T) equal to the other gauge B at every measured
  point (both legs); ``drift`` only equalises the relative slopes (zero bridge drift, the
  offset left to the DAC), for which a shunt alone suffices (Rs = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .parts import snap_values

TOPOLOGIES = ("shunt-series", "series-shunt")
OBJECTIVES = ("match", "drift")
SETTLING_TIME_CONSTANTS = 5.0  # a step has settled after 5 tau: exp(-5) = 0.7 % of it left
UV = 1e6  # V/V -> microvolt per volt


# --------------------------------------------------------------------------------------
# gauges


@dataclass(frozen=True)
class StepSettling:
    """First-order approach within one temperature step of a time series.

    R(t) = R_inf + A exp(-(t - t_start) / tau). `settled` when the step lasted at least
    5 tau (or showed no transient above the noise). `resistance_ohm` is the fitted
    asymptote R_inf: on a settled step it is the level of the settled part, corrected for
    the transient still left in it (e^-5 = 0.7 % of the step at 5 tau, a few hundredths
    of a degree for a 10 C step); on an unsettled step it is an extrapolation, flagged.
    """

    leg: str
    temperature_c: float
    n_samples: int
    duration_s: float
    tau_s: float | None
    settled: bool
    resistance_ohm: float

    def summary(self) -> dict:
        return {"leg": self.leg, "temperature_c": self.temperature_c, "n_samples": self.n_samples,
                "duration_s": self.duration_s, "tau_s": self.tau_s, "settled": self.settled,
                "resistance_ohm": self.resistance_ohm}


def settle_step(time_s: np.ndarray, resistance_ohm: np.ndarray, leg: str, temperature_c: float) -> StepSettling:
    """Estimate the settling of one step from its samples (time ascending)."""
    t = np.asarray(time_s, dtype=float) - float(time_s[0])
    r = np.asarray(resistance_ohm, dtype=float)
    duration = float(t[-1]) if len(t) else 0.0
    if len(r) < 4 or duration <= 0:
        return StepSettling(leg, temperature_c, len(r), duration, None, True, float(r.mean()))
    noise = float(np.median(np.abs(np.diff(r)))) / 0.954 + 1e-12  # robust sigma of white noise
    tail = r[-max(2, len(r) // 10):].mean()
    amplitude = r[0] - tail
    if abs(amplitude) < 5 * noise:
        return StepSettling(leg, temperature_c, len(r), duration, None, True, float(r.mean()))

    from scipy.optimize import least_squares

    def residual(x):
        return x[0] + x[1] * np.exp(-t / np.exp(x[2])) - r

    start = np.array([tail, amplitude, np.log(max(duration / 5, 1e-6))])
    solution = least_squares(residual, start, method="trf", x_scale=np.array([abs(amplitude), abs(amplitude), 1.0]))
    r_inf, _, log_tau = solution.x
    tau = float(np.exp(log_tau))
    settled = duration >= SETTLING_TIME_CONSTANTS * tau
    return StepSettling(leg, temperature_c, len(r), duration, tau, bool(settled), float(r_inf))


def infer_legs(temperature_c: np.ndarray) -> np.ndarray:
    """'up' until the first time the maximum temperature is reached (inclusive), then 'down'."""
    temperature_c = np.asarray(temperature_c, dtype=float)
    peak = int(np.argmax(temperature_c))
    legs = np.full(len(temperature_c), "down", dtype=object)
    legs[: peak + 1] = "up"
    return legs


@dataclass(frozen=True)
class GaugeFit:
    """Linear temperature model of one gauge and its checks (temperatures in C, R in ohm)."""

    name: str
    t0_c: float
    r0_ohm: float
    alpha_per_c: float
    temperature_c: np.ndarray
    resistance_ohm: np.ndarray
    leg: np.ndarray
    residual_ohm: np.ndarray
    linearity_max_c: float
    hysteresis_max_c: float | None
    max_linearity_c: float
    max_hysteresis_c: float
    steps: tuple[StepSettling, ...] = ()

    @property
    def slope_ohm_per_c(self) -> float:
        return self.alpha_per_c * self.r0_ohm

    @property
    def ok(self) -> bool:
        hysteresis_ok = self.hysteresis_max_c is None or self.hysteresis_max_c <= self.max_hysteresis_c
        return bool(self.linearity_max_c <= self.max_linearity_c and hysteresis_ok)

    def resistance_at(self, temperature_c: np.ndarray) -> np.ndarray:
        return self.r0_ohm * (1 + self.alpha_per_c * (np.asarray(temperature_c) - self.t0_c))

    def summary(self) -> dict:
        return {
            "r0_ohm": self.r0_ohm,
            "alpha_per_c": self.alpha_per_c,
            "linearity_max_c": self.linearity_max_c,
            "hysteresis_max_c": self.hysteresis_max_c,
            "ok": self.ok,
            "n_points": int(len(self.temperature_c)),
            "steps_settled": None if not self.steps else all(s.settled for s in self.steps),
        }


def fit_gauge(
    name: str,
    temperature_c: np.ndarray,
    resistance_ohm: np.ndarray,
    leg: np.ndarray,
    *,
    t0_c: float = 20.0,
    max_linearity_c: float = 0.1,
    max_hysteresis_c: float = 0.1,
    steps: Sequence[StepSettling] = (),
) -> GaugeFit:
    """R = R0 (1 + alpha (T - T0)) over all points of both legs, by linear least squares
    (the line through the centroid: slope = sum (x - x_mean)(R - R_mean) / sum (x - x_mean)^2
    with x = T - T0, and R0 = R_mean - slope x_mean; two distinct temperatures at least).

    Linearity: largest |residual|, hysteresis: largest |R_up - R_down| over set points
    measured on both legs, both divided by the slope alpha R0 (in C). One gauge of
    :func:`fit_gauges`.
    """
    return fit_gauges([(name, temperature_c, resistance_ohm, leg, steps)], t0_c=t0_c, max_linearity_c=max_linearity_c,
                      max_hysteresis_c=max_hysteresis_c)[0]


def fit_gauges(
    gauges: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray, Sequence[StepSettling]]],
    *,
    t0_c: float = 20.0,
    max_linearity_c: float = 0.1,
    max_hysteresis_c: float = 0.1,
) -> list[GaugeFit]:
    """:func:`fit_gauge` of many gauges, each (name, temperature_c, resistance_ohm, leg,
    steps): the line fits of the gauges with as many points are computed together, as
    arrays with one row per gauge."""
    fits: list[GaugeFit | None] = [None] * len(gauges)
    by_length: dict[int, list[int]] = {}
    for index, gauge in enumerate(gauges):
        by_length.setdefault(len(gauge[1]), []).append(index)
    for indices in by_length.values():
        t = np.array([gauges[i][1] for i in indices], dtype=float)
        r = np.array([gauges[i][2] for i in indices], dtype=float)
        x = t - t0_c
        x_mean, r_mean = x.mean(axis=1, keepdims=True), r.mean(axis=1, keepdims=True)
        centred = x - x_mean
        with np.errstate(invalid="ignore", divide="ignore"):  # one temperature only: no slope (NaN)
            slope = (centred * (r - r_mean)).sum(axis=1) / (centred**2).sum(axis=1)
            r0 = r_mean[:, 0] - slope * x_mean[:, 0]
            residual = r - (r0[:, None] + slope[:, None] * x)
            scale = np.where(slope != 0, np.abs(slope), np.nan)  # ohm per C: a residual in C
            linearity = np.abs(residual).max(axis=1) / scale
            alpha = slope / r0
        for row, index in enumerate(indices):
            name, _, _, leg, steps = gauges[index]
            leg = np.asarray(leg, dtype=object)
            fits[index] = GaugeFit(
                name=name, t0_c=t0_c, r0_ohm=float(r0[row]), alpha_per_c=float(alpha[row]), temperature_c=t[row],
                resistance_ohm=r[row], leg=leg, residual_ohm=residual[row], linearity_max_c=float(linearity[row]),
                hysteresis_max_c=_hysteresis(t[row], r[row], leg, float(scale[row])), max_linearity_c=max_linearity_c,
                max_hysteresis_c=max_hysteresis_c, steps=tuple(steps))
    return fits


def _hysteresis(t: np.ndarray, r: np.ndarray, leg: np.ndarray, scale: float) -> float | None:
    """Largest |R_up - R_down| over the set points measured on both legs, over `scale`
    (ohm per C): in C; None without such a set point."""
    up = {round(tt, 6): rr for tt, rr, ll in zip(t.tolist(), r.tolist(), leg) if ll == "up"}
    down = {round(tt, 6): rr for tt, rr, ll in zip(t.tolist(), r.tolist(), leg) if ll == "down"}
    common = sorted(set(up) & set(down))
    return float(max(abs(up[k] - down[k]) for k in common) / scale) if common else None


# --------------------------------------------------------------------------------------
# compensation network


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


@dataclass(frozen=True)
class SolverInfo:
    method: str
    status: int
    message: str
    nfev: int
    cost: float

    def summary(self) -> dict:
        return {"method": self.method, "status": self.status, "message": self.message, "nfev": self.nfev,
                "cost": self.cost}


def fit_resistors(
    r_a_ohm: np.ndarray,
    r_b_ohm: np.ndarray,
    a_is_upper: np.ndarray,
    topology: str,
    objective: str,
    starts: Sequence[ClosedForm],
) -> tuple[np.ndarray, np.ndarray, list[SolverInfo]]:
    """Rs [ohm] and Gp [S] with Rs >= 0, Gp >= 0 for m channels of n points (arrays (m, n),
    rows: channels) by scipy's trust-region-reflective least squares (`least_squares`,
    method "trf"), and the solver's report per channel.

    Variables are scaled to order one: x = (Rs / R_B0, Gp R_A0) (drift: Gp alone, Rs = 0).
    The start is the closed form, moved off the bounds (a start exactly on a bound stalls
    bounded TRF). Residuals: match, (Reff - R_B) / R_B0 at every point; drift, the bridge
    output minus its mean (V/V). The channels are independent, so they are solved
    :data:`SOLVER_CHUNK` at a time, one call per chunk on the block-diagonal Jacobian, each
    channel's residuals divided by their norm at the start (which moves no channel's
    minimum, and makes the relative stopping rule hold for each channel, not only for the
    sum): one call per channel costs about 1.5 ms in scipy's per-iteration overhead, and
    the sparse solver (LSMR) on one block-diagonal Jacobian of every channel needs inner
    iterations in proportion to the number of channels. A channel the closed form finds
    infeasible may have a plateau of minima (a shunt shorting its gauge) and is solved
    alone, so that where it stops does not depend on the other channels.
    """
    problem = _ResistorProblem(np.asarray(r_a_ohm, dtype=float), np.asarray(r_b_ohm, dtype=float), a_is_upper,
                               topology, objective)
    x0 = problem.start(starts)
    x, infos = np.empty_like(x0), [None] * len(x0)
    for rows in _chunks([start.feasible for start in starts]):
        x[rows], chunk_infos = _fit_chunk(problem, rows, x0[rows])
        for row, info in zip(rows, chunk_infos):
            infos[row] = info
    rs, gp = problem.resistors(x)
    # TRF approaches an active bound asymptotically: a value a billionth of the scale is the bound.
    return np.where(rs < 1e-9 * problem.scale_r, 0.0, rs), np.where(gp < 1e-9 * problem.scale_g, 0.0, gp), infos


SOLVER_CHUNK = 16  # channels per trust-region call: a (16 n x 32) dense Jacobian, decomposed in microseconds
SOLVER_TOLERANCE = 1e-12  # xtol, ftol and gtol of least_squares


def _chunks(feasible: Sequence[bool]) -> list[np.ndarray]:
    """Rows solved together: the feasible channels SOLVER_CHUNK at a time, the others alone."""
    feasible = np.asarray(feasible, dtype=bool)
    together = np.flatnonzero(feasible)
    return ([*np.array_split(together, -(-len(together) // SOLVER_CHUNK))] if len(together) else []) + \
        [np.array([row]) for row in np.flatnonzero(~feasible)]


def _fit_chunk(problem: "_ResistorProblem", rows: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, list[SolverInfo]]:
    """One least_squares call for the channels `rows` (scaled variables x0, rows x p)."""
    from scipy.optimize import least_squares

    m, p = x0.shape
    n = problem.r_a.shape[1]
    weight = 1.0 / np.maximum(np.linalg.norm(problem.evaluate(x0, rows)[0], axis=1), 1e-15)[:, None]  # a start on the minimum: any weight
    block = np.arange(m)

    def residual(flat):
        return (problem.evaluate(flat.reshape(m, p), rows)[0] * weight).ravel()

    def jacobian(flat):
        dense = np.zeros((m, n, m, p))
        dense[block, :, block, :] = problem.evaluate(flat.reshape(m, p), rows)[1] * weight[:, :, None]
        return dense.reshape(m * n, m * p)

    solution = least_squares(residual, x0.ravel(), jac=jacobian, method="trf", bounds=(0.0, np.inf), x_scale="jac",
                             xtol=SOLVER_TOLERANCE, ftol=SOLVER_TOLERANCE, gtol=SOLVER_TOLERANCE)
    x = solution.x.reshape(m, p)
    cost = 0.5 * (problem.evaluate(x, rows)[0] ** 2).sum(axis=1)
    infos = [SolverInfo("trf", int(solution.status), str(solution.message), int(solution.nfev), float(c)) for c in cost]
    return x, infos


class _ResistorProblem:
    """The least-squares problem of :func:`fit_resistors` for m channels of n points, in
    the scaled variables x = (Rs / R_B0, Gp R_A0), or x = (Gp R_A0,) for drift (rows:
    channels)."""

    def __init__(self, r_a: np.ndarray, r_b: np.ndarray, a_is_upper, topology: str, objective: str):
        if topology not in TOPOLOGIES:
            raise ValueError(f"unknown topology {topology!r}")
        self.r_a, self.r_b, self.topology, self.objective = r_a, r_b, topology, objective
        self.a_is_upper = np.asarray(a_is_upper, dtype=bool).reshape(-1, 1)
        self.scale_r = r_b.mean(axis=1)
        self.scale_g = 1.0 / r_a.mean(axis=1)

    def start(self, starts: Sequence[ClosedForm], interior: float = 1e-3) -> np.ndarray:
        """The closed forms in scaled variables, at least `interior` off each bound."""
        gp0 = np.array([start.gp_siemens for start in starts]) / self.scale_g
        rs0 = np.array([start.rs_ohm for start in starts]) / self.scale_r
        gp0 = np.where(np.isfinite(gp0), np.maximum(gp0, interior), interior)
        if self.objective == "drift":
            return gp0[:, None]
        return np.column_stack([np.where(np.isfinite(rs0), np.maximum(rs0, interior), interior), gp0])

    def resistors(self, x: np.ndarray, rows=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(Rs [ohm], Gp [S]) of the scaled x of the channels `rows`, each (rows,)."""
        gp = x[:, -1] * self.scale_g[rows]
        return (np.zeros_like(gp) if self.objective == "drift" else x[:, 0] * self.scale_r[rows]), gp

    def evaluate(self, x: np.ndarray, rows) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (rows, n) and their Jacobian (rows, n, p) in the scaled variables.

        match: e = (Reff - R_B) / R_B0; drift: e = Vout/Vex - mean (V/V), Rs = 0.
        dReff/dRs = 1 (shunt-series) or 1 / (1 + (R + Rs) Gp)^2 (series-shunt);
        dReff/dGp = -(branch / (1 + branch Gp))^2, branch = R (shunt-series) or R + Rs.
        """
        r_a, r_b = self.r_a[rows], self.r_b[rows]
        rs, gp = (value[:, None] for value in self.resistors(x, rows))
        branch = r_a if self.topology == "shunt-series" else r_a + rs
        denominator = 1.0 + branch * gp
        arm = effective_resistance(r_a, rs, gp, self.topology)
        d_gp = -((branch / denominator) ** 2)
        scale_r, scale_g = self.scale_r[rows][:, None], self.scale_g[rows][:, None]
        if self.objective == "match":
            d_rs = np.ones_like(arm) if self.topology == "shunt-series" else 1.0 / denominator**2
            return (arm - r_b) / scale_r, np.stack([d_rs, d_gp * scale_g / scale_r], axis=-1)
        upper = self.a_is_upper[rows]
        output = np.where(upper, bridge_output(arm, r_b), bridge_output(r_b, arm))
        d_output = np.where(upper, -r_b, r_b) / (arm + r_b) ** 2 * d_gp * scale_g
        d_output = d_output - d_output.mean(axis=1, keepdims=True)
        return output - output.mean(axis=1, keepdims=True), d_output[:, :, None]


# --------------------------------------------------------------------------------------
# channel


@dataclass(frozen=True)
class CompensationSpec:
    """What to compute for each channel (the options of `calib fit-temperature`)."""

    topology: str = "shunt-series"
    objective: str = "match"
    series: str = "E96"
    tolerance_pct: float = 1.0
    monte_carlo_draws: int = 2000
    seed: int = 0
    excitation_v: float = 5.0
    amp_gain: float | None = None
    adc_bits: int = 16
    adc_range_v: float = 5.0


@dataclass(frozen=True)
class ChannelResult:
    """Compensation of one half-bridge channel. Drifts in microvolt per volt per C."""

    sensor: str
    channel: str
    gauges: tuple[GaugeFit, GaugeFit]  # (upper arm, lower arm)
    compensated_gauge: str
    reference_gauge: str
    spec: CompensationSpec
    closed: ClosedForm
    feasible: bool
    reason: str
    alternative: str
    rs_ohm: float
    rp_ohm: float | None
    rs_series_ohm: float
    rp_series_ohm: float | None
    drift_before: float
    drift_after: float
    drift_after_series: float
    drift_p95_tolerance: float
    offset_before_uv_per_v: float
    offset_after_uv_per_v: float
    offset_after_series_uv_per_v: float
    span_factor: float
    power_rs_w: float
    power_rp_w: float | None
    solver: SolverInfo
    temperature_c: np.ndarray = field(repr=False)
    output_before: np.ndarray = field(repr=False)
    output_after: np.ndarray = field(repr=False)
    output_series: np.ndarray = field(repr=False)
    leg: np.ndarray = field(repr=False)
    monte_carlo_drift: np.ndarray = field(repr=False)
    adc_counts_per_c_before: float | None = None
    adc_counts_per_c_after: float | None = None
    load_drift_per_c: float | None = None
    sensitivity_uv_per_v_per_unit: float | None = None
    built: str = "requested objective"  # what the parts above realise (see recommend_build)

    @property
    def peak_to_peak_before(self) -> float:
        """Peak-to-peak bridge output over the swept range, uV/V: what a slope hides."""
        return float((self.output_before.max() - self.output_before.min()) * UV)  # np.ptp, without its overhead

    @property
    def peak_to_peak_after(self) -> float:
        return float((self.output_after.max() - self.output_after.min()) * UV)  # np.ptp, without its overhead

    @property
    def peak_to_peak_after_series(self) -> float:
        return float((self.output_series.max() - self.output_series.min()) * UV)  # np.ptp, without its overhead

    @property
    def counts_per_uv_per_v(self) -> float | None:
        """ADC counts per uV/V of bridge output (with --amp-gain), else None."""
        spec = self.spec
        if spec.amp_gain is None:
            return None
        return spec.excitation_v * spec.amp_gain * 2**spec.adc_bits / spec.adc_range_v / UV

    def peak_to_peak_in_units(self) -> dict:
        """The three peak-to-peak figures in ADC counts and load units, when the gain and
        the bridge sensitivity are given (None otherwise)."""
        values = {"before": self.peak_to_peak_before, "after": self.peak_to_peak_after,
                  "after_series": self.peak_to_peak_after_series}
        counts, sensitivity = self.counts_per_uv_per_v, self.sensitivity_uv_per_v_per_unit
        out = {}
        for name, value in values.items():
            out[f"peak_to_peak_{name}_counts"] = None if counts is None else value * counts
            out[f"peak_to_peak_{name}_load"] = None if not sensitivity else value / sensitivity
        return out

    def summary(self) -> dict:
        return {
            "sensor": self.sensor,
            "channel": self.channel,
            "upper_gauge": self.gauges[0].name,
            "lower_gauge": self.gauges[1].name,
            "gauges": {g.name: g.summary() for g in self.gauges},
            "compensated_gauge": self.compensated_gauge,
            "topology": self.spec.topology,
            "objective": self.spec.objective,
            "feasible": self.feasible,
            "reason": self.reason or None,
            "alternative": self.alternative or None,
            "built": self.built,
            "closed_form": {"rs_ohm": self.closed.rs_ohm, "rp_ohm": self.closed.rp_ohm, "k": self.closed.k},
            "rs_ohm": self.rs_ohm,
            "rp_ohm": self.rp_ohm,
            "rs_series_ohm": self.rs_series_ohm,
            "rp_series_ohm": self.rp_series_ohm,
            "series": self.spec.series,
            "drift_before_uv_per_v_per_c": self.drift_before,
            "drift_after_uv_per_v_per_c": self.drift_after,
            "drift_after_series_uv_per_v_per_c": self.drift_after_series,
            "drift_p95_tolerance_uv_per_v_per_c": self.drift_p95_tolerance,
            "peak_to_peak_before_uv_per_v": self.peak_to_peak_before,
            "peak_to_peak_after_uv_per_v": self.peak_to_peak_after,
            "peak_to_peak_after_series_uv_per_v": self.peak_to_peak_after_series,
            **self.peak_to_peak_in_units(),
            "offset_before_uv_per_v": self.offset_before_uv_per_v,
            "offset_after_uv_per_v": self.offset_after_uv_per_v,
            "offset_after_series_uv_per_v": self.offset_after_series_uv_per_v,
            "span_factor": self.span_factor,
            "power_rs_w": self.power_rs_w,
            "power_rp_w": self.power_rp_w,
            "adc_counts_per_c_before": self.adc_counts_per_c_before,
            "adc_counts_per_c_after": self.adc_counts_per_c_after,
            "sensitivity_uv_per_v_per_unit": self.sensitivity_uv_per_v_per_unit,
            "load_drift_per_c": self.load_drift_per_c,
            "solver": self.solver.summary(),
        }


def _offset_at_t0(temperature_c: np.ndarray, output: np.ndarray, t0_c) -> np.ndarray:
    """Output at T0 on its least-squares line (uV/V), along the last axis."""
    slope = drift_slope(temperature_c, output)
    return (np.mean(output, axis=-1) + slope * (t0_c - np.mean(temperature_c, axis=-1))) * UV


def _powers(r_a: np.ndarray, r_b: np.ndarray, rs: np.ndarray, gp: np.ndarray, topology: str, excitation_v: float):
    """Largest power (W) in Rs and in Rp over the measured points of each channel (rows),
    the two arms in series across Vex; NaN in Rp for no shunt."""
    rs_column, gp_column = rs[:, None], gp[:, None]
    arm = effective_resistance(r_a, rs_column, gp_column, topology)
    current = excitation_v / (arm + r_b)
    if topology == "shunt-series":
        p_rs = current**2 * rs_column
        v_shunt = current * (arm - rs_column)
    else:
        v_shunt = current * arm
        p_rs = (v_shunt / (r_a + rs_column)) ** 2 * rs_column
    p_rp = v_shunt**2 * gp_column
    return p_rs.max(axis=1), np.where(gp == 0, np.nan, p_rp.max(axis=1))


def _ohm(value: float | None) -> str:
    return "none" if value is None else f"{value:.4g} ohm"


@dataclass(frozen=True)
class BridgeChannel:
    """One half-bridge channel to compensate: its two gauges, measured at the same points
    in the same order (upper arm first), and its sensitivity (uV/V per N or N m) if known."""

    sensor: str
    channel: str
    upper: GaugeFit
    lower: GaugeFit
    sensitivity_uv_per_v_per_unit: float | None = None


def compensate_channel(
    sensor: str,
    channel: str,
    upper: GaugeFit,
    lower: GaugeFit,
    spec: CompensationSpec,
    sensitivity_uv_per_v_per_unit: float | None = None,
) -> ChannelResult:
    """Choose the gauge to compensate, test feasibility, fit, snap, and evaluate tolerances.

    The two gauges must have been measured at the same points (same order), which the
    caller guarantees. The compensated gauge is the one with the larger |alpha R0|
    (objective match) or the larger |alpha| (objective drift): only that one can be
    brought down to the other by a shunt. One channel of :func:`compensate_channels`.
    """
    return compensate_channels([BridgeChannel(sensor, channel, upper, lower, sensitivity_uv_per_v_per_unit)], spec)[0]


def compensate_channels(channels: Sequence[BridgeChannel], spec: CompensationSpec) -> list[ChannelResult]:
    """:func:`compensate_channel` for many channels at once: the channels measured at the
    same number of points are fitted, evaluated and toleranced together, as arrays with
    one row per channel. Each channel's result is the one it gets alone."""
    results: list[ChannelResult | None] = [None] * len(channels)
    by_length: dict[int, list[int]] = {}
    for index, item in enumerate(channels):
        by_length.setdefault(len(item.upper.temperature_c), []).append(index)
    for indices in by_length.values():
        for index, result in zip(indices, _compensate_same_length([channels[i] for i in indices], spec)):
            results[index] = result
    return results


def _compensate_same_length(group: Sequence[BridgeChannel], spec: CompensationSpec) -> list[ChannelResult]:
    """The steps of :func:`compensate_channels` for channels of n points each."""
    pairs = [_compensated_pair(item, spec.objective) for item in group]
    closed = [closed_form(a, b, spec.topology, spec.objective) for a, b in pairs]
    a_is_upper = np.array([a is item.upper for (a, _), item in zip(pairs, group)])
    r_a = np.stack([a.resistance_ohm for a, _ in pairs])
    r_b = np.stack([b.resistance_ohm for _, b in pairs])
    rs, gp, solvers = fit_resistors(r_a, r_b, a_is_upper, spec.topology, spec.objective, closed)
    columns = _evaluate_parts(group, r_a, r_b, a_is_upper, rs, gp, spec)
    fallbacks = _drift_fallbacks(group, closed, spec)
    results = []
    for i, item in enumerate(group):
        a, b = pairs[i]
        fallback = fallbacks.get(i)
        result = ChannelResult(
            sensor=item.sensor, channel=item.channel, gauges=(item.upper, item.lower), compensated_gauge=a.name,
            reference_gauge=b.name, spec=spec, closed=closed[i], feasible=closed[i].feasible, reason=closed[i].reason,
            alternative="" if closed[i].feasible else _alternative(columns, i, fallback, spec), solver=solvers[i],
            temperature_c=item.upper.temperature_c, leg=item.upper.leg,
            sensitivity_uv_per_v_per_unit=item.sensitivity_uv_per_v_per_unit,
            **{name: values[i] for name, values in columns.items()},
        )
        if not result.feasible:
            usable = fallback if (fallback is not None and fallback.feasible) else None
            result = recommend_build(result, usable, "drift objective (match is infeasible)")
        results.append(never_worse_than_nothing(result))
    return results


def _compensated_pair(item: BridgeChannel, objective: str) -> tuple[GaugeFit, GaugeFit]:
    """(A, B): the gauge to compensate and the one it is brought to (see compensate_channel)."""
    key = (lambda g: abs(g.slope_ohm_per_c)) if objective == "match" else (lambda g: abs(g.alpha_per_c))
    upper, lower = item.upper, item.lower
    return (upper, lower) if key(upper) >= key(lower) else (lower, upper)


def _bridge_with(r_a: np.ndarray, r_b: np.ndarray, a_is_upper: np.ndarray, rs: np.ndarray, gp: np.ndarray,
                 topology: str) -> np.ndarray:
    """Bridge output (V/V, rows: channels) with Rs and Gp (one per channel) on gauge A.
    Swapping the arms negates the output exactly."""
    output = bridge_output(effective_resistance(r_a, rs[:, None], gp[:, None], topology), r_b)
    return np.where(a_is_upper[:, None], output, -output)


def _evaluate_parts(group, r_a, r_b, a_is_upper, rs, gp, spec: CompensationSpec) -> dict[str, list]:
    """What the fitted resistors and the standard parts do to each channel: the fields of
    its ChannelResult (one list entry per channel) that depend on the resistors."""
    rp = [None if value == 0 else 1.0 / value for value in gp.tolist()]
    rs_series, rp_series = _standard_parts(rs, rp, spec.series)
    gp_series = np.array([0.0 if value is None else 1.0 / value for value in rp_series])
    t = np.stack([item.upper.temperature_c for item in group])
    t0 = np.array([item.upper.t0_c for item in group])
    before = bridge_output(np.stack([item.upper.resistance_ohm for item in group]),
                           np.stack([item.lower.resistance_ohm for item in group]))
    after = _bridge_with(r_a, r_b, a_is_upper, rs, gp, spec.topology)
    series_output = _bridge_with(r_a, r_b, a_is_upper, rs_series, gp_series, spec.topology)
    monte_carlo = _monte_carlo_drift(t, r_a, r_b, a_is_upper, rs_series, rp_series, spec)
    power_rs, power_rp = _powers(r_a, r_b, rs_series, gp_series, spec.topology, spec.excitation_v)
    drift_before, drift_series = drift_slope(t, before) * UV, drift_slope(t, series_output) * UV
    counts = None
    if spec.amp_gain is not None:
        counts = spec.excitation_v * spec.amp_gain * 2**spec.adc_bits / spec.adc_range_v / UV
    sensitivity = [item.sensitivity_uv_per_v_per_unit for item in group]
    return {
        "rs_ohm": rs.tolist(), "rp_ohm": rp, "rs_series_ohm": rs_series.tolist(), "rp_series_ohm": rp_series,
        "drift_before": drift_before.tolist(), "drift_after": (drift_slope(t, after) * UV).tolist(),
        "drift_after_series": drift_series.tolist(),
        "drift_p95_tolerance": np.percentile(np.abs(monte_carlo), 95, axis=1).tolist(),
        "offset_before_uv_per_v": _offset_at_t0(t, before, t0).tolist(),
        "offset_after_uv_per_v": _offset_at_t0(t, after, t0).tolist(),
        "offset_after_series_uv_per_v": _offset_at_t0(t, series_output, t0).tolist(),
        "span_factor": [(1 + k**2) / 2 for k in _shunt_ratios(group, a_is_upper, rs_series, rp_series, spec.topology)],
        "power_rs_w": power_rs.tolist(), "power_rp_w": [None if np.isnan(p) else p for p in power_rp.tolist()],
        "output_before": list(before), "output_after": list(after), "output_series": list(series_output),
        "monte_carlo_drift": list(monte_carlo),
        "adc_counts_per_c_before": [None if counts is None else d * counts for d in drift_before.tolist()],
        "adc_counts_per_c_after": [None if counts is None else d * counts for d in drift_series.tolist()],
        "load_drift_per_c": [d / s if s else None for d, s in zip(drift_series.tolist(), sensitivity)],
    }


def _standard_parts(rs: np.ndarray, rp: list[float | None], series: str) -> tuple[np.ndarray, list[float | None]]:
    """Rs and Rp snapped to the series (:func:`calib.parts.snap`; a 0 ohm Rs stays a wire,
    no Rp stays none), all channels at once; with series "none", the fitted values."""
    if series == "none":
        return rs, rp
    rs_series = rs.copy()
    parts = np.flatnonzero(rs != 0)
    rs_series[parts] = snap_values(rs[parts], series) if parts.size else []
    shunts = [k for k, value in enumerate(rp) if value is not None]
    rp_series = list(rp)
    for k, value in zip(shunts, snap_values([rp[k] for k in shunts], series) if shunts else []):
        rp_series[k] = value
    return rs_series, rp_series


def _shunt_ratios(group, a_is_upper, rs_series, rp_series, topology: str) -> list[float]:
    """k of each channel's standard parts: Rp / (R_A0 + Rp) (shunt-series) or
    Rp / (R_A0 + Rs + Rp) (series-shunt), 1 without a shunt."""
    ratios = []
    for item, upper, rs, rp in zip(group, a_is_upper.tolist(), rs_series.tolist(), rp_series):
        r_a0 = (item.upper if upper else item.lower).r0_ohm
        if rp is None:
            ratios.append(1.0)
        else:
            ratios.append(rp / (r_a0 + rp) if topology == "shunt-series" else rp / (r_a0 + rs + rp))
    return ratios


MONTE_CARLO_BLOCK = 100_000  # draws x points x channels computed at once (0.8 MB arrays: in the cache)


def _monte_carlo_drift(t, r_a, r_b, a_is_upper, rs_series, rp_series, spec: CompensationSpec) -> np.ndarray:
    """Drift (uV/V/C; rows: channels, columns: draws) of boards built with parts drawn
    uniformly within +-tolerance of the standard values. Every channel's generator starts
    from spec.seed (first Rs's deviations, then Rp's): each channel gets the draws it gets
    when computed alone, so the same deviations for all."""
    rng = np.random.default_rng(spec.seed)
    tolerance, draws = spec.tolerance_pct / 100.0, spec.monte_carlo_draws
    rs_deviation = 1 + tolerance * rng.uniform(-1, 1, (draws, 1))
    rp_deviation = 1 + tolerance * rng.uniform(-1, 1, (draws, 1))
    rp = np.array([np.nan if value is None else value for value in rp_series])
    m, n = r_a.shape
    drift = np.empty((m, draws))
    block = max(1, MONTE_CARLO_BLOCK // (draws * n))
    centred = t - t.mean(axis=-1, keepdims=True)
    for start in range(0, m, block):
        rows = slice(start, start + block)
        rs_draw = rs_series[rows, None, None] * rs_deviation
        gp_draw = np.where(np.isnan(rp[rows, None, None]), 0.0, 1.0 / (rp[rows, None, None] * rp_deviation))
        output = _twice_bridge_in_place(r_a[rows, None, :], r_b[rows, None, :], rs_draw, gp_draw, spec.topology)
        output *= centred[rows, None, :]
        drift[rows] = 0.5 * output.sum(axis=-1) / (centred[rows] ** 2).sum(axis=-1)[:, None] * UV
    return np.where(a_is_upper[:, None], drift, -drift)


def _twice_bridge_in_place(r_a: np.ndarray, r_b: np.ndarray, rs: np.ndarray, gp: np.ndarray,
                           topology: str) -> np.ndarray:
    """2 bridge_output(effective_resistance(r_a, rs, gp, topology), r_b): the same
    operations in the same order in two buffers instead of eight (the Monte-Carlo's arrays
    are draws x points x channels), less the halving, which the caller applies to the
    slope (a factor 2 is exact in binary: the same bits)."""
    if topology == "shunt-series":
        arm = np.multiply(r_a, gp)
        arm += 1.0
        np.divide(r_a, arm, out=arm)
        arm += rs
    else:
        branch = r_a + rs
        arm = np.multiply(branch, gp)
        arm += 1.0
        np.divide(branch, arm, out=arm)
    output = r_b - arm
    arm += r_b
    output /= arm
    return output


def _drift_fallbacks(group, closed: Sequence[ClosedForm], spec: CompensationSpec) -> dict[int, ChannelResult]:
    """For objective match, the drift objective's result of each infeasible channel (what
    to build instead, when it is feasible)."""
    infeasible = [i for i, form in enumerate(closed) if not form.feasible]
    if spec.objective != "match" or not infeasible:
        return {}
    drift_spec = CompensationSpec(**{**spec.__dict__, "objective": "drift"})
    return dict(zip(infeasible, compensate_channels([group[i] for i in infeasible], drift_spec)))


def _alternative(columns: dict[str, list], i: int, fallback: ChannelResult | None, spec: CompensationSpec) -> str:
    """What an infeasible channel can do instead: the drift objective (when it is
    feasible) and the best the requested objective reaches within the bounds."""
    alternative = ""
    if fallback is not None and fallback.feasible and fallback.built != "requested objective":
        alternative = f"--objective drift: {fallback.built}"
    elif fallback is not None and fallback.feasible:
        alternative = (f"--objective drift: a shunt of {_ohm(fallback.rp_series_ohm)} ({spec.series}) across gauge "
                       f"{fallback.compensated_gauge} alone leaves {fallback.drift_after_series:.3g} uV/V/C of drift "
                       f"(from {fallback.drift_before:.3g}) and an offset of "
                       f"{fallback.offset_after_series_uv_per_v:.4g} uV/V for the DAC")
    rs, rp = columns["rs_ohm"][i], columns["rp_ohm"][i]
    best = (f"best within the bounds for this objective: Rs = {rs:.4g} ohm, Rp = "
            + ("none" if rp is None else f"{rp:.4g} ohm") + f", drift {columns['drift_after'][i]:.3g} uV/V/C")
    return f"{alternative}; {best}" if alternative else best


_BUILD_FIELDS = ("compensated_gauge", "reference_gauge", "rs_ohm", "rp_ohm", "rs_series_ohm", "rp_series_ohm",
                 "drift_after", "drift_after_series", "drift_p95_tolerance", "offset_after_uv_per_v",
                 "offset_after_series_uv_per_v", "span_factor", "power_rs_w", "power_rp_w", "output_after",
                 "output_series", "monte_carlo_drift", "adc_counts_per_c_after", "load_drift_per_c")


def recommend_build(result: ChannelResult, source: ChannelResult | None, built: str) -> ChannelResult:
    """`result` (the requested objective, infeasible) carrying the parts and outputs of
    what to build instead: `source` (the drift-objective shunt), or no parts at all.
    Whatever a report shows as the thing to build is then the recommendation."""
    from dataclasses import replace

    if source is None:
        return no_parts(result, "no parts: no feasible compensation of this channel")
    label = built if source.built == "requested objective" else source.built
    return replace(result, built=label, **{name: getattr(source, name) for name in _BUILD_FIELDS})


def no_parts(result: ChannelResult, built: str) -> ChannelResult:
    """The bare bridge: nothing soldered, the output and drift as measured."""
    from dataclasses import replace

    before = result.output_before
    return replace(result, built=built, rs_ohm=0.0, rp_ohm=None, rs_series_ohm=0.0, rp_series_ohm=None,
                   drift_after=result.drift_before, drift_after_series=result.drift_before,
                   drift_p95_tolerance=abs(result.drift_before),
                   offset_after_uv_per_v=result.offset_before_uv_per_v,
                   offset_after_series_uv_per_v=result.offset_before_uv_per_v, span_factor=1.0, power_rs_w=0.0,
                   power_rp_w=None, output_after=before, output_series=before,
                   monte_carlo_drift=np.full_like(result.monte_carlo_drift, result.drift_before),
                   adc_counts_per_c_after=result.adc_counts_per_c_before,
                   load_drift_per_c=(None if result.load_drift_per_c is None else
                                     result.drift_before / result.sensitivity_uv_per_v_per_unit))


def never_worse_than_nothing(result: ChannelResult) -> ChannelResult:
    """A compensation whose standard parts leave more drift (slope) or a larger
    peak-to-peak output over the sweep than the bare bridge is not worth building."""
    worse = (abs(result.drift_after_series) > abs(result.drift_before)
             or result.peak_to_peak_after_series > result.peak_to_peak_before)
    return no_parts(result, "no parts: every compensation found leaves more drift than none") if worse else result
