"""The installed package: entry point, module names, and a light `calib --help`."""

from __future__ import annotations

import subprocess
import sys

from helpers import run_console_script


def test_help_imports_no_heavy_library(tmp_path):
    code = ("import sys, calib.cli; heavy = ('matplotlib', 'pinocchio', 'pandas', 'numpy', 'scipy', 'pyarrow'); "
            "print(','.join(m for m in heavy if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == ""


def test_no_bare_cli_module_is_installed(tmp_path):
    code = "import importlib.util; print(importlib.util.find_spec('cli'))"
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "None"


def test_console_script_help_and_version(tmp_path):
    done = run_console_script("--help", cwd=tmp_path)
    assert done.returncode == 0
    for command in ("demo", "ft-matrix", "fit-temperature", "check-joints", "ft-insitu", "gravity", "simulate"):
        assert command in done.stdout
    version = run_console_script("--version", cwd=tmp_path)
    assert version.returncode == 0 and version.stdout.startswith("calib ")


def test_usage_errors_exit_2_without_traceback(tmp_path):
    done = run_console_script("ft-matrix", "--loads", "x.csv", cwd=tmp_path)  # --raw missing
    assert done.returncode == 2 and "Traceback" not in done.stderr and "--raw" in done.stderr


def _commands(command, path=()):
    """(path, command) for every leaf command of the click tree."""
    children = getattr(command, "commands", None)
    if children:
        for name, child in children.items():
            yield from _commands(child, (*path, name))
    else:
        yield path, command


def test_every_unit_in_the_options_help_shows_in_the_rendered_help(tmp_path):
    """The help renderer eats [bracketed] text: units are written in parentheses, and every
    one of them must appear in `--help` as the user sees it."""
    import re

    import typer

    from calib.cli import app

    root = typer.main.get_command(app)
    checked = 0
    for path, command in _commands(root):
        result = run_console_script(*path, "--help", cwd=tmp_path)
        assert result.returncode == 0, (path, result.stderr)
        rendered = " ".join(result.stdout.replace("│", " ").split())
        for param in command.params:
            text = getattr(param, "help", None) or ""
            assert "[" not in text, (path, param.name, text)
            for unit in re.findall(r"\(([^()]{1,24})\)", text):
                assert " ".join(unit.split()) in rendered, (path, param.name, unit)
                checked += 1
    assert checked > 40


def test_quiet_prints_nothing_but_errors(tmp_path):
    done = run_console_script("-q", "firmware", "show", tmp_path / "missing.txt", cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == "" and done.stderr.startswith("calib: error:")
    (tmp_path / "matrix_X.txt").write_text("100\n" * 36 + "1\n" + "10\n" * 6)
    done = run_console_script("--quiet", "firmware", "show", tmp_path / "matrix_X.txt", cwd=tmp_path)
    assert done.returncode == 0 and done.stdout == "" and done.stderr == ""
    loud = run_console_script("firmware", "show", tmp_path / "matrix_X.txt", cwd=tmp_path)
    assert "PASS" in loud.stdout
