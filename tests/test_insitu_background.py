"""ft-insitu's work on a second thread (calib.background.in_background): from the end of
the fit, the models' predictions, then what the report's figures draw of them, then
samples.parquet, while the main thread runs the checks and draws. The results are those
of the same work done in line, and a run that fails meanwhile leaves its output folder
as it was."""

from __future__ import annotations

import dataclasses
import json
import threading
import time

import numpy as np
import pytest


@pytest.fixture
def sim(tmp_path):
    from calib.procedures.ft_insitu import InsituSimulation, run_simulate_insitu

    run_simulate_insitu(InsituSimulation(seed=5, rows=6000), out_dir=tmp_path / "sim")
    return tmp_path / "sim"


def _request(sim, **options):
    from calib.procedures.ft_insitu import InsituOptions, InsituRequest

    return InsituRequest(log_path=sim / "log.csv", prior_path=sim / "matrix_PRIOR.txt",
                         payloads_path=sim / "payloads.yaml", options=InsituOptions(temperature=True, **options))


def _assert_identical(ours, theirs, where="figure data"):
    """Exact equality of nested dicts, lists, tuples and arrays (same dtype, same values,
    NaN where NaN)."""
    assert type(ours) is type(theirs), where
    if isinstance(ours, dict):
        assert list(ours) == list(theirs), where
        for key in ours:
            _assert_identical(ours[key], theirs[key], f"{where}[{key!r}]")
    elif isinstance(ours, (list, tuple)):
        assert len(ours) == len(theirs), where
        for k, (a, b) in enumerate(zip(ours, theirs)):
            _assert_identical(a, b, f"{where}[{k}]")
    elif isinstance(ours, np.ndarray):
        assert ours.dtype == theirs.dtype and ours.shape == theirs.shape, where
        assert np.array_equal(ours, theirs, equal_nan=ours.dtype.kind == "f"), where
    else:
        assert ours == theirs, where


def test_figure_data_computed_alongside_the_checks_equal_those_computed_in_line(sim, tmp_path, monkeypatch):
    """ft-insitu computes what the report's figures draw (calib.report.insitu_figure_data)
    on a second thread while the checks run; the report gets exactly what the page's own
    rows give in line, and drawn without them (a library caller's page) the figures have
    the same bytes. A log with held-out and excluded stretches and four payloads."""
    import calib.report
    from calib.procedures.ft_insitu import run_ft_insitu
    from calib.report import InsituFigureData, insitu_figure_data

    pages = []
    draw = calib.report.insitu_report

    def keep_page(page, out_dir):
        pages.append(page)
        return draw(page, out_dir)

    monkeypatch.setattr(calib.report, "insitu_report", keep_page)
    run_ft_insitu(_request(sim, validate_window=(50.0, 60.0), exclude=((10.0, 12.5),)), out_dir=tmp_path / "out")
    (page,) = pages
    assert isinstance(page.figure_data, InsituFigureData)
    in_line = insitu_figure_data(page.expected, page.predictions, page.use, page.payload, page.time_s)
    assert page.figure_data.on_held_out and len(page.figure_data.held) == 1  # the window's rows, one stretch
    assert set(page.figure_data.force_space_payload) == {"none", "bottle", "dumbbell", "cuff"}
    for field in dataclasses.fields(InsituFigureData):
        _assert_identical(getattr(page.figure_data, field.name), getattr(in_line, field.name), field.name)
    assert json.loads((tmp_path / "out" / "result.json").read_text())["n_holdout"] > 0

    (tmp_path / "again").mkdir()
    draw(dataclasses.replace(page, figure_data=None), tmp_path / "again")
    pngs = sorted(path.name for path in (tmp_path / "out").glob("*.png"))
    assert len(pngs) == 4
    for name in pngs:
        assert (tmp_path / "out" / name).read_bytes() == (tmp_path / "again" / name).read_bytes(), name


def _snapshot(folder):
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


def test_a_check_failing_while_samples_parquet_is_written_leaves_the_folder_as_it_was(sim, tmp_path, monkeypatch):
    """samples.parquet is begun on the second thread before the checks end; a check that
    fails meanwhile (here: one made to fail once the write has begun) is raised only once
    the write has ended, inside the run's staging folder: the output folder keeps the
    previous run, and nothing of the failed one is left."""
    import calib.procedures.ft_insitu as ft_insitu
    import calib.procedures.insitu_outputs as outputs
    from calib.errors import DataError

    out = tmp_path / "out"
    ft_insitu.run_ft_insitu(_request(sim), out_dir=out, write_report=False)
    previous = _snapshot(out)
    began, written = threading.Event(), []
    write = outputs.write_samples

    def slow_write(path, run, predictions):
        began.set()
        time.sleep(0.5)  # long after the check below has failed
        write(path, run, predictions)
        written.append(path.is_file())

    def failing_check(*args):
        assert began.wait(60)
        raise DataError("a check failed while samples.parquet was written")

    monkeypatch.setattr(outputs, "write_samples", slow_write)
    monkeypatch.setattr(ft_insitu, "identifiability", failing_check)
    with pytest.raises(DataError, match="while samples.parquet"):
        ft_insitu.run_ft_insitu(_request(sim, folds=4), out_dir=out, write_report=False)
    assert written == [True]  # ended before the run did: its staging folder was still there
    assert _snapshot(out) == previous
    assert not [path.name for path in tmp_path.iterdir() if "calib-partial" in path.name]
