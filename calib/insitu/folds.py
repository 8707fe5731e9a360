"""Blocked cross-validation over the whole log, and the choice of lambda by it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .equations import NormalEquations, Samples, accumulate_ranges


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
        """Training and test normal equations of fold k."""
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


def blocked_folds(samples: Samples, fit_rows: np.ndarray, scale: np.ndarray, n_folds: int,
                  blocks_per_fold: int = 2, buffer_rows: int = 50) -> BlockedFolds:
    """Cut the fit rows of `samples` into blocks and accumulate their normal equations (see
    :class:`BlockedFolds`). Fewer blocks when the log is short (at least 20 rows each)."""
    index = np.flatnonzero(fit_rows)
    n_blocks = max(n_folds, min(n_folds * blocks_per_fold, len(index) // 20))
    n_blocks -= n_blocks % n_folds
    block_bounds = np.linspace(0, len(index), n_blocks + 1).astype(int)
    bounds = []
    for a, b in zip(block_bounds[:-1], block_bounds[1:]):
        edge = min(buffer_rows, (b - a) // 10)
        bounds += [a, a + edge, b - edge]
    bounds.append(len(index))
    pieces = accumulate_ranges(samples, index, np.array(bounds), scale)
    fold_of_row = np.full(len(fit_rows), -1, dtype=np.int64)
    for b, (a, e) in enumerate(zip(block_bounds[:-1], block_bounds[1:])):
        fold_of_row[index[a:e]] = b % n_folds
    return BlockedFolds(n_folds, fold_of_row, tuple(pieces), n_blocks // n_folds)


def cross_validated_sse(folds: BlockedFolds, fit) -> np.ndarray:
    """Sum over the folds of the test SSE per component of `fit(train equations)` (a
    function returning beta); NaN where a fold cannot be fitted."""
    total = np.zeros(6)
    for k in range(folds.n_folds):
        train, test = folds.train_test(k)
        try:
            total += test.sse(fit(train))
        except np.linalg.LinAlgError:
            return np.full(6, np.nan)
    return total


def recordings(labels: np.ndarray, time_s: np.ndarray | None, runs: np.ndarray | None = None) -> np.ndarray:
    """Recording id per row: a recording is a contiguous run of rows with the same
    payload label (and the same `runs` id, when given: a dumper's FT stream gaps), split
    further where time goes backwards or jumps by more than 10x the median step (no
    smoothing window of the screening straddles two)."""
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
            boundary[1:] |= (step <= 0) | (step > 10 * typical if typical > 0 else False)
    return np.cumsum(boundary) - 1


