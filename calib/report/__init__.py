"""Figures (PNG) and self-contained HTML reports. The only package importing matplotlib.

One module per report (:mod:`.ft_matrix`, :mod:`.thermal`, :mod:`.joints`,
:mod:`.insitu`) and the demo's :mod:`.index`, on the shared :mod:`.figures` (PNG writer,
layout, colours) and :mod:`.page` (the HTML page) helpers. Figures are drawn in this
process with matplotlib's object-oriented API (a ``Figure`` on the Agg canvas, no pyplot
state), one function per figure.

Every figure has a title, axes labelled with units and a caption telling the reader what
to look for. Reports embed their figures (base64), escape every string through Jinja2's
autoescaping (case names and file names come from users' files), and show the inputs'
names and checksums, the parameters and the tool's version.
"""

from .figures import DPI, PNG_COMPRESS_LEVEL, FigureRef, draw_figures, save_figure
from .ft_matrix import (
    ft_figures,
    ft_loads_residuals_figure,
    ft_matrix_figure,
    ft_noise_figure,
    ft_prior_figure,
    ft_residual_squared_figure,
)
from .index import IndexEntry, render_index
from .insitu import (
    InsituFigureData,
    InsituPage,
    MAX_PLOTTED_POINTS,
    insitu_errors_figure,
    insitu_figure_data,
    insitu_force_space_figure,
    insitu_lambda_figure,
    insitu_report,
    insitu_timeseries_figure,
)
from .joints import joint_figure, joints_report
from .page import INDEX_LINK, ReportDoc, Table, render_report
from .thermal import thermal_channel_figure, thermal_overview_figure, thermal_report

__all__ = [
    "DPI", "PNG_COMPRESS_LEVEL", "FigureRef", "draw_figures", "save_figure",
    "ft_figures", "ft_loads_residuals_figure", "ft_matrix_figure", "ft_noise_figure", "ft_prior_figure",
    "ft_residual_squared_figure",
    "IndexEntry", "render_index",
    "MAX_PLOTTED_POINTS", "insitu_errors_figure", "insitu_force_space_figure", "insitu_lambda_figure",
    "InsituFigureData", "InsituPage", "insitu_figure_data", "insitu_report", "insitu_timeseries_figure",
    "joint_figure", "joints_report",
    "INDEX_LINK", "ReportDoc", "Table", "render_report",
    "thermal_channel_figure", "thermal_overview_figure", "thermal_report",
]
