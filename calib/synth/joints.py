"""Static joint torque sweeps from the arm model (procedure 3), with truth."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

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

    from ..robot.model import load_robot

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
