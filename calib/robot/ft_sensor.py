"""The static measurement of a six-axis FT sensor of any URDF with the robot held at one
frame: the expected wrench, and gravity in the sensor frame (ft-insitu, payload).

Only the joints on which the measurement depends move (the path from the held frame to
the sensor, and the free side); revolute, continuous, prismatic and fixed joints are
handled by :mod:`calib.robot.joints`. Large batches of postures are computed in chunks
of WRENCH_CHUNK_ROWS with vectorised kinematics (:mod:`calib.robot.kinematics`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import DataError, InputFileError, OptionError
from .joints import JointSpace, joint_space
from .kinematics import WRENCH_CHUNK_ROWS, PointMass, joint_placements_columns
from .model import DEFAULT_GRAVITY
from .urdf import MOVING_TYPES, URDFInfo, build_model, read_urdf_info, robot_urdf


def _shown(text: object) -> str:
    from ..io import shown

    return shown(text)


@dataclass
class FTSensorModel(JointSpace):
    """The static measurement of one URDF FT sensor with the robot held at one frame.

    The world holds the robot at `fixed_frame` (a fixed base, or a foot flat on the
    ground) with one full-wrench contact there; gravity `gravity_m_per_s2` is given in
    that frame. Cutting the tree at the sensor joint leaves two sides; the one without
    the contact is free, and its weight is what the sensor carries:

    - free child side (the arm, the swinging leg): the sensor measures, child to parent,
      the weight of the child side, f = M g_s and tau = sum m_i (p_i - p_s) x g_s;
    - free parent side (the supporting leg's sensors): minus the weight of the parent
      side, everything beyond the sensor from the foot.

    Forces N, torques N m about the sensor frame origin, in the sensor frame (the URDF
    sensor's `frame`/`measure_direction`): the same as iDynTree's
    computeExpectedFTSensorsMeasurements with a full-wrench contact at `fixed_frame`
    (tested to 1e-9). Only `joints` (URDF names) move: those on the path from the fixed
    frame to the sensor and those of the free side; every other joint cannot change
    the measurement and is locked at 0.
    """

    label: str
    urdf: Path
    sensor: str
    fixed_frame: str
    gravity_m_per_s2: np.ndarray
    masses: list
    free_links: tuple[str, ...]
    free_side: str  # "child" or "parent"
    sign: float
    sensor_joint_id: int
    sensor_rotation: np.ndarray  # sensor frame in its parent joint's frame
    sensor_translation: np.ndarray
    fixed_joint_id: int
    fixed_rotation: np.ndarray
    fixed_translation: np.ndarray

    @property
    def sensor_frame(self) -> str:
        return self.sensor

    def gravity_in_sensor(self, q_si: np.ndarray) -> np.ndarray:
        """Gravity (m/s^2, n x 3) in the sensor frame, signed as the far side's weight acts
        on the reading: a point mass m at c on the free side reads f = m g, tau = c x m g
        with this g (minus the gravity when the free side is the parent side)."""
        q_si = np.atleast_2d(np.asarray(q_si, dtype=float))
        out = np.empty((q_si.shape[0], 3))
        for start in range(0, q_si.shape[0], WRENCH_CHUNK_ROWS):
            chunk = q_si[start: start + WRENCH_CHUNK_ROWS]
            rotations, _ = joint_placements_columns(self, chunk)
            sensor_rotation = np.einsum("acn,cb->abn", rotations[self.sensor_joint_id], self.sensor_rotation)
            fixed_rotation = np.einsum("acn,cb->abn", rotations[self.fixed_joint_id], self.fixed_rotation)
            gravity = np.einsum("abn,b->an", fixed_rotation, self.gravity_m_per_s2)
            out[start: start + len(chunk)] = self.sign * np.einsum("ban,bn->na", sensor_rotation, gravity)
        return out

    def point_mass_in_sensor_frame(self, mass: float, com_m: Sequence[float]) -> PointMass:
        """A payload (kg at `com_m` m in the sensor frame), as a point mass of the model."""
        position = self.sensor_rotation @ np.asarray(com_m, dtype=float) + self.sensor_translation
        return PointMass(self.sensor_joint_id, float(mass), position)

    @property
    def total_mass_kg(self) -> float:
        return float(sum(m.mass_kg for m in self.masses))

    def point_mass_in_frame(self, frame: str, mass: float, offset: Sequence[float]) -> PointMass:
        """A payload (kg at `offset` m in URDF frame `frame`); the frame must be on the free side."""
        model = self.model
        if not model.existFrame(frame):
            raise InputFileError(f"payload frame '{frame}' is not a frame of {self.label}")
        if frame not in self.free_links:
            raise InputFileError(f"payload frame '{frame}' is not on the free side of {self.sensor} "
                                 f"(held at {self.fixed_frame}): the sensor would not carry its weight")
        f = model.frames[model.getFrameId(frame)]
        return PointMass(int(f.parentJoint), float(mass), np.asarray(f.placement.act(np.asarray(offset, dtype=float))))

    def expected_wrench(self, q_si: np.ndarray, payloads: "RowPayloads | Sequence[Sequence[PointMass]] | None" = None
                        ) -> np.ndarray:
        """Expected measurement (n x 6: fx fy fz [N], tx ty tz [N m]) for postures (n x
        joints, rad), with the point masses each row carries beyond the model (`payloads`:
        a :class:`RowPayloads`, or a list of point masses per row)."""
        q_si = np.atleast_2d(np.asarray(q_si, dtype=float))
        if payloads is not None and not isinstance(payloads, RowPayloads):
            payloads = RowPayloads.of_rows(payloads)
        if q_si.shape[0] > WRENCH_CHUNK_ROWS:
            # chunk by chunk, on two threads (numpy releases the GIL in its loops): the same
            # numbers, in about two thirds of the time on two cores
            from concurrent.futures import ThreadPoolExecutor

            def chunk(k: int) -> np.ndarray:
                return self.expected_wrench(q_si[k: k + WRENCH_CHUNK_ROWS],
                                            None if payloads is None else payloads[k: k + WRENCH_CHUNK_ROWS])

            starts = range(0, q_si.shape[0], WRENCH_CHUNK_ROWS)
            with ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
                return np.vstack(list(pool.map(chunk, starts)))
        rotations, translations = joint_placements_columns(self, q_si)  # (joints, 3, 3, n), (joints, 3, n)
        mass, moment = _mass_moments(rotations, translations, self.masses, payloads)
        js, jf = self.sensor_joint_id, self.fixed_joint_id
        sensor_rotation = np.einsum("acn,cb->abn", rotations[js], self.sensor_rotation)
        sensor_position = np.einsum("acn,c->an", rotations[js], self.sensor_translation) + translations[js]
        fixed_rotation = np.einsum("acn,cb->abn", rotations[jf], self.fixed_rotation)
        gravity = np.einsum("abn,b->an", fixed_rotation, self.gravity_m_per_s2)  # in the root frame
        lever = moment - mass[None, :] * sensor_position
        force = mass[None, :] * gravity
        torque = np.stack([lever[1] * gravity[2] - lever[2] * gravity[1],
                           lever[2] * gravity[0] - lever[0] * gravity[2],
                           lever[0] * gravity[1] - lever[1] * gravity[0]])
        force_s = np.einsum("ban,bn->an", sensor_rotation, force)
        torque_s = np.einsum("ban,bn->an", sensor_rotation, torque)
        return self.sign * np.vstack([force_s, torque_s]).T


@dataclass(frozen=True)
class RowPayloads:
    """The point masses each row's free side carries beyond the model: row i carries
    `masses[index[i]]`. Rows are grouped by payload, so that a million rows of a few
    payloads cost a comparison per row and payload rather than a list per row."""

    masses: tuple  # of sequences of PointMass
    index: np.ndarray  # (rows,) into masses

    @classmethod
    def of_rows(cls, per_row: Sequence[Sequence[PointMass]]) -> "RowPayloads":
        """From a list of point masses per row; rows sharing one list object form one group."""
        ids = np.fromiter(map(id, per_row), dtype=np.uint64, count=len(per_row))
        _, first, index = np.unique(ids, return_index=True, return_inverse=True)
        return cls(tuple(per_row[k] for k in first), index.reshape(-1))

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, rows: slice) -> "RowPayloads":
        return RowPayloads(self.masses, self.index[rows])


def _mass_moments(rotations, translations, masses, payloads: RowPayloads | None) -> tuple[np.ndarray, np.ndarray]:
    """Per posture the free side's mass M (kg) and first moment sum m_i p_i (kg m, root
    frame): the model's `masses` on every row, and each row's payload point masses."""
    n = rotations.shape[-1]
    mass = np.zeros(n)
    moment = np.zeros((3, n))

    def accumulate(points: Sequence[PointMass], rows):
        by_joint: dict[int, list[float | np.ndarray]] = {}
        for point in points:  # one mass and first moment per joint frame
            entry = by_joint.setdefault(point.joint_id, [0.0, np.zeros(3)])
            entry[0] += point.mass_kg
            entry[1] = entry[1] + point.mass_kg * np.asarray(point.position_m)
        for j, (m, first) in by_joint.items():
            mass[rows] += m
            moment[:, rows] += np.einsum("acn,c->an", rotations[j][:, :, rows], first) + m * translations[j][:, rows]

    accumulate(masses, slice(None))
    if payloads is not None and n:
        if len(payloads) != n:
            raise ValueError(f"{len(payloads)} rows of payloads for {n} postures")
        for group, points in enumerate(payloads.masses):  # a row is in one group: their order is free
            rows = np.flatnonzero(payloads.index == group) if points else ()
            if len(rows):
                accumulate(points, rows)
    return mass, moment


def _frame_sensor(info: URDFInfo, frame: str, label: str) -> tuple:
    """An FT sensor declared by a frame (--sensor-frame): a link, or a joint (its child
    link's frame). It is cut at the joint above that link: what it measures is the wrench
    that the side beyond (the link, its subtree, any payload) exerts, child to parent, in
    the frame's axes, about its origin."""
    if frame in info.joints:
        joint, link = frame, info.joints[frame][2]
    elif frame in info.links:
        joint, link = info.parent_joint(frame), frame
        if joint is None:
            raise OptionError(f"--sensor-frame '{_shown(frame)}' is the root link of {label}: nothing is beyond it "
                              "on the robot's side; give the link or joint where the sensor is mounted")
    else:
        tools = [name for name in info.links if "tool" in name or name.endswith("ft") or "_ft_" in name]
        hint = f" (for example {', '.join(sorted(tools)[:4])})" if tools else ""
        raise OptionError(f"--sensor-frame '{_shown(frame)}' is neither a link nor a joint of {label}{hint}")
    return joint, np.eye(3), np.zeros(3), "frame:" + link, "child_to_parent"


def load_ft_sensor(
    model_name: str | None = None,
    urdf: Path | None = None,
    sensor: str | None = "r_arm_ft",
    fixed_frame: str | None = "root_link",
    gravity: Sequence[float] | None = None,
    sensor_frame: str | None = None,
) -> FTSensorModel:
    """The FT sensor `sensor` of a robot (icub-models name or URDF) held at `fixed_frame`,
    or a sensor at the link/joint `sensor_frame` of any URDF (see :func:`_frame_sensor`).
    `fixed_frame` None: the URDF's root link."""
    path, label = robot_urdf(model_name, urdf)
    info = read_urdf_info(path)
    fixed_frame = _held_frame(info, fixed_frame)
    if sensor_frame is not None:
        info.ft_sensors[sensor_frame] = _frame_sensor(info, sensor_frame, label)
        sensor = sensor_frame
    elif sensor is not None:
        from .icub import urdf_sensor_name

        sensor = urdf_sensor_name(sensor, info.ft_sensors)  # r_leg_ft also finds an older model's r_leg_ft_sensor
    gravity = _check_sensor_request(info, label, sensor, fixed_frame, gravity)
    joint, origin_rotation, origin_translation, frame_kind, direction = info.ft_sensors[sensor]
    if joint not in info.joints:
        raise InputFileError(f"URDF file {path}: sensor {sensor} names joint {joint}, which does not exist")
    free_side, free_links, needed = _sensor_sides(info, path, joint, frame_kind, fixed_frame)
    model = _reduced_model(path, needed)
    rotation, translation, sensor_joint_id = _sensor_placement(model, joint, info.joints[joint][1], frame_kind,
                                                               origin_rotation, origin_translation)
    sign = 1.0 if free_side == "child" else -1.0
    if direction == "parent_to_child":
        sign = -sign
    fixed = model.frames[model.getFrameId(fixed_frame)]
    names = tuple(model.names[j] for j in range(1, model.njoints))
    return FTSensorModel(
        **joint_space(model, names, path), label=label, urdf=path, sensor=sensor, fixed_frame=fixed_frame,
        gravity_m_per_s2=gravity, masses=_free_masses(model, info, free_links), free_links=tuple(sorted(free_links)),
        free_side=free_side, sign=sign, sensor_joint_id=sensor_joint_id, sensor_rotation=rotation,
        sensor_translation=translation, fixed_joint_id=int(fixed.parentJoint),
        fixed_rotation=np.asarray(fixed.placement.rotation), fixed_translation=np.asarray(fixed.placement.translation),
    )


def _held_frame(info, fixed_frame: str | None) -> str:
    """The frame the world holds: as given, or the URDF's root link (the default
    "root_link" names the iCub's root; any other URDF is held at its own root)."""
    if fixed_frame is None or (fixed_frame == "root_link" and "root_link" not in info.links):
        return info.root_link() or "root_link"
    return fixed_frame


def _check_sensor_request(info, label: str, sensor: str, fixed_frame: str, gravity) -> np.ndarray:
    """Refuse an unknown sensor or fixed frame and a meaningless gravity; returns gravity."""
    if sensor not in info.ft_sensors:
        known = ", ".join(sorted(info.ft_sensors)) or "none"
        raise OptionError(f"--sensor '{_shown(sensor)}' is not a six-axis FT sensor of {label} (its FT sensors: {known}; "
                          "for a sensor that the URDF declares only as a frame, give --sensor-frame FRAME)")
    if fixed_frame not in info.links:
        sole = [name for name in info.links if name.endswith("sole")]
        raise OptionError(f"--fixed-frame '{_shown(fixed_frame)}' is not a link of {label} "
                          f"(for example root_link{', ' + ', '.join(sorted(sole)) if sole else ''})")
    gravity = np.asarray(DEFAULT_GRAVITY if gravity is None else gravity, dtype=float)
    if gravity.shape != (3,) or not np.all(np.isfinite(gravity)) or np.linalg.norm(gravity) == 0:
        raise OptionError("--gravity must be three finite numbers gx,gy,gz, not all zero (m/s^2, fixed frame)")
    return gravity


def _sensor_sides(info, path: Path, joint: str, frame_kind: str, fixed_frame: str):
    """Which side of the sensor joint is free (away from the fixed frame), its links, and
    the movable joints the measurement depends on: those on the path from the fixed
    frame to the sensor and those of the free side."""
    _, parent_link, child_link = info.joints[joint]
    child_side = info.subtree(child_link)
    free_side = "parent" if fixed_frame in child_side else "child"
    free_links = child_side if free_side == "child" else set(info.links) - child_side
    fixed_chain = info.chain(fixed_frame)
    sensor_chain = info.chain(child_link if free_side == "parent" else parent_link)
    path_joints = set(fixed_chain) ^ set(sensor_chain)
    path_joints.discard(joint)
    free_joints = {name for name, (_, _, child) in info.joints.items() if child in free_links and name != joint}
    if frame_kind.startswith("frame:") and free_side == "child":
        path_joints.add(joint)  # a sensor frame below a moving joint turns with it
    movable = {name for name, (kind, _, _) in info.joints.items() if kind in MOVING_TYPES}
    unsupported = {name for name, (kind, _, _) in info.joints.items()
                   if kind not in (*MOVING_TYPES, "fixed") and name in path_joints | free_joints}
    if unsupported:
        kind = info.joints[sorted(unsupported)[0]][0]
        raise InputFileError(f"URDF file {path}: joint {sorted(unsupported)[0]} is {kind}; the FT sensor model "
                             "handles revolute, continuous, prismatic and fixed joints")
    return free_side, free_links, (path_joints | free_joints) & movable


def _reduced_model(path: Path, needed: set):
    """The Pinocchio model with every joint but `needed` locked at its neutral value."""
    import pinocchio as pin

    full = build_model(path)
    keep = {full.getJointId(name) for name in needed}
    lock = [j for j in range(1, full.njoints) if j not in keep]
    return pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full


def _free_masses(model, info, free_links) -> list:
    """The free side's links as point masses on their parent joints."""
    masses = []
    for link in sorted(free_links):
        mass, com = info.links.get(link, (0.0, np.zeros(3)))
        if mass <= 0 or not model.existFrame(link):
            continue
        f = model.frames[model.getFrameId(link)]
        masses.append(PointMass(int(f.parentJoint), float(mass), np.asarray(f.placement.act(com))))
    return masses


def _sensor_placement(model, joint: str, parent_link: str, frame_kind: str, origin_rotation, origin_translation):
    """The sensor frame's rotation and translation in its parent joint's frame, and that
    joint: the sensor joint's frame, a link's frame (--sensor-frame), the <sensor> tag's
    origin, or the parent link's frame."""
    import pinocchio as pin

    frame = model.frames[model.getFrameId(joint)]
    rotation = np.asarray(frame.placement.rotation)
    translation = np.asarray(frame.placement.translation)
    if frame_kind.startswith("frame:"):
        frame = model.frames[model.getFrameId(frame_kind.removeprefix("frame:"), pin.FrameType.BODY)]
        rotation = np.asarray(frame.placement.rotation)
        translation = np.asarray(frame.placement.translation)
    elif frame_kind == "sensor":
        translation = rotation @ origin_translation + translation
        rotation = rotation @ origin_rotation
    elif frame_kind == "parent":
        parent_frame = model.frames[model.getFrameId(parent_link)]
        rotation = np.asarray(parent_frame.placement.rotation)
        translation = np.asarray(parent_frame.placement.translation)
    return rotation, translation, int(frame.parentJoint)


def require_carried_load(sensor_model: FTSensorModel, payloads: dict) -> None:
    """Refuse a sensor that carries nothing: no mass beyond it in the URDF and no payload.
    Its reading would be its bias alone, which the model cannot tell from a calibration."""
    if sensor_model.total_mass_kg > 0 or any(payloads.values()):
        return
    side = "beyond" if sensor_model.free_side == "child" else "on the fixed frame's side of"
    raise DataError(f"sensor {sensor_model.sensor} of {sensor_model.label} carries no mass: no link {side} it has a "
                    "mass in the URDF and no payload is given, so the model expects a zero reading in every posture; "
                    "give --payloads (a known mass in a frame beyond the sensor), or identify the tool with "
                    "`calib payload`")


