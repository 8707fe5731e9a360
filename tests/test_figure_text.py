"""The words of figures (titles, legends) that a reader reads (issue 24.7 and 24.9):
each figure function is drawn with the PNG writer replaced by a catcher of the figure."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest


@pytest.fixture
def caught(monkeypatch):
    """The matplotlib figures the report modules would have saved, in order."""
    figures = []

    def catch(figure, out_dir, filename, title, caption):
        figures.append(figure)
        return SimpleNamespace(filename=filename, title=title, caption=caption)

    import calib.report.insitu
    import calib.report.joints

    for module in (calib.report.insitu, calib.report.joints):
        monkeypatch.setattr(module, "save_figure", catch)
    return figures


def _legend(figure) -> list[str]:
    return [text.get_text() for ax in figure.axes if ax.get_legend() for text in ax.get_legend().get_texts()]


def test_a_negative_offset_is_written_as_a_difference():
    from calib.report.joints import plus_term

    assert plus_term(-0.0515) == "- 0.0515" and plus_term(0.0624) == "+ 0.0624" and plus_term(0.0) == "+ 0"


def test_the_joint_figure_writes_the_fitted_model_with_its_sign(caught, tmp_path):
    from calib.joints import JointLimits, check_joint

    angle = np.linspace(-30, 60, 19)
    model = 1.5 * np.sin(np.deg2rad(angle)) + 0.2
    noise = 0.01 * np.random.default_rng(0).standard_normal(angle.size)
    result = check_joint("shoulder_roll", angle, 1.008 * model - 0.0515 + noise, model,
                         postures_deg=angle[:, None], direction=None, limits=JointLimits(tolerance_nm=0.3))
    assert result.offset_nm < 0  # the fitted offset, near the -0.0515 N m it was made with
    from calib.report.joints import joint_figure

    joint_figure(result, tmp_path)
    legend = _legend(caught[0])
    assert f"model x {result.gain:.4g} - {abs(result.offset_nm):.3g} N m (fitted gain, offset)" in legend, legend
    assert not any("+ -" in text for text in legend)


def test_the_lambda_figure_names_each_axis_choice(caught, tmp_path):
    from calib.report.insitu import insitu_lambda_figure

    curve = [(0.0, [1.3] * 6), (1.0, [1.1] * 6), (10.0, [1.0] * 6), (100.0, [1.2] * 6)]
    chosen = {"fx": 10.0, "fy": 0.0, "fz": 10.0, "tx": None, "ty": 1.0, "tz": 100.0}
    insitu_lambda_figure(tmp_path, curve, chosen, "counts²")
    assert _legend(caught[0]) == ["fx: lambda 10", "fy: lambda 0", "fz: lambda 10", "tx: kept (prior's row)",
                                  "ty: lambda 1", "tz: lambda 100"]


def test_an_infeasible_channel_title_says_infeasible_once():
    from calib.report.thermal import channel_title

    spec = SimpleNamespace(topology="shunt-series", objective="match")
    channel = dict(sensor="ft", channel="ch4", compensated_gauge="sg2", spec=spec)
    assert channel_title(SimpleNamespace(**channel, feasible=True, built="requested objective")) == \
        "ft / ch4: compensate sg2 (shunt-series, objective match)"
    assert channel_title(SimpleNamespace(**channel, feasible=False, built="drift objective (match is infeasible)")) == \
        "ft / ch4: compensate sg2 (shunt-series); shown: drift objective (match is infeasible)"
    title = channel_title(SimpleNamespace(**channel, feasible=False,
                                          built="no parts: no feasible compensation of this channel"))
    assert title == ("ft / ch4: compensate sg2 (shunt-series); objective match infeasible, shown: no parts: no "
                     "feasible compensation of this channel")


def test_a_joint_name_with_control_characters_is_drawn_escaped_without_a_font_warning(caught, tmp_path):
    """A form feed, tab or newline in a joint name (from a user's file) has no glyph: the
    figure writes its escape, and drawing it warns of no missing glyph."""
    import warnings

    from calib.joints import JointLimits, check_joint
    from calib.report.joints import joint_figure

    angle = np.linspace(-30, 60, 19)
    model = 1.5 * np.sin(np.deg2rad(angle))
    result = check_joint("knee\x0c$x$\t\n", angle, model, model, postures_deg=angle[:, None], direction=None,
                         limits=JointLimits(tolerance_nm=0.3))
    joint_figure(result, tmp_path)
    figure = caught[0]
    assert figure._suptitle.get_text().startswith("knee\\x0c\\$x\\$\\t\\n: sensor against the model")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figure.canvas.draw()


def test_a_long_case_name_is_cut_on_the_case_axis_and_short_ones_are_kept():
    """A case name longer than the bottom margin holds (CASE_LABEL_CHARS) ends in "…" under
    the ft-matrix panels (it ran into the legend and hid the axis label); the tables keep it
    whole."""
    from matplotlib.figure import Figure

    from calib.report.figures import CASE_LABEL_CHARS, _label_cases

    ax = Figure().subplots()
    long_name = "shoulder_mount_weight_5kg_position_3"
    _label_cases(ax, ["1", long_name, "a$b"])
    labels = [text.get_text() for text in ax.get_xticklabels()]
    assert labels == ["1", long_name[:CASE_LABEL_CHARS - 1] + "…", r"a\$b"]
    assert len(labels[1]) == CASE_LABEL_CHARS
