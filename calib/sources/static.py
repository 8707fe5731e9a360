"""The one static-stretch detector: where a robot log holds still long enough for its
samples to carry no acceleration (payload identification, joint torque checks).

The speed of every motion coordinate is its difference over a centred window of 0.2 s
(a derivative over a window, not sample to sample: encoder quantisation at 1 kHz would
read as speed). A stretch is a run in which every coordinate is slower than the
threshold, cut at gaps of the stream, without its first `settle_s` (the vibration after
a stop), and lasting at least the minimum time. Each stretch is then averaged to one
posture (:func:`segment_means`), and the readings stamped inside it to one reading
(:func:`average_wrench`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StaticOptions:
    """--static-speed-deg-s (deg/s; mm/s for a prismatic joint), --static-min-s (s),
    --settle-s (s) and --max-gap-s (s)."""

    speed_deg_s: float = 0.5
    min_s: float = 1.0
    settle_s: float = 0.25
    max_gap_s: float = 0.1


def joint_motion(position: np.ndarray, revolute) -> np.ndarray:
    """What the detector watches for joints: degrees for an angle, millimetres for a
    prismatic joint (so that the threshold in deg/s reads mm/s for it)."""
    return np.where(np.asarray(revolute, dtype=bool), np.rad2deg(position), np.asarray(position) * 1000.0)


def find_static(time_s: np.ndarray, motion: np.ndarray, options: StaticOptions) -> "Stretches":
    """:func:`static_stretches` with the options of the command line."""
    return static_stretches(time_s, motion, speed_threshold=options.speed_deg_s, min_duration_s=options.min_s,
                            settle_s=options.settle_s, max_gap_s=options.max_gap_s)


@dataclass(frozen=True)
class Stretches:
    """Static stretches of a motion stream: sample index ranges [start, end) and times."""

    start: np.ndarray
    end: np.ndarray
    start_s: np.ndarray
    end_s: np.ndarray


def motion_speed(time_s: np.ndarray, motion: np.ndarray, window_s: float) -> np.ndarray:
    """Largest speed of any motion coordinate (units per second) at each sample, from the
    difference over a window of `window_s` centred on it (a derivative over a window, not
    sample to sample: encoder quantisation at 1 kHz would read as speed)."""
    t = np.asarray(time_s, dtype=float)
    if len(t) < 2:
        return np.zeros(len(t))
    lo = np.clip(np.searchsorted(t, t - window_s / 2, side="left"), 0, len(t) - 1)
    hi = np.clip(np.searchsorted(t, t + window_s / 2, side="right") - 1, 0, len(t) - 1)
    span = t[hi] - t[lo]
    speed = np.zeros(len(t))
    valid = span > 0
    for column in range(motion.shape[1]):  # one column at a time: memory of a few vectors
        x = motion[:, column]
        speed[valid] = np.maximum(speed[valid], np.abs(x[hi[valid]] - x[lo[valid]]) / span[valid])
    return speed


def static_stretches(time_s: np.ndarray, motion: np.ndarray, *, speed_threshold: float, min_duration_s: float,
                     settle_s: float, max_gap_s: float, window_s: float = 0.2) -> Stretches:
    """Runs of samples slower than `speed_threshold` (motion units per second) lasting at
    least `min_duration_s` after dropping their first `settle_s` (the vibration after a
    stop); a gap longer than `max_gap_s` in the stream ends a run."""
    t = np.asarray(time_s, dtype=float)
    still = motion_speed(t, motion, window_s) < speed_threshold
    gap_after = np.zeros(len(t), dtype=bool)
    gap_after[:-1] = np.diff(t) > max_gap_s
    # a run ends at a gap: mark the boundary by splitting run ids at gaps
    edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    gap_index = np.flatnonzero(gap_after) + 1  # a gap lies before these samples
    run_starts, run_ends = [], []
    for a, b in zip(starts, ends):
        cuts = gap_index[(gap_index > a) & (gap_index < b)]
        bounds = [a, *cuts.tolist(), b]
        for s0, s1 in zip(bounds[:-1], bounds[1:]):
            first = int(np.searchsorted(t, t[s0] + settle_s, side="left"))
            if first < s1 and t[s1 - 1] - t[first] >= min_duration_s:
                run_starts.append(first)
                run_ends.append(int(s1))
    start, end = np.array(run_starts, dtype=int), np.array(run_ends, dtype=int)
    return Stretches(start=start, end=end, start_s=t[start] if len(start) else np.zeros(0),
                     end_s=t[end - 1] if len(end) else np.zeros(0))


def segment_means(values: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Mean of values[start:end] for each segment (segments x columns)."""
    values = np.asarray(values, dtype=float)
    if len(start) == 0:
        return np.zeros((0, values.shape[1]))
    cumulative = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(values, axis=0)])
    sums = cumulative[end] - cumulative[start]
    return sums / (end - start)[:, None]


def average_wrench(wrench_time_s: np.ndarray, wrench: np.ndarray, start_s: np.ndarray,
                   end_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, standard deviation and count of the wrench samples stamped inside each
    stretch [start_s, end_s] (the wrench stream has its own stamps)."""
    lo = np.searchsorted(wrench_time_s, start_s, side="left")
    hi = np.searchsorted(wrench_time_s, end_s, side="right")
    counts = hi - lo
    mean = np.full((len(lo), 6), np.nan)
    std = np.full((len(lo), 6), np.nan)
    for k in np.flatnonzero(counts > 0):  # a few hundred stretches: slices, no copy of the stream
        block = wrench[lo[k]: hi[k]]
        mean[k] = block.mean(axis=0)
        std[k] = block.std(axis=0)
    return mean, std, counts


