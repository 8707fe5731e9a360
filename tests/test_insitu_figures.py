"""What the in-situ time series draws of a long log: a line through each run's lowest and
highest sample (calib.report.insitu._envelope), so that a short spike of a million-row log
is on the figure, in time order, with about two points per pixel column; and the
--validate-window rows as spans of their first and last times."""

from __future__ import annotations

import numpy as np


def test_envelope_keeps_every_run_extreme_in_time_order():
    from calib.report.insitu import _envelope

    rng = np.random.default_rng(3)
    n, columns = 1_000_003, 600  # not a multiple of the columns: the tail is a run too
    x = np.arange(n) * 0.001
    values = np.column_stack([np.sin(x / 50) + 0.01 * rng.standard_normal(n), rng.standard_normal(n)])
    values[123_457, 0] = 40.0  # a one-sample spike a subsample of 4,000 rows would miss
    values[n - 1, 1] = -30.0  # in the tail
    values[500_000, 1] = np.nan  # a NaN is never an extreme
    curves = _envelope(x, values, columns)
    size = n // columns
    for k, (x_k, y_k) in enumerate(curves):
        assert len(x_k) <= 2 * columns + 2 and np.all(np.diff(x_k) > 0)
        rows = np.rint(x_k / 0.001).astype(int)
        np.testing.assert_array_equal(y_k, values[rows, k])  # every point is a sample of the log
        for run in (0, 205, columns - 1):  # each run's own lowest and highest sample is drawn
            part = values[run * size:(run + 1) * size, k]
            assert np.nanmax(part) in y_k and np.nanmin(part) in y_k
        assert not np.isnan(y_k).any()
    assert 40.0 in curves[0][1] and -30.0 in curves[1][1]


def test_envelope_of_a_short_log_is_the_log():
    from calib.report.insitu import _envelope

    x = np.linspace(0, 1, 50)
    values = np.column_stack([x, x**2])
    for k, (x_k, y_k) in enumerate(_envelope(x, values, 600)):
        np.testing.assert_array_equal(x_k, x)
        np.testing.assert_array_equal(y_k, values[:, k])


def test_held_out_rows_become_spans():
    from calib.report.insitu import _runs

    held = np.zeros(20, bool)
    held[3:7] = held[12:13] = held[19:] = True
    x = np.arange(20) * 0.5
    assert _runs(held, x) == [(1.5, 3.0), (6.0, 6.0), (9.5, 9.5)]
    assert _runs(np.zeros(5, bool), x[:5]) == []


def test_error_histograms_count_the_chosen_rows_as_numpy_does():
    from calib.report.insitu import _error_histograms

    rng = np.random.default_rng(8)
    expected = rng.normal(size=(10_001, 6))
    predicted = expected + rng.normal(scale=[0.1, 0.2, 0.3, 0.01, 0.02, 0.03], size=(10_001, 6))
    for rows in (np.ones(10_001, bool), rng.random(10_001) < 0.3):
        for k, (counts, edges) in enumerate(_error_histograms(predicted, expected, rows)):
            reference_counts, reference_edges = np.histogram(predicted[rows, k] - expected[rows, k], bins=50)
            np.testing.assert_array_equal(counts, reference_counts)
            np.testing.assert_array_equal(edges, reference_edges)
            assert counts.sum() == rows.sum()
