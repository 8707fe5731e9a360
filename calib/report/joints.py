"""The check-joints report: measured against model torque per joint."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np

from .figures import LOO_COLOR, RESIDUAL_COLOR, FigureRef, draw_figures, _literal, _new_figure, _safe_filename, save_figure
from .page import ReportDoc, Table, render_report


def plus_term(value: float, spec: str = ".3g") -> str:
    """`value` as the added term of a sum: "+ 0.05", "- 0.0515" (never "+ -0.0515")."""
    return f"{'-' if value < 0 else '+'} {abs(value):{spec}}"


def joint_figure(result, out_dir: Path) -> FigureRef:
    """Measured and expected torque against the joint angle, error below (thesis figure 5.8)."""
    figure = _new_figure(8, 6.5, left=0.12, top=0.86, bottom=0.1, hspace=0.1)
    top, bottom = figure.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    order = np.argsort(result.angle_deg, kind="stable")
    angle = result.angle_deg
    if result.direction is not None:
        for sign, marker, label in ((1, "^", "moving +"), (-1, "v", "moving -")):
            rows = result.direction == sign
            top.plot(angle[rows], result.measured_nm[rows], marker, color=RESIDUAL_COLOR, mfc="none" if sign < 0 else None,
                     markersize=5, label=f"measured ({label})")
            bottom.plot(angle[rows], result.error_nm[rows], marker, color=RESIDUAL_COLOR, markersize=4,
                        mfc="none" if sign < 0 else None)
    else:
        top.plot(angle, result.measured_nm, "o", color=RESIDUAL_COLOR, markersize=4, label="measured")
        bottom.plot(angle, result.error_nm, "o", color=RESIDUAL_COLOR, markersize=4)
    top.plot(angle[order], result.expected_nm[order], "-", color=LOO_COLOR, label="model gravity torque")
    corrected = result.gain * result.expected_nm[order] + result.offset_nm
    top.plot(angle[order], corrected, ":", color="black", linewidth=1.0,
             label=f"model x {result.gain:.4g} {plus_term(result.offset_nm)} N m (fitted gain, offset)")
    top.set_ylabel("torque [N m]")
    top.legend(fontsize=7, loc="best", framealpha=0.8)
    top.set_title(f"RMS error {result.rms_error_nm:.3g} N m (limit {result.tolerance_nm:g} N m; shaded below: +-RMS)\n"
                  f"gain {result.gain:.4g} +- {result.gain_std:.2g} (limit 1 +- {result.max_gain_error_pct:g} %), "
                  f"offset {result.offset_nm:.3g} N m", fontsize=9)
    bottom.axhline(0, color="black", linewidth=0.5)
    # The limit is on the RMS of these errors, not on each point: show the RMS itself.
    bottom.axhspan(-result.rms_error_nm, result.rms_error_nm, color=RESIDUAL_COLOR if not result.rms_passed else LOO_COLOR,
                   alpha=0.12, linewidth=0)
    bottom.set_xlabel(f"{_literal(result.name)} angle [deg]")
    bottom.set_ylabel("measured - model [N m]")
    figure.suptitle(f"{_literal(result.name)}: sensor against the model, {result.verdict()}", fontsize=11)
    return save_figure(
        figure, out_dir, f"joint_{_safe_filename(result.name)}.png", f"{result.name}",
        "Top: the sensor's reading and the gravity torque the model predicts at each static posture (as the "
        "thesis's figure 5.8), and the model corrected by the fitted gain and offset (dotted). Bottom: their "
        "difference; the shaded band is +-the RMS error, which the pass limit judges (an RMS limit, not a bound "
        "on every point). A constant gap is an "
        "offset, a gap growing with the torque a gain error; up (filled) and down (open) readings apart by a band "
        "is stiction; a smooth residual shaped like the torque itself points at the model (an unmodelled mass).",
    )


def joints_report(results, checks, inputs, parameters, out_dir: Path, passed: bool,
                  held_postures: dict[str, dict[str, tuple[float, float]]] | None = None) -> Path:
    figures = draw_figures([partial(joint_figure, result, out_dir) for result in results])
    rows = [[r.name, r.n, r.rms_error_nm, r.max_abs_error_nm, r.r2, r.gain, r.gain_std, r.offset_nm, r.offset_std_nm,
             r.rms_after_correction_nm, r.hysteresis_nm, r.gain_excess_std_errors,
             "pass" if r.passed else "FAIL: " + ", ".join(name for name, ok in (("RMS", r.rms_passed), ("gain", r.gain_passed))
                                                       if not ok)] for r in results]
    tables = [Table("Joints", ["joint", "samples", "RMS error [N m]", "max |error| [N m]", "R²", "gain", "gain std",
                               "offset [N m]", "offset std [N m]", "RMS after gain/offset [N m]", "hysteresis [N m]",
                               "gain error beyond its limit [std errors]", "verdict"], rows,
                    "Error = measured - model. Gain and offset: least squares of measured = gain x model + offset "
                    "(+ half the hysteresis band x direction, for a sweep both ways: the band is not scatter), standard "
                    "errors from the scatter left. Hysteresis: mean (moving +) - (moving -) reading at "
                    "postures reached both ways, a stiction estimate. Gain error beyond its limit: (|gain - 1| - limit) / "
                    "std(gain); above 1 a failing gain is wrong by more than its own uncertainty, negative within the "
                    "limit. Shoulder yaw is read by the FT sensor's tau_z.")]
    if held_postures:
        columns = list(next(iter(held_postures.values())))
        tables.append(Table(
            "Posture of the other joints during each sweep", ["swept joint", *[f"{j} [deg]" for j in columns]],
            [[joint, *["swept" if other == joint else (f"{lo:.4g}" if abs(hi - lo) < 1e-9 else f"{lo:.4g} .. {hi:.4g}")
                       for other, (lo, hi) in values.items()]]
             for joint, values in held_postures.items()],
            "The range of every other joint's angle over the swept joint's rows (one value: held still). The "
            "gravity torque of a joint depends on the posture of the joints beyond it."))
    doc = ReportDoc(
        title="Joint torque sensors against gravity", command="calib check-joints", passed=passed, inputs=inputs,
        parameters=parameters, checks=checks, tables=tables, figures=figures,
        notes=["Expected torques: the generalized gravity G(q) of the arm model (Pinocchio, fixed base, other joints at 0)."],
        outputs=["result.json", *[f.filename for f in figures], "report.html"],
    )
    return render_report(doc, out_dir)
