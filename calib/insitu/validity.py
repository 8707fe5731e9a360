"""How much of wrench space the log covers, and what the new calibration changes at the loads of service."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import AXES
from .equations import CHUNK_ROWS
from .uncertainty import along

WEAK_DIRECTION_RATIO = 0.05  # a wrench direction excited below 5 % of the strongest is "barely excited"


@dataclass(frozen=True)
class Excitation:
    """How much of wrench space the log covers.

    Singular values of the centred expected wrenches with torques divided by the log's
    characteristic lever arm L = RMS|tau| / RMS|f| (so all six are in N and commensurate),
    divided by sqrt(rows): the RMS excursion along each principal direction. A direction
    below 5 % of the strongest is "barely excited": the fit learns little about how the
    sensor responds along it, and leans on the prior there.
    """

    singular_values_n: np.ndarray
    directions: np.ndarray  # rows: unit directions in (f, tau / L) space
    lever_m: float
    weak: np.ndarray
    weak_wrench_directions: tuple[str, ...]

    @property
    def identifiable(self) -> bool:
        return not bool(self.weak.any())

    def summary(self) -> dict:
        return {"singular_values": self.singular_values_n.tolist(), "excitation_lever_m": self.lever_m,
                "weak_directions": list(self.weak_wrench_directions), "identifiable": self.identifiable}


def load_space(wrench: np.ndarray) -> tuple[np.ndarray, float]:
    """Wrenches (N, N m) with torques divided by the log's lever arm L = RMS|tau| / RMS|f|
    (all six in N, 1 m without force or torque), and L (m): the space in which the
    excitation is measured and the posture folds are cut."""
    wrench = np.asarray(wrench, dtype=float)
    force_rms, torque_rms = _rms_norm(wrench[:, :3]), _rms_norm(wrench[:, 3:])
    lever = torque_rms / force_rms if force_rms > 0 and torque_rms > 0 else 1.0
    scaled = wrench.copy(order="K")
    for k in range(3, scaled.shape[1]):  # column by column: a row of six is too short an inner loop
        scaled[:, k] *= 1 / lever
    return scaled, lever


def _rms_norm(vectors: np.ndarray) -> float:
    """RMS of the rows' norms, the squares summed column by column in order (the numbers
    of np.sum(vectors**2, axis=1), without an (n x 3) temporary)."""
    total = vectors[:, 0] ** 2
    for k in range(1, vectors.shape[1]):
        total += vectors[:, k] ** 2
    return float(np.sqrt(np.mean(total)))


def excitation(wrench: np.ndarray) -> Excitation:
    """The excitation of the expected wrenches `wrench` (N, N m)."""
    return load_excitation(*load_space(wrench))


def load_excitation(scaled: np.ndarray, lever: float) -> Excitation:
    """The excitation of wrenches already in load space (:func:`load_space`: `scaled`, at
    the lever arm `lever`, m)."""
    from ..ft import describe_directions

    centred = scaled - scaled.mean(axis=0)
    gram = np.zeros((6, 6))
    for start in range(0, len(centred), CHUNK_ROWS):
        chunk = centred[start : start + CHUNK_ROWS]
        gram += chunk.T @ chunk
    eigenvalues, vectors = np.linalg.eigh(gram)
    order = np.argsort(eigenvalues)[::-1]
    singular = np.sqrt(np.maximum(eigenvalues[order], 0.0) / max(len(centred), 1))
    directions = vectors[:, order].T
    weak = singular < WEAK_DIRECTION_RATIO * singular[0] if singular[0] > 0 else np.ones(6, bool)
    names = ["fx", "fy", "fz", "tx/L", "ty/L", "tz/L"]
    return Excitation(singular, directions, lever, weak, tuple(describe_directions(directions[weak], names)))


PROBE_CHANGE_SHARE = 0.10  # a change above 10 % of the probe is worth a warning when undetermined
PROBE_Z = 2.0  # "determined" = more than two standard errors from zero
PROBE_WEAK_SHARE = 0.5  # a probe lying mostly (over half its squared norm) along weak directions
LEG_WORDS = ("leg", "foot", "ankle", "sole")  # a sensor named so, or with such a link beyond it, carries the robot


@dataclass(frozen=True)
class ServiceLoads:
    """The load (N, N m) each probe applies on its axis, and where it comes from: what
    the sensor carries in use, at least the log's largest.

    A leg or foot sensor carries the whole robot in stance: at least the robot's weight
    (total URDF mass x |g|) on every force axis, and that weight at the log's lever arm L
    on every torque axis. An arm's sensor carries its free side with the heaviest
    payload, and its firmware file (raw counts) states the full scale it is built for:
    the larger of the two on each axis."""

    kind: str  # "leg" or "arm"
    loads: np.ndarray  # (6,) N, N m
    sources: tuple[str, ...]  # (6,) in words

    def summary(self) -> dict:
        return {"sensor_kind": self.kind,
                "loads": {a: {"load": float(v), "source": w} for a, v, w in zip(AXES, self.loads, self.sources)}}


def log_loads(expected: np.ndarray) -> ServiceLoads:
    """The log's largest |expected| per axis: the probes when nothing else is known."""
    largest = np.abs(expected).max(axis=0) if len(expected) else np.zeros(6)
    return ServiceLoads("unknown", largest, ("the log's largest",) * 6)


def service_loads(sensor_model, payloads: dict, full_scale, expected: np.ndarray, lever_m: float) -> ServiceLoads:
    """The probes of :class:`ServiceLoads` for `sensor_model` (an
    :class:`calib.robot.ft_sensor.FTSensorModel`), its payloads (label -> point masses),
    the firmware file's full scale (6, N and N m; None without one), the fit rows'
    expected wrench and the log's lever arm (m)."""
    names = [sensor_model.sensor, *(sensor_model.free_links if sensor_model.free_side == "child" else ())]
    leg = any(word in name.lower() for name in names for word in LEG_WORDS)
    gravity = float(np.linalg.norm(sensor_model.gravity_m_per_s2))
    logged = log_loads(expected)
    if leg:
        robot_kg = float(sum(inertia.mass for inertia in sensor_model.model.inertias))
        weight, what = robot_kg * gravity, f"the robot's weight, {robot_kg:.3g} kg: a leg in stance carries it"
        candidates = [(np.array([weight] * 3 + [weight * lever_m] * 3), (what,) * 3 +
                       (f"{what}, at the log's lever arm {lever_m:.3g} m",) * 3)]
        kind = "leg"
    else:
        heaviest = max((sum(p.mass_kg for p in points) for points in payloads.values()), default=0.0)
        carried = sensor_model.total_mass_kg + heaviest
        what = (f"the arm's free side with its heaviest payload, {carried:.3g} kg" if heaviest > 0 else
                f"the arm's free side, {carried:.3g} kg")
        candidates = [(np.array([carried * gravity] * 3 + [carried * gravity * lever_m] * 3),
                       (what,) * 3 + (f"{what}, at the log's lever arm {lever_m:.3g} m",) * 3)]
        if full_scale is not None:
            candidates.append((np.asarray(full_scale, dtype=float), ("the firmware file's full scale",) * 6))
        kind = "arm"
    loads, sources = logged.loads.copy(), list(logged.sources)
    for values, words in candidates:
        larger = values > loads
        loads[larger] = values[larger]
        sources = [w if up else old for w, up, old in zip(words, larger, sources)]
    return ServiceLoads(kind, loads, tuple(sources))


@dataclass(frozen=True)
class Probe:
    """The new calibration's output change from the prior's for one probe load."""

    axis: str
    load: float  # N or N m, on `axis` alone
    source: str  # where the load comes from (:class:`ServiceLoads`)
    change: np.ndarray  # (6,), N and N m
    std_error: np.ndarray  # (6,)
    relative_change: float  # |change| / |load|, torques divided by the lever arm
    weak_share: float  # share of the probe's squared norm along barely excited directions
    warning: str | None

    def summary(self) -> dict:
        return {"axis": self.axis, "load": self.load, "source": self.source,
                "change": {a: float(v) for a, v in zip(AXES, self.change)},
                "std_error": {a: float(v) for a, v in zip(AXES, self.std_error)},
                "relative_change": self.relative_change, "weak_share": self.weak_share, "warning": self.warning}


def validity_probes(loads: ServiceLoads, new_beta: np.ndarray, prior_matrix: np.ndarray, covariance: np.ndarray,
                    excitation_: Excitation) -> list[Probe]:
    """What the new calibration changes at the loads of service, per axis.

    For a probe load w = a e_k (a the service load of axis k, :class:`ServiceLoads`),
    the reading that the prior maps to w is v = C_prior^-1 w, and the new calibration
    outputs C_new v for it: the change is (C_new - C_prior) v (offsets excluded: they
    are fitted and do not extrapolate). Its standard error per component i is
    sqrt(v^T Cov_i v), `covariance` (6, p, p) the unregularised block covariance of the
    coefficients (:mod:`.uncertainty`: what the data alone determine, with the
    residuals' correlation). A probe gets a warning when the change exceeds 10 % of the
    probe while the log does not determine it: within two standard errors of zero on a
    component that moved by more than 10 % (the same errors and the same two standard
    errors as every "determined" sentence). A change the errors determine but whose probe
    lies mostly along barely excited directions is warned of as such, never as "not
    determined": no two sentences of a run contradict each other.
    """
    new_matrix = new_beta[:6].T
    lever = excitation_.lever_m
    weights = np.array([1, 1, 1, 1 / lever, 1 / lever, 1 / lever])
    weak_directions = excitation_.directions[excitation_.weak]
    probes = []
    for k, axis in enumerate(AXES):
        load = float(loads.loads[k])
        if not load > 0:
            continue
        w = np.zeros(6)
        w[k] = load
        try:
            v = np.linalg.solve(prior_matrix, w)
        except np.linalg.LinAlgError:
            continue
        change = (new_matrix - prior_matrix) @ v
        std = along(covariance, v)
        relative = float(np.linalg.norm(change * weights) / np.linalg.norm(w * weights))
        unit = w * weights / np.linalg.norm(w * weights)
        weak_share = float(np.sum((weak_directions @ unit) ** 2)) if len(weak_directions) else 0.0
        undetermined = undetermined_components(change, std, weights, load * weights[k])
        warning = None
        if relative > PROBE_CHANGE_SHARE and (undetermined.any() or weak_share > PROBE_WEAK_SHARE):
            start = (f"a load of {load:.3g} {'N' if k < 3 else 'N m'} on {axis} alone ({loads.sources[k]}) would "
                     f"read {100 * relative:.0f} % differently from the prior")
            if undetermined.any():
                warning = (f"{start}, and the log does not determine that change (within two standard errors of zero "
                           "on " + ", ".join(a for a, u in zip(AXES, undetermined) if u) + ")")
            else:
                warning = (f"{start}; the log determines that change, but {100 * weak_share:.0f} % of the probe lies "
                           "along directions it barely excites: the change rests on a narrow range of loads")
        probes.append(Probe(axis, load, loads.sources[k], change, std, relative, weak_share, warning))
    return probes


def undetermined_components(change: np.ndarray, std: np.ndarray, weights: np.ndarray, size: float) -> np.ndarray:
    """The one judgement of "determined by the log", for a probe and for a weak direction
    alike: per component of the change c (in (f, tau / L) space, `weights` w the per-axis
    factors, `std` s its standard errors), True where the log does not determine it.

    A change counts when it moved by more than PROBE_CHANGE_SHARE of the quantity's
    `size`: a component that moved that much alone is undetermined within PROBE_Z
    standard errors of zero; a change spread over components, none of which moved that
    much alone, is judged as a whole, by its length against the standard error of that
    length, sigma_u = sqrt(sum_i u_i^2 (w_i s_i)^2), u = c w / |c w| (the components are
    fitted independently, one output row each): undetermined, it marks the components
    within PROBE_Z standard errors of zero (at least one is)."""
    weighted = np.abs(change * weights)
    within = ~(np.abs(change) > PROBE_Z * std)  # an unknown (NaN) error determines nothing
    large = weighted > PROBE_CHANGE_SHARE * size
    if large.any() or not np.linalg.norm(weighted) > PROBE_CHANGE_SHARE * size:
        return large & within
    return within if move_z(change, std, weights) <= PROBE_Z else np.zeros(len(change), bool)


def move_z(change: np.ndarray, std: np.ndarray, weights: np.ndarray) -> float:
    """How many standard errors the change c moved, as a whole: |c w| / sigma_u
    (:func:`undetermined_components`); inf when it has no error, 0 when its error is
    infinite or unknown."""
    weighted = change * weights
    length = float(np.linalg.norm(weighted))
    if length == 0:
        return 0.0
    sigma = float(np.sqrt(np.sum((weighted / length) ** 2 * (weights * std) ** 2)))
    if not np.isfinite(sigma):
        return 0.0
    return length / sigma if sigma > 0 else float("inf")


def weak_direction_moves(new_beta: np.ndarray, prior_matrix: np.ndarray, covariance: np.ndarray,
                         excitation_: Excitation) -> list[tuple[float, float, bool]]:
    """How much the calibration moved along each barely excited wrench direction d (in
    (f, tau / L) space), how many standard errors, and whether the log determines it:
    (|(C_new - C_prior) C_prior^-1 d| / |d| in that space; the smallest |change_i| /
    std_error_i over the components that moved by more than PROBE_CHANGE_SHARE, or, when
    none did alone, the whole change's :func:`move_z`; no component undetermined by
    :func:`undetermined_components`). The same standard errors and the same judgement as
    the validity probes: the two never contradict each other."""
    lever = excitation_.lever_m
    weights = np.array([1, 1, 1, 1 / lever, 1 / lever, 1 / lever])
    moves = []
    for d in excitation_.directions[excitation_.weak]:
        try:
            v = np.linalg.solve(prior_matrix, d / weights)
        except np.linalg.LinAlgError:
            moves.append((float("nan"), float("nan"), False))
            continue
        change = (new_beta[:6].T - prior_matrix) @ v
        std = along(covariance, v)
        size = float(np.linalg.norm(d))
        large = np.abs(change * weights) > PROBE_CHANGE_SHARE * size
        with np.errstate(divide="ignore", invalid="ignore"):
            z_all = np.where(std > 0, np.abs(change) / std, np.inf)
        z = float(np.min(z_all[large])) if large.any() else move_z(change, std, weights)
        moves.append((float(np.linalg.norm(change * weights) / size), z,
                      not undetermined_components(change, std, weights, size).any()))
    return moves


VALIDITY_ADVICE = "the calibration holds for loads like those in the log; check it before use under other loads"


@dataclass(frozen=True)
class Validity:
    """The range of the expected wrench over the fit rows (N, N m per axis), the loads
    of service and the probes at them (none for an evaluation, which changes no matrix)."""

    range: dict
    probes: tuple[Probe, ...]
    loads: ServiceLoads | None = None

    @property
    def warnings(self) -> list[str]:
        return [p.warning for p in self.probes if p.warning]

    def summary(self) -> dict:
        return {"range": self.range, **({} if self.loads is None else {"service_loads": self.loads.summary()}),
                "probes": [p.summary() for p in self.probes], "warnings": self.warnings,
                "advice": VALIDITY_ADVICE if self.warnings else None}


def validity(fit, expected: np.ndarray, prior_matrix: np.ndarray, loads: ServiceLoads | None = None) -> Validity:
    """The validity of `fit` (an :class:`calib.insitu.fit.InsituFit`) at the loads of
    service `loads` (:func:`service_loads`; None: the log's largest, :func:`log_loads`),
    the fit rows' expected wrench being `expected`: see :func:`validity_probes`."""
    expected_range = {axis: [float(expected[:, k].min()), float(expected[:, k].max())] for k, axis in enumerate(AXES)}
    loads = log_loads(expected) if loads is None else loads
    if fit.evaluate_only:
        return Validity(expected_range, (), loads)
    return Validity(expected_range, tuple(validity_probes(loads, fit.betas["new"], prior_matrix,
                                                          fit.data_covariance, fit.excitation)), loads)


def identifiability(fit, prior) -> str:
    """Which wrench directions the log barely excites and, for each, how much the new
    calibration of `fit` moved along it from `prior` (an :class:`calib.insitu.fit.Prior`):
    "leans on the prior" only when it did not move."""
    excitation_ = fit.excitation
    lever = f"tx/L..tz/L are torques divided by the log's lever arm L = {excitation_.lever_m:.3g} m"
    if excitation_.identifiable:
        return "the log excites every wrench direction"
    named = "; ".join(excitation_.weak_wrench_directions)
    if fit.evaluate_only:
        return f"the log barely excites {named} ({lever}): there the prior is hardly tested"
    moves = weak_direction_moves(fit.betas["new"], prior.matrix, fit.data_covariance, excitation_)
    moved = ", ".join(f"{100 * m:.0f} %" for m, _, _ in moves)
    if all(m < PROBE_CHANGE_SHARE for m, _, _ in moves):
        return (f"the log barely excites {named} ({lever}): along those the result leans on the prior "
                f"({prior.description}; moved by {moved})")
    parts = [_move_sentence(m, z, determined) for m, z, determined in moves]
    return f"the log barely excites {named} ({lever}); the calibration moved along it by " + "; ".join(parts)


def _move_sentence(moved: float, z: float, determined: bool) -> str:
    """One weak direction's move, as :func:`identifiability` says it."""
    if not moved >= PROBE_CHANGE_SHARE:
        return f"{100 * moved:.0f} % (within the {100 * PROBE_CHANGE_SHARE:.0f} % that counts as no change: leans on the prior)"
    standard_errors = f"{z:.3g}" if z >= 0.01 else "under 0.01"
    return f"{100 * moved:.0f} % ({standard_errors} standard errors: " + (
        "determined by the log despite the weak excitation)" if determined else
        "not determined by the log; see the validity probes)")
