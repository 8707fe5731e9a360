"""Gravity torques of the moving joints of any URDF with Pinocchio (check-joints, gravity).

Models come from the `icub-models` package by name (`iCubGenova04`, ...) or from any URDF
file, with a fixed base (the URDF root link) and gravity given in that root frame
(default (0, 0, -9.81) m/s^2). Only the chosen joints move: every other joint (an iCub's
legs, torso, neck, other arm) is locked at 0 by building a reduced model, which leaves
the chosen joints' gravity torques G(q) of tau = M(q) qdd + C(q, qd) + B(qd) + G(q)
unchanged and costs a fraction of the full tree per posture.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputFileError, OptionError
from .icub import ARM_JOINTS, MAIN_JOINTS, SIDES, check_side
from .joints import JointSpace, joint_kind, joint_space
from .urdf import build_model, robot_urdf

DEFAULT_GRAVITY = (0.0, 0.0, -9.81)


@dataclass
class RobotModel(JointSpace):
    """A reduced Pinocchio model in which only `joints` move (the others at 0).

    Two kinds of robot share it. An iCub (an icub-models robot or any URDF with the
    ``r_``/``l_`` arm joints): `joints` are the short names of the --side arm
    (``shoulder_pitch``), the URDF names (``r_shoulder_pitch``) are accepted as aliases.
    Any other URDF: `joints` are the URDF names of every actuated joint (revolute,
    continuous, prismatic), or of those asked for. A prismatic joint's "torque" is a
    force in N.
    """

    label: str
    side: str | None
    urdf: Path
    data: object
    gravity_m_per_s2: np.ndarray
    aliases: dict  # other accepted name -> name in `joints`

    @property
    def icub(self) -> bool:
        return self.side is not None

    @property
    def title(self) -> str:
        """'iCubGenova04 right arm' or 'ur5_robot.urdf'."""
        return f"{self.label} {self.side} arm" if self.icub else self.label

    def full_name(self, short: str) -> str:
        return f"{SIDES[self.side]}_{short}" if self.icub else short

    def resolve(self, name: str) -> str | None:
        """The name in `joints` of a joint named `name` or one of its aliases, else None."""
        if name in self.joints:
            return name
        return self.aliases.get(name)

    def gravity_torques(self, q_si: np.ndarray) -> np.ndarray:
        """G(q) of the joints (N m; N for a prismatic joint) for postures (n x len(joints), rad/m)."""
        import pinocchio as pin

        q_si = np.atleast_2d(np.asarray(q_si, dtype=float))
        configurations = self.configuration(q_si)
        torque = np.empty((q_si.shape[0], self.model.nv))
        model, data = self.model, self.data
        for k in range(q_si.shape[0]):
            torque[k] = pin.computeGeneralizedGravity(model, data, configurations[k])
        return torque[:, self.v_index]


def _icub_joints(full, prefix: str, side: str, label: str, joints) -> tuple[list[str], list[str], dict]:
    """The --side arm's short names, URDF names and aliases (of `joints` only, when given)."""
    from ..io import shown

    present = [short for short in ARM_JOINTS if full.existJointName(f"{prefix}_{short}")]
    aliases = {f"{prefix}_{short}": short for short in present}
    if joints is not None:
        chosen = []
        for name in joints:
            short = name if name in present else aliases.get(name)
            if short is None:
                raise OptionError(f"--joints: '{shown(name)}' is not a joint of the {side} arm of {label} "
                                  f"(its joints: {', '.join(present)})")
            chosen.append(short)
        present = [short for short in present if short in chosen]
    return present, [f"{prefix}_{short}" for short in present], aliases


def _actuated_joints(full, path: Path, label: str, joints) -> list[str]:
    """Every revolute, continuous and prismatic joint of a URDF (of `joints` only, when given)."""
    from ..io import shown

    actuated = [full.names[j] for j in range(1, full.njoints) if joint_kind(full.joints[j]) is not None]
    if not actuated:
        raise InputFileError(f"URDF file {path} has no revolute, continuous or prismatic joint")
    if joints is not None:
        unknown = [name for name in joints if name not in actuated]
        if unknown:
            raise OptionError(f"--joints: '{shown(unknown[0])}' is not an actuated joint of {label} "
                              f"(its joints: {', '.join(actuated)})")
        actuated = [name for name in actuated if name in joints]
    return actuated


def load_robot(
    model_name: str | None = None,
    urdf: Path | None = None,
    side: str = "right",
    gravity: Sequence[float] = DEFAULT_GRAVITY,
    payloads: Sequence[tuple[str, float, Sequence[float]]] = (),
    joints: Sequence[str] | None = None,
) -> RobotModel:
    """Load the arm of an iCub (icub-models `model_name`, or a URDF with the iCub arm
    joints), or the actuated joints of any other URDF (`joints` to keep only some; the
    iCub's are the --side arm's short or URDF names).

    `payloads` add point masses (joint name, mass kg, position m in that joint's frame)
    to the model, for simulations of an unmodelled load.
    """
    import pinocchio as pin

    prefix = check_side(side)
    gravity = np.asarray(gravity, dtype=float)
    if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
        raise OptionError("--gravity must be three finite numbers gx,gy,gz (m/s^2, root frame)")
    path, label = robot_urdf(model_name, urdf)
    full = build_model(path)
    icub = all(full.existJointName(f"{prefix}_{short}") for short in MAIN_JOINTS)
    if icub:
        present, urdf_names, aliases = _icub_joints(full, prefix, side, label, joints)
    else:
        present = urdf_names = _actuated_joints(full, path, label, joints)
        aliases = {}
    for name, mass, position in payloads:
        joint_id = full.getJointId(f"{prefix}_{name}" if icub else name)
        full.inertias[joint_id] = full.inertias[joint_id] + pin.Inertia(
            float(mass), np.asarray(position, dtype=float), np.zeros((3, 3)))
    keep = {full.getJointId(name) for name in urdf_names}
    lock = [j for j in range(1, full.njoints) if j not in keep]
    reduced = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    reduced.gravity = pin.Motion(np.concatenate([gravity, np.zeros(3)]))
    space = joint_space(reduced, urdf_names, path)
    space["joints"] = tuple(present)
    return RobotModel(**space, label=label, side=side if icub else None, urdf=path, data=reduced.createData(),
                      gravity_m_per_s2=gravity, aliases=aliases)
