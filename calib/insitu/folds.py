"""Cross-validation of the in-situ fit: blocked folds over time (every fold's blocks
spread through the log) and folds by posture (every fold a region of load space that its
fit has not seen)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .equations import CentredRows, NormalEquations


@dataclass(frozen=True)
class BlockedFolds:
    """Blocked cross-validation over the whole log.

    The fit rows, in time order, are cut into `n_folds` x `blocks_per_fold` contiguous
    blocks of equal size; block b belongs to fold b mod n_folds, so every fold holds
    blocks spread from the start to the end of the log (not only its tail). Fold k is
    judged on its blocks by a fit to the other blocks, less `buffer_rows` rows on each
    side of the judged blocks: neighbouring samples of a trajectory are nearly copies,
    and training on them would judge the fit on its own data.
    """

    n_folds: int
    fold_of_row: np.ndarray  # per row: the fold that judges it, -1 for rows outside the fit
    pieces: tuple  # NormalEquations per piece: (left edge, core, right edge) of each block
    blocks_per_fold: int

    def train_test(self, k: int) -> tuple[NormalEquations, NormalEquations]:
        """Training and test normal equations of fold k (summed once: every candidate of
        the lambda choice is judged on the same folds)."""
        return self._splits[k]

    @cached_property
    def _splits(self) -> tuple:
        return tuple(self._sum_fold(k) for k in range(self.n_folds))

    def _sum_fold(self, k: int) -> tuple[NormalEquations, NormalEquations]:
        n_blocks = len(self.pieces) // 3
        fold = [b % self.n_folds for b in range(n_blocks)]
        test = train = None
        for b in range(n_blocks):
            left, core, right = self.pieces[3 * b : 3 * b + 3]
            if fold[b] == k:
                whole = left + core + right
                test = whole if test is None else test + whole
                continue
            part = core
            if not (b > 0 and fold[b - 1] == k):
                part = part + left
            if not (b + 1 < n_blocks and fold[b + 1] == k):
                part = part + right
            train = part if train is None else train + part
        return train, test


def blocked_folds(rows: CentredRows, n_folds: int, blocks_per_fold: int = 2, buffer_rows: int = 50,
                  min_block_rows: int = 20) -> BlockedFolds:
    """Cut the fit rows (`rows`, :meth:`.equations.Samples.centred`) into blocks and
    accumulate their normal equations (see :class:`BlockedFolds`). Fewer blocks when the
    log is short (at least `min_block_rows` rows each)."""
    index = rows.index
    n_blocks = max(n_folds, min(n_folds * blocks_per_fold, len(index) // max(min_block_rows, 1)))
    n_blocks -= n_blocks % n_folds
    block_bounds = np.linspace(0, len(index), n_blocks + 1).astype(int)
    bounds = []
    for a, b in zip(block_bounds[:-1], block_bounds[1:]):
        edge = min(buffer_rows, (b - a) // 10)
        bounds += [a, a + edge, b - edge]
    bounds.append(len(index))
    pieces = rows.pieces(np.array(bounds))
    fold_of_row = np.full(len(rows.samples), -1, dtype=np.int64)
    for b, (a, e) in enumerate(zip(block_bounds[:-1], block_bounds[1:])):
        fold_of_row[index[a:e]] = b % n_folds
    return BlockedFolds(n_folds, fold_of_row, tuple(pieces), n_blocks // n_folds)


@dataclass(frozen=True)
class PostureFolds:
    """Folds by posture: the fit rows grouped into `n_folds` regions of load space (k-means
    clusters of the expected wrench, torques divided by the log's lever arm); fold k is
    judged on region k by a fit to the other regions, so every judged row lies in a part
    of load space its fit has not seen (an extrapolation, not an interpolation between
    neighbouring samples)."""

    n_folds: int
    fold_of_row: np.ndarray  # per row: its region, -1 for rows outside the fit
    pieces: tuple  # NormalEquations of each region's fit rows

    def train_test(self, k: int) -> tuple[NormalEquations, NormalEquations]:
        """Training and test normal equations of fold k."""
        return self._total - self.pieces[k], self.pieces[k]

    @cached_property
    def _total(self) -> NormalEquations:
        total = self.pieces[0]
        for piece in self.pieces[1:]:
            total = total + piece
        return total


POSTURE_SAMPLE_ROWS = 5000  # the clusters' centres from at most this many regularly spaced rows


def posture_folds(rows: CentredRows, n_folds: int, points: np.ndarray | None = None) -> PostureFolds | None:
    """Group the fit rows (`rows`, :meth:`.equations.Samples.centred`) into `n_folds`
    regions of load space (see :class:`PostureFolds`; `points`: their expected wrenches in
    load space, :func:`.validity.load_space`, when already at hand): k-means (k-means++
    start, fixed seed: the same log gives the same folds) on at most POSTURE_SAMPLE_ROWS
    regularly spaced rows, every fit row then in the region of its nearest centre. None
    when fewer than two regions hold rows."""
    from scipy.cluster.vq import kmeans2

    from .validity import load_space

    if points is None:
        points = load_space(rows.samples.expected[rows.index])[0]
    sample = points[:: max(1, len(points) // POSTURE_SAMPLE_ROWS)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an empty cluster is dropped below
        centres, _ = kmeans2(sample, n_folds, minit="++", seed=np.random.default_rng(0))
    # nearest centre: |x - c|^2 = |x|^2 - 2 x.c + |c|^2, and |x|^2 is the same for every c
    region = np.argmin(np.einsum("ij,kj->ik", points, -2.0 * centres) + np.sum(centres**2, axis=1), axis=1)
    sizes = np.bincount(region, minlength=len(centres))
    if np.count_nonzero(sizes) < 2:
        return None
    region = (np.cumsum(sizes > 0) - 1)[region]  # the regions that hold rows, numbered from 0
    members = [np.flatnonzero(region == k) for k in range(int(region.max()) + 1)]
    order = np.concatenate(members)  # by region, each in time order
    bounds = np.concatenate([[0], np.cumsum([len(m) for m in members])])
    fold_of_row = np.full(len(rows.samples), -1, dtype=np.int64)
    fold_of_row[rows.index] = region
    return PostureFolds(len(members), fold_of_row, tuple(rows.pieces(bounds, order)))


def fold_sse(folds, fit) -> np.ndarray:
    """(folds x 6): per fold, the test SSE per component of `fit(train equations)` (a
    function returning beta); NaN rows where a fold cannot be fitted. `folds`: a
    :class:`BlockedFolds` or a :class:`PostureFolds`."""
    out = np.full((folds.n_folds, 6), np.nan)
    for k in range(folds.n_folds):
        train, test = folds.train_test(k)
        if test.n == 0:
            out[k] = 0.0
            continue
        try:
            out[k] = test.sse(fit(train))
        except np.linalg.LinAlgError:
            return np.full((folds.n_folds, 6), np.nan)
    return out


def cross_validated_sse(folds: BlockedFolds, fit) -> np.ndarray:
    """Sum over the folds of the test SSE per component of `fit(train equations)` (a
    function returning beta); NaN where a fold cannot be fitted."""
    return fold_sse(folds, fit).sum(axis=0)


def recordings(labels: np.ndarray, time_s: np.ndarray | None, runs: np.ndarray | None = None) -> np.ndarray:
    """Recording id per row: a recording is a contiguous run of rows with the same
    payload label (and the same `runs` id, when given: a dumper's FT stream gaps), split
    further where time goes backwards or jumps by more than 10x the median step (no
    smoothing window of the screening straddles two; rows of one stamp stay together)."""
    n = len(labels)
    labels = np.asarray(labels)
    boundary = np.zeros(n, dtype=bool)
    if n:
        boundary[0] = True
    if n > 1:
        boundary[1:] |= labels[1:] != labels[:-1]
        if runs is not None:
            boundary[1:] |= np.asarray(runs)[1:] != np.asarray(runs)[:-1]
        if time_s is not None:
            step = np.diff(np.asarray(time_s, dtype=float))
            positive = step[step > 0]
            typical = np.median(positive) if positive.size else 0.0
            boundary[1:] |= (step < 0) | (step > 10 * typical if typical > 0 else False)
    return np.cumsum(boundary) - 1


