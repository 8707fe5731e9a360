"""Reading a URDF: what the statics need from its XML (read with defusedxml), and the
Pinocchio model Pinocchio builds from it (fixed base: the URDF's root link).

The XML is read for what Pinocchio does not keep: the links' masses and centres of mass
by link name, the joints' types and links, and the robotology ``<sensor
type="force_torque">`` tags. defusedxml refuses entity declarations and external
resources, as for wholeBodyDynamics' files (:mod:`calib.wbd`).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import InputFileError, OptionError
from .icub import DEFAULT_MODEL, model_path

# the URDF joint types a model moves; "fixed" joints are merged by Pinocchio
MOVING_TYPES = ("revolute", "continuous", "prismatic")

# Bounds on a URDF, 20 and 5 times the largest real ones at hand (TIAGo dual 0.21 MB and
# 220 joints, iCub 0.17 MB and 213 joints, both without meshes, which a URDF only names):
# past them Pinocchio's parser runs for minutes in native code, deaf to Ctrl-C and SIGTERM,
# and a chain some thousands of joints deep overflows its stack (a crash, not an error).
URDF_MAX_BYTES = 4 * 1024 * 1024
URDF_MAX_JOINTS = 1000
# A link heavier than this (kg) is a typing or unit error, not a robot's (a whole
# industrial robot weighs some tonnes).
URDF_MAX_MASS_KG = 1e6


def _floats(text: str, path: Path, where: str, count: int) -> np.ndarray:
    """`count` numbers of an XML attribute; a refusal naming the file and element otherwise."""
    from ..io import shown

    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        values = None
    if values is None or values.shape != (count,) or not np.all(np.isfinite(values)):
        wanted = "a finite number" if count == 1 else f"{count} finite numbers"
        raise InputFileError(f"URDF file {path}: {where} is '{shown(text)}', not {wanted}")
    return values


def _origin(element, path: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    origin = element.find("origin") if element is not None else None
    xyz = np.zeros(3)
    rpy = np.zeros(3)
    if origin is not None:
        if origin.get("xyz"):
            xyz = _floats(origin.get("xyz"), path, f"{where}: origin xyz", 3)
        if origin.get("rpy"):
            rpy = _floats(origin.get("rpy"), path, f"{where}: origin rpy", 3)
    return xyz, rpy


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class URDFInfo:
    """What the statics need from a URDF.

    `links`: name -> (mass kg, COM in the link frame); `joints`: name -> (type, parent
    link, child link); `ft_sensors`: name -> (joint, origin rotation, origin translation,
    frame, measure direction) from the URDF's top-level ``<sensor type="force_torque">``.
    """

    links: dict
    joints: dict
    ft_sensors: dict

    def parent_joint(self, link: str) -> str | None:
        return self._parent_joint.get(link)

    @property
    def _parent_joint(self) -> dict:
        return {child: name for name, (_, _, child) in self.joints.items()}

    def root_link(self) -> str | None:
        """The link that is no joint's child."""
        children = {child for _, _, child in self.joints.values()}
        return next((name for name in self.links if name not in children), None)

    def chain(self, link: str) -> list[str]:
        """Joints from the root down to `link` (root first)."""
        parent_joint = self._parent_joint
        chain = []
        while link in parent_joint:
            joint = parent_joint[link]
            chain.append(joint)
            link = self.joints[joint][1]
        return chain[::-1]

    def subtree(self, link: str) -> set[str]:
        children: dict[str, list[str]] = {}
        for _, parent, child in self.joints.values():
            children.setdefault(parent, []).append(child)
        found, stack = set(), [link]
        while stack:
            current = stack.pop()
            found.add(current)
            stack.extend(children.get(current, []))
        return found


def _parse(path: Path):
    import defusedxml.ElementTree as ET

    try:
        size = os.stat(path).st_size
    except OSError:
        size = 0  # the parse names what is wrong
    if size > URDF_MAX_BYTES:
        raise InputFileError(f"URDF file {path} is {size / 2**20:.1f} MB; calib reads URDFs up to "
                             f"{URDF_MAX_BYTES // 2**20} MB (a robot's URDF without meshes is well under 1 MB): is it "
                             "the robot's URDF?")
    try:
        return ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputFileError(f"URDF file {path} could not be parsed: {exc}") from None
    except Exception as exc:  # defusedxml's refusals (entities, external resources)
        raise InputFileError(f"URDF file {path}: refused ({type(exc).__name__}); entity declarations are not "
                             "accepted") from None


def read_urdf_info(path: Path) -> URDFInfo:
    """The links, joints and FT sensors of a URDF, refusing (one line naming the file and
    the link or joint) a mass that is not a finite number >= 0 kg, a joint without its
    parent or child link, and links that do not form a tree (a link that is the child of
    two joints, a loop), which would make every walk of the tree run forever."""
    root = _parse(path)
    links = {_name(link, "link", path): _link_inertia(link, path) for link in root.findall("link")}
    joints = {}
    if len(root.findall("joint")) > URDF_MAX_JOINTS:
        raise InputFileError(f"URDF file {path} has {len(root.findall('joint'))} joints; calib reads URDFs of up to "
                             f"{URDF_MAX_JOINTS} (real robots have some tens to a few hundred): is it the robot's URDF?")
    for joint in root.findall("joint"):
        name = _name(joint, "joint", path)
        joints[name] = (joint.get("type"), _joint_link(joint, "parent", name, path),
                        _joint_link(joint, "child", name, path))
    _check_tree(joints, path)
    sensors = {}
    for sensor in root.findall("sensor"):
        if sensor.get("type") != "force_torque" or sensor.find("parent") is None:
            continue
        joint = sensor.find("parent").get("joint")
        ft = sensor.find("force_torque")
        frame = (ft.findtext("frame") if ft is not None else None) or "child"
        direction = (ft.findtext("measure_direction") if ft is not None else None) or "child_to_parent"
        xyz, rpy = _origin(sensor, path, f"sensor {_shown_name(sensor.get('name'))}")
        sensors[sensor.get("name")] = (joint, rpy_matrix(rpy), xyz, frame.strip(), direction.strip())
    return URDFInfo(links=links, joints=joints, ft_sensors=sensors)


def _shown_name(name: str | None) -> str:
    from ..io import shown

    return shown(name)


def _name(element, kind: str, path: Path) -> str:
    name = element.get("name")
    if not name:
        raise InputFileError(f"URDF file {path}: a <{kind}> has no name; give every {kind} a name")
    return name


def _link_inertia(link, path: Path) -> tuple[float, np.ndarray]:
    """(mass kg, COM in the link frame) of a link; no <inertial>: massless."""
    where = f"link {_shown_name(link.get('name'))}"
    inertial = link.find("inertial")
    if inertial is None:
        return 0.0, np.zeros(3)
    mass_node = inertial.find("mass")
    mass = 0.0
    if mass_node is not None:
        text = mass_node.get("value")
        if text is None:
            raise InputFileError(f"URDF file {path}: {where} has a <mass> without a value; give value=\"KG\"")
        mass = float(_floats(text, path, f"{where}: mass", 1)[0])
        if mass < 0:
            raise InputFileError(f"URDF file {path}: {where} has mass {text.strip()} kg, which is negative; "
                                 "a link's mass must be >= 0 kg")
        if mass > URDF_MAX_MASS_KG:
            raise InputFileError(f"URDF file {path}: {where} has mass {text.strip()} kg, more than "
                                 f"{URDF_MAX_MASS_KG:.0e} kg: not a link's mass (a unit or a typing error?)")
    return mass, _origin(inertial, path, f"{where} <inertial>")[0]


def _joint_link(joint, side: str, name: str, path: Path) -> str:
    node = joint.find(side)
    link = node.get("link") if node is not None else None
    if not link:
        raise InputFileError(f"URDF file {path}: joint {_shown_name(name)} has no <{side} link=\"...\"/>; "
                             f"every joint needs its {side} link")
    return link


def _check_tree(joints: dict, path: Path) -> None:
    """Refuse joints that do not form a tree: a link that is the child of two joints, or
    a loop of joints (each link's walk to the root must end). Linear in the joints."""
    parent_joint: dict[str, str] = {}
    for name, (_, _, child) in joints.items():
        if child in parent_joint:
            raise InputFileError(f"URDF file {path}: link {_shown_name(child)} is the child of two joints "
                                 f"({_shown_name(parent_joint[child])} and {_shown_name(name)}); "
                                 "a URDF's links must form a tree")
        parent_joint[child] = name
    rooted: set[str] = set()
    for start in parent_joint:
        walked, link = {}, start  # a dict: ordered, O(1) membership
        while link in parent_joint and link not in rooted:
            if link in walked:
                raise InputFileError(f"URDF file {path}: the joints from link {_shown_name(link)} form a loop "
                                     f"(joint {_shown_name(parent_joint[link])}); a URDF's links must form a tree")
            walked[link] = None
            link = joints[parent_joint[link]][1]
        rooted.update(walked)


def robot_urdf(model_name: str | None, urdf: Path | None) -> tuple[Path, str]:
    """Path and label of the robot model of --model / --urdf (default: the iCub of
    icub-models, DEFAULT_MODEL)."""
    if model_name is not None and urdf is not None:
        raise OptionError("give either --model or --urdf, not both")
    if urdf is not None:
        from ..io import require_file

        path = require_file(Path(urdf), "URDF")
        return path, path.name
    return model_path(model_name or DEFAULT_MODEL), model_name or DEFAULT_MODEL


def ft_sensor_names(model_name: str | None = None, urdf: Path | None = None) -> list[str]:
    path, _ = robot_urdf(model_name, urdf)
    return sorted(read_urdf_info(path).ft_sensors)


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


def build_model(path: Path):
    """Pinocchio's model of a URDF (fixed base); urdfdom's complaint as one line on failure.
    The XML is checked first (:func:`read_urdf_info`), so that every command refuses a
    bad mass, a joint without its links or a loop in the same words."""
    import pinocchio as pin

    read_urdf_info(path)

    with _captured_native_output() as messages:
        try:
            full = pin.buildModelFromUrdf(str(path))
            failure = None
        except (ValueError, RuntimeError) as exc:
            full, failure = None, exc
    if failure is not None:
        detail = next((m for m in messages if m.lower().startswith("error")), str(failure))
        raise InputFileError(f"URDF file {path} does not load: {detail.removeprefix('Error:').strip()}")
    return full
