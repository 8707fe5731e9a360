"""Forward kinematics of many postures at once, posture index last (numpy, no loop over
postures), and the point masses the statics sum.

oMi[j] = oMi[parent] * jointPlacement[j] * M_j(q_j) with M_j a rotation about the joint's
axis (revolute, continuous: Rodrigues' formula) or a translation along it (prismatic).
Checked against Pinocchio's forwardKinematics by the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .joints import PRISMATIC, joint_axis, joint_kind, joint_positions

WRENCH_CHUNK_ROWS = 65536  # postures per batch: memory of a few (joints x 3 x 3 x rows) arrays


@dataclass(frozen=True)
class PointMass:
    """A mass (kg) at a point (m) given in the frame of a Pinocchio joint."""

    joint_id: int
    mass_kg: float
    position_m: np.ndarray


def _skew(axis: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])


def joint_placements_columns(space, q_si: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World placement of every joint frame for many postures at once, posture index last:
    rotations (njoints, 3, 3, n) and translations (njoints, 3, n), index 0 the universe
    (the URDF root).

    `space` is a :class:`calib.robot.joints.JointSpace` (a model wrapper). With the
    posture index last every product is a long vector operation rather than n tiny
    matrix products.
    """
    model = space.model
    q = space.configuration(np.atleast_2d(q_si))
    n = q.shape[0]
    rotations = np.empty((model.njoints, 3, 3, n))
    translations = np.empty((model.njoints, 3, n))
    rotations[0] = np.eye(3)[:, :, None]
    translations[0] = 0.0
    identity = np.eye(3)[:, :, None]
    for j in range(1, model.njoints):
        parent = model.parents[j]
        placement = model.jointPlacements[j]
        axis = joint_axis(model.joints[j])
        position = joint_positions(model, q, j)
        parent_rotation = rotations[parent]
        fixed = np.einsum("acn,cb->abn", parent_rotation, np.asarray(placement.rotation))
        translations[j] = np.einsum("acn,c->an", parent_rotation, np.asarray(placement.translation)) + translations[parent]
        if joint_kind(model.joints[j]) == PRISMATIC:  # a slide along the axis: oMi = ... * Trans(axis q)
            rotations[j] = fixed
            translations[j] = translations[j] + np.einsum("acn,c->an", fixed, axis) * position
            continue
        k = _skew(axis)
        motion = identity + k[:, :, None] * np.sin(position) + (k @ k)[:, :, None] * (1.0 - np.cos(position))
        rotations[j] = np.einsum("acn,cbn->abn", fixed, motion)
    return rotations, translations


def batch_joint_placements(space, q_si: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same placements with the posture index first: rotations (n, njoints, 3, 3),
    translations (n, njoints, 3)."""
    rotations, translations = joint_placements_columns(space, q_si)
    return np.moveaxis(rotations, 3, 0), np.moveaxis(translations, 2, 0)
