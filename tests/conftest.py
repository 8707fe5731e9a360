"""Shared fixtures. The tests exercise the *installed* calib (pip install '.[test]'), never
the source tree: the CLI module only exists inside the installed package."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import settings
from typer.testing import CliRunner

from helpers import Result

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


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory):
    """`calib demo --out DIR` run once per test session by the installed console script:
    (exit code, stdout, the reports folder). Tests that only read the demo's outputs share it;
    tests of the demo's own behaviour (interrupts, mount points, a terminal) run their own."""
    from helpers import run_console_script

    work = tmp_path_factory.mktemp("demo")
    result = run_console_script("demo", "--out", work / "reports", cwd=work)
    return result.returncode, result.stdout, work / "reports"


@pytest.fixture(scope="session")
def demo(demo_run):
    """The demo's reports folder (the session's one demo run)."""
    code, stdout, reports = demo_run
    assert code == 0, stdout
    return reports

