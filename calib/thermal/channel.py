"""One channel's compensation: choose the gauge, test feasibility, fit, snap to standard
parts, evaluate tolerances, and recommend what to build."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .build import evaluate_parts
from .fit import SolverInfo, fit_resistors
from .gauges import GaugeFit
from .model import UV, ClosedForm, closed_form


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
        """ADC counts per uV/V of bridge output (with an amplifier gain), else None."""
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
    columns = evaluate_parts(group, r_a, r_b, a_is_upper, rs, gp, spec)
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
        alternative = f"the drift objective: {fallback.built}"
    elif fallback is not None and fallback.feasible:
        alternative = (f"the drift objective: a shunt of {_ohm(fallback.rp_series_ohm)} ({spec.series}) across gauge "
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
