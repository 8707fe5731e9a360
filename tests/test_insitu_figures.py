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


def _pixels(draw) -> np.ndarray:
    """The RGBA pixels of a 4 x 3 in figure whose single panel `draw(ax)` fills."""
    from calib.report.figures import _new_figure

    figure = _new_figure(4, 3)
    draw(figure.subplots())
    figure.canvas.draw()
    return np.asarray(figure.canvas.buffer_rgba()).copy()


def test_shaded_stretches_draw_what_one_axvspan_each_draws():
    from calib.report.insitu import SHADE_ALPHA, SHADE_COLORS, SHADE_LABELS, _shade

    stretches = [(1.0, 2.0, "held out"), (2.5, 2.6, "excluded"), (4.0, 6.0, "suspect"), (7.0, 8.5, "excluded")]

    def collections(ax):
        ax.plot([0, 10], [-1, 1])
        _shade(ax, stretches)

    def spans(ax):
        ax.plot([0, 10], [-1, 1])
        for index, (start, end, kind) in enumerate(stretches):
            ax.axvspan(start, end, color=SHADE_COLORS[kind], alpha=SHADE_ALPHA[kind], linewidth=0,
                       label=SHADE_LABELS[kind] if index != 3 else None)

    assert np.array_equal(_pixels(collections), _pixels(spans))
    from calib.report.figures import _new_figure

    ax = _new_figure(4, 3).subplots()
    _shade(ax, stretches)
    assert ax.get_legend_handles_labels()[1] == [SHADE_LABELS[k] for k in ("held out", "excluded", "suspect")]


def test_filled_steps_draw_what_stairs_draws():
    from calib.report.figures import _filled_steps

    counts, edges = np.array([3.0, 7.0, 0.0, 5.0, 1.0]), np.linspace(-2.0, 3.0, 6)
    assert np.array_equal(_pixels(lambda ax: _filled_steps(ax, counts, edges, color="#1f6f8b", alpha=0.6)),
                          _pixels(lambda ax: ax.stairs(counts, edges, fill=True, color="#1f6f8b", alpha=0.6)))


def test_ticks_in_view_are_the_ticks_drawn():
    from matplotlib.ticker import LogLocator, MaxNLocator

    from calib.report.figures import _few_ticks, _in_view

    def plain(ax):
        ax.plot([0.3, 9.7], [-0.05, 1.33])
        ax.yaxis.set_major_locator(MaxNLocator(nbins=4))

    def log(ax, wrap):
        ax.semilogy([1, 2], [1.3, 2400.0])
        for set_locator, get in ((ax.yaxis.set_major_locator, ax.yaxis.get_major_locator),
                                 (ax.yaxis.set_minor_locator, ax.yaxis.get_minor_locator)):
            set_locator(wrap(get()))
        assert isinstance(get(), LogLocator) != (wrap is _in_view)

    assert np.array_equal(_pixels(plain), _pixels(lambda ax: (plain(ax), _few_ticks(ax, x=True))))
    assert np.array_equal(_pixels(lambda ax: log(ax, lambda locator: locator)), _pixels(lambda ax: log(ax, _in_view)))


def test_png_has_the_pixels_savefig_draws():
    import io

    from PIL import Image

    from calib.report.figures import DPI, _new_figure, save_figure

    def figure():
        drawn = _new_figure(4, 3)
        drawn.subplots().plot([0, 1, 3], [2, -1, 5], label="a $ sign")
        drawn.suptitle("title")
        return drawn

    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        save_figure(figure(), Path(folder), "f.png", "t", "c")
        ours = np.asarray(Image.open(Path(folder) / "f.png"))
    buffer = io.BytesIO()
    figure().savefig(buffer, format="png", dpi=DPI)
    theirs = np.asarray(Image.open(buffer))
    assert ours.shape == theirs.shape[:2] + (3,) and np.array_equal(ours, theirs[..., :3])
