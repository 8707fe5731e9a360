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

from dataclasses import dataclass, field, replace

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


def regressor(gravity_s: np.ndarray, sessions: np.ndarray | None = None) -> np.ndarray:
    """Rows (k*6 x (4 + 6 S)) of [f; tau] = A p for poses with gravity `gravity_s` (k x 3,
    m/s^2): p = [m, m c, then per session f0 (3), t0 (3)]. `sessions` (k integers 0..S-1)
    gives each pose's session (a sensor zeroed anew has its own bias); None: one session,
    the ten columns [m, m c, f0, t0]."""
    g = np.atleast_2d(np.asarray(gravity_s, dtype=float))
    k = len(g)
    index = np.zeros(k, dtype=int) if sessions is None else np.asarray(sessions, dtype=int)
    n_sessions = int(index.max()) + 1 if k else 1
    a = np.zeros((k, 6, 4 + 6 * n_sessions))
    a[:, :3, 0] = g
    a[:, 3:, 1:4] = -skew(g)
    rows = np.arange(k)
    for axis in range(6):
        a[rows, axis, 4 + 6 * index + axis] = 1.0
    return a.reshape(k * 6, -1)


def predicted_wrench(params: np.ndarray, gravity_s: np.ndarray, sessions: np.ndarray | None = None) -> np.ndarray:
    """The model's readings (k x 6) for parameters p (:func:`regressor`) and gravity (k x 3)."""
    return (regressor(gravity_s, sessions) @ np.asarray(params, dtype=float)).reshape(-1, 6)


# --------------------------------------------------------------------------------------
# the fit


@dataclass(frozen=True)
class SessionBias:
    """The bias of one session (the sensor zeroed once): N, N m, with standard errors.
    `from_others`: a session of one pose, whose bias is its reading minus the tool fitted
    from the other sessions (it tells nothing about the tool)."""

    name: str
    n_poses: int
    force_bias_n: np.ndarray
    torque_bias_nm: np.ndarray
    force_bias_std_n: np.ndarray
    torque_bias_std_nm: np.ndarray

    @property
    def from_others(self) -> bool:
        return self.n_poses == 1

    def summary(self) -> dict:
        return {"name": self.name, "n_poses": int(self.n_poses), "from_others": self.from_others,
                "force_bias_n": [float(v) for v in self.force_bias_n],
                "torque_bias_nm": [float(v) for v in self.torque_bias_nm],
                "std": {"force_bias_n": [float(v) for v in self.force_bias_std_n],
                        "torque_bias_nm": [float(v) for v in self.torque_bias_std_nm]}}


@dataclass(frozen=True)
class PayloadFit:
    """The identified tool. Units: kg, m, N, N m; `std` the standard errors (same keys).
    With sessions, `force_bias_n` and `torque_bias_nm` are the last session's (the zero the
    sensor was left with) and `sessions` holds every session's."""

    mass_kg: float
    com_m: np.ndarray
    force_bias_n: np.ndarray
    torque_bias_nm: np.ndarray
    std: dict
    params: np.ndarray = field(repr=False)  # [m, m c, (f0, t0) per session]
    covariance: np.ndarray = field(repr=False)  # of params
    residuals: np.ndarray = field(repr=False)  # k x 6 (N, N m)
    condition_number: float
    direction_spread: float
    force_rms_n: float
    torque_rms_nm: float
    n_poses: int
    rotation_rad: np.ndarray | None = None  # sensor axes relative to the model frame (--fit-rotation)
    rotation_std_rad: np.ndarray | None = None
    sessions: tuple[SessionBias, ...] | None = None
    session_index: np.ndarray | None = field(default=None, repr=False)  # per pose, 0..S-1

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
        if self.sessions is not None:
            document["sessions"] = [session.summary() for session in self.sessions]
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


def session_indices(labels) -> tuple[np.ndarray, tuple[str, ...]]:
    """Per pose the index of its session label (0..S-1, in order of first appearance), and
    the labels."""
    names = tuple(dict.fromkeys(str(label) for label in labels))
    lookup = {name: i for i, name in enumerate(names)}
    return np.array([lookup[str(label)] for label in labels], dtype=int), names


def check_sessions(gravity_s: np.ndarray, index: np.ndarray, names, where: str = "the static poses") -> float:
    """Refuse sessions that together cannot determine the tool; return their spread.

    Each session's bias absorbs its poses' mean, so only the changes of gravity within a
    session inform the tool: the mass needs one, the centre of mass two independent ones
    (sum over the poses of [dg]x^T [dg]x is singular when the changes lie on one line).
    The spread is the second over the first singular value of the unit gravity directions
    less their session's mean, pooled over the sessions (from 0 to 1)."""
    g = np.atleast_2d(np.asarray(gravity_s, dtype=float))
    norms = np.linalg.norm(g, axis=1)
    if np.any(norms == 0):
        raise DataError(f"{where}: a pose has zero gravity (the gravity vector given is zero)")
    unit = g / norms[:, None]
    counts = np.bincount(index, minlength=len(names))
    if counts.max() < 2:
        raise DataError(f"{where}: every one of the {len(names)} sessions has one pose; each session's bias takes up "
                        "its pose, so nothing is left for the tool: record at least two poses in two sessions (or "
                        f"{MIN_POSES} in one) without zeroing the sensor between them")
    means = np.stack([unit[index == s].mean(axis=0) for s in range(len(names))])
    _, singular, vt = np.linalg.svd(unit - means[index], full_matrices=False)
    spread = float(singular[1] / singular[0])
    if spread < MIN_DIRECTION_SPREAD:
        raise DataError(f"{where}: within the sessions gravity changes along one line only "
                        f"(+-{_format_vector(vt[0])}, spread {spread:.3f} < {MIN_DIRECTION_SPREAD}); the centre of "
                        "mass needs changes in two independent directions without zeroing the sensor: tilt it about "
                        "two different horizontal axes within one session (or one in each of two sessions)")
    k, n = len(g), len(names)
    if 3 * k - 3 - 3 * n < 1:
        raise DataError(f"{where}: {k} poses in {n} sessions leave no degree of freedom for the noise (the torque "
                        "rows have as many unknowns as readings): record more poses within the sessions")
    return spread


def _condition_number(a: np.ndarray) -> float:
    """Of the design with unit-norm columns (so that units do not count)."""
    norms = np.linalg.norm(a, axis=0)
    singular = np.linalg.svd(a / np.where(norms > 0, norms, 1.0), compute_uv=False)
    return float(singular[0] / singular[-1]) if singular[-1] > 0 else float("inf")


def _derived(params: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, dict]:
    """Centre of mass c = (m c) / m and every standard error, by the delta method; the
    bias is the last session's (columns -6 to -1)."""
    mass = params[0]
    if not mass > 0:
        raise NonPositiveMass(float(mass))
    com = params[1:4] / mass
    jacobian = np.zeros((3, len(params)))
    jacobian[:, 0] = -params[1:4] / mass**2
    jacobian[:, 1:4] = np.eye(3) / mass
    com_cov = jacobian @ covariance @ jacobian.T
    variance = np.diag(covariance)
    std = {"mass_kg": float(np.sqrt(covariance[0, 0])), "com_m": np.sqrt(np.diag(com_cov)),
           "force_bias_n": np.sqrt(variance[-6:-3]), "torque_bias_nm": np.sqrt(variance[-3:])}
    return com, std


def _session_biases(params, covariance, index, names) -> tuple[SessionBias, ...]:
    std = np.sqrt(np.diag(covariance))
    counts = np.bincount(index, minlength=len(names))
    return tuple(SessionBias(name=name, n_poses=int(counts[s]), force_bias_n=params[4 + 6 * s: 7 + 6 * s].copy(),
                             torque_bias_nm=params[7 + 6 * s: 10 + 6 * s].copy(),
                             force_bias_std_n=std[4 + 6 * s: 7 + 6 * s], torque_bias_std_nm=std[7 + 6 * s: 10 + 6 * s])
                 for s, name in enumerate(names))


def _blocks(n_params: int) -> tuple[np.ndarray, np.ndarray]:
    """The parameter columns of the force rows (m and every f0) and of the torque rows."""
    sessions = (n_params - 4) // 6
    force = np.concatenate([[0], *[4 + 6 * s + np.arange(3) for s in range(sessions)]])
    torque = np.concatenate([[1, 2, 3], *[7 + 6 * s + np.arange(3) for s in range(sessions)]])
    return force, torque


def _linear_solution(g: np.ndarray, w: np.ndarray, index: np.ndarray | None):
    """Least squares of the force and torque rows apart, each with its own residual
    variance: (params, covariance, residuals)."""
    k = len(g)
    design = regressor(g, index).reshape(k, 6, -1)
    f_index, t_index = _blocks(design.shape[2])
    force_rows = design[:, :3][:, :, f_index].reshape(-1, len(f_index))
    torque_rows = design[:, 3:][:, :, t_index].reshape(-1, len(t_index))
    force_params, *_ = np.linalg.lstsq(force_rows, w[:, :3].ravel(), rcond=None)
    torque_params, *_ = np.linalg.lstsq(torque_rows, w[:, 3:].ravel(), rcond=None)
    params = np.empty(design.shape[2])
    params[f_index] = force_params
    params[t_index] = torque_params
    residuals = w - predicted_wrench(params, g, index)
    force_var = float((residuals[:, :3] ** 2).sum() / (3 * k - len(f_index)))
    torque_var = float((residuals[:, 3:] ** 2).sum() / (3 * k - len(t_index)))
    covariance = np.zeros((len(params), len(params)))
    covariance[np.ix_(f_index, f_index)] = force_var * np.linalg.inv(force_rows.T @ force_rows)
    covariance[np.ix_(t_index, t_index)] = torque_var * np.linalg.inv(torque_rows.T @ torque_rows)
    return params, covariance, residuals


def fit_payload(gravity_s: np.ndarray, wrench: np.ndarray, where: str = "the static poses",
                sessions=None) -> PayloadFit:
    """Linear least squares of p = [m, m c, f0, t0] from poses (gravity k x 3, readings
    k x 6). Standard errors from the residuals: force rows (k*3 - 4 degrees of freedom)
    and torque rows (k*3 - 6) each with their own variance. Refuses fewer than 3 poses or
    gravity directions that do not span three dimensions (:func:`check_directions`).

    `sessions` (a label per pose, or None): the sensor was zeroed anew between sessions,
    so each has its own f0 and t0 (k*3 - 1 - 3 S and k*3 - 3 - 3 S degrees of freedom);
    refused when the sessions together cannot determine the tool (:func:`check_sessions`)."""
    g = np.atleast_2d(np.asarray(gravity_s, dtype=float))
    w = np.atleast_2d(np.asarray(wrench, dtype=float))
    index, names = (None, None) if sessions is None else session_indices(sessions)
    if index is None or len(names) == 1:
        spread = check_directions(g, where)
    else:
        spread = check_sessions(g, index, names, where)
    params, covariance, residuals = _linear_solution(g, w, index)
    com, std = _derived(params, covariance)
    return PayloadFit(
        mass_kg=float(params[0]), com_m=com, force_bias_n=params[-6:-3].copy(), torque_bias_nm=params[-3:].copy(),
        std=std, params=params, covariance=covariance, residuals=residuals,
        condition_number=_condition_number(regressor(g, index)), direction_spread=spread,
        force_rms_n=float(np.sqrt(np.mean(residuals[:, :3] ** 2))),
        torque_rms_nm=float(np.sqrt(np.mean(residuals[:, 3:] ** 2))), n_poses=len(g),
        sessions=None if index is None else _session_biases(params, covariance, index, names), session_index=index,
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
                              where: str = "the static poses", sessions=None) -> PayloadFit:
    """The linear fit, then the parameters and the sensor's mounting rotation together
    by nonlinear least squares (scipy, Levenberg-Marquardt): the sensor's axes are the
    model frame's turned by R = exp([r]x), so gravity reads R^T g. Residuals are weighted
    by the linear fit's force and torque standard deviations; standard errors from the
    Jacobian at the solution. r is a small angle: the URDF frame is nearly right."""
    from scipy.optimize import least_squares

    linear = fit_payload(gravity_s, wrench, where, sessions)
    g = np.atleast_2d(np.asarray(gravity_s, dtype=float))
    w = np.atleast_2d(np.asarray(wrench, dtype=float))
    k, n = len(g), len(linear.params)
    index = linear.session_index
    if 6 * k - n - 3 <= 0:
        raise DataError(f"{where}: {k} poses cannot determine the {n} parameters and the rotation; record more")
    scale = np.array([max(linear.force_rms_n, 1e-9)] * 3 + [max(linear.torque_rms_nm, 1e-12)] * 3)

    def residual(x: np.ndarray) -> np.ndarray:
        turned = g @ rotation_matrix(x[n:])  # rows: (R^T g)^T = g^T R
        return ((w - predicted_wrench(x[:n], turned, index)) / scale).ravel()

    start = np.concatenate([linear.params, np.zeros(3)])
    solution = least_squares(residual, start, method="lm", x_scale="jac")
    dof = 6 * k - n - 3
    jacobian = solution.jac
    sigma2 = float((solution.fun**2).sum() / dof)
    try:
        covariance = sigma2 * np.linalg.inv(jacobian.T @ jacobian)
    except np.linalg.LinAlgError:
        raise DataError(f"{where}: the poses do not determine the mounting rotation; add poses in other "
                        "orientations") from None
    params = solution.x[:n]
    turned = g @ rotation_matrix(solution.x[n:])
    residuals = w - predicted_wrench(params, turned, index)
    com, std = _derived(params, covariance[:n, :n])
    return replace(
        linear, mass_kg=float(params[0]), com_m=com, force_bias_n=params[-6:-3].copy(),
        torque_bias_nm=params[-3:].copy(), std=std, params=params.copy(), covariance=covariance[:n, :n],
        residuals=residuals, condition_number=_condition_number(jacobian),
        force_rms_n=float(np.sqrt(np.mean(residuals[:, :3] ** 2))),
        torque_rms_nm=float(np.sqrt(np.mean(residuals[:, 3:] ** 2))),
        rotation_rad=solution.x[n:].copy(), rotation_std_rad=np.sqrt(np.diag(covariance)[n:]),
        sessions=None if index is None else _session_biases(params, covariance[:n, :n], index,
                                                            [b.name for b in linear.sessions]),
    )


# --------------------------------------------------------------------------------------
# bias drift over the recording

# A drift is reported as a warning when noise alone would make one as large, on any of the
# six axes, with a chance below this (Student t of each block's degrees of freedom,
# Bonferroni over the axes): with 6 poses a warning above 5.6 to 6.2 standard errors.
DRIFT_P = 0.001


@dataclass(frozen=True)
class BiasDrift:
    """A bias that changes linearly in time within each session: the change over `span_s`
    (the longest session's time from its first to its last pose), N and N m per axis,
    with standard errors and their ratio, and the degrees of freedom of the force and
    torque rows. `reason` says why it was not estimated (the other fields then None)."""

    force_n: np.ndarray | None = None
    torque_nm: np.ndarray | None = None
    force_std_n: np.ndarray | None = None
    torque_std_nm: np.ndarray | None = None
    span_s: float | None = None
    dof: tuple[int, int] = (0, 0)
    reason: str | None = None

    @property
    def estimated(self) -> bool:
        return self.reason is None

    @property
    def z(self) -> np.ndarray:
        """|drift| / standard error, the force axes then the torque axes."""
        return np.abs(np.concatenate([self.force_n, self.torque_nm])) / np.concatenate(
            [self.force_std_n, self.torque_std_nm])

    @property
    def p_value(self) -> float:
        """The chance that noise alone makes a drift as large as the largest of the six
        (two-sided Student t per axis, times six)."""
        from scipy.stats import t as student

        dof = np.repeat(np.asarray(self.dof, dtype=float), 3)
        return float(min(1.0, 6 * np.min(2 * student.sf(self.z, dof))))

    @property
    def warning(self) -> str | None:
        if not self.estimated or self.p_value >= DRIFT_P:
            return None
        return (f"the sensor's bias drifts over the recording by ({', '.join(f'{v:+.3g}' for v in self.force_n)}) N "
                f"and ({', '.join(f'{v:+.3g}' for v in self.torque_nm)}) N m in {self.span_s:.3g} s, up to "
                f"{float(self.z.max()):.1f} standard errors (noise alone: a chance of {self.p_value:.1g}): the "
                "fitted bias is its "
                "average, and the first and last poses' bias differ from it by about half the drift; let the "
                "sensor warm up, record faster, or zero it between poses and give each part as a session")

    def summary(self) -> dict:
        if not self.estimated:
            return {"estimated": False, "reason": self.reason, "warning": None}
        return {"estimated": True, "span_s": float(self.span_s), "force_n": [float(v) for v in self.force_n],
                "torque_nm": [float(v) for v in self.torque_nm],
                "std": {"force_n": [float(v) for v in self.force_std_n],
                        "torque_nm": [float(v) for v in self.torque_std_nm]},
                "max_z": float(self.z.max()), "p_value": self.p_value, "warn_below_p": DRIFT_P,
                "warning": self.warning}


def bias_drift(gravity_s: np.ndarray, wrench: np.ndarray, time_s: np.ndarray | None, sessions=None) -> BiasDrift:
    """The payload model with a bias linear in time, f0 + d (t - t_s) / T within each
    session s (t_s its mean pose time, T the longest session's span, s): least squares as
    :func:`fit_payload`, each block with its own residual variance, so that d (the change
    over T, one per axis for every session) is tested against the noise. Not estimated
    without times, or when too few poses leave no degree of freedom."""
    g = np.atleast_2d(np.asarray(gravity_s, dtype=float))
    w = np.atleast_2d(np.asarray(wrench, dtype=float))
    if time_s is None:
        return BiasDrift(reason="the log has no time: every row is a pose")
    t = np.asarray(time_s, dtype=float)
    index = np.zeros(len(g), dtype=int) if sessions is None else session_indices(sessions)[0]
    centred = t - np.array([t[index == s].mean() for s in range(index.max() + 1)])[index]
    span = max(float(np.ptp(t[index == s])) for s in range(index.max() + 1))
    base = regressor(g, None if sessions is None else index).reshape(len(g), 6, -1)
    f_index, t_index = _blocks(base.shape[2])
    blocks = []
    for rows, columns, start in ((slice(0, 3), f_index, 0), (slice(3, 6), t_index, 3)):
        design = np.concatenate([base[:, rows][:, :, columns], centred[:, None, None] / max(span, 1e-300) *
                                 np.eye(3)[None]], axis=2).reshape(-1, len(columns) + 3)
        dof = design.shape[0] - design.shape[1]
        if span <= 0 or dof < 1 or np.linalg.matrix_rank(design) < design.shape[1]:
            return BiasDrift(reason=f"{len(g)} poses leave no degree of freedom for a drift in time")
        solution, *_ = np.linalg.lstsq(design, w[:, start:start + 3].ravel(), rcond=None)
        variance = float(((w[:, start:start + 3].ravel() - design @ solution) ** 2).sum() / dof)
        std = np.sqrt(np.diag(variance * np.linalg.inv(design.T @ design))[-3:])
        blocks.append((solution[-3:], std, dof))
    (force, force_std, force_dof), (torque, torque_std, torque_dof) = blocks
    return BiasDrift(force_n=force, torque_nm=torque, force_std_n=force_std, torque_std_nm=torque_std, span_s=span,
                     dof=(force_dof, torque_dof))


# --------------------------------------------------------------------------------------
# what the sensor carries: the tool and the URDF's links beyond it


@dataclass(frozen=True)
class MassBeyond:
    """A mass (kg) and its centre of mass (m, sensor frame) with standard errors, and for
    the URDF's links beyond the sensor whether they are rigid over the poses (`spread_nm`:
    the RMS torque, N m, that one fixed centre of mass leaves of the model's wrench)."""

    mass_kg: float
    com_m: np.ndarray
    mass_std_kg: float = 0.0
    com_std_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    spread_nm: float = 0.0

    def summary(self) -> dict:
        return {"mass_kg": float(self.mass_kg), "com_m": [float(v) for v in self.com_m],
                "std": {"mass_kg": float(self.mass_std_kg), "com_m": [float(v) for v in self.com_std_m]}}


def model_beyond_sensor(gravity_s: np.ndarray, model_wrench: np.ndarray) -> MassBeyond:
    """The mass M and centre of mass c of the URDF's links beyond the sensor, from the
    model's wrench at the poses: f = M g, tau = -[g]x (M c), least squares over the
    poses (exact for a rigid far side; `spread_nm` measures how far from rigid)."""
    g = np.atleast_2d(np.asarray(gravity_s, dtype=float))
    wrench = np.atleast_2d(np.asarray(model_wrench, dtype=float))
    mass = float(np.sum(wrench[:, :3] * g) / np.sum(g * g))
    if mass <= 0:
        return MassBeyond(mass_kg=0.0, com_m=np.zeros(3))
    moment, *_ = np.linalg.lstsq((-skew(g)).reshape(-1, 3), wrench[:, 3:].ravel(), rcond=None)
    misfit = wrench[:, 3:] + np.einsum("kab,b->ka", skew(g), moment)
    return MassBeyond(mass_kg=mass, com_m=moment / mass, spread_nm=float(np.sqrt(np.mean(misfit**2))))


def total_beyond_sensor(fit: PayloadFit, model: MassBeyond) -> MassBeyond:
    """Everything the sensor carries: the tool (fitted) and the URDF's links beyond the
    sensor (known, no error): M = m + M_u, c = (m c_t + M_u c_u) / M; standard errors by
    the delta method from the fit's covariance of [m, m c]."""
    total = fit.mass_kg + model.mass_kg
    first = fit.params[1:4] + model.mass_kg * model.com_m
    jacobian = np.zeros((3, 4))
    jacobian[:, 0] = -first / total**2
    jacobian[:, 1:4] = np.eye(3) / total
    com_cov = jacobian @ fit.covariance[:4, :4] @ jacobian.T
    return MassBeyond(mass_kg=float(total), com_m=first / total, mass_std_kg=float(fit.std["mass_kg"]),
                      com_std_m=np.sqrt(np.diag(com_cov)), spread_nm=model.spread_nm)


def tool_alone(fit: PayloadFit) -> MassBeyond:
    return MassBeyond(mass_kg=fit.mass_kg, com_m=fit.com_m, mass_std_kg=float(fit.std["mass_kg"]),
                      com_std_m=np.asarray(fit.std["com_m"]))


# --------------------------------------------------------------------------------------
# parameter files of other tools


def ft_tools_parameters(fit: PayloadFit, carried: MassBeyond | None = None) -> dict:
    """The calibration file of ros2 ft_tools (FtParameters::from_yaml): mass,
    sensor_frame_to_com, force_offset, torque_offset, in its model f = m g + f0,
    tau = com x (m g) + tau0 with g in the sensor frame: the same as ours. The mass is
    `carried` (everything beyond the sensor, :func:`total_beyond_sensor`; default the tool
    alone), since ft_tools knows nothing of the URDF."""
    carried = carried or tool_alone(fit)
    return {"mass": float(carried.mass_kg), "sensor_frame_to_com": [float(v) for v in carried.com_m],
            "force_offset": [float(v) for v in fit.force_bias_n],
            "torque_offset": [float(v) for v in fit.torque_bias_nm]}


def force_torque_tools_parameters(fit: PayloadFit, sensor_frame: str, carried: MassBeyond | None = None) -> dict:
    """The parameters of kth force_torque_tools' gravity_compensation node: bias (6: f0,
    t0), gripper_mass, gripper_com_frame_id (the sensor frame, in which the centre of mass
    is given), gripper_com_child_frame_id (the frame it broadcasts at the centre of mass),
    gripper_com_pose (x y z roll pitch yaw; the orientation is not used). The gripper is
    `carried`, as for :func:`ft_tools_parameters`."""
    carried = carried or tool_alone(fit)
    return {"bias": [float(v) for v in np.concatenate([fit.force_bias_n, fit.torque_bias_nm])],
            "gripper_mass": float(carried.mass_kg), "gripper_com_frame_id": sensor_frame,
            "gripper_com_child_frame_id": f"{sensor_frame}_payload_com",
            "gripper_com_pose": [float(v) for v in carried.com_m] + [0.0, 0.0, 0.0]}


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
