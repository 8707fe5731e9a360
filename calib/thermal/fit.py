"""Rs and Gp fitted by scipy's trust-region-reflective least squares, many channels at once."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .model import TOPOLOGIES, ClosedForm, bridge_output, effective_resistance


@dataclass(frozen=True)
class SolverInfo:
    method: str
    status: int
    message: str
    nfev: int
    cost: float

    def summary(self) -> dict:
        return {"method": self.method, "status": self.status, "message": self.message, "nfev": self.nfev,
                "cost": self.cost}


def fit_resistors(
    r_a_ohm: np.ndarray,
    r_b_ohm: np.ndarray,
    a_is_upper: np.ndarray,
    topology: str,
    objective: str,
    starts: Sequence[ClosedForm],
) -> tuple[np.ndarray, np.ndarray, list[SolverInfo]]:
    """Rs [ohm] and Gp [S] with Rs >= 0, Gp >= 0 for m channels of n points (arrays (m, n),
    rows: channels) by scipy's trust-region-reflective least squares (`least_squares`,
    method "trf"), and the solver's report per channel.

    Variables are scaled to order one: x = (Rs / R_B0, Gp R_A0) (drift: Gp alone, Rs = 0).
    The start is the closed form, moved off the bounds (a start exactly on a bound stalls
    bounded TRF). Residuals: match, (Reff - R_B) / R_B0 at every point; drift, the bridge
    output minus its mean (V/V). The channels are independent, so they are solved
    :data:`SOLVER_CHUNK` at a time, one call per chunk on the block-diagonal Jacobian, each
    channel's residuals divided by their norm at the start (which moves no channel's
    minimum, and makes the relative stopping rule hold for each channel, not only for the
    sum): one call per channel costs about 1.5 ms in scipy's per-iteration overhead, and
    the sparse solver (LSMR) on one block-diagonal Jacobian of every channel needs inner
    iterations in proportion to the number of channels. A channel the closed form finds
    infeasible may have a plateau of minima (a shunt shorting its gauge) and is solved
    alone, so that where it stops does not depend on the other channels.
    """
    problem = _ResistorProblem(np.asarray(r_a_ohm, dtype=float), np.asarray(r_b_ohm, dtype=float), a_is_upper,
                               topology, objective)
    x0 = problem.start(starts)
    x, infos = np.empty_like(x0), [None] * len(x0)
    for rows in _chunks([start.feasible for start in starts]):
        x[rows], chunk_infos = _fit_chunk(problem, rows, x0[rows])
        for row, info in zip(rows, chunk_infos):
            infos[row] = info
    rs, gp = problem.resistors(x)
    # TRF approaches an active bound asymptotically: a value a billionth of the scale is the bound.
    return np.where(rs < 1e-9 * problem.scale_r, 0.0, rs), np.where(gp < 1e-9 * problem.scale_g, 0.0, gp), infos


SOLVER_CHUNK = 16  # channels per trust-region call: a (16 n x 32) dense Jacobian, decomposed in microseconds
SOLVER_TOLERANCE = 1e-12  # xtol, ftol and gtol of least_squares


def _chunks(feasible: Sequence[bool]) -> list[np.ndarray]:
    """Rows solved together: the feasible channels SOLVER_CHUNK at a time, the others alone."""
    feasible = np.asarray(feasible, dtype=bool)
    together = np.flatnonzero(feasible)
    return ([*np.array_split(together, -(-len(together) // SOLVER_CHUNK))] if len(together) else []) + \
        [np.array([row]) for row in np.flatnonzero(~feasible)]


def _fit_chunk(problem: "_ResistorProblem", rows: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, list[SolverInfo]]:
    """One least_squares call for the channels `rows` (scaled variables x0, rows x p)."""
    from scipy.optimize import least_squares

    m, p = x0.shape
    n = problem.r_a.shape[1]
    weight = 1.0 / np.maximum(np.linalg.norm(problem.evaluate(x0, rows)[0], axis=1), 1e-15)[:, None]  # a start on the minimum: any weight
    block = np.arange(m)

    last: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def evaluate(flat):  # scipy asks for the residuals, then the Jacobian, at the same x
        key = flat.tobytes()
        if key not in last:
            last.clear()
            last[key] = problem.evaluate(flat.reshape(m, p), rows)
        return last[key]

    def residual(flat):
        return (evaluate(flat)[0] * weight).ravel()

    def jacobian(flat):
        dense = np.zeros((m, n, m, p))
        dense[block, :, block, :] = evaluate(flat)[1] * weight[:, :, None]
        return dense.reshape(m * n, m * p)

    solution = least_squares(residual, x0.ravel(), jac=jacobian, method="trf", bounds=(0.0, np.inf), x_scale="jac",
                             xtol=SOLVER_TOLERANCE, ftol=SOLVER_TOLERANCE, gtol=SOLVER_TOLERANCE)
    x = solution.x.reshape(m, p)
    cost = 0.5 * (problem.evaluate(x, rows)[0] ** 2).sum(axis=1)
    infos = [SolverInfo("trf", int(solution.status), str(solution.message), int(solution.nfev), float(c)) for c in cost]
    return x, infos


class _ResistorProblem:
    """The least-squares problem of :func:`fit_resistors` for m channels of n points, in
    the scaled variables x = (Rs / R_B0, Gp R_A0), or x = (Gp R_A0,) for drift (rows:
    channels)."""

    def __init__(self, r_a: np.ndarray, r_b: np.ndarray, a_is_upper, topology: str, objective: str):
        if topology not in TOPOLOGIES:
            raise ValueError(f"unknown topology {topology!r}")
        self.r_a, self.r_b, self.topology, self.objective = r_a, r_b, topology, objective
        self.a_is_upper = np.asarray(a_is_upper, dtype=bool).reshape(-1, 1)
        self.scale_r = r_b.mean(axis=1)
        self.scale_g = 1.0 / r_a.mean(axis=1)

    def start(self, starts: Sequence[ClosedForm], interior: float = 1e-3) -> np.ndarray:
        """The closed forms in scaled variables, at least `interior` off each bound."""
        gp0 = np.array([start.gp_siemens for start in starts]) / self.scale_g
        rs0 = np.array([start.rs_ohm for start in starts]) / self.scale_r
        gp0 = np.where(np.isfinite(gp0), np.maximum(gp0, interior), interior)
        if self.objective == "drift":
            return gp0[:, None]
        return np.column_stack([np.where(np.isfinite(rs0), np.maximum(rs0, interior), interior), gp0])

    def resistors(self, x: np.ndarray, rows=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(Rs [ohm], Gp [S]) of the scaled x of the channels `rows`, each (rows,)."""
        gp = x[:, -1] * self.scale_g[rows]
        return (np.zeros_like(gp) if self.objective == "drift" else x[:, 0] * self.scale_r[rows]), gp

    def evaluate(self, x: np.ndarray, rows) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (rows, n) and their Jacobian (rows, n, p) in the scaled variables.

        match: e = (Reff - R_B) / R_B0; drift: e = Vout/Vex - mean (V/V), Rs = 0.
        dReff/dRs = 1 (shunt-series) or 1 / (1 + (R + Rs) Gp)^2 (series-shunt);
        dReff/dGp = -(branch / (1 + branch Gp))^2, branch = R (shunt-series) or R + Rs.
        """
        r_a, r_b = self.r_a[rows], self.r_b[rows]
        rs, gp = (value[:, None] for value in self.resistors(x, rows))
        branch = r_a if self.topology == "shunt-series" else r_a + rs
        denominator = 1.0 + branch * gp
        arm = effective_resistance(r_a, rs, gp, self.topology)
        d_gp = -((branch / denominator) ** 2)
        scale_r, scale_g = self.scale_r[rows][:, None], self.scale_g[rows][:, None]
        if self.objective == "match":
            d_rs = np.ones_like(arm) if self.topology == "shunt-series" else 1.0 / denominator**2
            return (arm - r_b) / scale_r, np.stack([d_rs, d_gp * scale_g / scale_r], axis=-1)
        upper = self.a_is_upper[rows]
        output = np.where(upper, bridge_output(arm, r_b), bridge_output(r_b, arm))
        d_output = np.where(upper, -r_b, r_b) / (arm + r_b) ** 2 * d_gp * scale_g
        d_output = d_output - d_output.mean(axis=1, keepdims=True)
        return output - output.mean(axis=1, keepdims=True), d_output[:, :, None]
