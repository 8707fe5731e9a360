"""Shared fixtures. The tests exercise the *installed* calib (pip install '.[test]'), never
the source tree: the CLI module only exists inside the installed package."""

from __future__ import annotations

import contextlib
import os
import subprocess
from pathlib import Path
from typing import NamedTuple

import pytest
from hypothesis import settings
from typer.testing import CliRunner

from helpers import Result, final_screen, run_on_terminal

import calib

# Property tests draw the same examples on every run and keep no example database: CI (a
# fresh clone) and a developer's checkout test the same cases.
settings.register_profile("calib", derandomize=True, database=None)
settings.load_profile("calib")

REPO = Path(__file__).resolve().parent.parent

if Path(calib.__file__).resolve().is_relative_to(REPO):
    raise RuntimeError(
        f"calib was imported from the source tree ({calib.__file__}); install it with "
        "pip install '.[test]' and run pytest from the repository root"
    )


@pytest.fixture
def run_cli(tmp_path, monkeypatch):
    """Run `calib ARGS` in-process (typer's runner) with the working directory in tmp_path."""
    from calib.cli import app

    monkeypatch.chdir(tmp_path)

    def run(*args: str) -> Result:
        runner = CliRunner()
        result = runner.invoke(app, [str(a) for a in args], prog_name="calib")
        exception = result.exception if not isinstance(result.exception, SystemExit) else None
        return Result(result.exit_code, result.stdout, result.stderr, exception)

    return run


@pytest.fixture(scope="session")
def truss_path() -> Path:
    from calib.resources import datasets_dir

    return datasets_dir() / "ft" / "truss_icub_v3.yaml"


@pytest.fixture(scope="session")
def sim_ft_dir(tmp_path_factory, truss_path) -> Path:
    """A simulated truss calibration written by the library (seed 7)."""
    from calib.procedures.ft_matrix import run_simulate_ft

    out = tmp_path_factory.mktemp("sim_ft")
    run_simulate_ft(out, seed=7, samples_per_case=200, noise_lsb=4.0, truss_path=truss_path)
    return out


DEMO_COLUMNS, DEMO_ROWS = 100, 40


class DemoRun(NamedTuple):
    exit_code: int
    received: str  # everything the terminal received: bars, verdicts, escape sequences
    screen: list[str]  # the lines left on the terminal once the demo ended (helpers.final_screen)
    reports: Path


@contextlib.contextmanager
def _reports_folder(work: Path):
    """The folder the session's demo writes into: a fresh tmpfs mounted at work/reports
    when root (as in CI: a mount point cannot be renamed, so the demo must fill it in
    place), a plain folder otherwise; either way holding a file of the user's
    (README.md, as the repository's reports/ does), which the demo must leave."""
    reports = work / "reports"
    reports.mkdir()
    mounted = os.geteuid() == 0
    if mounted:
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(reports)], check=True)
    try:
        (reports / "README.md").write_text("mine")
        yield reports
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(reports)], check=False)


@pytest.fixture(scope="session")
def demo_terminal(tmp_path_factory):
    """`calib demo --out REPORTS` run once per test session by the installed console script
    on a pseudo-terminal of 100 x 40 columns, as a person runs it (the tests reading it
    share one pytest-xdist worker: pytest_collection_modifyitems below). REPORTS is
    described in :func:`_reports_folder`. Tests that only read the demo's outputs share it;
    tests of the demo's own behaviour (interrupts, a folder of foreign files) run their own."""
    work = tmp_path_factory.mktemp("demo")
    with _reports_folder(work) as reports:
        code, received = run_on_terminal(["demo", "--out", reports], cwd=work, columns=DEMO_COLUMNS, rows=DEMO_ROWS)
        yield DemoRun(code, received, final_screen(received, DEMO_COLUMNS, DEMO_ROWS), reports)


@pytest.fixture(scope="session")
def demo_run(demo_terminal):
    """(exit code, the lines the demo left on the terminal, the reports folder)."""
    return demo_terminal.exit_code, "\n".join(demo_terminal.screen), demo_terminal.reports


@pytest.fixture(scope="session")
def demo(demo_run):
    """The demo's reports folder (the session's one demo run)."""
    code, stdout, reports = demo_run
    assert code == 0, stdout
    return reports


def pytest_collection_modifyitems(config, items):
    """The tests of the session's demo run on one pytest-xdist worker (--dist loadgroup in
    pyproject.toml): each worker has its own session, so the demo runs once, not once per
    worker."""
    for item in items:
        if "demo_terminal" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("demo"))
