"""What the fitted resistors and their standard parts do to each channel: outputs,
drifts, offsets, powers, span, and the drift of boards built with toleranced parts
(Monte-Carlo)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..parts import snap_values
from .model import UV, bridge_output, drift_slope, effective_resistance

if TYPE_CHECKING:
    from .channel import CompensationSpec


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



def _bridge_with(r_a: np.ndarray, r_b: np.ndarray, a_is_upper: np.ndarray, rs: np.ndarray, gp: np.ndarray,
                 topology: str) -> np.ndarray:
    """Bridge output (V/V, rows: channels) with Rs and Gp (one per channel) on gauge A.
    Swapping the arms negates the output exactly."""
    output = bridge_output(effective_resistance(r_a, rs[:, None], gp[:, None], topology), r_b)
    return np.where(a_is_upper[:, None], output, -output)


def evaluate_parts(group, r_a, r_b, a_is_upper, rs, gp, spec: CompensationSpec) -> dict[str, list]:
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


MONTE_CARLO_BLOCK = 100_000  # channels x points x draws computed at once (0.8 MB arrays: in the cache)


def _monte_carlo_drift(t, r_a, r_b, a_is_upper, rs_series, rp_series, spec: CompensationSpec) -> np.ndarray:
    """Drift (uV/V/C; rows: channels, columns: draws) of boards built with parts drawn
    uniformly within +-tolerance of the standard values. Every channel's generator starts
    from spec.seed (first Rs's deviations, then Rp's): each channel gets the draws it gets
    when computed alone, so the same deviations for all.

    The arrays are channels x points x draws, so that numpy's inner loops run over the
    2,000 draws rather than over a sweep's few points; the sum over the points is taken
    on a channels x draws x points copy, as numpy sums a contiguous last axis (the same
    bits as computing in that layout throughout: element-wise operations do not depend
    on the layout)."""
    rng = np.random.default_rng(spec.seed)
    tolerance, draws = spec.tolerance_pct / 100.0, spec.monte_carlo_draws
    rs_deviation = 1 + tolerance * rng.uniform(-1, 1, draws)
    rp_deviation = 1 + tolerance * rng.uniform(-1, 1, draws)
    rp = np.array([np.nan if value is None else value for value in rp_series])
    m, n = r_a.shape
    drift = np.empty((m, draws))
    block = max(1, MONTE_CARLO_BLOCK // (draws * n))
    centred = t - t.mean(axis=-1, keepdims=True)
    for start in range(0, m, block):
        rows = slice(start, start + block)
        rs_draw = rs_series[rows, None, None] * rs_deviation
        gp_draw = np.where(np.isnan(rp[rows, None, None]), 0.0, 1.0 / (rp[rows, None, None] * rp_deviation))
        output = _twice_bridge_in_place(r_a[rows, :, None], r_b[rows, :, None], rs_draw, gp_draw, spec.topology)
        output *= centred[rows, :, None]
        total = np.ascontiguousarray(output.transpose(0, 2, 1)).sum(axis=-1)
        drift[rows] = 0.5 * total / (centred[rows] ** 2).sum(axis=-1)[:, None] * UV
    return np.where(a_is_upper[:, None], drift, -drift)


def _twice_bridge_in_place(r_a: np.ndarray, r_b: np.ndarray, rs: np.ndarray, gp: np.ndarray,
                           topology: str) -> np.ndarray:
    """2 bridge_output(effective_resistance(r_a, rs, gp, topology), r_b): the same
    operations in the same order in two buffers instead of eight (the Monte-Carlo's arrays
    are channels x points x draws), less the halving, which the caller applies to the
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
