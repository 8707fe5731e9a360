"""The moving joints of a robot model, handled once for every model wrapper.

A URDF joint is revolute (an angle within limits), continuous (an angle without limits:
the last wrist joint of many arms), prismatic (a length) or fixed (merged by Pinocchio).
Positions are SI inside (rad, m); at the boundary (files, options) angles are degrees
and lengths metres. Pinocchio stores a continuous joint's angle q as (cos q, sin q): two
configuration entries for one degree of freedom, which :meth:`JointSpace.configuration`
writes and :func:`joint_positions` reads back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputFileError

REVOLUTE = "revolute"
CONTINUOUS = "continuous"
PRISMATIC = "prismatic"
_UNIT_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
# Pinocchio's joint models of one degree of freedom, by kind
_KINDS = {
    **{f"JointModelR{axis}": REVOLUTE for axis in _UNIT_AXES},
    **{f"JointModelRUB{axis}": CONTINUOUS for axis in _UNIT_AXES},
    **{f"JointModelP{axis}": PRISMATIC for axis in _UNIT_AXES},
    "JointModelRevoluteUnaligned": REVOLUTE,
    "JointModelRevoluteUnboundedUnaligned": CONTINUOUS,
    "JointModelPrismaticUnaligned": PRISMATIC,
}


def joint_kind(joint_model) -> str | None:
    """'revolute', 'continuous', 'prismatic', or None for any other joint model."""
    return _KINDS.get(joint_model.shortname())


def joint_axis(joint_model) -> np.ndarray:
    """The unit axis of a one-degree-of-freedom joint model, in its joint frame."""
    name = joint_model.shortname()
    if name not in _KINDS:
        raise InputFileError(f"joint type {name} is neither a revolute, continuous nor a prismatic joint")
    if name.endswith("Unaligned"):
        return np.asarray(joint_model.extract().axis, dtype=float)
    return np.array(_UNIT_AXES[name[-1]])


def revolute_mask(kinds) -> np.ndarray:
    """Per joint: True when its position is an angle (revolute or continuous)."""
    return np.array([kind != PRISMATIC for kind in kinds], dtype=bool)


def joint_positions(model, q: np.ndarray, joint_id: int) -> np.ndarray:
    """The position (rad or m) of joint `joint_id` in configurations q (n x nq)."""
    at = model.idx_qs[joint_id]
    if joint_kind(model.joints[joint_id]) == CONTINUOUS:
        return np.arctan2(q[:, at + 1], q[:, at])
    return q[:, at]


@dataclass
class JointSpace:
    """The joints `joints` (URDF names) that move in the reduced Pinocchio model `model`;
    every other joint of the URDF is locked.

    `kinds` per joint (revolute, continuous, prismatic); `q_index`/`v_index` their first
    entries in Pinocchio's configuration and velocity vectors; `lower_rad`/`upper_rad` the
    URDF limits in SI (rad; m for a prismatic joint; -inf/+inf for a continuous joint).
    """

    model: object
    joints: tuple[str, ...]
    kinds: tuple[str, ...]
    q_index: np.ndarray
    v_index: np.ndarray
    lower_rad: np.ndarray
    upper_rad: np.ndarray

    @property
    def revolute(self) -> np.ndarray:
        """Mask of the joints whose positions are angles (revolute and continuous)."""
        return revolute_mask(self.kinds)

    @property
    def continuous(self) -> np.ndarray:
        return np.array([kind == CONTINUOUS for kind in self.kinds], dtype=bool)

    def unit(self, joint: str) -> str:
        """The boundary unit of a joint's position: 'deg' or 'm'."""
        return "m" if self.kinds[self.joints.index(joint)] == PRISMATIC else "deg"

    def to_si(self, values: np.ndarray) -> np.ndarray:
        """Positions in boundary units (deg; m for a prismatic joint) -> rad, m (a new
        array; the angles times pi/180, as np.deg2rad computes them, column by column: no
        temporary the size of the log)."""
        si = np.array(values, dtype=float, order="K")
        for k in np.flatnonzero(self.revolute):
            si[..., k] *= np.pi / 180
        return si

    def from_si(self, values: np.ndarray) -> np.ndarray:
        """rad, m -> boundary units (deg; m for a prismatic joint)."""
        values = np.asarray(values, dtype=float)
        return np.where(self.revolute, np.rad2deg(values), values)

    @property
    def default_si(self) -> np.ndarray:
        """The position a joint not given takes (rad; m for a prismatic joint): 0 when the
        URDF limits hold it, else the middle of the limits (the bound itself when only one
        is finite), so that a default never lies outside them."""
        lower, upper = np.asarray(self.lower_rad, dtype=float), np.asarray(self.upper_rad, dtype=float)
        middle = np.where(np.isfinite(lower) & np.isfinite(upper), (lower + upper) / 2,
                          np.where(np.isfinite(lower), lower, upper))
        return np.where((lower <= 0) & (upper >= 0), 0.0, middle)

    def configuration(self, q_si: np.ndarray) -> np.ndarray:
        """Pinocchio configuration vectors (n x nq) for postures (n x len(joints), rad/m);
        a continuous joint's angle goes in as (cos, sin)."""
        import pinocchio as pin

        q_si = np.atleast_2d(np.asarray(q_si, dtype=float))
        q = np.tile(np.asarray(pin.neutral(self.model)), (q_si.shape[0], 1))
        continuous = self.continuous
        plain = ~continuous
        q[:, self.q_index[plain]] = q_si[:, plain]
        for k in np.flatnonzero(continuous):
            q[:, self.q_index[k]] = np.cos(q_si[:, k])
            q[:, self.q_index[k] + 1] = np.sin(q_si[:, k])
        return q


def joint_space(model, names, path) -> dict:
    """The fields of a :class:`JointSpace` for the joints `names` of the reduced `model`;
    refuses a joint that is not of one degree of freedom (a URDF `planar` or `floating`)."""
    ids = [model.getJointId(name) for name in names]
    for name, j in zip(names, ids):
        if joint_kind(model.joints[j]) is None or model.joints[j].nv != 1:
            raise InputFileError(f"URDF file {path}: joint {name} is not a 1-DoF revolute, continuous or prismatic "
                                 "joint")
    kinds = tuple(joint_kind(model.joints[j]) for j in ids)
    q_index = np.array([model.idx_qs[j] for j in ids], dtype=int)
    v_index = np.array([model.idx_vs[j] for j in ids], dtype=int)
    continuous = np.array([kind == CONTINUOUS for kind in kinds], dtype=bool)
    lower = np.where(continuous, -np.inf, np.asarray(model.lowerPositionLimit)[q_index])
    upper = np.where(continuous, np.inf, np.asarray(model.upperPositionLimit)[q_index])
    return {"model": model, "joints": tuple(names), "kinds": kinds, "q_index": q_index, "v_index": v_index,
            "lower_rad": lower.copy(), "upper_rad": upper.copy()}
