"""`calib firmware show FILE.cal` and `calib firmware compare A.cal B.cal`: ATI DAQ
calibration files (:mod:`calib.ati`); and ft-insitu's .cal prior and the .cal it writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import AXES, AXIS_UNITS
from ..ati import GAUGES, AtiCalibration, ati_differences
from ..errors import InputFileError
from ..io import dumps_json, shown
from . import Outcome
from .firmware import wrapped

MATRIX_UNIT = "N or N m per gauge volt"


def _header(cal: AtiCalibration, name: str) -> list[str]:
    return wrapped(f"{shown(name)}: ATI {shown(cal.body_style) or 'sensor'}"
                   + (f" ({shown(cal.family)})" if cal.family else "")
                   + f", serial {shown(cal.serial)}, part number {shown(cal.part_number) or 'not given'}, "
                   f"calibrated {shown(cal.calibration_date) or 'on a date not given'}") + wrapped(
        f"CalFileVersion {cal.file_version}, {cal.num_gauges} gauges; units in the file: force {cal.force_units}, "
        f"torque {cal.torque_units}, distance {cal.dist_units}; shown in N and N m")


def _matrix_lines(cal: AtiCalibration) -> list[str]:
    source = ("the UserAxis rows" if cal.user_axes is not None
              else "the Axis rows / scale, moved by the basic transform (1.0 has no UserAxis rows)")
    lines = wrapped(f"user matrix ({MATRIX_UNIT}) from {source}, rows fx..tz:")
    lines.append("    " + "".join(f"{g:>13}" for g in GAUGES))
    lines.extend(f"  {axis}  " + " ".join(f"{v:>12.5e}" for v in cal.matrix[k]) for k, axis in enumerate(AXES))
    lines.extend(wrapped("maximum loads: " + ", ".join(f"{axis} {v:.6g} {unit}" for axis, v, unit
                                                       in zip(AXES, cal.max_load, AXIS_UNITS))))
    t = cal.transform
    lines.append(f"basic transform: Dx {t.dx:g}, Dy {t.dy:g}, Dz {t.dz:g} {cal.dist_units}; Rx 0, Ry 0, Rz 0")
    return lines


def _verdict(cal: AtiCalibration) -> tuple[bool, str]:
    consistency = cal.consistency()
    if consistency is None:
        return True, ("PASS: CalFileVersion 1.0: the matrix is the Axis rows / scale moved by the basic transform "
                      "(no UserAxis rows to check it against)")
    unit = cal.torque_units if consistency.entry.startswith("T") else cal.force_units
    entry = consistency.entry.lower()
    if consistency.agrees:
        return True, (f"PASS: the UserAxis rows agree with the Axis rows / scale moved by the basic transform, within "
                      f"the rounding of their printed digits (closest to it: {entry}, {consistency.ratio:.2f} of it)")
    return False, (f"FAIL: the UserAxis rows disagree with the Axis rows: {entry} is {consistency.user_value:.5f} "
                   f"{unit}/V in UserAxis but {consistency.axis_value:.5f} from Axis / scale moved by the basic "
                   f"transform, {consistency.ratio:.3g} times the rounding of their digits: the file was edited or "
                   "damaged; ask ATI for the calibration file of this serial")


def show_ati(cal: AtiCalibration, as_json: bool = False) -> Outcome:
    """Describe a .cal file; exit 1 when its UserAxis and Axis rows disagree."""
    passed, verdict = _verdict(cal)
    code = 0 if passed else 1
    if as_json:
        document = {**cal.summary(), "checks": {"consistency": {"pass": passed}}, "pass": passed}
        return Outcome(exit_code=code, lines=(dumps_json(document).rstrip("\n"),))
    lines = _header(cal, cal.source or "") + _matrix_lines(cal) + wrapped(verdict)
    return Outcome(exit_code=code, lines=tuple(lines))


def _not_comparable(a, b, path_a: Path, path_b: Path) -> InputFileError:
    ati, other = (path_a, path_b) if a.kind == "ati" else (path_b, path_a)
    return InputFileError(
        f"{shown(ati.name)} is an ATI .cal (N and N m per gauge volt), {shown(other.name)} an iCub firmware file "
        "(per ADC count): their matrices are not comparable; compare two .cal files (e.g. the sensor's and one "
        "calib wrote) or two firmware files")


def compare_ati(a, b, path_a: Path, path_b: Path, as_json: bool = False) -> Outcome:
    """Compare two .cal files in SI (exit 0 equal within their rounding, 1 different)."""
    if a.kind != b.kind:
        raise _not_comparable(a, b, path_a, path_b)
    differences, relative = ati_differences(a, b)
    units = [f"{what} units differ (A {ua}, B {ub}): compared in SI" for what, ua, ub in
             (("force", a.force_units, b.force_units), ("torque", a.torque_units, b.torque_units),
              ("distance", a.dist_units, b.dist_units)) if ua != ub]
    code = 0 if not differences else 1
    if as_json:
        document = {"a": path_a.name, "b": path_b.name, "equal": not differences,
                    "differences": [d.summary() for d in differences],
                    "matrix_relative_change": dict(zip(AXES, relative.tolist())), "notes": units}
        return Outcome(exit_code=code, lines=(dumps_json(document).rstrip("\n"),))
    lines = [f"A = {shown(path_a, 200)}", f"B = {shown(path_b, 200)}"] + [f"note: {u}" for u in units]
    if not differences:
        lines.extend(wrapped("EQUAL: every matrix entry within the rounding of the two files' digits, and every "
                             "maximum load, the basic transform and the sensor's identity match"))
        return Outcome(exit_code=0, lines=tuple(lines))
    lines.append(f"DIFFERENT: {len(differences)} entries differ (matrix entries in {MATRIX_UNIT}):")
    lines.extend(f"  {d.text()}" for d in differences)
    rows = {d.entry.split("/")[0] for d in differences if "/" in d.entry}
    changed = [(axis, v) for axis, v in zip(AXES, relative) if axis in rows]
    if changed:
        lines.extend(wrapped("matrix change per row (largest |M_B - M_A| / largest |M_A| of the row): "
                             + ", ".join(f"{axis} {100 * v:.3g} %" for axis, v in changed)))
    return Outcome(exit_code=code, lines=tuple(lines))


# --------------------------------------------------------------------------------------
# ft-insitu: a .cal file as the prior of a log of gauge voltages, and the .cal it writes


def insitu_prior(path: Path):
    """The prior of a fit of gauge voltages g0..g5 (V): the .cal file's user matrix (N and
    N m per V) and offset zero (the file has no bias: ATI's software removes the
    unloaded voltages before multiplying), with the file as read (its identity and rows
    are what the written .cal keeps)."""
    from ..ati import calibration_matrix_si, read_cal
    from ..insitu import Prior

    if Path(path).suffix.lower() != ".cal":
        raise InputFileError(f"--prior {shown(path, 200)}: gauge voltages (g0..g5) are calibrated by an ATI "
                             "calibration file; --prior must be the sensor's .cal file")
    cal = read_cal(Path(path))
    consistency = cal.consistency()
    if consistency is not None and not consistency.agrees:
        raise InputFileError(f"--prior {shown(path, 200)}: its UserAxis rows disagree with its Axis rows "
                             f"({consistency.entry.lower()}; see calib firmware show): the file was edited or damaged")
    return Prior(calibration_matrix_si(cal), np.zeros(6), None,
                 f"{shown(cal.source)} (ATI serial {shown(cal.serial)}); offset zero (a .cal file has no bias)"), cal


def insitu_cal_files(run, withhold: str | None, failed: list[str]) -> tuple[dict, list[str]]:
    """The new calibration as a .cal file of the prior's version, named after the serial
    as ATI names its files (<serial>.cal): the UserAxis rows updated (a 1.1 file's Axis
    rows recomputed so that the two agree; a 1.0 file's Axis rows) and a comment saying
    what calib did. Withheld when a check failed, unless --write-firmware-on-fail."""
    from .. import __version__
    from ..ati import format_cal, parse_cal, with_matrix

    name = f"{_file_stem(run.firmware.serial)}.cal"
    if withhold:
        return {}, [f"{name} not written: {withhold}"]
    note = (f"calib {__version__} ft-insitu: in-situ calibration of {run.sensor}, prior {run.firmware.source}; "
            "the bias (the unloaded gauge voltages) is removed at run time, as for ATI's file")
    if failed:
        note += f"; WRITTEN DESPITE FAILED CHECKS (option write-firmware-on-fail): {'; '.join(failed)}"
    text = format_cal(with_matrix(run.firmware, run.fit.betas["new"][:6].T), note)
    written = parse_cal(text, Path(name))  # what a consumer will read: the checks of firmware show must pass
    check = written.consistency()
    if check is not None and not check.agrees:
        raise RuntimeError(f"the written {name} fails its own UserAxis/Axis check ({check.entry})")
    return {name: (text, "\r\n")}, []


def _file_stem(serial: str) -> str:
    """The serial as a file name (letters, digits, '-', '_'; else 'calibration')."""
    import re

    return serial if re.fullmatch(r"[A-Za-z0-9_-]{1,64}", serial or "") else "calibration"
