"""What is specific to the iCub: the icub-models lookup, the arm's joints, the parts and
ports of its yarpdatadumper logs, and the shoulder's cable differential.

Every other module of :mod:`calib.robot` serves any URDF; this one holds the iCub's
names and tables (docs/formats.md, yarpdatadumper logs; docs/procedures.md, shoulder
coupling).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import OptionError

ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_prosup", "wrist_pitch", "wrist_yaw")
MAIN_JOINTS = ARM_JOINTS[:4]
SIDES = {"right": "r", "left": "l"}
DEFAULT_MODEL = "iCubGenova04"

# iCub's parts with the URDF names of the joints of their stateExt:o groups, in order (the
# hands and eyes after the named joints are not in the URDF and are ignored), and the
# part and port of each FT sensor (docs/formats.md, yarpdatadumper logs).
ICUB_PARTS: dict[str, tuple[str, ...]] = {
    "torso": ("torso_yaw", "torso_roll", "torso_pitch"),
    "head": ("neck_pitch", "neck_roll", "neck_yaw"),
    **{f"{side}_leg": tuple(f"{p}_{j}" for j in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll"))
       for side, p in (("left", "l"), ("right", "r"))},
    **{f"{side}_arm": tuple(f"{p}_{j}" for j in ARM_JOINTS) for side, p in (("left", "l"), ("right", "r"))},
}
_SENSORS: dict[str, tuple[str, str]] = {
    **{f"{p}_arm_ft": (f"{side}_arm", "analog:o") for side, p in (("left", "l"), ("right", "r"))},
    **{f"{p}_leg_ft": (f"{side}_leg", "analog:o") for side, p in (("left", "l"), ("right", "r"))},
    **{f"{p}_foot_ft": (f"{side}_foot", "analog:o") for side, p in (("left", "l"), ("right", "r"))},
}
# URDFs from before icub-models 2 name the same sensors r_leg_ft_sensor, ...: the port map
# knows both names, so that a model's sensor finds its port whichever it uses.
LEGACY_SENSOR_SUFFIX = "_sensor"
ICUB_SENSORS: dict[str, tuple[str, str]] = {
    **_SENSORS, **{name + LEGACY_SENSOR_SUFFIX: port for name, port in _SENSORS.items()}}


def urdf_sensor_name(name: str, urdf_sensors) -> str:
    """The name under which a URDF declares the sensor asked for as `name`: itself, or its
    other iCub spelling (r_leg_ft in icub-models 2 and later, r_leg_ft_sensor before);
    `name` when the URDF has neither (the caller refuses it)."""
    if name in urdf_sensors:
        return name
    other = (name[:-len(LEGACY_SENSOR_SUFFIX)] if name.endswith("_ft" + LEGACY_SENSOR_SUFFIX)
             else name + LEGACY_SENSOR_SUFFIX if name.endswith("_ft") else None)
    return other if other in urdf_sensors else name


def available_models() -> list[str]:
    """The robots of the `icub-models` package."""
    import icub_models

    return sorted(icub_models.get_robot_names())


def model_path(name: str) -> Path:
    """URDF of an `icub-models` robot; refuses unknown names, listing the known ones."""
    import icub_models

    names = available_models()
    if name not in names:
        raise OptionError(f"unknown model '{name}'; available in icub-models: {', '.join(names)}")
    return Path(icub_models.get_model_file(name))


def check_side(side: str) -> str:
    """The URDF prefix (r, l) of an arm side; refuses anything but right and left."""
    if side not in SIDES:
        from ..io import shown

        raise OptionError(f"--side must be right or left, not '{shown(side)}'")
    return SIDES[side]


def arm_short_names(joints, side: str) -> dict[str, str]:
    """The --side arm's short names (shoulder_pitch) of the URDF joints among `joints`
    (r_shoulder_pitch): short name -> URDF name, the aliases a log's columns may use."""
    prefix = f"{SIDES[side]}_"
    return {joint[len(prefix):]: joint for joint in joints
            if joint.startswith(prefix) and joint[len(prefix):] in ARM_JOINTS}


# --------------------------------------------------------------------------------------
# the shoulder's cable differential


PULLEY_RATIO = 40.0 / 65.0


@dataclass(frozen=True)
class ShoulderCoupling:
    """Shoulder cable differential of the iCub arm (docs/procedures.md, shoulder coupling,
    *derived*).

    Motor angles phi = T theta, theta = (pitch, roll, yaw), from the gear-train fundamental
    circuits with the pulley ratio r = 40/65:

        T = [[1, 0, 0], [-1/r, 1/r, 0], [-1/r, 1/r, -1/r]].

    Virtual work, xi . phi_dot = tau . theta_dot for every motion, gives the joint torques
    from the motor torques, tau = T^T xi, hence xi = T^-T tau. T^-T is computed here, not
    copied: the thesis's printed equation 3.16 has the second row's sign wrong and does
    not invert T^T. The joint angles follow from the motor encoders as theta = T^-1 phi;
    in particular the yaw, which no joint encoder measures, is r (phi_2 - phi_3).
    """

    r: float
    T: np.ndarray
    T_transpose: np.ndarray
    T_inverse_transpose: np.ndarray
    T_inverse: np.ndarray

    def motor_angles(self, theta: np.ndarray) -> np.ndarray:
        return self.T @ np.asarray(theta, dtype=float)

    def joint_angles(self, phi: np.ndarray) -> np.ndarray:
        """theta = T^-1 phi (the encoder mapping)."""
        return self.T_inverse @ np.asarray(phi, dtype=float)

    def joint_torques(self, xi: np.ndarray) -> np.ndarray:
        return self.T_transpose @ np.asarray(xi, dtype=float)

    def motor_torques(self, tau: np.ndarray) -> np.ndarray:
        return self.T_inverse_transpose @ np.asarray(tau, dtype=float)

    def summary(self) -> dict:
        return {
            "r": self.r,
            "T": self.T.tolist(),
            "T_transpose": self.T_transpose.tolist(),
            "T_inverse_transpose": self.T_inverse_transpose.tolist(),
            "encoder_mapping_T_inverse": self.T_inverse.tolist(),
        }


def shoulder_coupling(r: float = PULLEY_RATIO) -> ShoulderCoupling:
    if not np.isfinite(r) or r == 0:
        raise OptionError(f"--r must be a finite non-zero pulley ratio, not {r}")
    T = np.array([[1.0, 0.0, 0.0], [-1.0 / r, 1.0 / r, 0.0], [-1.0 / r, 1.0 / r, -1.0 / r]])
    T_inverse = np.linalg.inv(T)
    T_inverse[np.abs(T_inverse) < 1e-12] = 0.0  # exact zeros (and no -0) where the algebra has them
    return ShoulderCoupling(r=r, T=T, T_transpose=T.T.copy(), T_inverse_transpose=T_inverse.T.copy(), T_inverse=T_inverse)
