"""Six-axis force-torque calibration matrix from truss load cases (procedure 2).

Model (docs/procedures.md, FT matrix): f = C (v - o), with f = [fx fy fz tx ty tz] in N and N m,
v the six raw ADC channels in counts, o their offset and C the 6x6 calibration matrix in
N or N m per count. With the N load cases stacked as rows, F (N x 6) and V (N x 6, offset
removed), F = V C^T and C^T = pinv(W^1/2 V) W^1/2 F, the (weighted) Moore-Penrose
least-squares solution. With ``offset="fit"`` the regressor gains a column of ones,
F = [V_raw 1] [C^T; b^T], and the offset follows as o = -C^-1 b.

Everything here is a pure function of arrays; reading files is :mod:`calib.io`'s job.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import pandas as pd

from . import AXES, AXIS_UNITS, CHANNELS
from .checks import Check
from .errors import DataError

ADC_MIN = -32768
ADC_MAX = 32767
ADC_BITS = 16
OFFSET_MODES = ("tare", "fit", "none")
TARE_CASE = "tare"


@dataclass(frozen=True)
class Tare:
    """The unloaded samples of one group (a workbench file), or of the whole file."""

    group: str | None
    mean_counts: np.ndarray  # (6,)
    std_counts: np.ndarray  # (6,), ddof=1 (NaN for one sample)
    n_samples: int

    @property
    def std_error_counts(self) -> np.ndarray | None:
        return self.std_counts / np.sqrt(self.n_samples) if self.n_samples > 1 else None


@dataclass(frozen=True)
class CaseMeans:
    """Samples reduced to one row per case.

    `mean_counts`, `std_counts` are (cases x 6) in ADC counts (std with ddof=1, NaN for a
    single sample). `tares` are the unloaded rows (case ``tare``): one for the whole
    input, or one per group when the input is grouped (a workbench archive, where each
    file is re-mounted on the cross and has its own tare); `case_groups` is each case's
    group (None when ungrouped). `pooled_noise_counts` is the within-case standard
    deviation pooled over all cases and tares.
    """

    cases: tuple[str, ...]
    mean_counts: np.ndarray
    std_counts: np.ndarray
    n_samples: np.ndarray
    tares: tuple[Tare, ...]
    case_groups: tuple[str | None, ...]
    pooled_noise_counts: np.ndarray

    @property
    def grouped(self) -> bool:
        return any(group is not None for group in self.case_groups)

    def case_tare(self, order: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None] | None:
        """Each case's tare mean (cases x 6) and its standard error, or None without tares."""
        if not self.tares:
            return None
        by_group = {tare.group: tare for tare in self.tares}
        tares = [by_group[group] for group in self.case_groups]
        mean = np.array([t.mean_counts for t in tares])
        errors = [t.std_error_counts for t in tares]
        error = None if any(e is None for e in errors) else np.array(errors)
        if order is not None:
            mean, error = mean[order], None if error is None else error[order]
        return mean, error

    @property
    def noise_bits(self) -> np.ndarray:
        """Bits of the 16 lost to noise per channel, log2(sigma / 1 count), floored at 0.

        The effective resolution is then 16 - noise_bits (the ADC vendors' definition,
        log2(full range / RMS noise)); the thesis reports 2-3 noise bits in practice.
        """
        return noise_bits(self.pooled_noise_counts)

    def effective_bits(self) -> np.ndarray:
        """Effective resolution per case and channel (cases x 6), bits."""
        return ADC_BITS - noise_bits(self.std_counts)


NOT_ESTIMABLE = "not estimable: one sample per case"


def noise_note(means: CaseMeans) -> str | None:
    """What the reader must know about the noise estimate, or None.

    The noise is pooled from the scatter of each case's (and tare's) samples about their
    mean, n - 1 degrees of freedom each: with one sample everywhere there are none, and
    the effective resolution cannot be measured. Cases of two or more samples all
    identical on every channel (std 0) are named: a stuck or repeated reading, or a file
    rounded before it was written, would pass as a noise below one count."""
    if not np.isfinite(means.pooled_noise_counts).all():
        return ("the noise is not estimable: every case and tare has one sample, so none scatters about its mean; "
                "the effective resolution (noise against quantisation) is not measured and its checks fail; record "
                "at least 2 samples per case")
    identical = [case for case, n, std in zip(means.cases, means.n_samples, means.std_counts)
                 if n > 1 and not np.any(std > 0)]
    if not identical:
        return None
    from .io import shown

    listed = ", ".join(shown(case) for case in identical[:5])
    more = f" and {len(identical) - 5} more" if len(identical) > 5 else ""
    return (f"{'case' if len(identical) == 1 else 'cases'} {listed}{more}: every sample identical on every "
            "channel (std 0 counts, counted as noise below one count); a stuck or repeated reading looks the same: "
            "check the acquisition")


def noise_bits(sigma_counts: np.ndarray) -> np.ndarray:
    sigma = np.asarray(sigma_counts, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        bits = np.log2(sigma)
    return np.where(np.isnan(sigma), np.nan, np.maximum(bits, 0.0))


def find_saturated(case_labels: np.ndarray, counts: np.ndarray, low: float = ADC_MIN,
                   high: float = ADC_MAX) -> list[tuple[str, str, int, int]]:
    """(case, channel, number of samples, first row) for every case/channel with samples
    at or beyond `low` / `high` (the ADC rails, or the board's unsaturated range)."""
    rails = (counts <= low) | (counts >= high)
    found = []
    if not rails.any():
        return found
    rows, cols = np.nonzero(rails)
    labels = np.asarray(pd.Series(case_labels).take(rows))
    pairs: dict[tuple[str, int], list[int]] = {}
    for label, col, row in zip(labels, cols, rows):
        entry = pairs.setdefault((str(label), int(col)), [0, int(row)])
        entry[0] += 1
    for (label, col), (n, first) in pairs.items():
        found.append((label, CHANNELS[col], n, first))
    return found


def _label_codes(labels: Sequence[str] | np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Integer code per row and the label of each code (labels compared as strings): a
    categorical column is used as it is, so a million rows cost one pass over integers."""
    series = labels if isinstance(labels, pd.Series) else pd.Series(np.asarray(labels, dtype=object))
    if not isinstance(series.dtype, pd.CategoricalDtype):
        series = series.astype(str).astype("category")
    categories = [str(c) for c in series.cat.categories]
    if len(set(categories)) != len(categories):  # two categories with one text (1 and "1")
        series = series.astype(str).astype("category")
        categories = [str(c) for c in series.cat.categories]
    return series.cat.codes.to_numpy().astype(np.int64), categories


def _case_groups(case_codes: np.ndarray, group_codes: np.ndarray, group_names: list[str], names: list[str],
                 case_keys: np.ndarray, tared: set[str]) -> tuple[str, ...]:
    """The group of each case (keys `case_keys`), from the codes of the case rows: a case
    lies in one group only, every group with cases has a tare and every tare has cases."""
    pairs = pd.DataFrame({"code": case_codes, "group": group_codes}).drop_duplicates()
    doubled = pairs["code"].duplicated(keep=False)
    if doubled.any():
        code = int(pairs["code"][doubled].iloc[0])
        found = sorted(group_names[g] for g in pairs["group"][pairs["code"] == code])
        raise DataError(f"case '{names[code]}' appears in groups {', '.join(found[:4])}; "
                        "each case belongs to one group (one tare)")
    group_of = {int(c): group_names[int(g)] for c, g in zip(pairs["code"], pairs["group"])}
    case_groups = tuple(group_of[int(k)] for k in case_keys)
    untared = sorted({g for g in case_groups if g not in tared})
    if untared:
        raise DataError(f"group '{untared[0]}' has cases but no 'tare' rows; each group needs its own tare")
    unused = sorted(tared - set(case_groups))
    if unused:
        raise DataError(f"group '{unused[0]}' has 'tare' rows but no cases; remove it or add its cases")
    return case_groups


def _key_statistics(counts: np.ndarray, codes: np.ndarray, n_keys: int):
    """Per key (`codes`: one per row, 0..n_keys-1): the sample count, the mean and the
    standard deviation (counts, two passes: deviations from the key's mean), and the
    noise pooled over every key (n - 1 degrees of freedom each)."""
    n_int = np.bincount(codes, minlength=n_keys)
    n = n_int.astype(float)
    # rows grouped by key (already so when each case's samples are contiguous, the usual
    # file layout), then one reduceat per pass over all six channels
    ordered = counts if bool(np.all(codes[1:] >= codes[:-1])) else counts[np.argsort(codes, kind="stable")]
    starts = np.concatenate([[0], np.cumsum(n_int)[:-1]])
    means = np.add.reduceat(ordered, starts, axis=0) / n[:, None] if n_keys else np.empty((0, counts.shape[1]))
    deviation = np.repeat(means, n_int, axis=0)  # one temporary, reused in place (fresh memory is slow)
    np.subtract(ordered, deviation, out=deviation)
    np.square(deviation, out=deviation)
    sq = np.add.reduceat(deviation, starts, axis=0) if n_keys else np.empty_like(means)
    del deviation
    with np.errstate(invalid="ignore", divide="ignore"):
        std = np.sqrt(sq / (n - 1)[:, None])
    std[n < 2] = np.nan
    dof = np.maximum(n - 1, 0).sum()
    pooled = np.sqrt(sq.sum(axis=0) / dof) if dof > 0 else np.full(counts.shape[1], np.nan)
    return n, means, std, pooled


def reduce_samples(case_labels: Sequence[str] | np.ndarray, counts: np.ndarray,
                   groups: Sequence[str] | np.ndarray | None = None) -> CaseMeans:
    """Average the samples of each case (in order of first appearance).

    `counts` is (samples x 6). Rows whose case is ``tare`` are the unloaded sensor: one
    tare for all rows, or with `groups` (one label per row) one tare per group that tares
    that group's cases. Means and standard deviations are computed in two passes
    (deviations from the case mean) so that large offsets do not cost precision.
    """
    label_codes, label_names = _label_codes(case_labels)
    tare_label = np.array([name.lower() == TARE_CASE for name in label_names], dtype=bool)
    is_tare_row = tare_label[label_codes] if len(label_names) else np.zeros(len(label_codes), bool)
    # one integer key per row: the case's label code, or for a tare row its group's
    # (all tare rows one key without groups); keys numbered in order of first appearance
    if groups is not None:
        group_codes, group_names = _label_codes(groups)
        tare_key = len(label_names) + group_codes
    else:
        group_codes, group_names = None, []
        tare_key = np.full(len(label_codes), len(label_names))
    raw_keys = np.where(is_tare_row, tare_key, label_codes)
    codes, unique_keys = pd.factorize(raw_keys, sort=False)
    names = [label_names[key] if key < len(label_names) else
             (TARE_CASE if groups is None else TARE_CASE + "\x00" + group_names[key - len(label_names)])
             for key in unique_keys.tolist()]
    n, means, std, pooled = _key_statistics(counts, codes, len(unique_keys))
    is_tare = np.asarray(unique_keys) >= len(label_names)
    tares = []
    for t in np.flatnonzero(is_tare):
        group = names[t].split("\x00", 1)[1] if "\x00" in names[t] else None
        tares.append(Tare(group=group, mean_counts=means[t], std_counts=std[t], n_samples=int(n[t])))
    keep = ~is_tare
    cases = tuple(name for name, k in zip(names, keep) if k)
    if groups is not None:
        case_groups = _case_groups(codes[~is_tare_row], group_codes[~is_tare_row], group_names, names,
                                   np.flatnonzero(keep), {tare.group for tare in tares})
    else:
        case_groups = tuple(None for _ in cases)
    return CaseMeans(
        cases=cases,
        mean_counts=means[keep],
        std_counts=std[keep],
        n_samples=n[keep].astype(int),
        tares=tuple(tares),
        case_groups=case_groups,
        pooled_noise_counts=pooled,
    )


def describe_directions(null_vectors: np.ndarray, names: Sequence[str]) -> list[str]:
    """Readable form of unexcited directions, e.g. 'tz' or '0.71 fx - 0.71 ty'."""
    described = []
    for vector in null_vectors:
        vector = vector / np.abs(vector).max()
        vector = vector * np.sign(vector[np.argmax(np.abs(vector))])
        terms = [(c, name) for c, name in zip(vector, names) if abs(c) >= 0.05]
        if len(terms) == 1:
            described.append(terms[0][1])
            continue
        text = ""
        for c, name in terms:
            sign = "-" if c < 0 else "+"
            text += (f" {sign} " if text else ("-" if c < 0 else "")) + f"{abs(c):.2g} {name}"
        described.append(text)
    return described


def _unexcited(matrix: np.ndarray, names: Sequence[str], relative_tol: float) -> tuple[int, list[str]]:
    """Rank of a column-normalised matrix and the directions it does not span."""
    scale = np.sqrt(np.mean(matrix**2, axis=0))
    zero = scale == 0
    normalised = matrix / np.where(zero, 1.0, scale)
    _, s, vt = np.linalg.svd(normalised, full_matrices=True)
    s_full = np.zeros(matrix.shape[1])
    s_full[: len(s)] = s
    small = s_full <= relative_tol * max(s_full.max(), 1e-300)
    rank = int((~small).sum())
    return rank, describe_directions(vt[small], names)


def validate_load_set(
    cases: Sequence[str],
    loads: np.ndarray,
    counts: np.ndarray,
    fit_offset: bool,
) -> int:
    """Refuse a load set that cannot determine C; return rank(F).

    - at least `n_parameters` cases (6, or 7 when the offset is fitted);
    - rank(F) = 6: every wrench direction excited (the missing ones are named);
    - rank(V) = 6: no dead channel, no linearly dependent channels.
    """
    n = len(cases)
    n_parameters = 7 if fit_offset else 6
    if n < n_parameters:
        raise DataError(
            f"only {n} load case(s); at least {n_parameters} are needed to determine the "
            f"6x6 matrix{' and the offset' if n_parameters > 6 else ''}"
        )
    rank_f, missing = _unexcited(loads, AXES, 1e-6)
    if rank_f < 6:
        raise DataError(
            f"the load cases span only {rank_f} of the 6 wrench directions (rank(F) = {rank_f}); "
            f"no case excites: {'; '.join(missing)}. Add load cases along those directions"
        )
    spread = counts.std(axis=0)
    dead = [f"{CHANNELS[k]} (spread {spread[k]:.3g} counts)" for k in range(6) if spread[k] < 1.0]
    if dead:
        raise DataError(
            "channel(s) barely change across the load cases: " + ", ".join(dead)
            + "; rank(V) < 6: check for a dead or disconnected channel"
        )
    # With a fitted offset only the variation of the counts about their mean informs C.
    rank_v, combos = _unexcited(counts - counts.mean(axis=0) if fit_offset else counts, CHANNELS, 1e-8)
    if rank_v < 6:
        raise DataError(
            f"the raw channels are linearly dependent (rank(V) = {rank_v}): "
            f"{'; '.join(combos)} stays constant; check the wiring of those channels"
        )
    return rank_f


def rms(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """Root mean square along `axis`, computed on values scaled by their largest |value|:
    neither tiny values (loads of 1e-300 N, whose squares underflow to an RMS of 0) nor
    huge ones (squares overflowing to inf) change the result's relative precision."""
    values = np.asarray(values, dtype=float)
    scale = np.max(np.abs(values), axis=axis, keepdims=True)
    safe = np.where((scale > 0) & np.isfinite(scale), scale, 1.0)
    return np.squeeze(np.sqrt(np.mean((values / safe) ** 2, axis=axis, keepdims=True)) * np.where(
        np.isfinite(scale), safe, scale), axis=axis)


@dataclass(frozen=True)
class FTFit:
    """Result of :func:`fit_ft_matrix`. Wrench arrays are (cases x 6) in N and N m.

    `residual` = C v - F (prediction minus applied load); `loo_residual` the same with
    each case left out of the fit (closed form r / (1 - h), h the leverage); NaN for a
    case without which C is not determined. `matrix_std_error` is the standard error of
    every entry of C (HC3, see :func:`fit_ft_matrix`), `residual_sigma` the residual RMS
    per component with `dof` degrees of freedom.
    """

    cases: tuple[str, ...]
    loads: np.ndarray
    counts: np.ndarray  # offset removed, counts
    weights: np.ndarray
    offset_mode: str
    offset_counts: np.ndarray
    offset_std_counts: np.ndarray | None
    matrix: np.ndarray
    matrix_std_error: np.ndarray
    residual: np.ndarray
    leverage: np.ndarray
    loo_residual: np.ndarray
    residual_sigma: np.ndarray
    dof: int
    condition_number: float
    rank_loads: int
    axis_range: np.ndarray = field(repr=False)

    @property
    def residual_rms(self) -> np.ndarray:
        return rms(self.residual)

    @property
    def residual_max_abs(self) -> np.ndarray:
        return np.abs(self.residual).max(axis=0)

    @property
    def loo_rms(self) -> np.ndarray:
        return rms(self.loo_residual)

    def percent_of_range(self, values: np.ndarray) -> np.ndarray:
        return 100.0 * np.asarray(values) / self.axis_range

    def predict(self, counts: np.ndarray) -> np.ndarray:
        """Wrench (N, N m) for offset-removed counts (rows x 6)."""
        return counts @ self.matrix.T

    def summary(self) -> dict:
        per_axis = lambda values: {axis: float(v) for axis, v in zip(AXES, values)}  # noqa: E731
        return {
            "n_cases": len(self.cases),
            "offset_mode": self.offset_mode,
            "offset": self.offset_counts.tolist(),
            "offset_std": None if self.offset_std_counts is None else self.offset_std_counts.tolist(),
            "matrix": self.matrix.tolist(),
            "matrix_std_error": self.matrix_std_error.tolist(),
            "residual_rms": per_axis(self.residual_rms),
            "residual_max_abs": per_axis(self.residual_max_abs),
            "residual_rms_pct_range": per_axis(self.percent_of_range(self.residual_rms)),
            "loo_rms": per_axis(self.loo_rms),
            "loo_rms_pct_range": per_axis(self.percent_of_range(self.loo_rms)),
            "axis_range": per_axis(self.axis_range),
            "condition_number": self.condition_number,
            "rank_loads": self.rank_loads,
            "dof": self.dof,
            "weighted": bool(np.any(self.weights != 1.0)),
        }


def _regressor(raw: np.ndarray, offset_mode: str, tare_counts: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(counts, regressor X) of an offset mode: ``tare`` subtracts the tare from the
    counts, ``fit`` appends a column of ones to X (the offset fitted with C), ``none``
    takes the counts as they are."""
    if offset_mode not in OFFSET_MODES:
        raise DataError(f"unknown offset mode '{offset_mode}'; use one of {', '.join(OFFSET_MODES)}")
    if offset_mode == "tare":
        if tare_counts is None:
            raise DataError("offset mode 'tare' needs rows whose case is 'tare' in the raw file; use --offset fit or none")
        counts = raw - tare_counts
        return counts, counts
    if offset_mode == "fit":
        return raw, np.hstack([raw, np.ones((len(raw), 1))])
    return raw, raw


def _offset(raw, counts, matrix, coefficients, offset_mode: str, tare_counts, tare_std_error_counts):
    """(offset-removed counts, offset [counts], its standard error or None): a fitted
    offset is the counts o with C o + c0 = 0 (c0 the fitted constant)."""
    if offset_mode == "fit":
        offset = np.linalg.solve(matrix, -coefficients[6])
        return raw - offset, offset, None
    if offset_mode == "tare":
        offset_std = None if tare_std_error_counts is None else np.asarray(tare_std_error_counts, dtype=float)
        return counts, np.asarray(tare_counts, dtype=float), offset_std
    return counts, np.zeros(6), None


def _residual_statistics(xw: np.ndarray, w: np.ndarray, residual: np.ndarray, dof: int):
    """Leverage h_k of each case, residual sigma per component, standard errors of C
    (:func:`_robust_std_error`) and leave-one-out residuals e_k / (1 - h_k) (NaN where a
    case alone fixes a direction)."""
    xtx_inv = np.linalg.inv(xw.T @ xw)
    leverage = np.einsum("ij,jk,ik->i", xw, xtx_inv, xw)
    sigma = np.sqrt((w[:, None] * residual**2).sum(axis=0) / dof) if dof > 0 else np.full(6, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        loo = residual / (1.0 - leverage)[:, None]
    loo[leverage > 1.0 - 1e-9] = np.nan
    std_error = _robust_std_error(xw @ xtx_inv, np.sqrt(w)[:, None] * loo) if dof > 0 else np.full((6, 6), np.nan)
    return leverage, sigma, std_error, loo


def _robust_std_error(influence: np.ndarray, loo_weighted: np.ndarray) -> np.ndarray:
    """Standard errors of C (6 x 6) that hold when the cases' errors differ in size: the
    HC3 sandwich estimator (MacKinnon and White 1985), Var(c_i) = A^T diag(u_i^2) A with
    A = X_w (X_w^T X_w)^-1 (`influence`, cases x p) and u_ki = sqrt(w_k) e_ki / (1 - h_k)
    the weighted leave-one-out residuals (`loo_weighted`): about the jackknife of the
    cases. A truss's errors are mostly those of its loads (a weight's direction off by a
    few mrad, its point by a fraction of a mm), so they grow with the load and differ from
    case to case; the textbook sigma^2 (X^T X)^-1 assumes one error size for all and covers
    the truth far less often than it says (docs/procedures.md, uncertainty of the matrix).
    NaN for an entry that depends on a case no other case checks (h_k = 1, its
    leave-one-out residual NaN); the other entries keep theirs."""
    lone = ~np.isfinite(loo_weighted)  # (cases x 6)
    variance = np.where(lone, 0.0, loo_weighted**2).T @ influence**2
    touches = np.abs(influence) > 1e-12 * np.max(np.abs(influence), axis=0, initial=0.0)
    variance[(lone.T.astype(float) @ touches) > 0] = np.nan
    return np.sqrt(variance)[:, :6]


def fit_ft_matrix(
    cases: Sequence[str],
    loads: np.ndarray,
    mean_counts: np.ndarray,
    *,
    offset_mode: str = "tare",
    tare_counts: np.ndarray | None = None,
    tare_std_error_counts: np.ndarray | None = None,
    weights: np.ndarray | None = None,
) -> FTFit:
    """Least-squares calibration matrix C (N or N m per count) from N load cases.

    `loads` (N x 6) are the applied wrenches, `mean_counts` (N x 6) the averaged raw
    counts. Offset: ``tare`` subtracts `tare_counts`; ``fit`` estimates it jointly;
    ``none`` uses the counts as they are. `weights` (N,) give a weighted least squares.

    Standard errors: each wrench component i is treated as its own linear regression
    F[:, i] = X c_i + e_i with errors independent between cases but of any size per case
    (the loads' own errors grow with the load): the HC3 sandwich of the weighted
    leave-one-out residuals (:func:`_robust_std_error`). They capture the averaged ADC
    noise and the loads' errors because both show up in the residuals; an error common to
    every case (the tare's own) does not. `residual_sigma` is the residual RMS per
    component with N - p degrees of freedom (p = 6 or 7).
    """
    loads = np.asarray(loads, dtype=float)
    raw = np.asarray(mean_counts, dtype=float)
    n = len(cases)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    counts, regressor = _regressor(raw, offset_mode, tare_counts)
    p = regressor.shape[1]
    rank_f = validate_load_set(cases, loads, counts, offset_mode == "fit")
    dof = n - p
    sqrt_w = np.sqrt(w)[:, None]
    xw = regressor * sqrt_w
    coefficients = np.linalg.pinv(xw) @ (loads * sqrt_w)  # p x 6
    matrix = coefficients[:6].T
    counts, offset, offset_std = _offset(raw, counts, matrix, coefficients, offset_mode, tare_counts,
                                         tare_std_error_counts)
    predicted = regressor @ coefficients
    residual = predicted - loads
    leverage, sigma, std_error, loo = _residual_statistics(xw, w, residual, dof)
    axis_range = loads.max(axis=0) - loads.min(axis=0)
    return FTFit(cases=tuple(cases), loads=loads, counts=counts, weights=w, offset_mode=offset_mode,
                 offset_counts=offset, offset_std_counts=offset_std, matrix=matrix, matrix_std_error=std_error,
                 residual=residual, leverage=leverage, loo_residual=loo, residual_sigma=sigma, dof=dof,
                 condition_number=float(np.linalg.cond(counts)), rank_loads=rank_f, axis_range=axis_range)


@dataclass(frozen=True)
class FTLimits:
    """Pass/fail limits of an FT calibration (percent of each axis's applied range)."""

    max_residual_pct: float = 1.0
    max_loo_pct: float = 2.0
    min_effective_bits: float = 12.0
    max_quantization_pct: float = 0.1

    def validate(self) -> None:
        """Refuse limits that are not finite numbers in their meaningful range."""
        from .errors import OptionError

        for name, value, low, high in (("max-residual-pct", self.max_residual_pct, 0, 100),
                                       ("max-loo-pct", self.max_loo_pct, 0, 100),
                                       ("max-quantization-pct", self.max_quantization_pct, 0, 100)):
            if not (np.isfinite(value) and low < value <= high):
                raise OptionError(f"--{name} must be a number in ({low}, {high}], not {value}")
        if not (np.isfinite(self.min_effective_bits) and 0 <= self.min_effective_bits <= ADC_BITS):
            raise OptionError(f"--min-effective-bits must be a number in [0, {ADC_BITS}], not {self.min_effective_bits}")


def assess(fit: FTFit, means: CaseMeans, limits: FTLimits, quantization_rms: np.ndarray | None = None) -> list[Check]:
    """The validation checks of an FT calibration, one per axis or channel.

    The quantisation check compares the extra RMS error of the Q1.15 firmware matrix with
    the larger of the fit's own residual RMS and `max_quantization_pct` of the range: the
    firmware must not lose what the calibration achieved (a sensor whose loads are tiny
    against its counts gets full scale 1 and loses everything to rounding).
    """
    checks = []
    res_pct = fit.percent_of_range(fit.residual_rms)
    loo_pct = fit.percent_of_range(fit.loo_rms)
    for k, axis in enumerate(AXES):
        checks.append(Check(
            name=f"residual RMS {axis}",
            value=float(res_pct[k]), limit=limits.max_residual_pct, unit="% of range",
            passed=bool(res_pct[k] <= limits.max_residual_pct),
            detail=f"{fit.residual_rms[k]:.4g} {AXIS_UNITS[k]} over a range of {fit.axis_range[k]:.4g} {AXIS_UNITS[k]}",
        ))
    for k, axis in enumerate(AXES):
        finite = bool(np.isfinite(loo_pct[k]))
        checks.append(Check(
            name=f"leave-one-out RMS {axis}",
            value=float(loo_pct[k]) if finite else None, limit=limits.max_loo_pct, unit="% of range",
            passed=finite and bool(loo_pct[k] <= limits.max_loo_pct),
            detail=(f"{fit.loo_rms[k]:.4g} {AXIS_UNITS[k]}" if finite
                    else "some case is indispensable: without it C is undetermined"),
        ))
    if quantization_rms is not None:
        quant_pct = fit.percent_of_range(quantization_rms)
        for k, axis in enumerate(AXES):
            allowed_pct = max(float(res_pct[k]), limits.max_quantization_pct)
            checks.append(Check(
                name=f"firmware quantisation RMS {axis}",
                value=float(quant_pct[k]), limit=allowed_pct, unit="% of range",
                passed=bool(quant_pct[k] <= allowed_pct),
                detail=(f"{quantization_rms[k]:.4g} {AXIS_UNITS[k]}; limit = the larger of the residual RMS and "
                        f"{limits.max_quantization_pct:g} % of range"),
            ))
    effective = ADC_BITS - means.noise_bits
    for k, channel in enumerate(CHANNELS):
        # one sample per case: the noise cannot be measured, and an unmeasured check fails
        finite = bool(np.isfinite(effective[k]))
        checks.append(Check(
            name=f"effective resolution {channel}",
            value=float(effective[k]) if finite else None, limit=limits.min_effective_bits, unit="bits",
            comparison=">=", passed=finite and bool(effective[k] >= limits.min_effective_bits),
            detail=f"noise {means.pooled_noise_counts[k]:.3g} counts RMS" if finite else "one sample per case",
        ))
    return checks
