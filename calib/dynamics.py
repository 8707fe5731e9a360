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


# --------------------------------------------------------------------------------------
# expected wrench at the arm FT sensor (in-situ calibration)


WRENCH_CHUNK_ROWS = 65536


@dataclass(frozen=True)
class PointMass:
    """A mass (kg) at a point (m) given in the frame of a Pinocchio joint."""

    joint_id: int
    mass_kg: float
    position_m: np.ndarray


def _urdf_tree(path: Path) -> tuple[dict[str, tuple[float, np.ndarray]], dict[str, list[str]], dict[str, str]]:
    """Link inertials (mass, COM in the link frame), children of each link, child link of each joint."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputFileError(f"URDF file {path} could not be parsed: {exc}") from None
    inertials: dict[str, tuple[float, np.ndarray]] = {}
    for link in root.findall("link"):
        inertial = link.find("inertial")
        mass = 0.0
        com = np.zeros(3)
        if inertial is not None:
            mass_node = inertial.find("mass")
            mass = float(mass_node.get("value", 0.0)) if mass_node is not None else 0.0
            origin = inertial.find("origin")
            if origin is not None and origin.get("xyz"):
                com = np.array([float(v) for v in origin.get("xyz").split()])
        inertials[link.get("name")] = (mass, com)
    children: dict[str, list[str]] = {}
    joint_child: dict[str, str] = {}
    for joint in root.findall("joint"):
        parent, child = joint.find("parent").get("link"), joint.find("child").get("link")
        children.setdefault(parent, []).append(child)
        joint_child[joint.get("name")] = child
    return inertials, children, joint_child


def _subtree(children: dict[str, list[str]], root: str) -> list[str]:
    found, stack = [], [root]
    while stack:
        link = stack.pop()
        found.append(link)
        stack.extend(children.get(link, []))
    return found


@dataclass
class SensorLoad:
    """Everything distal to an FT sensor, as point masses on the arm model's joints.

    Convention (the URDF's `child_to_parent`, frame `child`): the expected reading is the
    wrench the distal subtree (the sensor's child link and everything after it, plus any
    payload) exerts on the proximal side at rest, i.e. its weight: f = M g_s and
    tau = c_s x (M g_s), with g_s gravity in the sensor frame, c_s the subtree's centre of
    mass in the sensor frame, torque about the sensor frame's origin. N and N m.
    """

    arm: ArmModel
    sensor_frame: str
    sensor_frame_id: int
    masses: list[PointMass]
    distal_links: tuple[str, ...]

    @property
    def total_mass_kg(self) -> float:
        return float(sum(m.mass_kg for m in self.masses))

    def with_payloads(self, payloads: Sequence[tuple[str, float, Sequence[float]]]) -> "SensorLoad":
        """Add point masses (frame name, kg, COM offset in that frame, m); the frame must be distal."""
        added = list(self.masses)
        for frame, mass, offset in payloads:
            added.append(self.point_mass_in_frame(frame, mass, offset))
        return SensorLoad(self.arm, self.sensor_frame, self.sensor_frame_id, added, self.distal_links)

    def point_mass_in_frame(self, frame: str, mass: float, offset: Sequence[float]) -> PointMass:
        model = self.arm.model
        if not model.existFrame(frame):
            raise InputFileError(f"payload frame '{frame}' is not a frame of {self.arm.label}")
        if frame not in self.distal_links and not self._frame_is_distal(frame):
            raise InputFileError(f"payload frame '{frame}' is not distal to {self.sensor_frame}: "
                                 "the sensor would not feel its weight")
        f = model.frames[model.getFrameId(frame)]
        position = f.placement.act(np.asarray(offset, dtype=float))
        return PointMass(int(f.parentJoint), float(mass), np.asarray(position))

    def _frame_is_distal(self, frame: str) -> bool:
        model = self.arm.model
        f = model.frames[model.getFrameId(frame)]
        parent_frame = model.frames[f.parentFrame] if f.parentFrame < len(model.frames) else None
        return parent_frame is not None and parent_frame.name != frame and parent_frame.name in self.distal_links

    def expected_wrench(self, q_rad: np.ndarray, payload_masses: Sequence[Sequence[PointMass]] | None = None) -> np.ndarray:
        """Expected sensor wrench (n x 6: fx fy fz [N], tx ty tz [N m]) for postures (n x joints).

        `payload_masses[k]`, when given, adds point masses for row k (one list per row,
        usually shared between rows of one payload configuration).
        """
        q_rad = np.atleast_2d(np.asarray(q_rad, dtype=float))
        if q_rad.shape[0] > WRENCH_CHUNK_ROWS:  # bounded memory: (rows x joints x 3 x 3) per chunk
            return np.vstack([
                self.expected_wrench(q_rad[k : k + WRENCH_CHUNK_ROWS],
                                     None if payload_masses is None else payload_masses[k : k + WRENCH_CHUNK_ROWS])
                for k in range(0, q_rad.shape[0], WRENCH_CHUNK_ROWS)])
        n = q_rad.shape[0]
        rotations, translations = batch_joint_placements(self.arm, q_rad)  # indexed by joint id
        frame = self.arm.model.frames[self.sensor_frame_id]
        parent = frame.parentJoint
        sensor_rotation = rotations[:, parent] @ frame.placement.rotation
        sensor_translation = np.einsum("nij,j->ni", rotations[:, parent], frame.placement.translation) + translations[:, parent]
        mass = np.zeros(n)
        moment = np.zeros((n, 3))  # sum m_i p_i in the world frame

        def accumulate(point: PointMass, rows: np.ndarray | slice):
            j = point.joint_id
            world = np.einsum("nij,j->ni", rotations[rows, j], point.position_m) + translations[rows, j]
            mass[rows] += point.mass_kg
            moment[rows] += point.mass_kg * world

        for point in self.masses:
            accumulate(point, slice(None))
        if payload_masses is not None:
            groups: dict[int, list[int]] = {}
            for k, row in enumerate(payload_masses):
                groups.setdefault(id(row), []).append(k)
            for rows in groups.values():
                index = np.asarray(rows)
                for point in payload_masses[rows[0]]:
                    accumulate(point, index)
        gravity = self.arm.gravity_m_per_s2
        force_world = mass[:, None] * gravity[None, :]
        lever_world = moment - mass[:, None] * sensor_translation  # sum m_i (p_i - p_s)
        torque_world = np.cross(lever_world, gravity[None, :])
        # Express in the sensor frame: R^T v.
        force = np.einsum("nji,nj->ni", sensor_rotation, force_world)
        torque = np.einsum("nji,nj->ni", sensor_rotation, torque_world)
        return np.hstack([force, torque])


def _joint_axis(joint_model) -> np.ndarray:
    name = joint_model.shortname()
    fixed_axes = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
    if name in fixed_axes:
        return np.array(fixed_axes[name])
    if name == "JointModelRevoluteUnaligned":
        return np.asarray(joint_model.extract().axis, dtype=float)
    raise InputFileError(f"joint type {name} is not a revolute joint")


def batch_joint_placements(arm: ArmModel, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World placement of every joint frame for many postures at once (numpy, no Python loop
    over postures): oMi[j] = oMi[parent] * jointPlacement[j] * Rot(axis_j, q_j).

    Returns rotations (n, njoints, 3, 3) and translations (n, njoints, 3), index 0 the
    universe. Checked against Pinocchio's forwardKinematics by the tests.
    """
    model = arm.model
    q = arm.configuration(np.atleast_2d(q_rad))
    n = q.shape[0]
    rotations = np.empty((n, model.njoints, 3, 3))
    translations = np.empty((n, model.njoints, 3))
    rotations[:, 0] = np.eye(3)
    translations[:, 0] = 0.0
    for j in range(1, model.njoints):
        parent = model.parents[j]
        placement = model.jointPlacements[j]
        axis = _joint_axis(model.joints[j])
        angle = q[:, model.idx_qs[j]]
        k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
        motion = (np.eye(3)[None] + np.sin(angle)[:, None, None] * k[None]
                  + (1.0 - np.cos(angle))[:, None, None] * (k @ k)[None])
        fixed = rotations[:, parent] @ placement.rotation
        rotations[:, j] = fixed @ motion
        translations[:, j] = np.einsum("nij,j->ni", rotations[:, parent], placement.translation) + translations[:, parent]
    return rotations, translations


def sensor_load(arm: ArmModel, sensor_frame: str | None = None) -> SensorLoad:
    """The links distal to the arm FT sensor (`<side>_arm_ft_sensor`) as point masses."""
    model = arm.model
    sensor_frame = sensor_frame or f"{SIDES[arm.side]}_arm_ft_sensor"
    if not model.existFrame(sensor_frame):
        raise InputFileError(f"URDF file {arm.urdf} has no frame {sensor_frame} (the arm FT sensor)")
    inertials, children, joint_child = _urdf_tree(arm.urdf)
    if sensor_frame not in joint_child:
        raise InputFileError(f"URDF file {arm.urdf}: {sensor_frame} is not a joint whose child link could be weighed")
    distal = _subtree(children, joint_child[sensor_frame])
    masses = []
    for link in distal:
        mass, com = inertials.get(link, (0.0, np.zeros(3)))
        if mass <= 0 or not model.existFrame(link):
            continue
        frame = model.frames[model.getFrameId(link)]
        masses.append(PointMass(int(frame.parentJoint), mass, np.asarray(frame.placement.act(com))))
    return SensorLoad(arm=arm, sensor_frame=sensor_frame, sensor_frame_id=model.getFrameId(sensor_frame),
                      masses=masses, distal_links=tuple(distal))
