"""Synthetic data with known ground truth, for tests, benchmarks and the demo.

Every generator is seeded (numpy's PCG64 through ``default_rng(seed)``), so the same
arguments give the same files byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ft import ADC_MAX, ADC_MIN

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


# --------------------------------------------------------------------------------------
# thermal sweeps (procedure 1)

THERMAL_SET_POINTS_C = (20.0, 30.0, 40.0, 50.0, 40.0, 30.0, 20.0)
THERMAL_CHANNELS = (
    *((f"joint_{joint}", "bridge") for joint in ("shoulder_pitch", "shoulder_roll", "elbow")),
    *(("ft", f"ch{k}") for k in range(6)),
)
INFEASIBLE_CHANNEL = ("ft", "ch4")
HYSTERETIC_GAUGE = ("joint_elbow", "bridge", "sg2")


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
) -> tuple["pd.DataFrame", dict]:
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
    peak = int(np.argmax(set_points_c))
    for sensor, channel in channels:
        alpha_ref = rng.uniform(0.005, 0.01)
        r_ref = 1000.0 * (1 + rng.normal(0, 0.02))
        if (sensor, channel) == infeasible:
            r_big, alpha_big = r_ref * 1.05, alpha_ref * 1.02
        else:
            r_big = 1000.0 * (1 + rng.normal(0, 0.02))
            ratio = max(r_big / r_ref, r_ref / r_big)
            alpha_big = alpha_ref * ratio * (1 + rng.uniform(0.02, 0.15))
        gauges = {"sg1": (r_big, alpha_big), "sg2": (r_ref, alpha_ref)}
        if rng.uniform() < 0.5:  # which of the two names gets the larger slope
            gauges = {"sg1": (r_ref, alpha_ref), "sg2": (r_big, alpha_big)}
        truth_gauges = {}
        for name, (r0, alpha) in gauges.items():
            beta = curvature_c * alpha / span**2 * rng.choice([-1.0, 1.0])  # quadratic coefficient, 1/C^2
            tau = rng.uniform(360.0, 600.0)
            extra_c = hysteresis_c if (sensor, channel, name) == hysteretic else 0.0
            truth_gauges[name] = {"r0_ohm": r0, "alpha_per_c": alpha, "beta_per_c2": beta, "tau_s": tau,
                                  "down_leg_offset_c": extra_c}

            def resistance(t_c, leg_down):
                dt = t_c - t0
                return r0 * (1 + alpha * dt + beta * dt**2 + (alpha * extra_c if leg_down else 0.0))

            previous = resistance(set_points_c[0], False)
            for step, set_point in enumerate(set_points_c):
                down = step > peak
                target = resistance(set_point, down)
                if time_series:
                    times = np.arange(0.0, step_s, sample_s)
                    values = target + (previous - target) * np.exp(-times / tau)
                    values = values + noise_ohm * noise_rng.standard_normal(len(times))
                    for time, value in zip(times, values):
                        rows.append((sensor, channel, name, set_point, value, step * step_s + time))
                else:
                    rows.append((sensor, channel, name, set_point, target + noise_ohm * noise_rng.standard_normal(), None))
                previous = target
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
) -> tuple["pd.DataFrame", dict]:
    """Static sweeps of each main arm joint over its URDF range, both ways, with truth.

    The other joints rest at a nominal posture per swept joint. Readings = gain G(q) + offset +
    direction * band/2 + noise, with G from the model carrying an unmodelled `payload`
    on the forearm and noise of one LSB at `effective_bits` over +-peak torque (thesis
    table: 13 effective bits in practice).
    """
    import pandas as pd

    from .dynamics import load_arm

    truth = DEFAULT_JOINT_TRUTH if truth is None else truth
    rng = np.random.default_rng(seed)
    nominal = load_arm(model_name, side=side)
    payloads = [("elbow", payload[0], payload[1])] if payload else []
    loaded = load_arm(model_name, side=side, payloads=payloads)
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
