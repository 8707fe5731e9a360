"""Tool (payload) identification from static poses: mass, centre of mass, FT sensor bias.

Model and sign convention (the same as ft-insitu, ros2 ft_tools and kth force_torque_tools):
the reading is the wrench that the payload applies to the sensor, in the sensor frame,
torque about the sensor frame's origin. With gravity g (m/s^2, pointing down) expressed in
the sensor frame, a tool of mass m with its centre of mass at c (sensor frame) reads

    f = m g + f0,        tau = c x (m g) + t0 = -[g]x (m c) + t0,

linear in the ten parameters p = [m, m c (3), f0 (3), t0 (3)]. The force rows hold m and f0,
the torque rows m c and t0, so the least squares splits into two independent problems,
each with its own residual variance (N^2 and (N m)^2), from which the standard errors
come. A driver that publishes the opposite wrench (what the sensor applies to the tool)
is read with ``flip_sign`` (every reading negated).

Samples taken while the robot moves carry accelerations (the tool's inertia adds m a to
the force), so only static stretches are used (:mod:`calib.sources.static`): runs in
which every joint (or the sensor's orientation) moves slower than a threshold for a
minimum time, each averaged to one pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import DataError

# The gravity directions must span three dimensions: the smallest singular value of the
# poses' unit gravity directions (k x 3) over the largest below this means they lie near
# a plane (or a line). 0.1 is a spread of about 6 degrees out of the best plane (RMS).
MIN_DIRECTION_SPREAD = 0.1
MIN_POSES = 3


class NonPositiveMass(DataError):
    """The fit found a mass of zero or less: the readings look like minus the tool's wrench
    (a driver publishing the wrench on the tool, not on the sensor), or the sensor frame
    or the gravity is wrong. The command words what to try."""

    def __init__(self, mass_kg: float):
        self.mass_kg = mass_kg
        super().__init__(f"the fitted mass is {mass_kg:.4g} kg, not positive: the readings look like minus the tool's "
                         "wrench (a driver publishing the wrench on the tool, not on the sensor)")


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x for vectors (..., 3) -> (..., 3, 3), so that [v]x w = v x w."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def regressor(gravity_s: np.ndarray) -> np.ndarray:
    """Rows (k*6 x 10) of [f; tau] = A p for poses with gravity `gravity_s` (k x 3, m/s^2)."""
    g = np.atleast_2d(np.asarray(gravity_s, dtype=float))
    k = len(g)
    a = np.zeros((k, 6, 10))
    a[:, :3, 0] = g
    a[:, 3:, 1:4] = -skew(g)
    a[:, :3, 4:7] = np.eye(3)
    a[:, 3:, 7:10] = np.eye(3)
    return a.reshape(k * 6, 10)


def predicted_wrench(params: np.ndarray, gravity_s: np.ndarray) -> np.ndarray:
    """The model's readings (k x 6) for parameters p (10) and gravity (k x 3)."""
    return (regressor(gravity_s) @ np.asarray(params, dtype=float)).reshape(-1, 6)


# --------------------------------------------------------------------------------------
# the fit


@dataclass(frozen=True)
class PayloadFit:
    """The identified tool. Units: kg, m, N, N m; `std` the standard errors (same keys)."""

    mass_kg: float
    com_m: np.ndarray
    force_bias_n: np.ndarray
    torque_bias_nm: np.ndarray
    std: dict
    params: np.ndarray = field(repr=False)  # [m, m c, f0, t0]
    covariance: np.ndarray = field(repr=False)  # of params (10 x 10)
    residuals: np.ndarray = field(repr=False)  # k x 6 (N, N m)
    condition_number: float
    direction_spread: float
    force_rms_n: float
    torque_rms_nm: float
    n_poses: int
    rotation_rad: np.ndarray | None = None  # sensor axes relative to the model frame (--fit-rotation)
    rotation_std_rad: np.ndarray | None = None

    def summary(self) -> dict:
        document = {
            "mass_kg": float(self.mass_kg), "com_m": [float(v) for v in self.com_m],
            "force_bias_n": [float(v) for v in self.force_bias_n],
            "torque_bias_nm": [float(v) for v in self.torque_bias_nm],
            "std": {key: (float(value) if np.ndim(value) == 0 else [float(v) for v in value])
                    for key, value in self.std.items()},
            "condition_number": float(self.condition_number), "direction_spread": float(self.direction_spread),
            "force_rms_n": float(self.force_rms_n), "torque_rms_nm": float(self.torque_rms_nm),
            "n_poses": int(self.n_poses),
        }
        if self.rotation_rad is not None:
            document["rotation_deg"] = [float(v) for v in np.rad2deg(self.rotation_rad)]
            document["std"]["rotation_deg"] = [float(v) for v in np.rad2deg(self.rotation_std_rad)]
        return document


def _format_vector(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"


def check_directions(gravity_s: np.ndarray, where: str = "the static poses") -> float:
    """Refuse poses whose gravity directions do not span three dimensions; return the
    spread (smallest over largest singular value of the unit directions)."""
    g = np.atleast_2d(np.asarray(gravity_s, dtype=float))
    k = len(g)
    if k < MIN_POSES:
        raise DataError(f"{where}: {k} static pose(s); at least {MIN_POSES} with gravity in three independent "
                        "directions of the sensor frame are needed for the mass, centre of mass and bias; record more "
                        "poses (hold each still for the minimum time)")
    norms = np.linalg.norm(g, axis=1)
    if np.any(norms == 0):
        raise DataError(f"{where}: a pose has zero gravity (the gravity vector given is zero)")
    unit = g / norms[:, None]
    _, singular, vt = np.linalg.svd(unit, full_matrices=False)
    spread = float(singular[2] / singular[0])
    if singular[1] / singular[0] < MIN_DIRECTION_SPREAD:
        raise DataError(f"{where}: in all {k} poses gravity points along one axis of the sensor frame "
                        f"(+-{_format_vector(vt[0])}); poses with gravity in two more independent directions are "
                        "missing: tilt the sensor about two different horizontal axes")
    if spread < MIN_DIRECTION_SPREAD:
        raise DataError(f"{where}: the gravity directions of the {k} poses lie in one plane of the sensor frame "
                        f"(normal {_format_vector(vt[2])}, spread {spread:.3f} < {MIN_DIRECTION_SPREAD}); a third "
                        "independent direction is missing: add poses in which gravity has a component along that "
                        "normal")
    return spread


def _condition_number(a: np.ndarray) -> float:
    """Of the design with unit-norm columns (so that units do not count)."""
    norms = np.linalg.norm(a, axis=0)
    singular = np.linalg.svd(a / np.where(norms > 0, norms, 1.0), compute_uv=False)
    return float(singular[0] / singular[-1]) if singular[-1] > 0 else float("inf")


def _derived(params: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, dict]:
    """Centre of mass c = (m c) / m and every standard error, by the delta method."""
    mass = params[0]
    if not mass > 0:
        raise NonPositiveMass(float(mass))
    com = params[1:4] / mass
    jacobian = np.zeros((3, 10))
    jacobian[:, 0] = -params[1:4] / mass**2
    jacobian[:, 1:4] = np.eye(3) / mass
    com_cov = jacobian @ covariance @ jacobian.T
    std = {"mass_kg": float(np.sqrt(covariance[0, 0])), "com_m": np.sqrt(np.diag(com_cov)),
           "force_bias_n": np.sqrt(np.diag(covariance)[4:7]), "torque_bias_nm": np.sqrt(np.diag(covariance)[7:10])}
    return com, std


def fit_payload(gravity_s: np.ndarray, wrench: np.ndarray, where: str = "the static poses") -> PayloadFit:
    """Linear least squares of p = [m, m c, f0, t0] from poses (gravity k x 3, readings
    k x 6). Standard errors from the residuals: force rows (k*3 - 4 degrees of freedom)
    and torque rows (k*3 - 6) each with their own variance. Refuses fewer than 3 poses or
    gravity directions that do not span three dimensions (:func:`check_directions`)."""
    g = np.atleast_2d(np.asarray(gravity_s, dtype=float))
    w = np.atleast_2d(np.asarray(wrench, dtype=float))
    spread = check_directions(g, where)
    k = len(g)
    a = regressor(g).reshape(k, 6, 10)
    force_rows = a[:, :3, [0, 4, 5, 6]].reshape(-1, 4)
    torque_rows = a[:, 3:, [1, 2, 3, 7, 8, 9]].reshape(-1, 6)
    force_params, *_ = np.linalg.lstsq(force_rows, w[:, :3].ravel(), rcond=None)
    torque_params, *_ = np.linalg.lstsq(torque_rows, w[:, 3:].ravel(), rcond=None)
    params = np.empty(10)
    params[[0, 4, 5, 6]] = force_params
    params[[1, 2, 3, 7, 8, 9]] = torque_params
    residuals = w - predicted_wrench(params, g)
    force_var = float((residuals[:, :3] ** 2).sum() / (3 * k - 4))
    torque_var = float((residuals[:, 3:] ** 2).sum() / (3 * k - 6))
    covariance = np.zeros((10, 10))
    f_index, t_index = np.array([0, 4, 5, 6]), np.array([1, 2, 3, 7, 8, 9])
    covariance[np.ix_(f_index, f_index)] = force_var * np.linalg.inv(force_rows.T @ force_rows)
    covariance[np.ix_(t_index, t_index)] = torque_var * np.linalg.inv(torque_rows.T @ torque_rows)
    com, std = _derived(params, covariance)
    return PayloadFit(
        mass_kg=float(params[0]), com_m=com, force_bias_n=params[4:7].copy(), torque_bias_nm=params[7:10].copy(),
        std=std, params=params, covariance=covariance, residuals=residuals,
        condition_number=_condition_number(regressor(g)), direction_spread=spread,
        force_rms_n=float(np.sqrt(np.mean(residuals[:, :3] ** 2))),
        torque_rms_nm=float(np.sqrt(np.mean(residuals[:, 3:] ** 2))), n_poses=k,
    )


def rotation_matrix(rotation_vector: np.ndarray) -> np.ndarray:
    """exp([r]x) (Rodrigues)."""
    r = np.asarray(rotation_vector, dtype=float)
    angle = float(np.linalg.norm(r))
    if angle < 1e-12:
        return np.eye(3) + skew(r)
    k = skew(r / angle)
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def fit_payload_with_rotation(gravity_s: np.ndarray, wrench: np.ndarray,
                              where: str = "the static poses") -> PayloadFit:
    """The linear fit, then the ten parameters and the sensor's mounting rotation together
    by nonlinear least squares (scipy, Levenberg-Marquardt): the sensor's axes are the
    model frame's turned by R = exp([r]x), so gravity reads R^T g. Residuals are weighted
    by the linear fit's force and torque standard deviations; standard errors from the
    Jacobian at the solution. r is a small angle: the URDF frame is nearly right."""
    from scipy.optimize import least_squares

    linear = fit_payload(gravity_s, wrench, where)
    g = np.atleast_2d(np.asarray(gravity_s, dtype=float))
    w = np.atleast_2d(np.asarray(wrench, dtype=float))
    k = len(g)
    if 6 * k - 13 <= 0:
        raise DataError(f"{where}: {k} poses cannot determine the ten parameters and the rotation; record at least 3")
    scale = np.array([max(linear.force_rms_n, 1e-9)] * 3 + [max(linear.torque_rms_nm, 1e-12)] * 3)

    def residual(x: np.ndarray) -> np.ndarray:
        turned = g @ rotation_matrix(x[10:])  # rows: (R^T g)^T = g^T R
        return ((w - predicted_wrench(x[:10], turned)) / scale).ravel()

    start = np.concatenate([linear.params, np.zeros(3)])
    solution = least_squares(residual, start, method="lm", x_scale="jac")
    dof = 6 * k - 13
    jacobian = solution.jac
    sigma2 = float((solution.fun**2).sum() / dof)
    try:
        covariance = sigma2 * np.linalg.inv(jacobian.T @ jacobian)
    except np.linalg.LinAlgError:
        raise DataError(f"{where}: the poses do not determine the mounting rotation; add poses in other "
                        "orientations") from None
    params = solution.x[:10]
    turned = g @ rotation_matrix(solution.x[10:])
    residuals = w - predicted_wrench(params, turned)
    com, std = _derived(params, covariance[:10, :10])
    return PayloadFit(
        mass_kg=float(params[0]), com_m=com, force_bias_n=params[4:7].copy(), torque_bias_nm=params[7:10].copy(),
        std=std, params=params.copy(), covariance=covariance[:10, :10], residuals=residuals,
        condition_number=_condition_number(jacobian), direction_spread=linear.direction_spread,
        force_rms_n=float(np.sqrt(np.mean(residuals[:, :3] ** 2))),
        torque_rms_nm=float(np.sqrt(np.mean(residuals[:, 3:] ** 2))), n_poses=k,
        rotation_rad=solution.x[10:].copy(), rotation_std_rad=np.sqrt(np.diag(covariance)[10:]),
    )


# --------------------------------------------------------------------------------------
# parameter files of other tools


def ft_tools_parameters(fit: PayloadFit) -> dict:
    """The calibration file of ros2 ft_tools (FtParameters::from_yaml): mass,
    sensor_frame_to_com, force_offset, torque_offset, in its model f = m g + f0,
    tau = com x (m g) + tau0 with g in the sensor frame: the same as ours."""
    return {"mass": float(fit.mass_kg), "sensor_frame_to_com": [float(v) for v in fit.com_m],
            "force_offset": [float(v) for v in fit.force_bias_n],
            "torque_offset": [float(v) for v in fit.torque_bias_nm]}


def force_torque_tools_parameters(fit: PayloadFit, sensor_frame: str) -> dict:
    """The parameters of kth force_torque_tools' gravity_compensation node: bias (6: f0,
    t0), gripper_mass, gripper_com_frame_id (the sensor frame, in which the centre of mass
    is given), gripper_com_child_frame_id (the frame it broadcasts at the centre of mass),
    gripper_com_pose (x y z roll pitch yaw; the orientation is not used)."""
    return {"bias": [float(v) for v in np.concatenate([fit.force_bias_n, fit.torque_bias_nm])],
            "gripper_mass": float(fit.mass_kg), "gripper_com_frame_id": sensor_frame,
            "gripper_com_child_frame_id": f"{sensor_frame}_payload_com",
            "gripper_com_pose": [float(v) for v in fit.com_m] + [0.0, 0.0, 0.0]}


# The kth file's first line: its sign convention, since kth's PR #18 (2021) negated the
# gravity in gravity_compensation (a comment: rosparam load ignores it).
KTH_SIGN_COMMENT = ("# sign convention of kth force_torque_tools from PR #18 (2021) on: compensated = raw - bias - "
                    "m g, torque - c x (m g), g the gravity (pointing down) in the sensor frame; a gravity_compensation "
                    "older than PR #18 adds m g instead (the opposite sign)\n")


def parameters_yaml(document: dict) -> str:
    """YAML of a flat mapping of numbers, strings and lists of numbers, in the order given,
    numbers written with 17 significant digits (read back exactly)."""
    import yaml

    return yaml.safe_dump(document, sort_keys=False, default_flow_style=None, width=1000)
