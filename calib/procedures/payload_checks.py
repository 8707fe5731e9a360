"""`calib payload`'s policies beyond the fit: the known-weight check (--expect-mass,
--expect-com), the joint-limit screen of the static poses, and which files a failed
check withholds.

Known weight (robotology/community #93: users want a pass/fail against a known added
weight). The identified mass m (+- s_m) agrees with the expected m0 when

    |m - m0| <= 3 s_m + mass_tol_kg,

and the centre of mass per axis when |c_i - c0_i| <= 3 s_ci + com_tol_m. The standard
errors cover the noise of this log; the tolerance covers what they do not: the local
gravity (9.78 to 9.83 m/s^2, 0.3 %), a good sensor's gain error (about 1 % of the
reading), screws and cables not weighed, a centre of mass from CAD or a ruler.
"""

from __future__ import annotations

import numpy as np

from ..checks import Check
from ..errors import DataError, OptionError
from ..io import shown
from ..sources.limits import FAR_OUTSIDE_DEG, MEASURED_LIMIT_MARGIN_DEG, screen_limits

MASS_TOL_KG = 0.05  # about 1 % of an arm payload of a few kg, plus the 0.3 % of the local gravity
COM_TOL_M = 0.005  # a centre of mass from CAD or measured by hand, and the flange's offset: a few mm
MASS_CHECK = "difference from the expected mass"
COM_CHECK = "difference from the expected centre of mass"
CONSUMER_FILES = ("ft_tools_calibration.yaml", "force_torque_tools_calibration.yaml")


def parse_com(text: str | None) -> tuple[float, float, float] | None:
    """--expect-com 'x,y,z' (m, sensor frame) -> three finite numbers."""
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(np.isfinite(values)) or max(abs(v) for v in values) > 10:
        raise OptionError(f"--expect-com '{shown(str(text))}': expected three numbers x,y,z in metres (sensor frame), "
                          "each within +-10 m")
    return values  # type: ignore[return-value]


def validate_expectation(expect_mass_kg, expect_com_m, mass_tol_kg: float, com_tol_m: float) -> None:
    """Refuse expected values and tolerances that are not numbers in range (OptionError)."""
    if expect_mass_kg is not None and not (np.isfinite(expect_mass_kg) and 0 < expect_mass_kg <= 10_000):
        raise OptionError(f"--expect-mass {expect_mass_kg:g}: give the known mass in kg, a positive number (at most "
                          "10000)")
    for name, value in (("--mass-tol-kg", mass_tol_kg), ("--com-tol-m", com_tol_m)):
        if not (np.isfinite(value) and value >= 0):
            raise OptionError(f"{name} {value:g}: must be zero or a positive number")
    if expect_com_m is not None:
        parse_com(",".join(str(v) for v in expect_com_m))


def expectation_checks(fit, options) -> list[Check]:
    """The known-weight checks asked for (none without --expect-mass / --expect-com)."""
    checks = []
    if options.expect_mass_kg is not None:
        difference = abs(fit.mass_kg - options.expect_mass_kg)
        limit = 3 * fit.std["mass_kg"] + options.mass_tol_kg
        checks.append(Check(MASS_CHECK, float(difference), float(limit), "kg",
                            bool(difference <= limit),
                            f"identified {fit.mass_kg:.5g} +- {fit.std['mass_kg']:.2g} kg, expected "
                            f"{options.expect_mass_kg:g} kg; limit 3 standard errors + --mass-tol-kg "
                            f"{options.mass_tol_kg:g}"))
    if options.expect_com_m is not None:
        expected = np.asarray(options.expect_com_m, dtype=float)
        difference = np.abs(fit.com_m - expected)
        limit = 3 * np.asarray(fit.std["com_m"]) + options.com_tol_m
        worst = int(np.argmax(difference / limit)) if np.all(limit > 0) else int(np.argmax(difference))
        checks.append(Check(COM_CHECK, float(1000 * difference[worst]),
                            float(1000 * limit[worst]), "mm", bool(np.all(difference <= limit)),
                            f"axis {'xyz'[worst]} (the worst); identified "
                            f"({', '.join(f'{1000 * v:.4g}' for v in fit.com_m)}) +- "
                            f"({', '.join(f'{1000 * v:.2g}' for v in fit.std['com_m'])}) mm, expected "
                            f"({', '.join(f'{1000 * v:.4g}' for v in expected)}) mm; limit per axis 3 standard "
                            f"errors + --com-tol-m {options.com_tol_m:g}"))
    return checks


def expectation_lines(fit, options, checks: list[Check]) -> list[str]:
    """One verdict line per known-weight check."""
    lines = []
    for check in checks:
        verdict = "PASS" if check.passed else "FAIL"
        if check.name == MASS_CHECK:
            lines.append(f"known-weight check: mass {fit.mass_kg:.5g} +- {fit.std['mass_kg']:.2g} kg, expected "
                         f"{options.expect_mass_kg:g} kg: off by {check.value:.3g} kg, limit {check.limit:.3g} kg "
                         f"(3 standard errors + {options.mass_tol_kg:g} kg): {verdict}")
        elif check.name == COM_CHECK:
            lines.append(f"known-weight check: centre of mass off by {check.value:.3g} mm on its worst axis, limit "
                         f"{check.limit:.3g} mm (3 standard errors + {1000 * options.com_tol_m:g} mm): {verdict}")
    return lines


def screen_pose_limits(posture_si, sensor_model, allow_out_of_range: bool, where: str) -> tuple[list[str], list]:
    """payload's joint-limit policy on the static poses' mean postures (rad, m).

    A static pose past a URDF limit is still a pose the robot held, and the gravity in the
    sensor frame follows from the kinematics, not from the limits (a limit is a number
    someone typed, often inside the hardware stop): such poses are kept, with a note per
    joint naming the poses and the largest excess. Angles that cannot be this robot's in
    this order (every angle within +-pi where the ranges span tens of degrees: radians;
    a joint more than FAR_OUTSIDE_DEG past its limits in more than half of the poses:
    wrong unit, joint order or model) give a wrong gravity, so the log is refused unless
    `allow_out_of_range`. Returns the notes and the excursions (result.json)."""
    if posture_si is None or sensor_model is None or not len(posture_si):
        return [], []
    screen = screen_limits(sensor_model.joints, sensor_model.lower_rad, sensor_model.upper_rad, posture_si,
                           sensor_model.revolute, MEASURED_LIMIT_MARGIN_DEG)
    far = screen.far_outside()
    if not allow_out_of_range and len(posture_si) >= 3 and screen.log_looks_like_radians():
        raise DataError(f"{where}: every joint angle of the static poses is within +-3.15 (largest "
                        f"{screen.largest_angle_deg:.3g}) while the URDF ranges span up to "
                        f"{screen.largest_range_deg:.0f} deg: these look like radians; angles are in degrees (pass "
                        "--allow-out-of-range to use them as they are)")
    if not allow_out_of_range and far is not None:
        raise DataError(f"{where}: joint {far.joint} is more than {FAR_OUTSIDE_DEG:g} deg past its URDF limits "
                        f"({far.lower:.1f}..{far.upper:.1f} deg) in {100 * far.far_share():.0f} % of the static "
                        "poses: the gravity from these angles would be wrong; check the units, the joint order and "
                        "the model (or pass --allow-out-of-range to use them)")
    notes, excursions = [], []
    for e in screen.excursions:
        poses = [int(k) + 1 for k in np.flatnonzero(e.outside)]
        listed = ", ".join(str(p) for p in poses[:8]) + (f" and {len(poses) - 8} more" if len(poses) > 8 else "")
        notes.append(f"{where}: {e.joint} is past its URDF limits ({e.lower:.6g}..{e.upper:.6g} {e.unit}) by up to "
                     f"{e.largest_excess:.3g} {e.unit} in static pose(s) {listed}; kept: a pose the robot held is "
                     "valid for the payload, check the URDF limits")
        excursions.append({"joint": e.joint, "unit": e.unit, "limits": [e.lower, e.upper], "poses": poses,
                           "largest_excess": e.largest_excess})
    return notes, excursions


def withheld_files(checks: list[Check], write_on_fail: bool) -> tuple[str | None, list[str]]:
    """What a failed check does to the files a consumer loads (ft_tools, kth): without
    --write-firmware-on-fail they are not written (returned: why, per file); with it they
    are, the YAML's first line naming the failed checks (returned: that comment)."""
    failed = [c.name for c in checks if not c.passed]
    if not failed:
        return None, []
    if write_on_fail:
        return f"# WRITTEN DESPITE FAILED CHECKS (option write-firmware-on-fail): {'; '.join(failed)}\n", []
    return None, [f"{name} not written: a check failed (pass --write-firmware-on-fail to write it anyway)"
                  for name in CONSUMER_FILES]
