"""Stamped samples and their alignment: the one place where streams on their own clocks
(yarpdatadumper ports, ROS 2 topics) are put on common times.

The FT (wrench) samples keep their own times; the joints are interpolated to them. An FT
sample is left out when it is stale (the strain2 board, or a driver, resending its last
reading: three or more identical in a row), outside --window, or inside a gap of a joint
stream longer than --max-gap-s (no interpolation across a gap, no extrapolation). A gap
of the FT stream itself starts a new recording.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError, OptionError


@dataclass(frozen=True)
class Samples:
    """One stream's samples: time stamps (s), values (samples x columns) and, for a joint
    state stream, its named groups (q, dq, torque: samples x joints). `path` names the
    stream in messages (a dumper port's data.log, a bag's topic); `notes` say what the
    reader left out (a half-written last line)."""

    path: Path
    time_s: np.ndarray
    values: np.ndarray
    groups: dict[str, np.ndarray] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    columns: tuple[str, ...] = ()  # the values' column names with their units, for messages
    name: str = ""  # how messages name the stream (a bag's topic); default from `path`


@dataclass(frozen=True)
class AlignOptions:
    """--max-gap-s (s) and --window START:END (s from the log's origin, None: all)."""

    max_gap_s: float = 0.1
    window: tuple[float, float] | None = None


@dataclass(frozen=True)
class Lost:
    """The FT samples inside --window left out on reading: times (s, as the log's), their
    readings and why (stale, in a gap of which stream)."""

    dropped_time_s: np.ndarray
    dropped_readings: np.ndarray
    dropped_reason: np.ndarray


@dataclass(frozen=True)
class Aligned:
    """FT samples with the joint positions interpolated to their times (s from the
    earliest first sample of the streams), the recordings between FT gaps, what was left
    out and why."""

    position: np.ndarray
    readings: np.ndarray
    time_s: np.ndarray
    recording: np.ndarray
    dropped: dict[str, int]
    lost: Lost


def stale_mask(values: np.ndarray, min_run: int = 3) -> np.ndarray:
    """Samples that repeat their predecessor exactly within a run of at least `min_run`
    identical samples (the strain2 board resends its last valid output while saturated).
    The first sample of a run is kept."""
    values = np.asarray(values)
    if len(values) < 2:
        return np.zeros(len(values), dtype=bool)
    same = np.zeros(len(values), dtype=bool)
    same[1:] = np.all(values[1:] == values[:-1], axis=1)
    run_id = np.cumsum(~same)
    run_length = np.bincount(run_id)[run_id]
    return same & (run_length >= min_run)


def gap_mask(stream_time: np.ndarray, sample_time: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Samples (at `sample_time`) inside a gap of `stream_time` longer than `max_gap_s`,
    or outside the stream's time span (no extrapolation)."""
    index = np.searchsorted(stream_time, sample_time, side="right")
    outside = (index == 0) | (index >= len(stream_time))
    inside = np.clip(index, 1, len(stream_time) - 1)
    gap = (stream_time[inside] - stream_time[inside - 1]) > max_gap_s
    exact_end = sample_time == stream_time[-1]
    return (outside & ~exact_end) | (gap & ~outside)


# Stamps at or after this (2001-09-09, 1e9 s since 1970) are shown as UTC dates.
EPOCH_STAMP_S = 1e9
# Readings of one stamp that differ by more than this many times the stream's typical
# change between consecutive samples come from two sources (two drivers on one topic).
DUPLICATE_SPREAD_FACTOR = 10.0


def stream_name(stream: Samples) -> str:
    """A stream as messages name it: a dumper port's folder, a bag's topic."""
    if stream.name:
        return stream.name
    return stream.path.parent.name if stream.path.name == "data.log" else str(stream.path.name)


def shown_stamp(time_s: float) -> str:
    """A stamp (s) as a message shows it: a UTC date for epoch times, else seconds."""
    if EPOCH_STAMP_S <= time_s < 1e11:
        import datetime

        moment = datetime.datetime.fromtimestamp(time_s, tz=datetime.timezone.utc)
        return moment.strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"
    return f"{time_s:.6g} s"


def check_overlap(streams, where: str) -> float:
    """Refuse streams whose time goes backwards or that do not overlap (naming each
    stream's first and last stamp); returns the earliest first stamp (the origin of the
    log's times)."""
    for stream in streams:
        if np.any(np.diff(stream.time_s) < 0):
            row = int(np.flatnonzero(np.diff(stream.time_s) < 0)[0]) + 1
            raise DataError(f"{where} {stream.path}: time goes backwards at sample {row + 1}; "
                            "the log is not one recording")
    latest_start = max(float(s.time_s[0]) for s in streams)
    earliest_end = min(float(s.time_s[-1]) for s in streams)
    if latest_start >= earliest_end:
        ranges = "; ".join(f"{stream_name(s)} from {shown_stamp(float(s.time_s[0]))} to "
                           f"{shown_stamp(float(s.time_s[-1]))}" for s in streams)
        raise DataError(f"{where}: the streams' stamps do not overlap ({ranges}); were they recorded in the same "
                        "session, on the same clock?")
    return min(float(s.time_s[0]) for s in streams)


def check_duplicate_stamps(stream: Samples, where: str) -> None:
    """Refuse a stream in which one stamp carries readings that disagree (two sensors or
    drivers publishing on one topic: averaging them would give a reading of neither),
    naming the first such stamp and the spread. Disagreeing means a spread larger than
    DUPLICATE_SPREAD_FACTOR times the stream's median change between consecutive samples
    (per column); exact repeats are harmless and kept."""
    time_s, values = np.asarray(stream.time_s), np.asarray(stream.values, dtype=float)
    if len(time_s) < 2:
        return
    same = np.flatnonzero(np.diff(time_s) == 0)
    if not same.size:
        return
    spread = np.abs(values[same + 1] - values[same])
    step = np.median(np.abs(np.diff(values[np.r_[True, np.diff(time_s) != 0]], axis=0)), axis=0) \
        if np.count_nonzero(np.diff(time_s)) >= 2 else np.zeros(values.shape[1])
    disagree = np.any(spread > DUPLICATE_SPREAD_FACTOR * step + 1e-12, axis=1)
    if not disagree.any():
        return
    first = int(same[np.flatnonzero(disagree)[0]])
    column = int(np.argmax(spread[np.flatnonzero(disagree)[0]] / (step + 1e-12)))
    rows = np.flatnonzero(time_s == time_s[first])
    label = stream.columns[column] if stream.columns else f"column {column + 1}"
    values_at = values[rows, column]
    raise DataError(f"{where} {stream_name(stream)}: {int(disagree.sum())} stamp(s) carry readings that disagree, the "
                    f"first at {shown_stamp(float(time_s[first]))}{'' if time_s[first] >= EPOCH_STAMP_S else ' from the start'} ({len(rows)} readings, {label} from "
                    f"{values_at.min():.6g} to {values_at.max():.6g}, a spread of {np.ptp(values_at):.3g}); two "
                    "sensors or drivers publish on one topic? Record one source")


def align(ft: Samples, states: dict[str, Samples], joint_columns: dict[str, tuple[str, int]],
          options: AlignOptions = AlignOptions(), where: str = "dumper log") -> Aligned:
    """Interpolate every joint (joint -> (stream name, column) of `states`, in SI units)
    to the FT sample times, dropping stale samples, those outside the window (s from the
    origin) and those in a gap of a joint stream. `where` names the container."""
    max_gap_s, window = options.max_gap_s, options.window
    if not (np.isfinite(max_gap_s) and max_gap_s > 0):
        raise OptionError("--max-gap-s must be a positive number of seconds")
    streams = [ft, *states.values()]
    start = check_overlap(streams, where)
    check_duplicate_stamps(ft, where)
    t = ft.time_s
    keep, reason, dropped, inside_window = _drop(ft, states, start, max_gap_s, window)
    ft_gap = np.zeros(len(t), dtype=bool)
    ft_gap[1:] = np.diff(t) > max_gap_s
    dropped["FT stream gaps (counted, not samples)"] = int(ft_gap.sum())
    recording = np.cumsum(ft_gap)
    if not keep.any():
        span = f"the streams span 0 to {max(float(s.time_s[-1]) for s in streams) - start:.3f} s from the earliest " \
               "first sample"
        raise DataError(f"no FT sample is left after removing stale samples, gaps and the window ({span}); "
                        "check --window and --max-gap-s")
    kept_t = t[keep]
    position = np.empty((len(kept_t), len(joint_columns)))
    for k, (name, column) in enumerate(joint_columns.values()):
        stream = states[name]
        position[:, k] = np.interp(kept_t, stream.time_s, stream.values[:, column])
    lost = inside_window & ~keep
    return Aligned(position=position, readings=ft.values[keep], time_s=kept_t - start, recording=recording[keep],
                   dropped=dropped, lost=Lost(t[lost] - start, ft.values[lost], reason[lost]))


def _drop(ft: Samples, states: dict[str, Samples], start: float, max_gap_s: float, window):
    """Which FT samples to keep, why each other one is left out, the counts, and the
    samples inside the window."""
    t = ft.time_s
    keep = np.ones(len(t), dtype=bool)
    dropped: dict[str, int] = {}
    reason = np.full(len(t), "", dtype=object)
    stale = stale_mask(ft.values)
    dropped["stale FT samples"] = int(stale.sum())
    reason[stale] = "stale FT sample"
    keep &= ~stale
    inside_window = np.ones(len(t), dtype=bool)
    if window is not None:
        outside = ((t - start) < window[0]) | ((t - start) > window[1])
        dropped["outside --window"] = int((outside & keep).sum())
        inside_window = ~outside
        keep &= ~outside
    for part, stream in states.items():
        gaps = gap_mask(stream.time_s, t, max_gap_s)
        name = f"in a gap or outside {part} {stream.path.parent.name}"
        dropped[name] = int((gaps & keep).sum())
        reason[gaps & keep] = name
        keep &= ~gaps
    return keep, reason, dropped, inside_window
