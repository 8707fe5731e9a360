"""The installed package: entry point, module names, and a light `calib --help`."""

from __future__ import annotations

import subprocess
import sys

import pytest
from helpers import run_console_script, run_in_process


def test_help_imports_no_heavy_library(tmp_path):
    code = ("import sys, calib.cli; heavy = ('matplotlib', 'pinocchio', 'pandas', 'numpy', 'scipy', 'pyarrow'); "
            "print(','.join(m for m in heavy if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == ""


@pytest.mark.parametrize("command", [["--help"], ["ft-matrix", "--help"], ["simulate", "thermal", "--help"]])
def test_help_renders_without_rich_or_pydantic(tmp_path, command):
    """`calib --help` and a subcommand's are the plain click formatter: importing rich (or
    typer's pydantic coercion, which the group's --help flag not given would build) would
    double their time (benchmarks/bench_help.py)."""
    code = (f"import sys; sys.argv = ['calib', *{command!r}]\n"
            "from calib.cli import main\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print('LOADED', ','.join(m for m in ('rich', 'pydantic', 'numpy') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert "Usage: calib" in done.stdout
    assert done.stdout.strip().splitlines()[-1] == "LOADED"


def test_usage_line_and_flags_read_as_typed(tmp_path):
    """`calib truss-loads [OPTIONS] TRUSS` (no braces), optional arguments in brackets,
    and a flag is `--json`, never `--json <bool>`."""
    usage = run_console_script("truss-loads", "--help", cwd=tmp_path).stdout
    assert "Usage: calib truss-loads [OPTIONS] TRUSS\n" in usage
    shown = run_console_script("firmware", "show", "--help", cwd=tmp_path).stdout
    assert "Usage: calib firmware show [OPTIONS] FILE\n" in shown
    assert "--json " in shown and "<bool>" not in shown and "{" not in shown
    root = run_console_script("--help", cwd=tmp_path).stdout
    assert "<bool>" not in root and "..." not in root.split("Commands:")[1]  # whole first sentences


def test_no_bare_cli_module_is_installed(tmp_path):
    code = "import importlib.util; print(importlib.util.find_spec('cli'))"
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "None"


def test_console_script_help_and_version(tmp_path):
    done = run_console_script("--help", cwd=tmp_path)
    assert done.returncode == 0
    for command in ("demo", "ft-matrix", "fit-temperature", "check-joints", "ft-insitu", "gravity", "payload", "simulate"):
        assert command in done.stdout
    version = run_console_script("--version", cwd=tmp_path)
    assert version.returncode == 0 and version.stdout.startswith("calib ")


@pytest.mark.parametrize("command", [[], ["-q"]], ids=lambda c: " ".join(["calib", *c]))
def test_calib_without_a_command_prints_its_help_plainly_and_exits_2(tmp_path, command):
    """`calib` alone prints the help on stdout, not as a `calib: error: Usage: ...` line;
    exit 2 is click's code for a missing command."""
    done = run_console_script(*command, cwd=tmp_path)
    assert done.returncode == 2 and done.stderr == ""
    assert done.stdout.startswith("Usage: calib [OPTIONS] COMMAND [ARGS]...\n")
    assert "Commands:" in done.stdout and "--help" in done.stdout


@pytest.mark.parametrize("group, commands", [("simulate", "ft, thermal, joints, insitu, payload"),
                                             ("firmware", "show, compare")])
def test_a_sub_group_without_a_command_is_a_one_line_usage_error(tmp_path, group, commands):
    """`calib firmware` alone: the README's usage error, one line on stderr naming the
    group's commands and its --help, nothing on stdout, exit 2."""
    done = run_console_script(group, cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == f"calib: error: calib {group} needs a command: {commands} (see 'calib {group} --help')\n"
    assert run_console_script(group, "--help", cwd=tmp_path).returncode == 0


def test_the_tool_is_not_described_as_an_icub_arm_tool(tmp_path):
    """calib serves any URDF robot: its top-level help and its package summary say so."""
    from importlib.metadata import metadata

    root = " ".join(run_console_script("--help", cwd=tmp_path).stdout.split())
    summary = metadata("calib")["Summary"]
    for text in (root, summary):
        assert "iCub arm" not in text and "any URDF robot" in text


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
    """Units are written in parentheses (typer's rich renderer ate [bracketed] text, and
    the project keeps one convention), and every one of them must appear in `--help` as
    the user sees it (rendered in-process, as the console script renders it: the console
    script's own --help is tested above)."""
    import re

    import typer

    from calib.cli import app

    root = typer.main.get_command(app)
    checked = 0
    for path, command in _commands(root):
        result = run_in_process(*path, "--help", cwd=tmp_path)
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
    (tmp_path / "matrix_X.txt").write_text("1555\n" * 36 + "1\n" + "10\n" * 6)  # rows normalised: 6 x 0x1555 = 32766
    done = run_console_script("--quiet", "firmware", "show", tmp_path / "matrix_X.txt", cwd=tmp_path)
    assert done.returncode == 0 and done.stdout == "" and done.stderr == ""
    loud = run_console_script("firmware", "show", tmp_path / "matrix_X.txt", cwd=tmp_path)
    assert "PASS" in loud.stdout
