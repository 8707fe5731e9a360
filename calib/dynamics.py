"""Rigid-body statics of the iCub arm with Pinocchio. The only module importing pinocchio.

Models come from the `icub-models` package by name (`iCubGenova04`, ...) or from any URDF
file, with a fixed base (the URDF root link) and gravity given in that root frame
(default (0, 0, -9.81) m/s^2). Only the arm's joints move: every other joint (legs,
torso, neck, the other arm) is locked at 0 by building a reduced model, which leaves
the arm's gravity torques G(q) of tau = M(q) qdd + C(q, qd) + B(qd) + G(q) unchanged and
costs a fraction of the full tree per posture.

Angles are degrees at the boundary (files, options) and radians inside.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from .errors import InputFileError, OptionError

ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_prosup", "wrist_pitch", "wrist_yaw")
MAIN_JOINTS = ARM_JOINTS[:4]
SIDES = {"right": "r", "left": "l"}
DEFAULT_MODEL = "iCubGenova04"
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)


@contextlib.contextmanager
def _captured_native_output() -> Iterator[list[str]]:
    """Capture what C++ libraries (urdfdom) print on file descriptors 1 and 2."""
    lines: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as sink:
        saved = [os.dup(1), os.dup(2)]
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield lines
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            lines.extend(line.strip() for line in sink.read().decode(errors="replace").splitlines() if line.strip())


def available_models() -> list[str]:
    import icub_models

    return sorted(icub_models.get_robot_names())


def model_path(name: str) -> Path:
    """URDF of an `icub-models` robot; refuses unknown names, listing the known ones."""
    import icub_models

    names = available_models()
    if name not in names:
        raise OptionError(f"unknown model '{name}'; available in icub-models: {', '.join(names)}")
    return Path(icub_models.get_model_file(name))


@dataclass
class ArmModel:
    """A reduced Pinocchio model in which only the arm's joints move."""

    label: str
    side: str
    urdf: Path
    model: object
    data: object
    joints: tuple[str, ...]  # short names present, in ARM_JOINTS order
    q_index: np.ndarray
    v_index: np.ndarray
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    gravity_m_per_s2: np.ndarray

    def full_name(self, short: str) -> str:
        return f"{SIDES[self.side]}_{short}"

    def configuration(self, q_rad: np.ndarray) -> np.ndarray:
        """Pinocchio configuration vectors (n x nq) for arm postures (n x len(joints))."""
        q = np.zeros((q_rad.shape[0], self.model.nq))
        q[:, self.q_index] = q_rad
        return q

    def gravity_torques(self, q_rad: np.ndarray) -> np.ndarray:
        """G(q) of the arm joints (N m) for postures (n x len(joints), radians)."""
        import pinocchio as pin

        q_rad = np.atleast_2d(np.asarray(q_rad, dtype=float))
        configurations = self.configuration(q_rad)
        torque = np.empty((q_rad.shape[0], self.model.nv))
        model, data = self.model, self.data
        for k in range(q_rad.shape[0]):
            torque[k] = pin.computeGeneralizedGravity(model, data, configurations[k])
        return torque[:, self.v_index]


def load_arm(
    model_name: str | None = None,
    urdf: Path | None = None,
    side: str = "right",
    gravity: Sequence[float] = DEFAULT_GRAVITY,
    payloads: Sequence[tuple[str, float, Sequence[float]]] = (),
) -> ArmModel:
    """Load the arm of an icub-models robot (`model_name`) or of a URDF file.

    `payloads` add point masses (body joint short name, mass kg, position m in that
    joint's frame) to the model, for simulations of an unmodelled load.
    """
    import pinocchio as pin

    if side not in SIDES:
        raise OptionError(f"--side must be right or left, not '{side}'")
    gravity = np.asarray(gravity, dtype=float)
    if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
        raise OptionError("--gravity must be three finite numbers gx,gy,gz (m/s^2, root frame)")
    if urdf is not None:
        path = Path(urdf)
        if not path.is_file():
            raise InputFileError(f"URDF file {path} does not exist")
        label = path.name
    else:
        path = model_path(model_name or DEFAULT_MODEL)
        label = model_name or DEFAULT_MODEL
    with _captured_native_output() as messages:
        try:
            full = pin.buildModelFromUrdf(str(path))
            failure = None
        except (ValueError, RuntimeError) as exc:
            failure = exc
    if failure is not None:
        detail = next((m for m in messages if m.lower().startswith("error")), str(failure))
        raise InputFileError(f"URDF file {path} does not load: {detail.removeprefix('Error:').strip()}")
    prefix = SIDES[side]
    present = [short for short in ARM_JOINTS if full.existJointName(f"{prefix}_{short}")]
    missing = [f"{prefix}_{short}" for short in MAIN_JOINTS if short not in present]
    if missing:
        raise InputFileError(f"URDF file {path} lacks the {side} arm joint(s) {', '.join(missing)}")
    for short in present:
        joint = full.joints[full.getJointId(f"{prefix}_{short}")]
        if joint.nq != 1:
            raise InputFileError(f"URDF file {path}: joint {prefix}_{short} is not a 1-DoF revolute joint")
    for short, mass, position in payloads:
        joint_id = full.getJointId(f"{prefix}_{short}")
        full.inertias[joint_id] = full.inertias[joint_id] + pin.Inertia(
            float(mass), np.asarray(position, dtype=float), np.zeros((3, 3)))
    keep = {full.getJointId(f"{prefix}_{short}") for short in present}
    lock = [j for j in range(1, full.njoints) if j not in keep]
    reduced = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    reduced.gravity = pin.Motion(np.concatenate([gravity, np.zeros(3)]))
    ids = [reduced.getJointId(f"{prefix}_{short}") for short in present]
    q_index = np.array([reduced.idx_qs[j] for j in ids])
    v_index = np.array([reduced.idx_vs[j] for j in ids])
    return ArmModel(
        label=label, side=side, urdf=path, model=reduced, data=reduced.createData(), joints=tuple(present),
        q_index=q_index, v_index=v_index,
        lower_rad=np.asarray(reduced.lowerPositionLimit)[q_index].copy(),
        upper_rad=np.asarray(reduced.upperPositionLimit)[q_index].copy(),
        gravity_m_per_s2=gravity,
    )
