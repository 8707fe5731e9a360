"""`calib ft-insitu` and `calib simulate insitu`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import AXES, AXIS_UNITS, CHANNELS, __version__
from ..checks import Check, exit_code
from ..errors import DataError, InputFileError, OptionError
from ..firmware import board_source, firmware_files, format_matrix_txt, quantize, read_firmware_file, resolve_serial
from ..ft import ADC_MAX, ADC_MIN
from ..io import (
    prepare_output_dir,
    describe_input,
    numeric_columns,
    read_table,
    read_yaml,
    row_label,
    write_json_atomic,
    write_text_atomic,
)
from .check_joints import _arm, _postures_rad
from . import Outcome

SCHEMA = "calib.ft-insitu/1"
MODELS = ("prior", "prior_offset", "new")
MODEL_TITLES = {"prior": "prior as given", "prior_offset": "prior, offset re-estimated", "new": "new fit"}
NO_PAYLOAD = "none"


@dataclass(frozen=True)
class InsituOptions:
    temperature: bool = False
    lam: float | None = None
    lambda_sweep: bool = False
    holdout: float = 0.2
    evaluate_only: bool = False
    tolerance_n: float = 1.0
    tolerance_nm: float = 0.1
    t0_c: float = 20.0
    allow_saturated: bool = False
    noise_correction: bool = True


def read_payloads(path: Path | None, load) -> dict[str, list]:
    """Payload file: label -> {mass_kg, frame, com_m}; returns label -> point masses."""
    payloads: dict[str, list] = {NO_PAYLOAD: []}
    if path is None:
        return payloads
    document = read_yaml(Path(path), "payloads")
    if not isinstance(document, dict) or not document:
        raise InputFileError(f"payloads file {path}: expected a mapping label -> {{mass_kg, frame, com_m}}")
    for label, spec in document.items():
        label = str(label).strip()
        if not isinstance(spec, dict):
            raise InputFileError(f"payloads file {path}, payload {label}: expected mass_kg, frame and com_m")
        mass = spec.get("mass_kg")
        if isinstance(mass, bool) or not isinstance(mass, (int, float)) or not mass > 0:
            raise InputFileError(f"payloads file {path}, payload {label}: 'mass_kg' must be a positive number")
        frame = spec.get("frame")
        if not isinstance(frame, str):
            raise InputFileError(f"payloads file {path}, payload {label}: 'frame' must name a URDF frame")
        com = spec.get("com_m", [0.0, 0.0, 0.0])
        try:
            com = np.asarray(com, dtype=float)
        except (TypeError, ValueError):
            com = np.array([])
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise InputFileError(f"payloads file {path}, payload {label}: 'com_m' must be three numbers (m)")
        try:
            payloads[label] = [load.point_mass_in_frame(frame, float(mass), com)]
        except InputFileError as exc:
            raise InputFileError(f"payloads file {path}, payload {label}: {exc}") from None
    return payloads


@dataclass
class InsituLog:
    q_rad: np.ndarray
    counts: np.ndarray
    temperature_c: np.ndarray | None
    payload: np.ndarray
    time_s: np.ndarray | None


def read_log(path: Path, arm, payloads: dict[str, list], options: InsituOptions) -> InsituLog:
    required = [f"q_{j}" for j in arm.joints[:4]] + list(CHANNELS)
    if options.temperature:
        required.append("temperature_c")
    frame = read_table(path, "log", required, text_columns=["payload"])
    _, q_rad = _postures_rad(frame, path, "log", arm)
    counts = numeric_columns(frame, path, "log", CHANNELS)
    outside = (counts < ADC_MIN) | (counts > ADC_MAX)
    if outside.any():
        row, col = (int(v[0]) for v in np.nonzero(outside))
        raise InputFileError(f"log file {path}, {row_label(path, row)}, column {CHANNELS[col]}: {counts[row, col]:g} "
                             "is not a signed 16-bit ADC count")
    if not options.allow_saturated:
        rails = (counts <= ADC_MIN) | (counts >= ADC_MAX)
        if rails.any():
            rows, cols = np.nonzero(rails)
            listed = ", ".join(f"{row_label(path, int(r))} {CHANNELS[c]}" for r, c in zip(rows[:4], cols[:4]))
            more = f" and {len(rows) - 4} more" if len(rows) > 4 else ""
            raise DataError(f"log file {path}: saturated samples at {ADC_MIN} or {ADC_MAX}: {listed}{more}; "
                            "pass --allow-saturated to use them anyway")
    temperature = numeric_columns(frame, path, "log", ["temperature_c"])[:, 0] if options.temperature else None
    time_s = numeric_columns(frame, path, "log", ["time_s"])[:, 0] if "time_s" in frame.columns else None
    if "payload" in frame.columns:
        labels = frame["payload"].astype(str).to_numpy()
        unknown = np.flatnonzero(~np.isin(labels, list(payloads)))
        if unknown.size:
            row = int(unknown[0])
            known = ", ".join(sorted(payloads))
            raise InputFileError(f"log file {path}, {row_label(path, row)}, column payload: unknown payload "
                                 f"'{labels[row]}'; define it in --payloads (known: {known})")
    else:
        labels = np.full(len(frame), NO_PAYLOAD, dtype=object)
    return InsituLog(q_rad=q_rad, counts=counts, temperature_c=temperature, payload=labels, time_s=time_s)


def _per_axis(values) -> dict[str, float]:
    return {axis: float(v) for axis, v in zip(AXES, values)}


def run_ft_insitu(
    log_path: Path,
    prior_path: Path,
    *,
    model: str | None = None,
    urdf: Path | None = None,
    side: str = "right",
    gravity: str | None = None,
    payloads_path: Path | None = None,
    options: InsituOptions = InsituOptions(),
    serial: str | None = None,
    registers_path: Path | None = None,
    out_dir: Path = Path("reports/ft-insitu"),
    write_report: bool = True,
    write_firmware_on_fail: bool = False,
) -> Outcome:
    """Calibrate (or, with evaluate_only, validate) the mounted arm FT sensor from a log."""
    from .. import insitu
    from ..dynamics import sensor_load

    log_path, prior_path, out_dir = Path(log_path), Path(prior_path), Path(out_dir)
    if not 0.0 <= options.holdout <= 0.9:
        raise OptionError("--holdout must be between 0 and 0.9 (the held-out fraction of each recording)")
    if options.lam is not None and (not np.isfinite(options.lam) or options.lam < 0):
        raise OptionError("--lambda must be zero or positive")
    if options.lam is not None and options.lambda_sweep:
        raise OptionError("give --lambda or --lambda-sweep, not both")
    if options.lambda_sweep and options.holdout == 0:
        raise OptionError("--lambda-sweep chooses lambda on the held-out part: --holdout must be above 0")
    if not (options.tolerance_n > 0 and options.tolerance_nm > 0):
        raise OptionError("--tolerance-n and --tolerance-nm must be positive")
    inputs_paths = [log_path, prior_path] + [Path(p) for p in (payloads_path, registers_path) if p]
    prepare_output_dir(out_dir, inputs_paths, ["result.json", "report.html"])
    prior = read_firmware_file(prior_path)
    board = board_source(prior, registers_path)
    file_serial = resolve_serial(serial, board)
    prepare_output_dir(out_dir, inputs_paths, [f"matrix_{file_serial}.txt", f"calibrationData{file_serial}.dat"])

    prior_offset = np.zeros(6) if prior.tare is None else prior.tare.astype(float)
    arm = _arm(model, urdf, side, gravity)
    load = sensor_load(arm)
    payloads = read_payloads(payloads_path, load)
    log = read_log(log_path, arm, payloads, options)
    n = len(log.counts)

    row_masses = [payloads[label] for label in log.payload]
    expected = load.expected_wrench(log.q_rad, row_masses)
    held, recording = insitu.holdout_mask(log.payload, log.time_s, options.holdout)
    train = ~held
    insitu.check_rows(int(train.sum()), options.temperature)
    scale = insitu.column_scale(log.counts, log.temperature_c, options.t0_c)
    eq_train = insitu.accumulate(log.counts, log.temperature_c, options.t0_c, expected, train, scale)
    eq_held = insitu.accumulate(log.counts, log.temperature_c, options.t0_c, expected, held, scale)
    eq_eval = eq_held if held.any() else eq_train
    p = len(scale)
    noise = insitu.noise_counts(log.counts, recording)
    noise_var = noise**2 if options.noise_correction else None

    betas = {"prior": insitu.prior_coefficients(prior.matrix, prior_offset, p)}
    betas["prior_offset"] = insitu.solve(eq_train, prior.matrix, 0.0, offset_only=True)
    lambda_curve = []
    lam = None
    if not options.evaluate_only:
        baseline = eq_eval.sse(betas["prior_offset"])
        if options.lam is not None:
            lam = options.lam
        elif held.any():  # choose lambda on the held-out part (also without --lambda-sweep)
            reference = eq_train.n * float(np.mean(scale[:6] ** 2))
            grid = [0.0] + list(reference * np.logspace(-8, 2, 21))
            for candidate in grid:
                beta = insitu.solve(eq_train, prior.matrix, candidate, noise_var_counts=noise_var)
                score = float(np.mean(eq_held.sse(beta) / np.maximum(baseline, 1e-300)))
                lambda_curve.append((candidate, score))
            lam = min(lambda_curve, key=lambda item: item[1])[0]
        else:
            lam = 0.0
        try:
            betas["new"] = insitu.solve(eq_train, prior.matrix, lam, noise_var_counts=noise_var)
        except np.linalg.LinAlgError:
            raise DataError("the log does not determine the matrix and lambda = 0 leaves it singular; "
                            "pass --lambda > 0 or --lambda-sweep so that the prior fills the gaps") from None
    rms = {name: eq_eval.rms(beta) for name, beta in betas.items()}
    excitation = insitu.excitation(expected[train])

    judged = "new" if not options.evaluate_only else "prior_offset"
    limits = np.array([options.tolerance_n] * 3 + [options.tolerance_nm] * 3)
    where = "held-out rows" if held.any() else "all rows"
    checks = [Check(f"{MODEL_TITLES[judged]} RMS {axis} ({where})", float(rms[judged][k]), float(limits[k]),
                    AXIS_UNITS[k], bool(rms[judged][k] <= limits[k]),
                    f"prior {rms['prior'][k]:.4g}, prior with offset {rms['prior_offset'][k]:.4g}")
              for k, axis in enumerate(AXES)]
    code = exit_code(checks)

    new = betas.get("new")
    result_matrix = new[:6].T if new is not None else prior.matrix
    result_offset = insitu.offset_counts(new if new is not None else betas["prior_offset"])
    temperature_coefficients = (new[7].tolist() if (new is not None and options.temperature) else None)
    std = None
    if new is not None:
        std = insitu.coefficient_std(eq_train, new, lam or 0.0, noise_var)
    firmware = quantize(result_matrix, serial=file_serial) if new is not None else None
    identifiability = ("the log excites every wrench direction" if excitation.identifiable else
                       "the log barely excites " + "; ".join(excitation.weak_wrench_directions)
                       + (f": those parts of the matrix lean on the prior (lambda = {lam:.3g})" if lam else
                          ": with lambda = 0 they are poorly determined; consider --lambda-sweep or added payloads"))
    inputs = [describe_input(path) for path in inputs_paths]
    parameters = {
        "model": arm.label, "side": side, "gravity_m_per_s2": ",".join(f"{g:g}" for g in arm.gravity_m_per_s2),
        "sensor_frame": load.sensor_frame, "distal_mass_kg": load.total_mass_kg, "temperature": options.temperature,
        "t0_c": options.t0_c if options.temperature else None, "holdout": options.holdout,
        "evaluate_only": options.evaluate_only, "lambda": lam, "lambda_choice": (
            "given" if options.lam is not None else ("held-out sweep" if lambda_curve else "none (no held-out rows)")),
        "tolerance_n": options.tolerance_n, "tolerance_nm": options.tolerance_nm, "serial": file_serial,
        "noise_correction": options.noise_correction,
        "prior_offset": "tare of the prior file" if prior.tare is not None else "zero (the prior file has none)",
        "sign_convention": "reading = weight of the distal subtree on the sensor, sensor frame, about its origin "
                           "(URDF child_to_parent)",
    }
    document = {
        "schema": SCHEMA, "version": __version__, "inputs": [i.summary() for i in inputs], "parameters": parameters,
        "pass": code == 0, "n_rows": n, "n_train": int(train.sum()), "n_holdout": int(held.sum()),
        "n_recordings": int(recording.max() + 1) if n else 0,
        "matrix": result_matrix.tolist(),
        "matrix_std_error": None if std is None else std[:6].T.tolist(),
        "offset": result_offset.tolist(),
        "temperature_coefficients": temperature_coefficients,
        "lambda": lam,
        "lambda_curve": [{"lambda": a, "score": b} for a, b in lambda_curve] or None,
        "holdout_rms": {name: _per_axis(values) for name, values in rms.items()},
        "noise_counts": noise.tolist(),
        "singular_values": excitation.singular_values_n.tolist(),
        "excitation_lever_m": excitation.lever_m,
        "weak_directions": list(excitation.weak_wrench_directions),
        "identifiable": excitation.identifiable,
        "full_scale": None if firmware is None else firmware.full_scale.tolist(),
        "q15": None if firmware is None else firmware.q.tolist(),
        "checks": [c.summary() for c in checks],
    }
    written = firmware_files(firmware, file_serial, board,
                             None if code == 0 or write_firmware_on_fail else
                             "a validation check failed (pass --write-firmware-on-fail to write them anyway)"
                             ) if firmware is not None else None
    document["firmware_files"] = written.names() if written else []
    document["firmware_withheld"] = list(written.withheld) if written else []
    for name, (text, newline) in (written.files.items() if written else ()):
        write_text_atomic(out_dir / name, text, newline=newline)
    write_json_atomic(out_dir / "result.json", document)
    report = None
    if write_report:
        from ..report import insitu_report

        predictions = {name: _predict(log, beta, options.t0_c) for name, beta in betas.items()}
        report = insitu_report(expected, predictions, held, log.payload, log.time_s, lambda_curve, lam, checks,
                               inputs, parameters, identifiability, rms, out_dir, code == 0)
    lines = [f"{n} rows ({int(held.sum())} held out, {document['n_recordings']} recordings), distal mass "
             f"{load.total_mass_kg:.4g} kg, {arm.label} {side} arm" + (f", lambda {lam:.4g}" if lam is not None else ""),
             f"RMS on the {where}: " + " ".join(f"{a:>9}" for a in AXES)]
    for name in betas:
        lines.append(f"  {MODEL_TITLES[name]:<27}" + " ".join(f"{v:>9.4g}" for v in rms[name]))
    lines.append(identifiability)
    lines.append("PASS: every component within tolerance" if code == 0 else
                 "FAIL: " + "; ".join(f"{c.name} = {c.value:.4g} {c.unit} (limit {c.limit:g})" for c in checks if not c.passed))
    lines.extend(f"note: {text}" for text in (written.withheld if written else ()))
    lines.append(f"wrote {out_dir / 'result.json'}" + "".join(f", {out_dir / name}" for name in document["firmware_files"])
                 + (f", {report}" if report else ""))
    title = "FT sensor in situ" + (" (evaluation)" if options.evaluate_only else "")
    return Outcome(exit_code=code, lines=tuple(lines), out_dir=out_dir, report=report, title=title,
                   summary=f"{n} rows; held-out RMS force/torque, {MODEL_TITLES[judged]}: "
                           f"{max(rms[judged][:3]):.3g} N / {max(rms[judged][3:]):.3g} N m")


def _predict(log: InsituLog, beta: np.ndarray, t0_c: float) -> np.ndarray:
    from ..insitu import regressor

    temperature = log.temperature_c if beta.shape[0] == 8 else None
    x = regressor(log.counts, temperature, t0_c)
    return x @ beta[: x.shape[1]]


def run_simulate_insitu(out_dir: Path, *, seed: int = 0, rows: int = 20000, model: str | None = None,
                        side: str = "right") -> Outcome:
    from ..synth import simulate_insitu_log

    if rows < 100:
        raise OptionError("--rows must be at least 100")
    out_dir = Path(out_dir)
    frame, payload_text, prior, truth = simulate_insitu_log(seed=seed, rows=rows, model_name=model, side=side)
    write_text_atomic(out_dir / "log.csv", frame.to_csv(index=False, lineterminator="\n"))
    write_text_atomic(out_dir / "payloads.yaml", payload_text)
    write_text_atomic(out_dir / "matrix_PRIOR.txt", format_matrix_txt(prior), newline="\r\n")
    write_json_atomic(out_dir / "truth.json", {"schema": "calib.simulate-insitu/1", "version": __version__, **truth})
    return Outcome(exit_code=0, lines=(f"wrote {out_dir / 'log.csv'} ({len(frame)} rows), payloads.yaml, "
                                       "matrix_PRIOR.txt, truth.json",), out_dir=out_dir)
