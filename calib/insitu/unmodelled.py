"""Is the residual a mass missing from the model, rather than a sensor to recalibrate?

A tool that the URDF (and --payloads) do not have adds its weight to every reading:
with g_s the gravity in the sensor frame, the reading minus the model is

    r = f_read - f_model = m g_s + f0,   tau: c x (m g_s) + t0,

the payload model of `calib payload` (:mod:`calib.payload`, ten parameters p = [m,
m c, f0, t0]). A new matrix absorbs it (for a rigid load beyond the sensor the readings
are linear in g_s, and so is the tool's wrench), and passes with a file that makes the
sensor wrong under any other tool. So before the residual is blamed on the sensor, the
payload model is fitted to it and the two explanations are compared on held-out data:

- the residual r is that of the prior with its offset refitted (the "prior + offset"
  of the verdict), on at most MAX_ROWS regularly spaced fit rows;
- the rows are cut into contiguous blocks of about MASS_BLOCK_S; the payload is fitted
  by :func:`calib.payload.fit_payload` to the blocks' mean gravity and mean residual
  (the model is linear in g_s, so block means lose nothing of it), and its standard
  errors come from the scatter of the block means: they hold for residuals correlated
  over less than a block, as slow model errors are (about 1 s);
- held-out: FOLDS folds of the blocks, spread through the log as the fit's; per fold the
  payload fitted to the other folds' blocks is judged on every row of the fold's. Its
  mean square error per axis, MSE_pay, is set against the fit's cross-validated ones of
  the prior + offset (MSE_off) and of the new matrix (MSE_new), each axis in units of
  MSE_new (the noise floor the best model reaches):

      share = sum_k (MSE_off,k - MSE_pay,k) / MSE_new,k  /  sum_k (MSE_off,k - MSE_new,k) / MSE_new,k,

  the part of what the new matrix explains that the mass explains too.

A mass is reported missing (flagged) when it is there, |m| > MASS_Z standard errors; it
explains the residual about as well as the matrix, share >= AS_WELL_SHARE; and it
matters, lowering the prior + offset's held-out RMS by more than MATERIAL_GAIN on some
axis (the tolerance by which the verdict says a new fit beats prior + offset). A sensor
whose gain is off by the same factor on every axis looks exactly like a tool of another
mass (the two cannot be told apart from gravity alone); then too the tool must be
weighed (`calib payload`) before the sensor is recalibrated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import AXES
from ..checks import Check
from ..errors import DataError

MASS_BLOCK_S = 2.0  # twice a slow model error's correlation time (about 1 s, :mod:`.uncertainty`)
MIN_BLOCKS = 30  # a short log: 30 blocks of fewer rows, so that the ten parameters have degrees of freedom
MAX_BLOCKS = 300  # poses enough for ten parameters (each fit is an SVD of 6 rows per block); longer blocks in a long log
MAX_ROWS = 50_000  # the payload has ten parameters: this many rows estimate its error to 0.6 %
ASSUMED_DT_S = 0.01  # a log without time: 100 Hz
FOLDS = 5
MASS_Z = 5.0  # the mass is there: five standard errors from zero
AS_WELL_SHARE = 0.8  # it explains at least 80 % of what a new matrix explains
MATERIAL_GAIN = 0.01  # ... and lowers the prior + offset's RMS by more than 1 % on some axis


def rows_used(fit_rows: np.ndarray) -> np.ndarray:
    """Indices of at most MAX_ROWS regularly spaced fit rows (boolean mask `fit_rows`)."""
    index = np.flatnonzero(fit_rows)
    return index[:: max(1, -(-len(index) // MAX_ROWS))]


@dataclass(frozen=True)
class UnmodelledMass:
    """The payload (mass kg, centre of mass m and bias N, N m, all in the sensor frame)
    that best explains the residual, how sure (z: |m| in standard errors), its held-out
    RMS per axis against the prior + offset's and the new matrix's, the share of the
    matrix's gain it explains, and whether it is reported missing. `note`: why it was not
    tested (empty when it was)."""

    frame: str
    note: str = ""
    mass_kg: float = float("nan")
    mass_std_kg: float = float("nan")
    com_m: np.ndarray | None = None
    com_std_m: np.ndarray | None = None
    force_bias_n: np.ndarray | None = None
    torque_bias_nm: np.ndarray | None = None
    z: float = float("nan")
    rms: dict | None = None  # prior_offset, payload, new: (6,) held-out RMS, N and N m
    share: float = float("nan")
    material: bool = False
    blocks: int = 0

    @property
    def tested(self) -> bool:
        return not self.note

    @property
    def flagged(self) -> bool:
        return self.tested and self.z > MASS_Z and self.share >= AS_WELL_SHARE and self.material

    def summary(self) -> dict:
        def vector(v):
            return None if v is None else [float(x) for x in v]

        return {"tested": self.tested, "note": self.note or None, "flagged": self.flagged,
                "sensor_frame": self.frame, "mass_kg": _number(self.mass_kg), "mass_std_kg": _number(self.mass_std_kg),
                "com_m": vector(self.com_m), "com_std_m": vector(self.com_std_m),
                "force_bias_n": vector(self.force_bias_n), "torque_bias_nm": vector(self.torque_bias_nm),
                "mass_z": _number(self.z), "share_of_matrix_gain": _number(self.share), "material": self.material,
                "holdout_rms": None if self.rms is None else {name: {a: float(v) for a, v in zip(AXES, values)}
                                                              for name, values in self.rms.items()},
                "blocks": self.blocks,
                "limits": {"mass_z": MASS_Z, "share_of_matrix_gain": AS_WELL_SHARE, "material_gain": MATERIAL_GAIN}}

    def found(self) -> str:
        """The payload found, in words."""
        com = ", ".join(f"{v:+.3f}" for v in self.com_m)
        heavier = "missing from" if self.mass_kg > 0 else "too much in"
        return (f"a mass of {abs(self.mass_kg):.3g} kg (+- {self.mass_std_kg:.2g}) {heavier} the model, centre of "
                f"mass ({com}) m in the {self.frame} frame")

    def detail(self) -> str:
        if not self.tested:
            return f"not tested: {self.note}"
        statistic = (f"{self.z:.3g} standard errors from zero, explaining {100 * self.share:.0f} % of what a new "
                     f"matrix explains on held-out data (limits {MASS_Z:g} standard errors and {100 * AS_WELL_SHARE:.0f} %)")
        if self.flagged:
            what = ("add the tool to the URDF or to --payloads" if self.mass_kg > 0 else
                    "correct the URDF's or --payloads' masses beyond the sensor")
            return (f"{self.found()}, {statistic}: {what} (or weigh it with `calib payload`) and calibrate again; a "
                    "matrix fitted now would absorb it")
        return f"best payload {self.mass_kg:+.3g} kg, {statistic}" + ("" if self.material else "; it changes nothing "
                                                                        "material")

    def check(self) -> Check:
        """The verdict's yes/no check."""
        return Check("residual not explained by a mass missing from the model", 0.0 if self.flagged else 1.0, 1.0, "",
                     not self.flagged, self.detail(), comparison=">=")


def _number(value: float):
    return float(value) if np.isfinite(value) else None


def _payload(gravity_s: np.ndarray, residual: np.ndarray):
    """fit_payload of the residual, or of its negative when the mass comes out negative
    (the model carries more than the sensor sees); returns the fit and the sign."""
    from ..payload import NonPositiveMass, fit_payload

    try:
        return fit_payload(gravity_s, residual, "the unmodelled-mass test's blocks"), 1.0
    except NonPositiveMass:
        return fit_payload(gravity_s, -residual, "the unmodelled-mass test's blocks"), -1.0


@dataclass(frozen=True)
class _Blocks:
    """Per block: row count, mean gravity and residual, and the sums Z^T Z, Z^T R, R^T R
    (diagonal) of its rows, z = [g_s, 1]."""

    n: np.ndarray
    gravity: np.ndarray
    residual: np.ndarray
    zz: np.ndarray
    zr: np.ndarray
    rr: np.ndarray


def _blocks(gravity_s: np.ndarray, residual: np.ndarray, time_s: np.ndarray | None) -> _Blocks:
    n = len(gravity_s)
    dt = ASSUMED_DT_S
    if time_s is not None and n > 1:
        steps = np.diff(np.asarray(time_s, dtype=float))
        steps = steps[steps > 0]
        dt = float(np.median(steps)) if steps.size else ASSUMED_DT_S
    n_blocks = int(np.clip(n // max(1, int(round(MASS_BLOCK_S / dt))), MIN_BLOCKS, MAX_BLOCKS))
    starts = np.linspace(0, n, min(n_blocks, n) + 1).astype(int)[:-1]
    z = np.hstack([gravity_s, np.ones((n, 1))])
    count = np.diff(np.append(starts, n)).astype(float)
    sums = np.add.reduceat(np.hstack([z, residual, np.einsum("ni,nj->nij", z, z).reshape(n, 16),
                                      np.einsum("ni,nj->nij", z, residual).reshape(n, 24), residual**2]), starts)
    return _Blocks(count, sums[:, :3] / count[:, None], sums[:, 4:10] / count[:, None],
                   sums[:, 10:26].reshape(-1, 4, 4), sums[:, 26:50].reshape(-1, 4, 6), sums[:, 50:56])


def _heldout_sse(blocks: _Blocks) -> np.ndarray:
    """Per axis, the SSE of every row under the payload fitted to the other folds."""
    from ..payload import predicted_wrench

    n_blocks = len(blocks.n)
    fold = (np.arange(n_blocks) * 2 * FOLDS // n_blocks) % FOLDS
    basis = np.vstack([np.eye(3), np.zeros(3)])  # z = e_x, e_y, e_z, and 0 for the constant
    sse = np.zeros(6)
    for k in range(FOLDS):
        test = fold == k
        fit, sign = _payload(blocks.gravity[~test], blocks.residual[~test])
        at = sign * predicted_wrench(fit.params, basis)  # (4, 6): the wrench at g = e_j, and at g = 0
        b = np.vstack([at[:3] - at[3], at[3]])  # r = z^T b, z = [g_s, 1]
        zz, zr, rr = blocks.zz[test].sum(axis=0), blocks.zr[test].sum(axis=0), blocks.rr[test].sum(axis=0)
        sse += rr - 2 * np.einsum("ij,ij->j", b, zr) + np.einsum("ij,ik,kj->j", b, zz, b)
    return sse


def unmodelled_mass(gravity_s: np.ndarray, residual: np.ndarray, time_s: np.ndarray | None,
                    rms_offset: np.ndarray, rms_matrix: np.ndarray, frame: str) -> UnmodelledMass:
    """The test of the module docstring on the rows given (in time order): gravity in the
    sensor frame (m/s^2, n x 3, as :meth:`FTSensorModel.gravity_in_sensor`), the residual
    of the prior + offset (reading through it minus the model, N and N m, n x 6), their
    time (s, or None), and the fit's cross-validated RMS per axis of the prior + offset
    and of the new matrix. A log whose gravity directions do not span three dimensions
    cannot tell a mass from a bias: not tested, and `note` says why."""
    gravity_s, residual = np.asarray(gravity_s, dtype=float), np.asarray(residual, dtype=float)
    rms_offset, rms_matrix = np.asarray(rms_offset, dtype=float), np.asarray(rms_matrix, dtype=float)
    if len(gravity_s) < 3 * MIN_BLOCKS:
        return UnmodelledMass(frame, f"{len(gravity_s)} fit rows; at least {3 * MIN_BLOCKS} are needed")
    if not (np.all(np.isfinite(rms_offset)) and np.all(np.isfinite(rms_matrix))):
        return UnmodelledMass(frame, "the fit has no held-out error to compare with")
    blocks = _blocks(gravity_s, residual, time_s)
    try:
        fit, sign = _payload(blocks.gravity, blocks.residual)
        mse_payload = _heldout_sse(blocks) / len(gravity_s)
    except DataError as exc:
        return UnmodelledMass(frame, f"{exc}: a mass cannot be told from a bias")
    mse_offset, mse_matrix = rms_offset**2, rms_matrix**2
    unit = np.where(mse_matrix > 0, mse_matrix, np.maximum(mse_offset, 1e-300))
    gain_matrix = float(np.sum((mse_offset - mse_matrix) / unit))
    gain_payload = float(np.sum((mse_offset - mse_payload) / unit))
    share = gain_payload / gain_matrix if gain_matrix > 0 else 0.0
    rms_payload = np.sqrt(mse_payload)
    return UnmodelledMass(
        frame, mass_kg=sign * fit.mass_kg, mass_std_kg=fit.std["mass_kg"], com_m=np.asarray(fit.com_m),
        com_std_m=np.asarray(fit.std["com_m"]), force_bias_n=sign * fit.force_bias_n,
        torque_bias_nm=sign * fit.torque_bias_nm, z=fit.mass_kg / max(fit.std["mass_kg"], 1e-300),
        rms={"prior_offset": rms_offset, "payload": rms_payload, "new": rms_matrix}, share=share,
        material=bool(np.any(rms_offset > rms_payload * (1 + MATERIAL_GAIN))), blocks=len(blocks.n))
