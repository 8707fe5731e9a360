"""ft-insitu's screening step: what each row of the log is used for, and why rows are
left out (--exclude, --validate-window, suspect stretches: contact changes, and joints
past their URDF limits where the residual shows the model failing), and whether the log
loads the sensor enough to calibrate it."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .. import progress, screening
from ..checks import Check
from ..sources.limits import MEASURED_LIMIT_MARGIN_DEG
from ..errors import DataError, OptionError
from ..insitu import Samples, find_suspects

USE_NAMES = ("train", "holdout", "excluded")
TRAIN, HOLDOUT, EXCLUDED = 0, 1, 2
REASONS = ("", "joint past its URDF limits, model failing", "excluded by hand", "suspect: residual shifted")
LIMIT_REASON = "past its URDF limits, where the residual shows the model failing"
PAST_LIMIT, BY_HAND, SUSPECT = 1, 2, 3


@dataclass(frozen=True)
class Screen:
    """What each row of the log is used for, and why rows are left out."""

    use: np.ndarray  # per row: TRAIN, HOLDOUT (--validate-window) or EXCLUDED
    reason: np.ndarray  # per row: index into REASONS (0: not excluded)
    recording: np.ndarray
    excursions: tuple  # JointExcursion per joint past its limits
    excluded_intervals: tuple  # Interval: joints past limits where the model fails (unless --allow-out-of-range), --exclude
    suspect_intervals: tuple  # Interval: residual shifts (excluded unless --keep-suspect)
    notes: tuple[str, ...]

    @property
    def fit_rows(self) -> np.ndarray:
        return self.use == TRAIN

    def summary(self) -> dict:
        return {
            "n_train": int(self.fit_rows.sum()), "n_holdout": int((self.use == HOLDOUT).sum()),
            "n_excluded": int((self.use == EXCLUDED).sum()),
            "n_recordings": int(self.recording.max() + 1) if len(self.recording) else 0,
            "excluded_intervals": [i.summary() for i in self.excluded_intervals],
            "suspect_intervals": [i.summary() for i in self.suspect_intervals],
            "joints_out_of_range": [e.summary() for e in self.excursions],
        }


def screen(source, samples: Samples, prior_matrix: np.ndarray, sensor_model, options) -> Screen:
    """Rows of `source` (an ft-insitu Source) excluded by hand, in the validate window,
    and the suspect stretches where the residual shifts (each excluded unless kept by
    option; the first and the last with screening.GUARD_S on each side: the
    transients). Samples past the joint limits are reported per joint and left out only
    where the residual shows the model failing there (a suspect stretch mostly past the
    limits, or a sample far off on its own, :func:`calib.insitu.find_suspects`): a URDF
    limit is a number someone typed, not evidence that the kinematics are wrong."""
    log = source.log
    n = len(log.readings)
    evidence, outside, excursions = screening.joint_angles(sensor_model.joints, sensor_model.lower_rad,
                                                           sensor_model.upper_rad, log.q_rad, log.time_s,
                                                           MEASURED_LIMIT_MARGIN_DEG)
    if evidence:
        raise DataError(f"{source.where}: {evidence}")
    _refuse_constant(log, samples.expected, source.where, sensor_model)
    use = np.full(n, TRAIN, dtype=np.int8)
    reason = np.zeros(n, dtype=np.int8)
    manual, excluded = screening.manual_exclusions(log.time_s, n, options.exclude, source.where)
    _exclude(use, reason, manual, BY_HAND)
    if options.validate_window is not None:
        start, end = options.validate_window
        if log.time_s is None:
            raise OptionError(f"--validate-window needs times: {source.where} has no time_s column")
        window = (log.time_s >= start) & (log.time_s <= end) & (use == TRAIN)
        use[window] = HOLDOUT
    with progress.step("Looking for stretches the model cannot explain"):
        found = find_suspects(samples, use != EXCLUDED, use == TRAIN, prior_matrix, watch=outside)
    failing, stretches = _past_limits(found, outside)
    excursions = [replace(e, left_out=tuple(screening.intervals(failing & e.rows(n), log.time_s,
                                                                f"{e.joint} {LIMIT_REASON}")))
                  for e in excursions]
    if not options.allow_out_of_range:
        excluded.extend(interval for e in excursions for interval in e.left_out)
        _exclude(use, reason, screening.pad(failing, log.time_s), PAST_LIMIT)
    if not options.keep_suspect:
        _exclude(use, reason, screening.pad(found.shifts.mask & ~failing, log.time_s), SUSPECT)
    if not (use == TRAIN).any():
        raise DataError(f"{source.where}: every sample is excluded ({_count_reasons(reason)}); pass "
                        "--allow-out-of-range or --keep-suspect to use them, narrow --exclude, or record the sensor "
                        "within the model")
    notes = list(found.shifts.notes)
    if failing.any() and options.allow_out_of_range:
        notes.append("samples past the URDF joint limits where the residual shows the model failing are kept in the "
                     "fit (--allow-out-of-range)")
    return Screen(use, reason, samples.recording, tuple(excursions), tuple(sorted(excluded, key=_first_row)),
                  tuple(stretches), tuple(notes))


def _first_row(interval) -> int:
    return interval.start_row


def _past_limits(found, outside: np.ndarray) -> tuple[np.ndarray, list]:
    """The rows past the joint limits where the model fails (the suspect stretches lying
    mostly past the limits, whole, and the watched rows far off on their own), and the
    other suspect stretches."""
    failing = found.watched.copy()
    others = []
    for stretch in found.shifts.stretches:
        rows = slice(stretch.start_row, stretch.end_row + 1)
        if outside[rows].mean() > 0.5:
            failing[rows] |= found.shifts.mask[rows]
        else:
            others.append(stretch)
    return failing, others


BARELY_LOADED_SHARE = 0.1  # the model must explain at least this share of the force range the sensor reads
LOAD_RANGE_ROWS = 100_000


def load_check(samples: Samples, screen_: Screen, prior_matrix: np.ndarray) -> Check:
    """Whether the log loads the sensor enough to calibrate it: the range (1st to 99th
    percentile, per force axis, N) of the expected force over the fitted rows against
    that of the readings through the prior over every row read, as the ratio of the
    two ranges' norms (>= BARELY_LOADED_SHARE passes).

    A sensor whose readings vary ten times more than the model predicts (a free foot's
    sensor carries only the foot, a few newtons, while the foot's touch-downs read
    150 N) cannot be calibrated by the log: a matrix fitted on the few newtons the model
    explains would be applied to loads ten times larger, and a fit that sees the large
    ones scales the readings towards zero. Forces only: a contact's torques grow with a
    lever arm that the free side's own weight does not share."""
    def force_range(values: np.ndarray) -> float:
        values = values[:: max(1, len(values) // LOAD_RANGE_ROWS)]  # percentiles of a regular subsample
        values = values[np.all(np.isfinite(values), axis=1)]
        if len(values) < 2:
            return 0.0
        return float(np.linalg.norm(np.percentile(values, 99, axis=0) - np.percentile(values, 1, axis=0)))

    fitted = np.flatnonzero(screen_.fit_rows)
    fitted = fitted[:: max(1, len(fitted) // LOAD_RANGE_ROWS)]  # the subsample first: no copy of every fit row
    expected = force_range(np.asarray(samples.expected, dtype=float)[fitted, :3])
    readings = np.asarray(samples.readings, dtype=float)
    read = force_range(readings[:: max(1, len(readings) // LOAD_RANGE_ROWS)] @ np.asarray(prior_matrix, dtype=float)[:3].T)
    share = expected / read if read > 0 else 1.0
    detail = (f"the model's force range over the fitted rows {expected:.3g} N, the readings' (through the prior) over "
              f"the whole log {read:.3g} N")
    if share < BARELY_LOADED_SHARE:
        detail += ("; the log barely loads the sensor, it cannot calibrate it: the readings vary far more than the "
                   "model predicts (contacts the model lacks, or a sensor that carries almost nothing, such as a free "
                   "foot's); calibrate it on a log where the model explains the loads it carries, or on the workbench")
    return Check("force range the model explains / force range the sensor reads", float(share),
                 BARELY_LOADED_SHARE, "", bool(share >= BARELY_LOADED_SHARE), detail, ">=")


def _refuse_constant(log, expected, where: str, sensor_model) -> None:
    from ..sources.payloads import NO_PAYLOAD

    if (float(np.ptp(expected, axis=0).max()) == 0 and sensor_model.total_mass_kg == 0
            and np.all(log.payload == NO_PAYLOAD)):
        raise DataError(f"{where}: the expected wrench is zero on every row: nothing with mass lies beyond "
                        f"{sensor_model.sensor} in the model, and the log names no payload (a bag or a dumper log "
                        "carries no payload column); identify the tool with calib payload, or give a CSV log with "
                        "a payload column and --payloads")
    if float(np.ptp(expected, axis=0).max()) == 0 or float(np.ptp(log.readings, axis=0).max()) == 0:
        still = "postures" if float(np.ptp(expected, axis=0).max()) == 0 else "readings"
        raise DataError(f"{where}: the log's {still} never change over its {len(log.readings)} rows: it cannot "
                        "calibrate anything; record the robot moving through different postures")


def _exclude(use: np.ndarray, reason: np.ndarray, mask: np.ndarray, why: int) -> None:
    fresh = mask & (use != EXCLUDED)
    use[fresh] = EXCLUDED
    reason[fresh] = why


def _count_reasons(reason: np.ndarray) -> str:
    counts = np.bincount(reason, minlength=len(REASONS))
    return ", ".join(f"{c} {name}" for name, c in zip(REASONS[1:], counts[1:]) if c) or "none"
