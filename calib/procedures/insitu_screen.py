"""ft-insitu's screening step: what each row of the log is used for, and why rows are
left out (joints past their URDF limits, --exclude, --validate-window, suspect stretches)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import progress, screening
from ..sources.limits import MEASURED_LIMIT_MARGIN_DEG
from ..errors import DataError, OptionError
from ..insitu import Samples, find_suspects

USE_NAMES = ("train", "holdout", "excluded")
TRAIN, HOLDOUT, EXCLUDED = 0, 1, 2
REASONS = ("", "joint past its URDF limits", "excluded by hand", "suspect: residual shifted")
PAST_LIMIT, BY_HAND, SUSPECT = 1, 2, 3


@dataclass(frozen=True)
class Screen:
    """What each row of the log is used for, and why rows are left out."""

    use: np.ndarray  # per row: TRAIN, HOLDOUT (--validate-window) or EXCLUDED
    reason: np.ndarray  # per row: index into REASONS (0: not excluded)
    recording: np.ndarray
    excursions: tuple  # JointExcursion per joint past its limits
    excluded_intervals: tuple  # Interval: joints past limits (unless --allow-out-of-range) and --exclude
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
    """Rows of `source` (an ft-insitu Source) past the joint limits, excluded by hand, in
    the validate window, and the suspect stretches where the residual shifts (each
    excluded unless kept by option; the first and the last with screening.GUARD_S on
    each side: the transients)."""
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
    excluded = []
    if not options.allow_out_of_range:
        for excursion in excursions:
            excluded.extend(excursion.intervals)
        _exclude(use, reason, screening.pad(outside, log.time_s), PAST_LIMIT)
    manual, by_hand = screening.manual_exclusions(log.time_s, options.exclude, source.where)
    excluded.extend(by_hand)
    _exclude(use, reason, manual, BY_HAND)
    if options.validate_window is not None:
        start, end = options.validate_window
        if log.time_s is None:
            raise OptionError(f"--validate-window needs times: {source.where} has no time_s column")
        window = (log.time_s >= start) & (log.time_s <= end) & (use == TRAIN)
        use[window] = HOLDOUT
    with progress.step("Looking for stretches the model cannot explain"):
        shifts = find_suspects(samples, use != EXCLUDED, use == TRAIN, prior_matrix)
    if not options.keep_suspect:
        _exclude(use, reason, screening.pad(shifts.mask, log.time_s), SUSPECT)
    if not (use == TRAIN).any():
        raise DataError(f"{source.where}: every sample is excluded ({_count_reasons(reason)}); pass "
                        "--allow-out-of-range or --keep-suspect to use them, narrow --exclude, or record the sensor "
                        "within the model")
    notes = list(shifts.notes)
    if excursions and options.allow_out_of_range:
        notes.append("samples past the URDF joint limits are kept in the fit (--allow-out-of-range)")
    return Screen(use, reason, samples.recording, tuple(excursions), tuple(excluded), tuple(shifts.stretches),
                  tuple(notes))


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
