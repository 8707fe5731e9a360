"""The one joint-limit screen: which joints of a log pass their URDF limits, where, and
by how much. What to do about it (refuse the input, leave the samples out, keep them)
is the caller's policy.

Angles are compared in degrees (the unit users write), lengths in metres. Measured
angles (encoders) may pass the URDF limits a little: the software limits are set inside
the hardware stops, and an encoder's zero can be off by a fraction of a degree after a
recalibration, hence MEASURED_LIMIT_MARGIN_DEG. Beyond it a log has wrong units, a wrong
joint order or a model of another robot; typed postures get no margin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

MEASURED_LIMIT_MARGIN_DEG = 2.0
FAR_OUTSIDE_DEG = 30.0  # further than this past a limit is not an encoder offset or an overshoot
FAR_OUTSIDE_SHARE = 0.5  # ... and on more than this share of the samples: wrong unit, order or model
_TOLERANCE = 1e-6  # deg (or m): a posture on its limit is inside


@dataclass(frozen=True)
class Excursion:
    """The samples of one joint past its limits by more than the margin.

    `column` is the joint's column in the screened postures; `excess` per sample how far
    it lies beyond its nearer limit (deg, or m for a prismatic joint; <= 0 inside);
    `outside` the samples past the limit by more than the margin."""

    joint: str
    column: int
    unit: str  # "deg" or "m"
    lower: float
    upper: float
    excess: np.ndarray
    outside: np.ndarray

    @property
    def samples(self) -> int:
        return int(np.count_nonzero(self.outside))

    @property
    def largest_excess(self) -> float:
        return float(self.excess[self.outside].max())

    def far_share(self) -> float:
        """The share of the samples more than FAR_OUTSIDE_DEG past a limit (angles only)."""
        return 0.0 if self.unit != "deg" else float(np.count_nonzero(self.excess > FAR_OUTSIDE_DEG) / len(self.excess))


@dataclass(frozen=True)
class LimitScreen:
    """What :func:`screen_limits` found: the joints past their limits, and the facts
    about the angles that tell radians from degrees (largest |angle| and largest motion
    of any revolute joint, largest URDF range, all in degrees)."""

    excursions: tuple[Excursion, ...]
    rows: int
    margin_deg: float
    largest_angle_deg: float
    largest_motion_deg: float
    largest_range_deg: float

    @property
    def outside(self) -> np.ndarray:
        """Per sample: some joint past its limits by more than the margin."""
        mask = np.zeros(self.rows, dtype=bool)
        for excursion in self.excursions:
            mask |= excursion.outside
        return mask

    def angles_look_like_radians(self) -> bool:
        """Every angle within +-pi, not all zero: typed radians, where degrees are asked."""
        return 0 < self.largest_angle_deg <= np.pi + 1e-9

    def log_looks_like_radians(self) -> bool:
        """A moving log whose angles stay within +-pi while the URDF ranges span tens of
        degrees: radians read as degrees."""
        return (self.largest_angle_deg <= np.pi + 1e-9 and self.largest_motion_deg > 0.5
                and self.largest_range_deg > 20)

    def far_outside(self) -> Excursion | None:
        """The first joint more than FAR_OUTSIDE_DEG past its limits on more than
        FAR_OUTSIDE_SHARE of the samples (wrong unit, joint order or model), if any."""
        return next((e for e in self.excursions if e.far_share() > FAR_OUTSIDE_SHARE), None)


def screen_limits(joints: Sequence[str], lower_si, upper_si, q_si: np.ndarray, revolute=None,
                  margin_deg: float = 0.0) -> LimitScreen:
    """Screen postures (rows x joints; rad, m for a prismatic joint) against the limits
    (rad, m) in one pass: only the joints whose extremes pass a limit are looked at
    sample by sample. `revolute` marks the angles (default: all); a prismatic joint gets
    no margin."""
    q_si = np.atleast_2d(np.asarray(q_si, dtype=float))
    n = len(q_si)
    revolute = np.ones(len(joints), dtype=bool) if revolute is None else np.asarray(revolute, dtype=bool)
    to_unit = lambda values, k: np.rad2deg(values) if revolute[k] else values  # noqa: E731
    lower = np.array([to_unit(lower_si[k], k) for k in range(len(joints))], dtype=float)
    upper = np.array([to_unit(upper_si[k], k) for k in range(len(joints))], dtype=float)
    if not q_si.size:
        return LimitScreen((), n, margin_deg, 0.0, 0.0, 0.0)
    low = np.array([to_unit(v, k) for k, v in enumerate(q_si.min(axis=0))])
    high = np.array([to_unit(v, k) for k, v in enumerate(q_si.max(axis=0))])
    margin = np.where(revolute, margin_deg, 0.0)
    excursions = []
    for k in np.flatnonzero((low < lower - margin - _TOLERANCE) | (high > upper + margin + _TOLERANCE)):
        values = to_unit(q_si[:, k], k)
        excess = np.maximum(lower[k] - values, values - upper[k])
        excursions.append(Excursion(joints[k], int(k), "deg" if revolute[k] else "m", float(lower[k]),
                                    float(upper[k]), excess, excess > margin[k] + _TOLERANCE))
    ranges = (upper - lower)[revolute]  # a continuous joint's is infinite
    return LimitScreen(
        tuple(excursions), n, margin_deg,
        largest_angle_deg=float(np.maximum(np.abs(low), np.abs(high))[revolute].max()) if revolute.any() else 0.0,
        largest_motion_deg=float((high - low)[revolute].max()) if revolute.any() else 0.0,
        largest_range_deg=float(ranges.max()) if ranges.size else 0.0,
    )
