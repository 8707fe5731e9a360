"""Synthetic data with known ground truth, for tests, benchmarks and the demo.

Every generator is seeded (numpy's PCG64 through ``default_rng(seed)``), so the same
arguments give the same files byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from .ft import ADC_MAX, ADC_MIN

if TYPE_CHECKING:
    import pandas as pd

# Three-spoke FT sensor (iCub style): gauges ch1, ch2, ch5 sense in-plane bending of the
# spokes at 0, 120 and 240 degrees (fx, fy, tz); ch0, ch3, ch4 sense out-of-plane
# bending (fz, tx, ty). Gains chosen to match the magnitudes of real iCub matrices
# (about 0.02 N and 0.0002-0.0003 N m per count).
_IN_PLANE_CHANNELS = (1, 2, 5)
_OUT_OF_PLANE_CHANNELS = (0, 3, 4)
_SPOKE_ANGLES_RAD = np.deg2rad([0.0, 120.0, 240.0])


def three_spoke_matrix(
    in_plane_n_per_count: float = 0.0245,
    axial_n_per_count: float = 0.0190,
    bending_nm_per_count: float = 0.00031,
    twist_nm_per_count: float = 0.00021,
    gauge_height_m: float = 0.0085,
    coupling: float = 0.03,
    seed: int = 192,
) -> np.ndarray:
    """Calibration matrix C (N or N m per count) of an idealised three-spoke sensor.

    The structure follows the real iCub matrices: fy = k cos(theta_s) and fx = k sin(theta_s)
    on the in-plane channels, fz equal on the out-of-plane ones, tx = -k' sin, ty = -k' cos
    on those, tz equal on the in-plane ones, torques picking up the in-plane forces
    through the gauges' height above the frame origin; plus a seeded relative cross
    coupling of about `coupling` of each row's scale (machining and gauge placement).
    """
    matrix = np.zeros((6, 6))
    for s, ch in enumerate(_IN_PLANE_CHANNELS):
        matrix[0, ch] = in_plane_n_per_count * 2 / 3 * np.sin(_SPOKE_ANGLES_RAD[s]) * np.sqrt(3)
        matrix[1, ch] = in_plane_n_per_count * np.cos(_SPOKE_ANGLES_RAD[s])
        matrix[5, ch] = twist_nm_per_count
    for s, ch in enumerate(_OUT_OF_PLANE_CHANNELS):
        matrix[2, ch] = axial_n_per_count
        matrix[3, ch] = -bending_nm_per_count * 2 / 3 * np.sin(_SPOKE_ANGLES_RAD[s]) * np.sqrt(3)
        matrix[4, ch] = -bending_nm_per_count * np.cos(_SPOKE_ANGLES_RAD[s])
    # moments of the in-plane forces about the origin (signs as in the real iCub files)
    matrix[3] += gauge_height_m * matrix[1]
    matrix[4] -= gauge_height_m * matrix[0]
    rng = np.random.default_rng(seed)
    row_scale = np.abs(matrix).max(axis=1, keepdims=True)
    return matrix + coupling * row_scale * rng.standard_normal((6, 6)) / 3


DEFAULT_OFFSET_COUNTS = np.array([1210.0, -845.0, 330.0, -1520.0, 615.0, 905.0])


@dataclass(frozen=True)
class SyntheticFT:
    """Raw samples generated from a known matrix and offset."""

    cases: np.ndarray  # (samples,) case label per sample, 'tare' for the unloaded rows
    counts: np.ndarray  # (samples, 6) int64
    true_matrix: np.ndarray
    true_offset_counts: np.ndarray
    noise_lsb: float
    samples_per_case: int


def simulate_ft_samples(
    cases: tuple[str, ...],
    loads: np.ndarray,
    *,
    matrix: np.ndarray | None = None,
    offset_counts: np.ndarray | None = None,
    samples_per_case: int = 1000,
    noise_lsb: float = 4.0,
    seed: int = 0,
) -> SyntheticFT:
    """Samples = C^-1 f + offset + N(0, noise_lsb^2), rounded and clipped to 16 bits.

    A tare block (zero load) of the same length comes first, as in the iCub procedure.
    """
    matrix = three_spoke_matrix() if matrix is None else np.asarray(matrix, dtype=float)
    offset = DEFAULT_OFFSET_COUNTS if offset_counts is None else np.asarray(offset_counts, dtype=float)
    rng = np.random.default_rng(seed)
    wrench = np.vstack([np.zeros((1, 6)), np.asarray(loads, dtype=float)])
    labels = np.array(["tare", *cases], dtype=object)
    ideal = np.linalg.solve(matrix, wrench.T).T + offset  # (cases + 1, 6)
    samples = np.repeat(ideal, samples_per_case, axis=0)
    samples += noise_lsb * rng.standard_normal(samples.shape)
    counts = np.clip(np.rint(samples), ADC_MIN, ADC_MAX).astype(np.int64)
    return SyntheticFT(
        cases=np.repeat(labels, samples_per_case),
        counts=counts,
        true_matrix=matrix,
        true_offset_counts=offset,
        noise_lsb=noise_lsb,
        samples_per_case=samples_per_case,
    )


CROSS_MASS_KG = 1.8  # the calibration cross itself, loading the sensor in every mounting
CROSS_COM_M = (0.0, 0.0, 0.025)
WORKBENCH_STEP = 8  # strain2: 13-bit conversions shifted left by 3


@dataclass(frozen=True)
class SyntheticArchive:
    """A workbench acquisition archive: file name -> (samples x 7) integers, and its truth."""

    files: dict[str, np.ndarray]
    true_matrix: np.ndarray
    true_offset_counts: np.ndarray  # signed counts, without the cross
    tare_wrench: dict[str, np.ndarray]  # the cross's own wrench in each mounting (N, N m)


def simulate_workbench_archive(
    truss,
    *,
    matrix: np.ndarray | None = None,
    offset_counts: np.ndarray | None = None,
    block_samples: int = 1000,
    noise_lsb: float = 4.0,
    seed: int = 0,
    cross_mass_kg: float = CROSS_MASS_KG,
) -> SyntheticArchive:
    """The 13-file archive (docs/formats.md, workbench archive) for a truss with a file/block layout.

    In each file the sensor is mounted so that gravity pulls along the (mean) direction
    of that file's hung weights, so the cross's own weight (`cross_mass_kg` at
    CROSS_COM_M) adds a different wrench in every file: block 0 (the tare) reads
    C^-1 f_cross + offset, block k reads C^-1 (f_case + f_cross) + offset, plus noise,
    quantised to multiples of 8 counts, as unsigned offset-binary 0..65535. Column 1 is
    a sample counter.
    """
    from .truss import hung_weight_wrench

    matrix = three_spoke_matrix() if matrix is None else np.asarray(matrix, dtype=float)
    offset = DEFAULT_OFFSET_COUNTS if offset_counts is None else np.asarray(offset_counts, dtype=float)
    rng = np.random.default_rng(seed)
    index = {case: k for k, case in enumerate(truss.cases)}
    files, tare_wrench = {}, {}
    counter = 0
    for name, cases in truss.files().items():
        rows = [index[c] for c in cases]
        direction = truss.wrench[rows, :3].sum(axis=0)
        direction = direction / np.linalg.norm(direction)
        cross = hung_weight_wrench(np.array([cross_mass_kg]), direction[None, :], np.array([CROSS_COM_M]),
                                   truss.g_m_per_s2)[0]
        wrench = np.vstack([cross, truss.wrench[rows] + cross])
        ideal = np.linalg.solve(matrix, wrench.T).T + offset
        samples = np.repeat(ideal, block_samples, axis=0) + noise_lsb * rng.standard_normal((len(wrench) * block_samples, 6))
        unsigned = np.clip(WORKBENCH_STEP * np.rint((samples + 32768) / WORKBENCH_STEP), 0, 65535 - 65535 % WORKBENCH_STEP)
        sample_counter = counter + np.arange(len(unsigned))
        counter += len(unsigned)
        files[name] = np.column_stack([sample_counter, unsigned]).astype(np.int64)
        tare_wrench[name] = cross
    return SyntheticArchive(files=files, true_matrix=matrix, true_offset_counts=offset, tare_wrench=tare_wrench)


def format_archive_file(values: np.ndarray) -> str:
    """One archive file's text: 7 space-separated integers per line."""
    return "\n".join(" ".join(str(int(v)) for v in row) for row in values) + "\n"


# --------------------------------------------------------------------------------------
# thermal sweeps (procedure 1)

THERMAL_SET_POINTS_C = (20.0, 30.0, 40.0, 50.0, 40.0, 30.0, 20.0)
THERMAL_CHANNELS = (
    *((f"joint_{joint}", "bridge") for joint in ("shoulder_pitch", "shoulder_roll", "elbow")),
    *(("ft", f"ch{k}") for k in range(6)),
)
INFEASIBLE_CHANNEL = ("ft", "ch4")
HYSTERETIC_GAUGE = ("joint_elbow", "bridge", "sg2")


def _gauge_resistance(t_c: float, leg_down: bool, r0: float, alpha: float, beta: float, extra_c: float,
                      t0: float) -> float:
    """R0 (1 + alpha dT + beta dT^2), reading `extra_c` degrees high on the down leg."""
    dt = t_c - t0
    return r0 * (1 + alpha * dt + beta * dt**2 + (alpha * extra_c if leg_down else 0.0))


def _gauge_pair(rng: np.random.Generator, infeasible: bool) -> dict[str, tuple[float, float]]:
    """(R0 [ohm], alpha [1/C]) of sg1 and sg2: the gauge with the larger slope is
    compensable (alpha ratio above the resistance ratio by 2-15 %), unless `infeasible`
    (ratio 1.02 against a resistance ratio of 1.05); a coin gives it its name."""
    alpha_ref = rng.uniform(0.005, 0.01)
    r_ref = 1000.0 * (1 + rng.normal(0, 0.02))
    if infeasible:
        r_big, alpha_big = r_ref * 1.05, alpha_ref * 1.02
    else:
        r_big = 1000.0 * (1 + rng.normal(0, 0.02))
        ratio = max(r_big / r_ref, r_ref / r_big)
        alpha_big = alpha_ref * ratio * (1 + rng.uniform(0.02, 0.15))
    gauges = {"sg1": (r_big, alpha_big), "sg2": (r_ref, alpha_ref)}
    if rng.uniform() < 0.5:  # which of the two names gets the larger slope
        gauges = {"sg1": (r_ref, alpha_ref), "sg2": (r_big, alpha_big)}
    return gauges


def _gauge_readings(gauge: tuple, tau: float, set_points_c, time_series: bool, step_s: float, sample_s: float,
                    noise_ohm: float, noise_rng: np.random.Generator) -> list[tuple]:
    """(set point [C], resistance [ohm], time [s] or None) of one gauge over the sweep:
    one noisy reading per step, or with `time_series` a sample every `sample_s` with a
    first-order approach (time constant `tau`) from the previous step's value."""
    peak = int(np.argmax(set_points_c))
    readings = []
    previous = _gauge_resistance(set_points_c[0], False, *gauge)
    for step, set_point in enumerate(set_points_c):
        down = step > peak
        target = _gauge_resistance(set_point, down, *gauge)
        if time_series:
            times = np.arange(0.0, step_s, sample_s)
            values = target + (previous - target) * np.exp(-times / tau)
            values = values + noise_ohm * noise_rng.standard_normal(len(times))
            readings.extend((set_point, value, step * step_s + time) for time, value in zip(times, values))
        else:
            readings.append((set_point, target + noise_ohm * noise_rng.standard_normal(), None))
        previous = target
    return readings


def simulate_thermal_sweep(
    seed: int = 0,
    time_series: bool = False,
    set_points_c: tuple[float, ...] = THERMAL_SET_POINTS_C,
    channels: tuple[tuple[str, str], ...] = THERMAL_CHANNELS,
    noise_ohm: float = 0.01,
    step_s: float = 3600.0,
    sample_s: float = 60.0,
    curvature_c: float = 0.02,
    hysteresis_c: float = 0.15,
    infeasible: tuple[str, str] | None = INFEASIBLE_CHANNEL,
    hysteretic: tuple[str, str, str] | None = HYSTERETIC_GAUGE,
) -> tuple[pd.DataFrame, dict]:
    """A climate-chamber sweep of half-bridge gauge pairs (thesis procedure), with truth.

    Per channel two semiconductor gauges sg1, sg2: R0 about 1 kOhm (+-2 %), alpha 0.5 to
    1 %/C. The gauge with the larger slope is made compensable (alpha ratio above the
    resistance ratio by 2-15 %), except `infeasible` (ratio 1.02 against a resistance
    ratio of 1.05). Every gauge has a small quadratic term (`curvature_c` at the ends of
    the range, in C); `hysteretic` reads `hysteresis_c` higher on the down leg. With
    `time_series` each step holds samples every `sample_s` approaching the set point with
    first-order lag (tau 6-10 min, so every one-hour step settles).
    """
    import pandas as pd

    rng = np.random.default_rng(seed)  # gauge parameters: the same with or without time series
    noise_rng = np.random.default_rng([seed, 1])
    t0 = set_points_c[0]
    span = max(abs(t - t0) for t in set_points_c)
    rows, truth_channels = [], []
    for sensor, channel in channels:
        truth_gauges = {}
        for name, (r0, alpha) in _gauge_pair(rng, (sensor, channel) == infeasible).items():
            beta = curvature_c * alpha / span**2 * rng.choice([-1.0, 1.0])  # quadratic coefficient, 1/C^2
            tau = rng.uniform(360.0, 600.0)
            extra_c = hysteresis_c if (sensor, channel, name) == hysteretic else 0.0
            truth_gauges[name] = {"r0_ohm": r0, "alpha_per_c": alpha, "beta_per_c2": beta, "tau_s": tau,
                                  "down_leg_offset_c": extra_c}
            readings = _gauge_readings((r0, alpha, beta, extra_c, t0), tau, set_points_c, time_series, step_s,
                                       sample_s, noise_ohm, noise_rng)
            rows.extend((sensor, channel, name, *reading) for reading in readings)
        truth_channels.append({"sensor": sensor, "channel": channel, "gauges": truth_gauges,
                               "feasible": (sensor, channel) != infeasible})
    columns = ["sensor", "channel", "gauge", "temperature_c", "resistance_ohm", "time_s"]
    frame = pd.DataFrame(rows, columns=columns)
    if not time_series:
        frame = frame.drop(columns=["time_s"])
    truth = {"seed": seed, "time_series": time_series, "set_points_c": list(set_points_c), "t0_c": t0,
             "noise_ohm": noise_ohm, "channels": truth_channels,
             "hysteretic_gauge": list(hysteretic) if hysteretic else None,
             "infeasible_channel": list(infeasible) if infeasible else None}
    return frame, truth


# --------------------------------------------------------------------------------------
# joint torque sweeps (procedure 3)

JOINT_PEAK_TORQUE_NM = {"shoulder_pitch": 40.5, "shoulder_roll": 18.1, "shoulder_yaw": 7.9, "elbow": 18.6}
# Where the other joints rest while one is swept: chosen so that gravity loads the swept
# joint over a wide range (iCubGenova04: about -3.6..-0.2, 0.2..3.7, -0.8..0.6, 0.1..1.1 N m).
NOMINAL_POSTURES_DEG = {
    "shoulder_pitch": {"shoulder_roll": 20.0, "shoulder_yaw": 0.0, "elbow": 45.0},
    "shoulder_roll": {"shoulder_pitch": 0.0, "shoulder_yaw": 0.0, "elbow": 45.0},
    "shoulder_yaw": {"shoulder_pitch": -80.0, "shoulder_roll": 20.0, "elbow": 45.0},
    "elbow": {"shoulder_pitch": -80.0, "shoulder_roll": 20.0, "shoulder_yaw": 0.0},
}
DEFAULT_JOINT_TRUTH = {
    # gain, offset N m, stiction band N m (full width), noise multiplier
    "shoulder_pitch": (1.02, 0.08, 0.10, 1.0),
    "shoulder_roll": (0.97, -0.05, 0.08, 1.0),
    "shoulder_yaw": (1.00, 0.03, 0.05, 3.0),  # read through the FT sensor's tau_z: noisier
    "elbow": (1.04, 0.12, 0.60, 1.0),  # Harmonic Drive and tendons: the largest stiction
}
FOREARM_PAYLOAD = (0.12, (0.0, 0.0, 0.07))  # kg, position in the elbow joint's frame (m)


def simulate_joint_sweeps(
    seed: int = 0,
    model_name: str | None = None,
    side: str = "right",
    step_deg: float = 5.0,
    truth: dict | None = None,
    payload: tuple[float, tuple[float, float, float]] | None = FOREARM_PAYLOAD,
    effective_bits: float = 13.0,
) -> tuple[pd.DataFrame, dict]:
    """Static sweeps of each main arm joint over its URDF range, both ways, with truth.

    The other joints rest at a nominal posture per swept joint. Readings = gain G(q) + offset +
    direction * band/2 + noise, with G from the model carrying an unmodelled `payload`
    on the forearm and noise of one LSB at `effective_bits` over +-peak torque (thesis
    table: 13 effective bits in practice).
    """
    import pandas as pd

    from .robot.model import load_robot

    truth = DEFAULT_JOINT_TRUTH if truth is None else truth
    rng = np.random.default_rng(seed)
    nominal = load_robot(model_name, side=side)
    payloads = [("elbow", payload[0], payload[1])] if payload else []
    loaded = load_robot(model_name, side=side, payloads=payloads)
    joints = nominal.joints
    rows = []
    for k, joint in enumerate(joints[:4]):
        lo, hi = np.rad2deg(nominal.lower_rad[k]), np.rad2deg(nominal.upper_rad[k])
        grid = np.arange(np.ceil(lo / step_deg) * step_deg, hi + 1e-9, step_deg)
        path = np.concatenate([grid, grid[::-1][1:]])
        direction = np.concatenate([np.ones(len(grid)), -np.ones(len(grid) - 1)])
        direction[0] = 1.0
        base = np.array([NOMINAL_POSTURES_DEG[joint].get(j, 0.0) for j in joints])
        base = np.clip(base, np.rad2deg(nominal.lower_rad), np.rad2deg(nominal.upper_rad))
        postures = np.tile(base, (len(path), 1))
        postures[:, k] = path
        gravity = loaded.gravity_torques(np.deg2rad(postures))[:, k]
        gain, offset, band, noise_scale = truth[joint]
        lsb = 2 * JOINT_PEAK_TORQUE_NM[joint] / 2**effective_bits
        reading = gain * gravity + offset + direction * band / 2 + noise_scale * lsb * rng.standard_normal(len(path))
        for p, d, tau in zip(postures, direction, reading):
            rows.append([joint, *p[:4], float(tau), int(d)])
    frame = pd.DataFrame(rows, columns=["joint", *[f"q_{j}" for j in joints[:4]], "tau_measured_nm", "direction"])
    document = {
        "seed": seed, "model": nominal.label, "side": side, "step_deg": step_deg,
        "joints": {j: {"gain": t[0], "offset_nm": t[1], "stiction_band_nm": t[2],
                       "noise_nm": t[3] * 2 * JOINT_PEAK_TORQUE_NM[j] / 2**effective_bits}
                   for j, t in truth.items()},
        "payload": None if not payload else {"joint": "elbow", "mass_kg": payload[0], "position_m": list(payload[1])},
        "nominal_postures_deg": NOMINAL_POSTURES_DEG,
    }
    return frame, document


# --------------------------------------------------------------------------------------
# in-situ logs of the mounted FT sensor

INSITU_PAYLOADS = {
    # label: (mass kg, link short name, COM offset in that link's frame m)
    "bottle": (0.5, "hand", (0.0, 0.0, -0.05)),
    "dumbbell": (1.0, "hand", (0.04, 0.0, 0.0)),
    "cuff": (0.8, "forearm", (0.0, 0.0, 0.06)),
}
INSITU_TEMPERATURE_COEFFICIENTS = (0.05, -0.03, 0.08, 0.002, -0.001, 0.0015)  # N/C and N m/C


def smooth_trajectory(rng: np.random.Generator, n: int, dt: float, lower: np.ndarray, upper: np.ndarray,
                      margin: float = 0.05) -> np.ndarray:
    """Joint angles (n x joints) from a sum of three random sines per joint, inside the limits."""
    t = np.arange(n) * dt
    span = upper - lower
    centre = (upper + lower) / 2
    q = np.empty((n, len(lower)))
    for j in range(len(lower)):
        frequency = rng.uniform(0.01, 0.1, 3)
        phase = rng.uniform(0, 2 * np.pi, 3)
        weight = rng.uniform(0.5, 1.0, 3)
        wave = (weight[None, :] * np.sin(2 * np.pi * frequency[None, :] * t[:, None] + phase[None, :])).sum(1)
        q[:, j] = centre[j] + (0.5 - margin) * span[j] * wave / weight.sum()
    return q


def simulate_insitu_log(
    seed: int = 0,
    rows: int = 20000,
    model_name: str | None = None,
    side: str = "right",
    noise_lsb: float = 4.0,
    dt_s: float = 0.01,
    t0_c: float = 20.0,
    prior_error: float = 0.05,
    payloads: dict | None = None,
):
    """A log of the mounted arm FT sensor with known matrix, offset and temperature terms.

    One recording per payload configuration (none and each of `payloads`), each a
    smooth random trajectory of the seven arm joints within their URDF limits, sampled
    every `dt_s`; the temperature drifts slowly from 28 to 34 C. Counts =
    C^-1 (f_expected - k (T - T0)) + offset + N(0, noise_lsb^2), rounded and clipped.
    The prior is the true matrix with each entry perturbed by `prior_error` (relative),
    quantised as a firmware file would be.
    """
    import pandas as pd

    from .robot.ft_sensor import load_ft_sensor
    from .robot.icub import ARM_JOINTS, SIDES
    from .firmware import quantize

    payloads = INSITU_PAYLOADS if payloads is None else payloads
    rng = np.random.default_rng(seed)
    prefix = SIDES[side]
    load = load_ft_sensor(model_name, sensor=f"{prefix}_arm_ft", fixed_frame="root_link")
    arm_columns = [k for k, j in enumerate(load.joints) if j.startswith(prefix + "_")]
    column_names = [f"q_{j[len(prefix) + 1:]}" if k in arm_columns and j[len(prefix) + 1:] in ARM_JOINTS else f"q_{j}"
                    for k, j in enumerate(load.joints)]
    matrix = three_spoke_matrix()
    offset = DEFAULT_OFFSET_COUNTS
    k = np.array(INSITU_TEMPERATURE_COEFFICIENTS)
    labels = ["none", *payloads]
    per_recording = rows // len(labels)
    frames = []
    elapsed = 0.0
    for label in labels:
        n = per_recording if label != labels[-1] else rows - per_recording * (len(labels) - 1)
        q = np.zeros((n, len(load.joints)))  # the torso stays at 0, the arm moves
        q[:, arm_columns] = smooth_trajectory(rng, n, dt_s, load.lower_rad[arm_columns], load.upper_rad[arm_columns])
        masses = []
        if label != "none":
            mass, link, com = payloads[label]
            masses = [load.point_mass_in_frame(f"{prefix}_{link}", mass, com)]
        wrench = load.expected_wrench(q, [masses] * n)
        time = elapsed + np.arange(n) * dt_s
        elapsed = time[-1] + 5.0  # a pause between recordings
        frames.append((label, q, wrench, time))
    total_time = elapsed
    rows_out = []
    for label, q, wrench, time in frames:
        temperature = 28.0 + 6.0 * time / total_time + 0.3 * np.sin(2 * np.pi * time / 600.0)
        ideal = np.linalg.solve(matrix, (wrench - (temperature - t0_c)[:, None] * k[None, :]).T).T + offset
        counts = np.clip(np.rint(ideal + noise_lsb * rng.standard_normal(ideal.shape)), -32768, 32767).astype(np.int64)
        frame = pd.DataFrame(np.round(np.rad2deg(q), 4) + 0.0, columns=column_names)
        for c in range(6):
            frame[f"ch{c}"] = counts[:, c]
        frame["temperature_c"] = np.round(temperature, 3)
        frame["payload"] = label
        frame["time_s"] = np.round(time, 4)
        rows_out.append(frame)
    log = pd.concat(rows_out, ignore_index=True)
    prior_matrix = matrix * (1 + prior_error * rng.standard_normal(matrix.shape))
    prior = quantize(prior_matrix, serial="PRIOR")
    payload_text = "# Payloads of the simulated in-situ log: label -> mass, URDF frame, COM offset in that frame\n"
    for label, (mass, link, com) in payloads.items():
        payload_text += f"{label}: {{mass_kg: {mass}, frame: {prefix}_{link}, com_m: [{', '.join(repr(float(c)) for c in com)}]}}\n"
    truth = {"seed": seed, "model": load.label, "side": side, "matrix": matrix.tolist(), "offset": offset.tolist(),
             "temperature_coefficients": k.tolist(), "t0_c": t0_c, "noise_lsb": noise_lsb, "dt_s": dt_s,
             "payloads": {label: {"mass_kg": m, "frame": f"{prefix}_{link}", "com_m": list(com)}
                          for label, (m, link, com) in payloads.items()},
             "prior_relative_error": prior_error}
    return log, payload_text, prior, truth


# --------------------------------------------------------------------------------------
# yarpdatadumper logs of a robot standing on a foot (in-situ, wrench readings)

DUMPER_SECONDARY_SEED = 11


def far_secondary_matrix(seed: int = DUMPER_SECONDARY_SEED, spread: float = 0.4) -> np.ndarray:
    """A secondary calibration matrix far from identity: diagonal 0.6-1.5, off-diagonal
    entries up to +-`spread` (the 10-90 % errors found in service)."""
    rng = np.random.default_rng(seed)
    matrix = rng.uniform(-spread, spread, (6, 6))
    np.fill_diagonal(matrix, rng.uniform(0.6, 1.5, 6))
    return matrix


def _sines(rng: np.random.Generator, lower: np.ndarray, upper: np.ndarray, fraction: float = 0.35):
    """q(t): three random sines per joint around the middle of its range (rad)."""
    centre, span = (upper + lower) / 2, (upper - lower)
    frequency = rng.uniform(0.02, 0.12, (len(lower), 3))
    phase = rng.uniform(0, 2 * np.pi, (len(lower), 3))
    weight = rng.uniform(0.5, 1.0, (len(lower), 3))

    def q(t: np.ndarray) -> np.ndarray:
        wave = (weight[None] * np.sin(2 * np.pi * frequency[None] * np.asarray(t)[:, None, None] + phase[None])).sum(2)
        return centre[None] + fraction * span[None] * wave / weight.sum(1)[None]

    return q


def _clock(rng: np.random.Generator, start: float, end: float, rate_hz: float) -> np.ndarray:
    """Time stamps of a port at about `rate_hz` with 5 % jitter, from `start` to `end`."""
    n = int((end - start) * rate_hz) + 1
    steps = (1.0 / rate_hz) * (1 + 0.05 * rng.uniform(-1, 1, n))
    return start + np.cumsum(steps) - steps[0]


def simulate_dumper_log(
    root,
    *,
    seed: int = 0,
    seconds: float = 120.0,
    model_name: str | None = None,
    sensor: str = "r_leg_ft",
    fixed_frame: str = "l_sole",
    secondary: np.ndarray | None = None,
    offset: Sequence[float] = (3.0, -2.0, 5.0, 0.2, -0.1, 0.05),
    noise_n: float = 0.05,
    noise_nm: float = 0.002,
    gap: tuple[str, float, float] | None = ("right_leg", 40.0, 40.6),
    stale: tuple[float, int] | None = (70.0, 25),
    port_map=None,
    contacts: Sequence[tuple[float, float, Sequence[float]]] = (),
    hold: tuple[str, float, float, float] | None = None,
    trajectory=None,
    payload: tuple[float, Sequence[float]] | None = None,
) -> dict:
    """Write a yarpdatadumper folder (root/icub/<part>/<port>/data.log, info.log) in the
    exact text format of real dumps, and return its truth.

    The joints the sensor model needs follow smooth random trajectories; each part's
    stateExt:o and the sensor's analog:o run at about 100 Hz on their own clocks
    (different start times, jitter). analog:o holds f_board = C2^-1 (f_expected + o)
    plus noise, so that wholeBodyDynamics' f = C2 f_board - o gives the expected wrench.
    `gap` removes a stretch of one part's state samples; `stale` repeats one FT sample
    (start time, count), as a saturated strain2 board does. `trajectory(t)` (t in s from
    the start; postures n x joints in rad) replaces the random sines; `payload` (mass kg,
    centre of mass m in the sensor frame) adds a tool beyond the sensor. `contacts` add a
    wrench (N, N m, sensor frame) that the model does not know to the sensor's
    measurement from start to end (seconds from the first sample); `hold` = (joint,
    excess_deg, start, end) holds a joint that many degrees past its upper URDF limit
    meanwhile (on a hard stop; give the stop's force as a contact over the same time).
    """
    from pathlib import Path

    from .sources.dumper import PortMap
    from .robot.ft_sensor import load_ft_sensor

    root = Path(root)
    port_map = port_map or PortMap()
    rng = np.random.default_rng(seed)
    model = load_ft_sensor(model_name, sensor=sensor, fixed_frame=fixed_frame)
    secondary = far_secondary_matrix() if secondary is None else np.asarray(secondary, dtype=float)
    offset = np.asarray(offset, dtype=float)
    q_of_t = _dumper_postures(model, _sines(rng, model.lower_rad, model.upper_rad), trajectory, hold)
    ft_part, ft_port = port_map.sensors[sensor]
    ft_time = _clock(rng, DUMPER_EPOCH_S + 0.14, DUMPER_EPOCH_S + seconds, 100.0)
    tool = [[model.point_mass_in_sensor_frame(payload[0], payload[1])]] * len(ft_time) if payload else None
    measured = model.expected_wrench(q_of_t(ft_time), tool)
    for start, end, wrench in contacts:
        measured[(ft_time >= DUMPER_EPOCH_S + start) & (ft_time <= DUMPER_EPOCH_S + end)] += np.asarray(wrench, float)
    board = np.linalg.solve(secondary, (measured + offset).T).T
    board += rng.standard_normal(board.shape) * np.array([noise_n] * 3 + [noise_nm] * 3)
    stale_rows = _make_stale(board, ft_time, stale)
    seq0 = int(rng.integers(1000, 30000))
    ft_lines = [f"{seq0 + k} {t:.6f} " + " ".join(f"{v:.6f}" for v in row)
                for k, (t, row) in enumerate(zip(ft_time, board))]
    _write_dumper_port(root, port_map.prefix, ft_part, ft_port, ft_lines, ft_time[0], ft_time[-1])
    joint_part = {j: port_map.part_of(j) for j in model.joints}
    dropped_by_gap = np.zeros(len(ft_time), dtype=bool)
    for part in dict.fromkeys(joint_part.values()):
        dropped_by_gap |= _write_state_port(root, port_map, part, model, joint_part, q_of_t, rng, seconds, gap, ft_time)
    return {
        "sensor": sensor, "fixed_frame": fixed_frame, "model": model.label, "seed": seed,
        "secondary_matrix": secondary.tolist(), "offset": offset.tolist(),
        "noise": [noise_n] * 3 + [noise_nm] * 3, "joints": list(model.joints),
        "n_ft_samples": int(len(ft_time)), "n_stale": int(stale_rows.sum()),
        "n_in_gap": int((dropped_by_gap & ~stale_rows).sum()),
    }


DUMPER_EPOCH_S = 1457614036.0  # the simulated dumps' clocks start at this Unix time


def _dumper_postures(model, sines, trajectory, hold):
    """q(t) (rad, t in Unix s): the random sines or `trajectory`, with the `hold` joint on
    its hard stop meanwhile."""
    def q_of_t(t):
        q = sines(t) if trajectory is None else trajectory(np.asarray(t) - DUMPER_EPOCH_S)
        if hold is not None:
            joint, excess_deg, start, end = hold
            k = list(model.joints).index(joint)
            inside = (np.asarray(t) >= DUMPER_EPOCH_S + start) & (np.asarray(t) <= DUMPER_EPOCH_S + end)
            q[inside, k] = model.upper_rad[k] + np.deg2rad(excess_deg)
        return q

    return q_of_t


def _make_stale(board: np.ndarray, ft_time: np.ndarray, stale) -> np.ndarray:
    """Repeat one FT sample `stale` = (start s, count) times in place; the repeated rows."""
    stale_rows = np.zeros(len(ft_time), dtype=bool)
    if stale is not None and DUMPER_EPOCH_S + stale[0] + stale[1] / 100.0 < ft_time[-1]:
        first = int(np.searchsorted(ft_time, DUMPER_EPOCH_S + stale[0]))
        board[first + 1: first + stale[1]] = board[first]
        stale_rows[first + 1: first + stale[1]] = True
    return stale_rows


def _write_dumper_port(root, prefix: str, part: str, port: str, lines: list[str], first_time: float,
                       last_time: float) -> None:
    """One port folder as yarpdatadumper writes it: info.log and data.log."""
    folder = root / prefix / part / port
    folder.mkdir(parents=True, exist_ok=True)
    name = f"/{prefix}/{part}/{port}"
    (folder / "info.log").write_text(f"Type: Bottle;\n[{first_time - 0.005:.6f}] {name} [connected]\n"
                                     f"[{last_time + 0.4:.6f}] {name} [disconnected]\n")
    (folder / "data.log").write_text("\n".join(lines) + "\n")


def _write_state_port(root, port_map, part: str, model, joint_part, q_of_t, rng, seconds: float, gap,
                      ft_time: np.ndarray) -> np.ndarray:
    """One part's stateExt:o on its own clock (the model's joints of that part moving, the
    others at 0), with the `gap` if it is this part's; returns the FT samples in the gap."""
    names = port_map.parts[part]
    start = DUMPER_EPOCH_S + float(rng.uniform(-0.2, 0.1))
    times = _clock(rng, start, DUMPER_EPOCH_S + seconds + 0.3, 100.0)
    q_all = np.zeros((len(times), len(names)))
    full = q_of_t(times)
    for k, joint in enumerate(model.joints):
        if joint_part[joint] == part:
            q_all[:, names.index(joint)] = full[:, k]
    degrees = np.rad2deg(q_all)
    in_gap = np.zeros(len(ft_time), dtype=bool)
    if gap is not None and gap[0] == part and DUMPER_EPOCH_S + gap[2] < times[-1]:
        inside = (times > DUMPER_EPOCH_S + gap[1]) & (times < DUMPER_EPOCH_S + gap[2])
        times, degrees = times[~inside], degrees[~inside]
        before = times[np.searchsorted(times, DUMPER_EPOCH_S + gap[1]) - 1]
        after = times[np.searchsorted(times, DUMPER_EPOCH_S + gap[1])]
        in_gap = (ft_time > before) & (ft_time < after)
    zeros = "(" + " ".join(["0.0"] * len(names)) + ") [ok]"
    torque = "(" + " ".join("0.0" for _ in names) + ") [ok]"
    modes = "(" + " ".join(["1718187123"] * len(names)) + ") [ok]"
    seq = int(rng.integers(1000, 30000))
    lines = [f"{seq + k} {t:.6f} (" + " ".join(f"{v:.6f}" for v in row) + f") [ok] {zeros} {zeros} {zeros} {zeros} "
             f"{zeros} {torque} {zeros} {modes} {modes}" for k, (t, row) in enumerate(zip(times, degrees))]
    _write_dumper_port(root, port_map.prefix, part, port_map.state_port, lines, times[0], times[-1])
    return in_gap


def simulate_arm_static_dumper(
    root,
    *,
    seed: int = 0,
    model_name: str | None = None,
    side: str = "right",
    postures: int = 30,
    hold_s: float = 2.5,
    move_s: float = 1.0,
    gain: float = 1.0,
    offset_nm: float = 0.0,
    noise_nm: float = 0.02,
    rate_hz: float = 100.0,
) -> dict:
    """A yarpdatadumper stateExt:o of the `side` arm holding `postures` random postures
    (hold, then a smooth cosine move to the next), 7 arm joints and 9 hand joints.
    dq is the exact speed; the torque group is gain G(q) + offset + noise (N m), G from
    the arm model. Returns the truth (postures held, gain, offset)."""
    from pathlib import Path

    from .sources.dumper import PortMap
    from .robot.icub import ARM_JOINTS
    from .robot.model import load_robot

    root = Path(root)
    rng = np.random.default_rng(seed)
    arm = load_robot(model_name, side=side)
    n_arm = len(arm.joints)
    span = arm.upper_rad - arm.lower_rad
    held = arm.lower_rad + (0.15 + 0.7 * rng.uniform(size=(postures, n_arm))) * span
    held[:, 4:] = 0.0  # wrists at rest
    t_list, q_list, dq_list = [], [], []
    t0 = 1457614036.0
    period = hold_s + move_s
    for k in range(postures):
        t_hold = np.arange(0, hold_s, 1 / rate_hz)
        t_list.append(t0 + k * period + t_hold)
        q_list.append(np.repeat(held[k][None], len(t_hold), 0))
        dq_list.append(np.zeros((len(t_hold), n_arm)))
        if k + 1 < postures:
            t_move = np.arange(0, move_s, 1 / rate_hz)
            s = 0.5 * (1 - np.cos(np.pi * t_move / move_s))
            ds = 0.5 * np.pi / move_s * np.sin(np.pi * t_move / move_s)
            delta = held[k + 1] - held[k]
            t_list.append(t0 + k * period + hold_s + t_move)
            q_list.append(held[k][None] + s[:, None] * delta[None])
            dq_list.append(ds[:, None] * delta[None])
    times, q, dq = np.concatenate(t_list), np.vstack(q_list), np.vstack(dq_list)
    torque = gain * arm.gravity_torques(q) + offset_nm + noise_nm * rng.standard_normal(q.shape)
    port_map = PortMap()
    part = f"{side}_arm"
    n_part = 16
    folder = root / port_map.prefix / part / port_map.state_port
    folder.mkdir(parents=True, exist_ok=True)
    name = f"/{port_map.prefix}/{part}/{port_map.state_port}"
    (folder / "info.log").write_text(f"Type: Bottle;\n[{times[0] - 0.01:.6f}] {name} [connected]\n")

    def group(values: np.ndarray) -> str:
        padded = np.zeros(n_part)
        padded[: len(values)] = values
        return "(" + " ".join(f"{v:.6f}" for v in padded) + ") [ok]"

    zeros = group(np.zeros(0))
    lines = []
    for k in range(len(times)):
        lines.append(f"{20000 + k} {times[k]:.6f} {group(np.rad2deg(q[k]))} {group(np.rad2deg(dq[k]))} {zeros} "
                     f"{zeros} {zeros} {zeros} {group(torque[k])} {zeros} {zeros} {zeros}")
    (folder / "data.log").write_text("\n".join(lines) + "\n")
    return {"side": side, "model": arm.label, "postures_deg": np.rad2deg(held).tolist(), "gain": gain,
            "offset_nm": offset_nm, "noise_nm": noise_nm, "joints": [arm.full_name(j) for j in arm.joints],
            "arm_joints": list(ARM_JOINTS[:n_arm])}


# --------------------------------------------------------------------------------------
# tool payload on a wrist FT sensor (calib payload)


def simulate_payload_log(sensor_model, *, mass_kg: float, com_m, bias, n_poses: int = 12, hold_s: float = 3.0,
                         move_s: float = 2.0, wrench_rate_hz: float = 500.0, joint_rate_hz: float = 125.0,
                         noise_n: float = 0.05, noise_nm: float = 0.003, inertial_scale: float = 1.0,
                         seed: int = 0, postures_deg=None) -> dict:
    """A log of a robot visiting `n_poses` random postures (held `hold_s`, moved between
    in `move_s` along a smooth cosine profile) with a tool of known mass, centre of mass
    (sensor frame) and sensor bias (6). The wrench stream (its own stamps) reads
    f = m g + f0 + noise, tau = c x m g + t0 + noise while static; while moving, each
    reading is disturbed by m a of the joints' acceleration (`inertial_scale` N per
    rad/s^2, a stand-in for the tool's inertia) so that a fit using moving samples is
    biased. The joint stream is sampled at `joint_rate_hz` with a phase offset: no stamp
    is shared. Positions in degrees (m for prismatic joints). Returns the arrays and the
    truth."""
    rng = np.random.default_rng(seed)
    n_joints = len(sensor_model.joints)
    lower = np.where(np.isfinite(sensor_model.lower_rad), sensor_model.lower_rad, -np.pi)
    upper = np.where(np.isfinite(sensor_model.upper_rad), sensor_model.upper_rad, np.pi)
    lower, upper = np.maximum(lower, -np.pi), np.minimum(upper, np.pi)
    revolute = sensor_model.revolute
    if postures_deg is None:
        postures = rng.uniform(lower, upper, size=(n_poses, n_joints))
    else:
        postures = sensor_model.to_si(np.asarray(postures_deg, dtype=float))
        n_poses = len(postures)
    period = hold_s + move_s
    duration = n_poses * period - move_s

    def trajectory(t):
        """Positions (SI), accelerations at times t."""
        index = np.clip((t // period).astype(int), 0, n_poses - 1)
        phase = t - index * period
        moving = (phase > hold_s) & (index < n_poses - 1)
        s = np.where(moving, (phase - hold_s) / move_s, 0.0)
        blend = 0.5 - 0.5 * np.cos(np.pi * s)
        nxt = np.minimum(index + 1, n_poses - 1)
        q = postures[index] + blend[:, None] * (postures[nxt] - postures[index])
        acc = np.where(moving, 0.5 * (np.pi / move_s) ** 2 * np.cos(np.pi * s), 0.0)[:, None] * (
            postures[nxt] - postures[index])
        return q, acc

    joint_time = np.arange(0.0, duration, 1.0 / joint_rate_hz) + 0.37 / joint_rate_hz
    wrench_time = np.arange(0.0, duration, 1.0 / wrench_rate_hz)
    joint_q, _ = trajectory(joint_time)
    wrench_q, wrench_acc = trajectory(wrench_time)
    payload = sensor_model.point_mass_in_sensor_frame(mass_kg, com_m)
    wrench = sensor_model.expected_wrench(wrench_q, [[payload]] * len(wrench_q)) + np.asarray(bias, dtype=float)
    wrench[:, :3] += inertial_scale * mass_kg * wrench_acc[:, :3 if n_joints >= 3 else n_joints].sum(axis=1)[:, None]
    wrench += rng.normal(0.0, 1.0, wrench.shape) * np.array([noise_n] * 3 + [noise_nm] * 3)
    joint_user = np.where(revolute, np.rad2deg(joint_q), joint_q)
    return {"joint_time_s": joint_time, "q": joint_user, "wrench_time_s": wrench_time, "wrench": wrench,
            "postures": np.where(revolute, np.rad2deg(postures), postures),
            "truth": {"mass_kg": mass_kg, "com_m": [float(v) for v in com_m],
                      "force_bias_n": [float(v) for v in bias[:3]], "torque_bias_nm": [float(v) for v in bias[3:]]}}
