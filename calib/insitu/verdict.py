"""The verdict of an in-situ calibration (or evaluation): per axis, the judged model
against the prior with its offset refitted, cross-validated and on every validation."""

from __future__ import annotations

import numpy as np

from .. import AXES, AXIS_UNITS
from ..checks import Check
from .fit import MODEL_TITLES, InsituFit, Validation

BEATS_TOLERANCE = 0.01  # "beats prior + offset": not worse by more than 1 % (a right prior ties with its refit)
YARDSTICK_GAIN = 0.25  # evaluate_only: a fresh calibration may improve the prior + offset by at most 25 %
NOISE_FLOOR_FACTOR = 2.0  # ... or the prior + offset's error may be up to twice the readings' noise through it


def verdict(fit: InsituFit, validations: list[Validation], prior_matrix: np.ndarray,
            tolerances: tuple[float | None, float | None] = (None, None), show_prior: bool = True) -> list[Check]:
    """Per axis: a calibration passes an axis when its new row (or the prior's row, kept
    with its offset refitted: see :func:`.fit.choose_per_axis`) is not worse than prior +
    offset by more than 1 %, cross-validated and on every validation; an evaluation
    passes a prior that a fresh calibration would improve by at most 25 % on any axis, or
    whose error is within twice the readings' own noise through the prior (a fresh fit
    "improves" an axis the log never loads by ignoring its noisy reading); `tolerances`
    (N, N m; --tolerance-n/-nm) add absolute limits on the judged model. A calibration
    judged only in-sample (no folds) cannot pass without a validation: in-sample a new
    matrix always beats the prior. `show_prior` false leaves the prior as given out of the
    details (a prior that removes no offset: its error says little of the matrix)."""
    noise_floor = np.sqrt((np.asarray(prior_matrix) ** 2) @ (np.asarray(fit.noise) ** 2))
    unvalidated = fit.judged_on == "in-sample" and not fit.evaluate_only
    checks = [_judged_on_unseen(validations)] if unvalidated else []
    places = [] if unvalidated else [(fit.judged_on, fit.rms)]
    for where, rms in places + [(v.name, v.rms) for v in validations]:
        for k, axis in enumerate(AXES):
            new, reference = float(rms["new"][k]), float(rms["prior_offset"][k])
            if fit.evaluate_only:
                limit = float(max(new * (1 + YARDSTICK_GAIN), NOISE_FLOOR_FACTOR * noise_floor[k]))
                checks.append(Check(f"prior + refitted offset RMS {axis} ({where}) against a fresh calibration",
                                    reference, limit, AXIS_UNITS[k], bool(reference <= limit),
                                    f"a fresh in-situ calibration gives {new:.4g}, the readings' noise through the "
                                    f"prior {noise_floor[k]:.3g}; limit = the larger of {1 + YARDSTICK_GAIN:g} x the "
                                    f"first and {NOISE_FLOOR_FACTOR:g} x the second"))
            else:
                kept = fit.axes[k].kept
                checks.append(Check(f"new fit RMS {axis} ({where}) against prior + refitted offset", new,
                                    float(reference * (1 + BEATS_TOLERANCE)), AXIS_UNITS[k],
                                    bool(new <= reference * (1 + BEATS_TOLERANCE)),
                                    f"prior + refitted offset {reference:.4g}"
                                    + (f", prior as given {float(rms['prior'][k]):.4g}" if show_prior else "")
                                    + ("; kept: the prior's row with its offset refitted (the log improves it by "
                                       "less than one standard error)" if kept else "")))
    for k, axis in enumerate(AXES):
        limit = tolerances[0] if k < 3 else tolerances[1]
        if limit is not None:
            value = float(fit.rms[fit.judged][k])
            checks.append(Check(f"{MODEL_TITLES[fit.judged]} RMS {axis} ({fit.judged_on})", value, float(limit),
                                AXIS_UNITS[k], bool(value <= limit), "--tolerance-n / --tolerance-nm"))
    return checks


def _judged_on_unseen(validations: list[Validation]) -> Check:
    """A calibration judged in-sample passes only with a validation on samples it has not seen."""
    return Check("new fit judged on samples it has not seen", float(min(len(validations), 1)), 1.0, "",
                 bool(validations), "--folds 0 (or a log too short for folds) judges the fit on its own samples, "
                 "where a new matrix always beats the prior; pass --validate-window, --validate-log or "
                 "--validate-dumper, or 2 or more --folds", comparison=">=")


def kept_suspect_check(samples: int) -> Check:
    """--keep-suspect with suspect stretches found: the fit absorbed samples the model
    cannot explain, and a cross-validation over them judges the fit on the same error it
    absorbed, so no check can validate that calibration."""
    return Check("suspect samples kept in the fit (--keep-suspect)", float(samples), 0.0, "samples", samples == 0,
                 "the screen found stretches the model cannot explain (a contact, a cable, a hard stop) and "
                 "--keep-suspect kept them: the matrix absorbs them and the cross-validation, judged on them too, "
                 "cannot tell; leave them out (the default) or add what acts there to the model")


def axis_verdicts(checks: list[Check]) -> dict[str, bool]:
    """Per axis: whether every check of that axis passed (the checks :func:`verdict` names
    "... RMS <axis> (...)"; a check of no axis, such as the in-sample one, counts for every axis)."""
    return {axis: all(c.passed for c in checks if f" RMS {axis} (" in c.name or " RMS " not in c.name)
            for axis in AXES}
