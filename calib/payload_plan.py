"""D-optimal choice of the static poses to record for `calib payload --plan`.

The information matrix of the ten payload parameters p = [m, m c, f0, t0]
(:func:`calib.payload.regressor`) over a set of poses is M = sum_i A_i^T W A_i, with W the
inverse noise variances of the force and torque rows (1/noise_n^2, 1/noise_nm^2). The
plan maximises log det M: greedy forward choice, then exchanges (Fedorov) until none
raises it.

The force rows [g, I3] hold [m, f0] and the torque rows [-[g]x, I3] hold [m c, t0], so M
is block diagonal (4 x 4 and 6 x 6) and a pose adds three rows to each block. Adding pose
i to M changes log det M by (matrix determinant lemma)

    log det(I3 + F_i M_f^-1 F_i^T) + log det(I3 + T_i M_t^-1 T_i^T),

with F_i, T_i pose i's whitened force and torque rows: one 3 x 3 determinant per block and
candidate, evaluated for every candidate at once. Removing a pose is the same with its
rows taken out of M first. Each step inverts the two small blocks afresh (no drift), so a
step costs O(candidates) and the plan O(candidates x poses x passes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import progress
from .errors import DataError, OptionError
from .payload import MIN_POSES, check_directions, regressor, skew

# Work bound: candidates x poses. 20,000 candidates x 150 poses take 3.6 s of CPU, x 500
# poses 7 s (benchmarks/bench_payload_plan.py); a larger request is refused at once rather
# than left running.
MAX_WORK = 10_000_000
MAX_CANDIDATES = 200_000  # ten monomials (80 bytes) per candidate, and a step's temporaries: under 1 kB each
MAX_EXCHANGE_PASSES = 25  # each pass tries every position; in practice 2 to 5 passes end the exchanges
TIE = 1e-9  # log det differences below this are ties (the first candidate in the file wins)


@dataclass(frozen=True)
class Plan:
    """Chosen candidate rows and the predicted standard errors of [m, m c, f0, t0]
    (kg, kg m, N, N m); `passes` the exchange passes made, `converged` False when they
    stopped at MAX_EXCHANGE_PASSES with a swap still raising log det M."""

    chosen: np.ndarray  # candidate indices, in the order chosen
    predicted_std: np.ndarray  # 10
    log_det: float
    passes: int = 0
    converged: bool = True


def information_matrix(gravity_s: np.ndarray, noise_n: float, noise_nm: float) -> np.ndarray:
    """M = A^T W A (10 x 10) of poses with gravity `gravity_s` (k x 3, m/s^2)."""
    a = regressor(gravity_s)
    weights = np.tile([1 / noise_n**2] * 3 + [1 / noise_nm**2] * 3, len(np.atleast_2d(gravity_s)))
    return a.T @ (weights[:, None] * a)


def check_plan_size(candidates: int, n: int) -> None:
    """Refuse a plan too large to end in seconds, before any work (OptionError)."""
    if candidates > MAX_CANDIDATES:
        raise OptionError(f"--plan: {candidates} candidate postures, at most {MAX_CANDIDATES:,} are planned from: "
                          "thin the candidates file (e.g. every second row)")
    if candidates * n > MAX_WORK:
        raise OptionError(f"--plan {n} of {candidates} candidates: poses x candidates = {candidates * n:,} exceeds "
                          f"{MAX_WORK:,} (the choice's work grows with both): plan fewer poses or thin the "
                          "candidates file")


_PAIRS = [(a, b) for a in range(4) for b in range(a, 4)]  # monomials h_a h_b of h = (1, gx, gy, gz)
_UPPER = ([0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2])  # the six entries of a symmetric 3 x 3


class _Rows:
    """Every candidate's whitened rows, kept as what they are: affine in the gravity g.

    A pose's force rows (of [m, f0]) are F(g) = [g, I3] / noise_n and its torque rows (of
    [m c, t0]) T(g) = [-[g]x, I3] / noise_nm, both R(g) = B_0 + sum_c g_c B_c with fixed
    3 x q matrices B. Hence R P R^T = sum_ab h_a h_b B_a P B_b^T with h = (1, g): the ten
    monomials h_a h_b of every candidate (k x 10) times ten 3 x 3 coefficient matrices,
    one small product per step for all candidates (numpy's einsum loop: a BLAS product of
    this shape is slower, and much slower on a busy machine where its threads wait for
    each other). `ridge` keeps an empty choice
    invertible: 1e-9 of the mean diagonal of all candidates' information."""

    def __init__(self, g: np.ndarray, noise_n: float, noise_nm: float):
        h = np.column_stack([np.ones(len(g)), g])
        self.monomials = np.stack([h[:, a] * h[:, b] for a, b in _PAIRS])  # 10 x k, one row per monomial
        self.g = g
        self.force_basis = np.zeros((4, 3, 4))
        self.force_basis[0, :, 1:] = np.eye(3)
        self.torque_basis = np.zeros((4, 3, 6))
        self.torque_basis[0, :, 3:] = np.eye(3)
        for c in range(3):
            self.force_basis[1 + c, c, 0] = 1.0
            self.torque_basis[1 + c, :, :3] = -skew(np.eye(3)[c])
        self.force_basis /= noise_n
        self.torque_basis /= noise_nm
        self.ridge = 1e-9 * float(np.trace(self.information(range(len(g))))) / 10

    def rows(self, indices) -> tuple[np.ndarray, np.ndarray]:
        """The force (j x 3 x 4) and torque (j x 3 x 6) rows of the poses `indices`."""
        h = np.column_stack([np.ones(len(indices)), self.g[list(indices)]])
        return (np.einsum("ka,aiq->kiq", h, self.force_basis), np.einsum("ka,aiq->kiq", h, self.torque_basis))

    def information(self, indices) -> np.ndarray:
        """M (10 x 10, in the order [m, f0, m c, t0]) of the poses `indices`, no ridge."""
        force, torque = self.rows(indices)
        f, t = force.reshape(-1, 4), torque.reshape(-1, 6)
        out = np.zeros((10, 10))
        out[:4, :4], out[4:, 4:] = f.T @ f, t.T @ t
        return out

    def blocks(self, indices) -> tuple[np.ndarray, np.ndarray]:
        """M_f (4 x 4) and M_t (6 x 6) of the poses `indices`, ridge included."""
        information = self.information(list(indices)) + self.ridge * np.eye(10)
        return information[:4, :4], information[4:, 4:]

    def gains(self, m_f: np.ndarray, m_t: np.ndarray) -> np.ndarray:
        """log det(M + A_i^T A_i) - log det M for every candidate i (determinant lemma)."""
        return (_gain(self.monomials, self.force_basis, np.linalg.inv(m_f))
                + _gain(self.monomials, self.torque_basis, np.linalg.inv(m_t)))


def _gain(monomials: np.ndarray, basis: np.ndarray, inverse: np.ndarray) -> np.ndarray:
    """log det(I3 + R_i P R_i^T) per candidate, R_i = sum_a h_a B_a (`monomials` 10 x k,
    `basis` 4 x 3 x q, P q x q); the 3 x 3 determinant in closed form."""
    k = np.einsum("aim,mn,bjn->abij", basis, inverse, basis)  # B_a P B_b^T
    coefficients = np.stack([(k[a, b] + k[b, a]) if a != b else k[a, a] for a, b in _PAIRS])
    upper = coefficients[:, _UPPER[0], _UPPER[1]]  # 10 x 6
    s = np.einsum("uj,uk->jk", upper, monomials)  # (s00 s01 s02 s11 s12 s22) x k; einsum's own loop, not BLAS
    s00, s01, s02, s11, s12, s22 = s
    s00, s11, s22 = s00 + 1.0, s11 + 1.0, s22 + 1.0
    det = s00 * (s11 * s22 - s12 * s12) - s01 * (s01 * s22 - s12 * s02) + s02 * (s01 * s12 - s11 * s02)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(det > 0, np.log(np.where(det > 0, det, 1.0)), -np.inf)


def _log_det(m_f: np.ndarray, m_t: np.ndarray) -> float:
    (sign_f, value_f), (sign_t, value_t) = np.linalg.slogdet(m_f), np.linalg.slogdet(m_t)
    return float(value_f + value_t) if sign_f > 0 and sign_t > 0 else -np.inf


def _first_best(values: np.ndarray) -> int:
    """The best candidate; among those within TIE of the best, the first in the file."""
    return int(np.flatnonzero(values >= values.max() - TIE)[0])


def _greedy(rows: _Rows, n: int) -> list[int]:
    chosen: list[int] = []
    taken = np.zeros(len(rows.g), dtype=bool)
    with progress.step("Choosing the poses (D-optimal, greedy)", total=n):
        for _ in range(n):
            gains = rows.gains(*rows.blocks(chosen))
            gains[taken] = -np.inf
            pick = _first_best(gains)
            chosen.append(pick)
            taken[pick] = True
            progress.advance()
    return chosen


def _exchange_pass(rows: _Rows, chosen: list[int], best: float, number: int) -> tuple[list[int], float, bool]:
    """One pass over the positions: each pose is replaced by the candidate that raises
    log det M most, when it raises it by more than TIE."""
    taken = np.zeros(len(rows.g), dtype=bool)
    taken[chosen] = True
    improved = False
    with progress.step(f"Improving the choice by exchanges (pass {number})", total=len(chosen)):
        for position in range(len(chosen)):
            others = chosen[:position] + chosen[position + 1:]
            m_f, m_t = rows.blocks(others)
            values = _log_det(m_f, m_t) + rows.gains(m_f, m_t)
            values[taken] = -np.inf
            pick = _first_best(values)
            if values[pick] > best + TIE:
                taken[chosen[position]], taken[pick] = False, True
                chosen = others[:position] + [pick] + others[position:]
                best, improved = _log_det(*rows.blocks(chosen)), True
            progress.advance()
    return chosen, best, improved


def plan_poses(candidates_gravity_s: np.ndarray, n: int, noise_n: float = 0.1, noise_nm: float = 0.005) -> Plan:
    """Choose `n` of the candidate poses (gravity k x 3 in the sensor frame, m/s^2)
    maximising det of the ten-parameter information matrix (D-optimal): greedy forward
    choice, then exchanges (Fedorov) until none raises log det M by more than TIE (at
    most MAX_EXCHANGE_PASSES passes). The force and torque blocks decouple, so the choice
    does not depend on the noise levels; the predicted standard errors (noise per
    averaged pose: `noise_n` N, `noise_nm` N m) do."""
    g = np.atleast_2d(np.asarray(candidates_gravity_s, dtype=float))
    if not MIN_POSES <= n <= len(g):
        raise ValueError(f"plan_poses: {n} poses asked of {len(g)} candidates; from {MIN_POSES} to the candidates")
    check_plan_size(len(g), n)
    rows = _Rows(g, noise_n, noise_nm)
    chosen = _greedy(rows, n)
    best = _log_det(*rows.blocks(chosen))
    passes, improved = 0, True
    while improved and passes < MAX_EXCHANGE_PASSES:
        passes += 1
        chosen, best, improved = _exchange_pass(rows, chosen, best, passes)
    information = information_matrix(g[chosen], noise_n, noise_nm)
    try:
        covariance = np.linalg.inv(information)
        check_directions(g[chosen], "the planned poses")
    except (np.linalg.LinAlgError, DataError):
        raise DataError("the candidate postures do not contain three independent gravity directions of the sensor "
                        "frame; add candidates that tilt the sensor about two horizontal axes") from None
    predicted = np.sqrt(np.diag(covariance))
    if not np.all(np.isfinite(predicted)):
        raise DataError("the predicted standard errors of the plan are not finite: check the candidates' gravity "
                        "and --noise-n / --noise-nm")
    return Plan(chosen=np.array(chosen), predicted_std=predicted, log_det=best, passes=passes,
                converged=not improved)
