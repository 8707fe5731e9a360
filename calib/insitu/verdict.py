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
    """A calibration passes when it beats prior + offset on every axis (cross-validated,
    and on every validation); an evaluation passes a prior that a fresh calibration would
    improve by at most 25 % on any axis, or whose error is within twice the readings' own
    noise through the prior (a fresh fit "improves" an axis the log never loads by
    ignoring its noisy reading); `tolerances` (N, N m; --tolerance-n/-nm) add absolute
    limits on the judged model. `show_prior` false leaves the prior as given out of the
    details (a prior that removes no offset: its error says little of the matrix)."""
    noise_floor = np.sqrt((np.asarray(prior_matrix) ** 2) @ (np.asarray(fit.noise) ** 2))
    checks = []
    for where, rms in [(fit.judged_on, fit.rms)] + [(v.name, v.rms) for v in validations]:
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
                checks.append(Check(f"new fit RMS {axis} ({where}) against prior + refitted offset", new,
                                    float(reference * (1 + BEATS_TOLERANCE)), AXIS_UNITS[k],
                                    bool(new <= reference * (1 + BEATS_TOLERANCE)),
                                    f"prior + refitted offset {reference:.4g}"
                                    + (f", prior as given {float(rms['prior'][k]):.4g}" if show_prior else "")))
    for k, axis in enumerate(AXES):
        limit = tolerances[0] if k < 3 else tolerances[1]
        if limit is not None:
            value = float(fit.rms[fit.judged][k])
            checks.append(Check(f"{MODEL_TITLES[fit.judged]} RMS {axis} ({fit.judged_on})", value, float(limit),
                                AXIS_UNITS[k], bool(value <= limit), "--tolerance-n / --tolerance-nm"))
    return checks
