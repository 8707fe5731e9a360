"""Which samples of a robot log the rigid-body model can explain, and which it cannot.

An in-situ calibration fits f_expected = C v + b to every sample it is given; a sample
that the model cannot explain pulls the matrix towards the wrong answer. Three kinds are
kept out of the fit by default and reported, each as a list of :class:`Interval`:

- **joints past their URDF limits** (:func:`joint_angles`): encoders in service pass the
  software limits by a little, and a URDF limit is a number someone typed; the samples
  past it are reported, and left out only where the residual shows the model failing
  there (a hard stop, a cable, wrong kinematics: ft-insitu's policy,
  :mod:`calib.procedures.insitu_screen`);
- **suspect stretches** (:func:`step_stretches`, :func:`detect_shifts`): where the
  residual of the best linear calibration steps or shifts on some axis and stays
  shifted (a contact, another foot touching down, a cable catching, a connector
  knocked): an abrupt, persistent level change, unlike the smooth, posture-driven
  misfit of a wrong matrix;
- **stretches excluded by hand** (:func:`manual_exclusions`, ``--exclude START:END``).

A log is refused only on evidence that its angles are in the wrong unit or order
(:func:`joint_angles`), never because a few samples pass a limit.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import AXES, AXIS_UNITS

GUARD_S = 0.1  # the transients into and out of a stretch the model cannot explain are left out too


def pad(mask: np.ndarray, time_s: np.ndarray | None, guard_s: float = GUARD_S, dt_s: float = 0.01) -> np.ndarray:
    """`mask` widened by `guard_s` seconds on both sides of each run (rows at `dt_s`
    without time)."""
    time_s = np.arange(len(mask)) * dt_s if time_s is None else np.asarray(time_s)
    starts, ends = runs(mask)
    wide = np.zeros(len(mask), dtype=bool)
    for a, b in zip(starts, ends):
        lo = int(np.searchsorted(time_s, time_s[a] - guard_s - 1e-9, side="left"))
        hi = int(np.searchsorted(time_s, time_s[b - 1] + guard_s + 1e-9, side="right"))
        wide[max(lo, 0):max(hi, b)] = True
    return wide


@dataclass(frozen=True)
class Interval:
    """A stretch of the log [start_row, end_row] (rows as read, inclusive), with its
    times in seconds (None for a log without time) and why it is there."""

    start_row: int
    end_row: int
    start_s: float | None
    end_s: float | None
    reason: str
    samples: int
    shift: dict[str, float] | None = None  # suspect stretches: per axis, N or N m

    @property
    def axes(self) -> list[str]:
        return [] if self.shift is None else [axis for axis, value in self.shift.items() if value is not None]

    def summary(self) -> dict:
        out = {"start_s": self.start_s, "end_s": self.end_s, "reason": self.reason,
               "start_row": self.start_row, "end_row": self.end_row, "samples": self.samples}
        if self.shift is not None:
            out["axes"] = self.axes
            out["shift"] = {axis: value for axis, value in self.shift.items() if value is not None}
        return out

    def describe(self) -> str:
        where = (f"{self.start_s:.2f}-{self.end_s:.2f} s" if self.start_s is not None
                 else f"rows {self.start_row + 1}-{self.end_row + 1}")
        shift = ""
        if self.shift:
            shift = " (" + ", ".join(f"{axis} {value:+.3g} {AXIS_UNITS[AXES.index(axis)]}"
                                     for axis, value in self.shift.items() if value is not None) + ")"
        return f"{where} ({self.samples} samples){shift}: {self.reason}"


def runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the runs of True in a boolean mask."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def intervals(mask: np.ndarray, time_s: np.ndarray | None, reason: str) -> list[Interval]:
    """One interval per run of True in `mask`."""
    starts, ends = runs(mask)
    return [_interval(int(a), int(b), time_s, reason) for a, b in zip(starts, ends)]


def _interval(start: int, end: int, time_s, reason: str, shift=None) -> Interval:
    t0 = None if time_s is None else float(time_s[start])
    t1 = None if time_s is None else float(time_s[end - 1])
    return Interval(start, end - 1, t0, t1, reason, end - start, shift)


# ---------------------------------------------------------------------------------------
# Joint angles


@dataclass(frozen=True)
class JointExcursion:
    """The samples of one joint past its URDF limits (plus the margin)."""

    joint: str
    samples: int
    largest_excess_deg: float
    lower_deg: float
    upper_deg: float
    intervals: tuple[Interval, ...]
    left_out: tuple[Interval, ...] = ()  # where the residual shows the model failing (ft-insitu)

    def summary(self) -> dict:
        where = lambda i: [i.start_s, i.end_s] if i.start_s is not None else [i.start_row, i.end_row]  # noqa: E731
        return {"joint": self.joint, "samples": self.samples, "largest_excess_deg": self.largest_excess_deg,
                "limits_deg": [self.lower_deg, self.upper_deg], "intervals": [where(i) for i in self.intervals],
                "left_out_samples": sum(i.samples for i in self.left_out),
                "left_out_intervals": [where(i) for i in self.left_out]}

    def rows(self, n: int) -> np.ndarray:
        """Its samples past the limits, as a mask over the `n` rows."""
        mask = np.zeros(n, dtype=bool)
        for i in self.intervals:
            mask[i.start_row: i.end_row + 1] = True
        return mask


def joint_angles(joints, lower_rad, upper_rad, q_rad, time_s, margin_deg: float, revolute=None
                 ) -> tuple[str | None, np.ndarray, list[JointExcursion]]:
    """ft-insitu's policy on the joint-limit screen (:func:`calib.sources.limits.screen_limits`).

    Returns the evidence that the angles cannot be degrees of these joints in this order
    (or None), the samples with a joint past its limits by more than `margin_deg`, and
    the excursions per joint (count, largest excess beyond the limit, intervals).

    The evidence is of two kinds: every angle within +-pi while the log moves and the URDF
    ranges span tens of degrees (radians read as degrees), or a joint more than
    FAR_OUTSIDE_DEG past its limits on more than half of the samples (wrong unit, joint
    order or model).
    """
    from .sources.limits import FAR_OUTSIDE_DEG, screen_limits

    screen = screen_limits(joints, lower_rad, upper_rad, q_rad, revolute, margin_deg)
    evidence = None
    if screen.rows and screen.log_looks_like_radians():
        evidence = (f"every angle is within +-3.15 (largest {screen.largest_angle_deg:.3g}) while the URDF ranges "
                    f"span up to {screen.largest_range_deg:.0f} deg: these look like radians; angles are in degrees")
    far = screen.far_outside()
    if evidence is None and far is not None:
        evidence = (f"joint {far.joint} is more than {FAR_OUTSIDE_DEG:g} deg past its URDF limits "
                    f"({far.lower:.1f}..{far.upper:.1f} deg) on {100 * far.far_share():.0f} % of the samples (median "
                    f"{np.median(np.rad2deg(np.asarray(q_rad)[:, far.column])):.4g} deg): check the units, the joint "
                    "order and the model")
    excursions = []
    for e in screen.excursions:
        reason = f"{e.joint} past its URDF limits ({e.lower:.1f}..{e.upper:.1f} {e.unit})"
        excursions.append(JointExcursion(e.joint, e.samples, e.largest_excess, e.lower, e.upper,
                                         tuple(intervals(e.outside, time_s, reason))))
    return evidence, screen.outside, excursions


# ---------------------------------------------------------------------------------------
# Stretches excluded by hand


def manual_exclusions(time_s: np.ndarray | None, n_rows: int, windows, where: str
                      ) -> tuple[np.ndarray, list[Interval]]:
    """Rows (of `n_rows`) inside any of the `windows` ((start_s, end_s) pairs, --exclude);
    a log without times has none."""
    from .errors import OptionError

    mask = np.zeros(n_rows, dtype=bool)
    if not windows:
        return mask, []
    if time_s is None:
        raise OptionError(f"--exclude needs times: {where} has no time_s column")
    found = []
    for start, end in windows:
        inside = (time_s >= start) & (time_s <= end)
        found += intervals(inside, time_s, f"excluded by hand (--exclude {start:g}:{end:g})")
        mask |= inside
    return mask, found


# ---------------------------------------------------------------------------------------
# Suspect stretches: persistent shifts of the residual


@dataclass(frozen=True)
class ShiftDetector:
    """Settings of :func:`detect_shifts`.

    The residual (n x 6) is smoothed by a centred moving mean of `window_s`; its robust
    spread per axis (1.4826 MAD of the smoothed residual over the usable samples,
    floored at the white-noise level of the mean) sets the scale. A sample is shifted
    when its smoothed residual lies more than `threshold` such scales from the median on
    any axis; runs of shifted samples closer than `merge_gap_s` are merged, and runs
    lasting at least `min_duration_s` are suspect. Each end is then moved to the
    strongest step of the raw residual within one window of it.
    """

    window_s: float = 0.25
    min_duration_s: float = 0.5
    merge_gap_s: float = 0.25
    threshold: float = 6.0
    step_threshold: float = 10.0
    assumed_dt_s: float = 0.01  # a log without time: 100 Hz


@dataclass(frozen=True)
class Shifts:
    """Suspect rows and stretches, with the scales the detector used."""

    mask: np.ndarray
    stretches: tuple[Interval, ...]
    scale: np.ndarray  # robust spread of the smoothed residual per axis (N, N m)
    window_samples: int
    notes: tuple[str, ...] = field(default=())


def _segment_bounds(segment: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the first and one-past-last row of its segment (segment ids contiguous)."""
    n = len(segment)
    change = np.flatnonzero(np.diff(segment) != 0) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [n]])
    which = np.repeat(np.arange(len(starts)), ends - starts)
    return starts[which], ends[which]


def _window_sums(cumulative: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return cumulative[hi] - cumulative[lo]


def median(values: np.ndarray):
    """np.median(values, axis=0), the same numbers (a float for 1-D values), by one
    partition of each column at its upper middle rank and, for an even count, the largest
    value below it: np.median partitions at both middle ranks (and at the last, for NaN),
    several times slower on the long columns the screening takes medians of. A column
    with NaN, or no values: np.median's own answer."""
    columns = np.array(np.asarray(values, dtype=float).T, order="C")  # a copy: partitioned in place
    n = columns.shape[-1]
    if n == 0 or np.isnan(columns).any():
        return np.median(values, axis=0)
    half = n // 2
    columns.partition(half, axis=-1)
    upper = columns[..., half]
    return (upper if n % 2 else (columns[..., :half].max(axis=-1) + upper) / 2)[()]  # [()]: a float for 1-D values


def _finite_rows(values: np.ndarray) -> np.ndarray:
    """Whether each row of `values` is finite (the row test only when some value is not)."""
    finite = np.isfinite(values)
    return np.ones(len(values), dtype=bool) if finite.all() else finite.all(axis=1)


def _usable_values(residual: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """The residual with its unusable rows zeroed: the residual itself when every row is
    usable (and it is a C-ordered float array, as the zeroed copy would be)."""
    if usable.all() and isinstance(residual, np.ndarray) and residual.dtype == float and residual.flags.c_contiguous:
        return residual
    return np.where(usable[:, None], residual, 0.0)


def _robust_spread(values: np.ndarray, limit: int = 100_000) -> tuple[np.ndarray, np.ndarray]:
    """Median and 1.4826 MAD per column, over the rows without NaN (a regular subsample
    of at most `limit` of them)."""
    sample = values[:: max(1, len(values) // limit)]
    finite = np.isfinite(sample)
    if not finite.all():
        sample = sample[finite.all(axis=1)]
    if not len(sample):
        return np.zeros(values.shape[1]), np.zeros(values.shape[1])
    centre = median(sample)
    return centre, 1.4826 * median(np.abs(sample - centre))


def detect_shifts(residual: np.ndarray, time_s: np.ndarray | None, segment: np.ndarray, usable: np.ndarray,
                  detector: ShiftDetector = ShiftDetector(), reference: np.ndarray | None = None,
                  binned: "Binned | None" = None) -> Shifts:
    """Suspect stretches: the residual (N, N m) shifts on some axis and stays shifted.

    `segment` numbers the contiguous recordings (no window straddles two); `usable`
    marks the rows to judge (others, already excluded, are ignored and never flagged);
    `reference` the rows whose residual sets the level and spread that a shift is judged
    from (default: the usable rows; ft-insitu: those outside the pieces the steps set
    apart, which may be most of a standing log).
    A log longer than COMPRESS_ABOVE rows is judged on the means of bins of a few rows
    (see :class:`Bins`; `binned`: this residual's, when already at hand): the windows hold
    several bins, and the ends are found to a bin.
    """
    usable = np.asarray(usable, dtype=bool)
    reference = usable if reference is None else usable & np.asarray(reference, dtype=bool)
    binned = Binned.of(residual, time_s, segment, usable) if binned is None else binned.judging(usable)
    if binned is not None:
        bins = binned.bins
        found = _detect_shifts(*binned.compressed, detector, bins.held(reference))
        return Shifts(bins.expand(found.mask) & usable, tuple(bins.interval(i, time_s) for i in found.stretches),
                      found.scale, found.window_samples * bins.size, found.notes)
    return _detect_shifts(residual, time_s, segment, usable, detector, reference)


def _detect_shifts(residual, time_s, segment, usable, detector: ShiftDetector, reference=None) -> Shifts:
    residual = np.asarray(residual, dtype=float)
    n = len(residual)
    usable = np.asarray(usable, dtype=bool) & _finite_rows(residual)
    notes = []
    has_time = time_s is not None
    if not has_time:
        time_s = np.arange(n) * detector.assumed_dt_s
        notes.append(f"the log has no time_s: the detector assumed {1 / detector.assumed_dt_s:g} samples per second")
    steps = np.diff(time_s)
    same = np.diff(segment) == 0
    typical = steps[same & (steps > 0)]
    dt = float(median(typical)) if typical.size else detector.assumed_dt_s
    half = max(1, int(round(detector.window_s / 2 / dt)))
    empty = Shifts(np.zeros(n, bool), (), np.zeros(6), 2 * half + 1, tuple(notes))
    if usable.sum() < 4 * half:
        return empty
    values = _usable_values(residual, usable)
    cumulative = np.vstack([np.zeros(6), np.cumsum(values, axis=0)])
    counts = np.concatenate([[0], np.cumsum(usable)])
    seg_start, seg_end = _segment_bounds(np.asarray(segment))
    index = np.arange(n)
    lo = np.maximum(index - half, seg_start)
    hi = np.minimum(index + half + 1, seg_end)
    count = _window_sums(counts, lo, hi)
    with np.errstate(invalid="ignore", divide="ignore"):
        level = _window_sums(cumulative, lo, hi) / count[:, None]
    level[(count < half) | ~usable] = np.nan
    reference = usable if reference is None else usable & np.asarray(reference, dtype=bool)
    centre, spread = _robust_spread(level[reference if reference.sum() >= 4 * half else usable])
    # White-noise floor of a window mean: first differences of the raw residual.
    consecutive = usable[1:] & usable[:-1] & same
    diffs = (residual[1:] - residual[:-1])[consecutive]
    _, diff_spread = _robust_spread(diffs) if len(diffs) else (None, np.zeros(6))
    floor = diff_spread / np.sqrt(2) / np.sqrt(2 * half + 1)
    scale = np.maximum(np.nan_to_num(spread), np.maximum(np.nan_to_num(floor), 1e-12))
    with np.errstate(invalid="ignore"):
        z = np.abs(level - centre) / scale
    shifted = np.nan_to_num(z) > detector.threshold
    flagged = shifted.any(axis=1) & usable
    starts, ends = runs(flagged)
    if not len(starts):
        return Shifts(np.zeros(n, bool), (), scale, 2 * half + 1, tuple(notes))
    starts, ends = _merge(starts, ends, time_s, np.asarray(segment), detector.merge_gap_s)
    mask = np.zeros(n, dtype=bool)
    stretches = []
    quiet = usable & ~flagged
    raw_centre = _robust_spread(residual[quiet])[0] if quiet.any() else centre
    for a, b in zip(starts, ends):
        axes_hit = shifted[a:b].any(axis=0)
        a = _refine_edge(cumulative, counts, a, half, axes_hit, scale, seg_start[a], seg_end[a])
        b = _refine_edge(cumulative, counts, b, half, axes_hit, scale, seg_start[b - 1], seg_end[b - 1])
        if b <= a or time_s[b - 1] - time_s[a] < detector.min_duration_s:
            continue
        inside = usable[a:b]
        shift = median(residual[a:b][inside]) - raw_centre
        stretches.append(_interval(a, b, time_s if has_time else None, "residual shifted (contact, cable?)",
                                   {axis: (float(shift[k]) if axes_hit[k] else None) for k, axis in enumerate(AXES)}))
        mask[a:b] = True
    return Shifts(mask & usable, tuple(stretches), scale, 2 * half + 1, tuple(notes))


def _merge(starts, ends, time_s, segment, gap_s):
    """Merge runs of one segment separated by less than `gap_s`."""
    merged_starts, merged_ends = [int(starts[0])], [int(ends[0])]
    for a, b in zip(starts[1:], ends[1:]):
        previous_end = merged_ends[-1]
        if segment[a] == segment[previous_end - 1] and time_s[a] - time_s[previous_end - 1] < gap_s:
            merged_ends[-1] = int(b)
        else:
            merged_starts.append(int(a))
            merged_ends.append(int(b))
    return np.array(merged_starts), np.array(merged_ends)


def _refine_edge(cumulative, counts, edge, half, axes_hit, scale, seg_start, seg_end) -> int:
    """The row within one window of `edge` where the raw residual steps most: the
    largest difference between the means of the `half` rows after and before it, on
    the shifted axes (in units of their scales)."""
    if edge <= seg_start or edge >= seg_end:  # the stretch reaches the end of its recording
        return edge
    candidates = np.arange(max(seg_start + 1, edge - 2 * half), min(seg_end - 1, edge + 2 * half) + 1)
    if not len(candidates):
        return edge
    before_lo = np.maximum(candidates - half, seg_start)
    after_hi = np.minimum(candidates + half, seg_end)
    with np.errstate(invalid="ignore", divide="ignore"):
        before = _window_sums(cumulative, before_lo, candidates) / _window_sums(counts, before_lo, candidates)[:, None]
        after = _window_sums(cumulative, candidates, after_hi) / _window_sums(counts, candidates, after_hi)[:, None]
    step = np.nan_to_num(np.abs(after - before)[:, axes_hit] / scale[axes_hit]).sum(axis=1)
    return int(candidates[int(np.argmax(step))]) if step.max() > 0 else edge


def step_stretches(residual: np.ndarray, time_s: np.ndarray | None, segment: np.ndarray, usable: np.ndarray,
                   detector: ShiftDetector = ShiftDetector(), counted: np.ndarray | None = None,
                   binned: "Binned | None" = None) -> np.ndarray:
    """See :func:`_step_stretches`; a long log is judged on bin means, as in :func:`detect_shifts`
    (`binned`: this residual's, when already at hand).
    `counted` marks the rows that count towards a piece's size (default: every usable row;
    ft-insitu: one row per posture)."""
    counted = np.asarray(usable if counted is None else counted, dtype=float)
    binned = Binned.of(residual, time_s, segment, usable) if binned is None else binned.judging(usable)
    if binned is not None:
        bins = binned.bins
        return bins.expand(_step_stretches(*binned.compressed, detector,
                                           np.add.reduceat(counted, bins.starts))) & usable
    return _step_stretches(residual, time_s, segment, usable, detector, counted)


def _step_stretches(residual: np.ndarray, time_s: np.ndarray | None, segment: np.ndarray, usable: np.ndarray,
                    detector: ShiftDetector = ShiftDetector(), counted: np.ndarray | None = None) -> np.ndarray:
    """Rows of the pieces of the log that the residual's abrupt steps set apart from the
    rest: the contact changes.

    A contact, a cable catching, a knocked connector or another foot touching down
    starts and ends abruptly, while the misfit of a wrong matrix follows the posture
    smoothly. Even a fit that a long contact has bent (least squares absorbs much of a
    shift that lasts 10 % of a log) keeps the steps at its ends: the readings jump there,
    and the fitted matrix maps the jump to nearly the contact force. Steps are the peaks
    of the difference between the mean residual over the half-window after and before
    each row, above `step_threshold` robust spreads of that difference on some axis.

    The steps cut each recording into pieces (change-point segmentation); each piece's
    level is its median residual. Two pieces agree when their levels differ on every axis
    by less than `step_threshold` spreads of the step signal (a smaller difference would
    not have been seen as a step) or `threshold` robust spreads of the residual about
    its piece's level (the posture-driven misfit two pieces of different postures may
    differ by, not a contact). The model's pieces are the largest group in agreement with one
    piece, counted in rows over all recordings; every other piece is marked. So a
    contact between two steps, a stretch from the log's start to its first step or from
    its last step to the end (the double support of a standing log), and several such
    stretches together, are all found, as long as together they are fewer rows than the
    pieces the model explains.
    """
    residual = np.asarray(residual, dtype=float)
    n = len(residual)
    usable = np.asarray(usable, dtype=bool) & _finite_rows(residual)
    time_s = np.arange(n) * detector.assumed_dt_s if time_s is None else time_s
    segment = np.asarray(segment)
    steps = np.diff(time_s)
    same = np.diff(segment) == 0
    typical = steps[same & (steps > 0)]
    dt = float(median(typical)) if typical.size else detector.assumed_dt_s
    half = max(2, int(round(detector.window_s / 2 / dt)))
    mask = np.zeros(n, dtype=bool)
    if usable.sum() < 8 * half:
        return mask
    edge, spread = _step_signal(residual, usable, segment, half)
    strength = np.nan_to_num(np.max(np.abs(edge) / spread, axis=1))
    above = strength > detector.step_threshold
    if not above.any():
        return mask
    # a step at each row above the threshold that is the strongest within a window on
    # either side (a contact whose wrench turns with the posture stays above it throughout)
    from scipy.ndimage import maximum_filter1d

    peaks = above & (strength >= maximum_filter1d(strength, size=4 * half + 1, mode="nearest"))
    # a new piece at each step and at each recording
    piece = np.cumsum(peaks.astype(np.int64)) + np.cumsum(np.concatenate([[0], ~same]))
    model_pieces = _model_pieces(residual, usable, piece, usable if counted is None else counted,
                                 detector.step_threshold * spread, detector.threshold)
    return ~model_pieces[piece] & usable


def _step_signal(residual: np.ndarray, usable: np.ndarray, segment: np.ndarray, half: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the mean residual over the `half` usable rows after it less that over the
    `half` before it, within its recording (NaN where a side has fewer), and the robust
    spread of that difference per axis (at least 1e-12)."""
    n = len(residual)
    values = _usable_values(residual, usable)
    cumulative = np.vstack([np.zeros(6), np.cumsum(values, axis=0)])
    counts = np.concatenate([[0], np.cumsum(usable)])
    seg_start, seg_end = _segment_bounds(segment)
    index = np.arange(n)
    lo, hi = np.maximum(index - half, seg_start), np.minimum(index + half, seg_end)
    at = cumulative[:n]  # cumulative[index], as a view
    n_before, n_after = counts[:n] - counts[lo], counts[hi] - counts[:n]
    with np.errstate(invalid="ignore", divide="ignore"):
        edge = (cumulative[hi] - at) / n_after[:, None] - (at - cumulative[lo]) / n_before[:, None]
    edge[(n_before < half) | (n_after < half)] = np.nan
    _, spread = _robust_spread(edge[usable])
    return edge, np.maximum(np.nan_to_num(spread), 1e-12)


def _model_pieces(residual: np.ndarray, usable: np.ndarray, piece: np.ndarray, counted: np.ndarray,
                  step_tolerance: np.ndarray, threshold: float) -> np.ndarray:
    """Per piece, whether it is one of the model's: the largest group (in counted rows) of
    pieces whose levels agree with one piece's on every axis, within `step_tolerance` (the
    step a detector would see) or `threshold` robust spreads of the residual about its
    piece's level, whichever is larger (:func:`_step_stretches`)."""
    levels, sizes = _piece_levels(residual, usable, piece, counted)
    within = 1.4826 * median(np.abs(residual - levels[piece])[usable])  # the pieces' own spread
    tolerance = np.maximum(step_tolerance, threshold * np.nan_to_num(within))
    apart = np.abs(levels[:, None, :] - levels[None, :, :]) / tolerance  # pieces x pieces x axes
    agree = np.all(np.nan_to_num(apart, nan=np.inf) < 1.0, axis=2)
    return agree[int(np.argmax(agree @ sizes))]


def _piece_levels(residual: np.ndarray, usable: np.ndarray, piece: np.ndarray, counted: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per piece (ids 0..k-1 over the rows), the median residual of its usable rows (NaN
    without one) and its size: the sum of `counted` over them."""
    count = int(piece.max()) + 1
    levels = np.full((count, residual.shape[1]), np.nan)
    sizes = np.bincount(piece[usable], weights=np.asarray(counted, dtype=float)[usable], minlength=count)
    bounds = np.flatnonzero(np.diff(piece)) + 1
    for k, (lo, hi) in enumerate(zip(np.concatenate([[0], bounds]), np.concatenate([bounds, [len(piece)]]))):
        rows = residual[lo:hi][usable[lo:hi]]
        if len(rows):
            levels[int(piece[lo])] = median(rows)
    return levels, sizes


COMPRESS_ABOVE = 200_000  # rows; longer logs are screened on bin means


@dataclass(frozen=True)
class Bins:
    """Consecutive rows of one recording averaged together (a bin never straddles two
    recordings), so that a long log is screened at about COMPRESS_ABOVE points: a
    contact lasts at least half a second, hundreds of samples at the usual rates."""

    starts: np.ndarray  # first row of each bin
    ends: np.ndarray  # one past its last row
    segments: np.ndarray  # the recording of each bin
    size: int

    @classmethod
    def of(cls, segment: np.ndarray, n: int) -> "Bins":
        size = int(np.ceil(n / COMPRESS_ABOVE))
        segment = np.asarray(segment)
        change = np.flatnonzero(np.diff(segment) != 0) + 1
        starts = np.concatenate([np.arange(a, b, size) for a, b in zip(np.append(0, change), np.append(change, n))])
        return cls(starts, np.append(starts[1:], n), segment[starts], size)

    def compress(self, residual, time_s, usable):
        """Bin means of the usable rows' residual (NaN for a bin without one), the bins'
        mean times, their recordings and whether they hold a usable row."""
        usable = np.asarray(usable, dtype=bool)
        values = _usable_values(residual, usable)
        counts = np.add.reduceat(usable.astype(np.int64), self.starts)
        with np.errstate(invalid="ignore", divide="ignore"):
            means = np.add.reduceat(values, self.starts, axis=0) / counts[:, None]
        times = np.add.reduceat(np.asarray(time_s, dtype=float), self.starts) / (self.ends - self.starts)
        return means, times, self.segments, counts > 0

    def held(self, mask: np.ndarray) -> np.ndarray:
        """Whether each bin holds a row of `mask` (as :meth:`compress` tells of its usable rows)."""
        return np.add.reduceat(np.asarray(mask, dtype=np.int64), self.starts) > 0

    def expand(self, mask: np.ndarray) -> np.ndarray:
        """A mask over the bins as a mask over the rows."""
        return np.repeat(np.asarray(mask, dtype=bool), self.ends - self.starts)

    def interval(self, found: Interval, time_s) -> Interval:
        """An interval found on the bins, in rows and the rows' times."""
        start, end = int(self.starts[found.start_row]), int(self.ends[found.end_row])
        return replace(found, start_row=start, end_row=end - 1, start_s=float(time_s[start]),
                       end_s=float(time_s[end - 1]), samples=end - start)


@dataclass(frozen=True)
class Binned:
    """A long residual as the detectors judge it: its bins (:class:`Bins`) and their means
    over the usable rows (:meth:`Bins.compress`). Made once, it serves
    :func:`step_stretches` and :func:`detect_shifts` of the same residual and usable rows
    (ft-insitu judges one residual with both)."""

    bins: Bins
    compressed: tuple
    usable: np.ndarray

    @classmethod
    def of(cls, residual: np.ndarray, time_s: np.ndarray | None, segment: np.ndarray, usable: np.ndarray,
           bins: Bins | None = None) -> "Binned | None":
        """None for a log judged row by row (at most COMPRESS_ABOVE rows, or no time);
        `bins`: the log's, when already at hand (they depend on its recordings only)."""
        if len(residual) <= COMPRESS_ABOVE or time_s is None:
            return None
        bins = Bins.of(segment, len(residual)) if bins is None else bins
        usable = np.asarray(usable, dtype=bool)
        return cls(bins, bins.compress(residual, time_s, usable), usable)

    def judging(self, usable: np.ndarray) -> "Binned":
        """Itself, after checking that it was made for these usable rows."""
        if not np.array_equal(self.usable, usable):
            raise ValueError("bin means made for other usable rows")
        return self
