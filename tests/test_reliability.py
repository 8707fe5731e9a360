"""Hostile inputs and conditions: nothing half-written, nothing injected, no traceback.

Generated inputs (hypothesis) feed every loader; real runs are interrupted at random
moments and run concurrently; then the output folder must be exactly one complete run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import assert_refused, run_console_script, run_in_process
from calib.errors import CalibError

CALIB = str(Path(sys.executable).with_name("calib"))


# ---------------------------------------------------------------------------------------
# every loader either reads a file or refuses it with a CalibError: nothing else escapes

def _write(tmp_path_factory, name: str, data: bytes) -> Path:
    path = tmp_path_factory.mktemp("h") / name
    path.write_bytes(data)
    return path


firmware_like = st.one_of(
    st.binary(max_size=600),
    st.lists(st.sampled_from(["0", "1", "FFFF", "10000", "0x1F", "1_2AB", "-3", "A9", "", " ", "\r", "1e3", "3BE0",
                              "File version:", "3", "2", "Board type:", "strain2", "strain9", "Serial number:", "SN1",
                              "Amplifier registers:", "0x00 0x80 0x02 0x64 0x29 0x62", "0x1ff 0 0 0 0 0",
                              "Calibration matrix:", "Matrix gain:", "Tare:", "Full scale values:", "Offsets:", "511",
                              "\x1b[31m", "\x00"]),
             max_size=80).map(lambda lines: "\n".join(lines).encode("utf-8", "surrogatepass")),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=firmware_like, suffix=st.sampled_from(["matrix_X.txt", "calibrationDataX.dat"]))
def test_firmware_reader_refuses_or_reads(tmp_path_factory, data, suffix):
    from calib.firmware import read_firmware_file

    path = _write(tmp_path_factory, suffix, data)
    try:
        firmware = read_firmware_file(path)
    except CalibError as error:
        assert "\x1b" not in str(error) and "\x00" not in str(error)
        return
    assert firmware.q.shape == (6, 6) and np.all((firmware.full_scale >= 1) & (firmware.full_scale <= 65535))


yaml_like = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True), st.text(max_size=12)),
    lambda children: st.one_of(st.lists(children, max_size=4),
                               st.dictionaries(st.sampled_from(["name", "mass_kg", "direction", "point_m", "weight",
                                                                "file", "block", "wieght", "g", "cases"]),
                                               children, max_size=5)),
    max_leaves=25,
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(document=yaml_like)
def test_truss_reader_refuses_or_reads_any_yaml(tmp_path_factory, document):
    import yaml

    from calib.truss import load_truss

    path = _write(tmp_path_factory, "truss.yaml", yaml.safe_dump({"cases": document} if not isinstance(document, dict)
                                                                 else document).encode())
    try:
        truss = load_truss(path)
    except CalibError as error:
        assert len(str(error)) < 1000
        return
    assert np.all(np.isfinite(truss.wrench))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(lines=st.lists(st.one_of(
    st.just("29011 1457614036.783346 (0.1 0.2 0.3 0.4 0.5 0.6) [ok] (0 0 0 0 0 0) [ok]"),
    st.just("29012 1457614036.793401 (0.1 0.2 0.3 0.4 0.5) [ok] (0 0 0 0 0) [ok]"),
    st.just("29013 x (0.1 0.2 0.3 0.4 0.5 0.6) [ok]"), st.just("garbage"), st.just(""), st.just("1 2 (nan 1 1 1 1 1) [ok]"),
    st.text(max_size=30)), min_size=1, max_size=12))
def test_state_reader_refuses_or_reads(tmp_path_factory, lines):
    from calib.sources.dumper import read_state

    path = _write(tmp_path_factory, "data.log", "\n".join(lines).encode("utf-8", "surrogatepass"))
    try:
        stream = read_state(path, 6, groups=("q", "dq"))
    except CalibError:
        return
    assert stream.values.shape[1] == 6 and np.isfinite(stream.values).all()


# ---------------------------------------------------------------------------------------
# no traceback, ever: hostile options and values through the command line (in-process, as
# the console script runs it; a usage error and a refused value through the real one)

HOSTILE = [
    ["fit-temperature", "{sweep}", "--seed", "-1"],
    ["fit-temperature", "{sweep}", "--draws", "0"],
    ["fit-temperature", "{sweep}", "--draws", "1000000000000"],
    ["fit-temperature", "{sweep}", "--t0", "nan"],
    ["simulate", "ft", "--out", "{tmp}/s1", "--seed", "-1"],
    ["simulate", "ft", "--out", "{tmp}/s2", "--samples-per-case", "1000000000000"],
    ["simulate", "thermal", "--out", "{tmp}/s3", "--seed", "-1"],
    ["simulate", "joints", "--out", "{tmp}/s4", "--seed", "-1"],
    ["simulate", "insitu", "--out", "{tmp}/s5", "--seed", "-1"],
    ["ft-insitu", "{log}", "--prior", "{prior}", "--gravity", "0,0,0"],
    ["ft-insitu", "{log}", "--prior", "{prior}", "--t0", "nan", "--temperature"],
    ["check-joints", "{sweeps}", "--gravity", "0,0,-1e308"],
    ["ft-matrix", "--truss", "{truss}", "--raw", "{raw}", "--max-loo-pct", "inf"],
    ["ft-matrix", "--truss", "{truss}", "--raw", "{raw}", "--serial", ""],
    ["firmware", "show", "{tmp}"],
    ["truss-loads", "{tmp}/nope.yaml"],
    ["ft-matrix", "--nonsense"],
    ["gravity", "--q", "elbow=abc"],
]
THROUGH_THE_CONSOLE_SCRIPT = (["ft-matrix", "--nonsense"], ["fit-temperature", "{sweep}", "--seed", "-1"])


@pytest.fixture(scope="module")
def shipped():
    from calib.resources import datasets_dir

    data = datasets_dir()
    return {"sweep": data / "thermal" / "sweep.csv", "log": data / "insitu" / "log.csv",
            "prior": data / "insitu" / "matrix_PRIOR.txt", "sweeps": data / "joints" / "sweeps.csv",
            "truss": data / "ft" / "truss_icub_v3.yaml", "raw": data / "ft" / "raw.csv"}


@pytest.mark.parametrize("arguments", HOSTILE, ids=lambda a: " ".join(a)[:60])
def test_hostile_options_are_refused_in_one_line_without_traceback(arguments, shipped, tmp_path):
    args = [a.format(tmp=tmp_path, **shipped) for a in arguments]
    if args[0] not in ("simulate", "firmware", "truss-loads", "gravity") and "--out" not in args \
            and "--nonsense" not in args:
        args += ["--out", str(tmp_path / "out")]
    before = sorted(tmp_path.rglob("*"))
    run = run_console_script if arguments in THROUGH_THE_CONSOLE_SCRIPT else run_in_process
    result = run(*args, cwd=tmp_path)
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr + result.stdout
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert result.stderr.startswith("calib: error: ")
    assert sorted(tmp_path.rglob("*")) == before  # refused before any work: nothing written, not even a staging folder


def test_an_internal_error_is_exit_3_with_the_traceback_in_a_log(run_cli, monkeypatch, tmp_path):
    import calib.procedures.firmware as module

    def broken(*args, **kwargs):
        raise ZeroDivisionError("simulated bug")

    monkeypatch.setattr(module, "show_firmware", broken)
    result = run_cli("firmware", "show", tmp_path / "x.txt")
    assert result.exit_code == 3
    assert "internal error (ZeroDivisionError: simulated bug)" in result.stderr
    log = Path(result.stderr.split("the traceback is in ")[1].split(";")[0])
    assert "ZeroDivisionError" in log.read_text()


# ---------------------------------------------------------------------------------------
# nothing injected

EVIL_CASE = "=cmd|' /C calc'!A0"


def test_csv_cells_are_neutralised_and_the_terminal_and_report_are_safe(run_cli, sim_ft_dir, tmp_path):
    loads = pd.read_csv(sim_ft_dir / "loads.csv", dtype={"case": str})
    raw = pd.read_csv(sim_ft_dir / "raw.csv", dtype={"case": str})
    mapping = {"1": EVIL_CASE, "2": "$\\frac{a}$", "3": "-5+3", "4": "@SUM(A1)"}
    loads["case"] = loads["case"].replace(mapping)
    raw["case"] = raw["case"].replace(mapping)
    loads.to_csv(tmp_path / "loads.csv", index=False)
    raw.to_csv(tmp_path / "raw.csv", index=False)
    out = tmp_path / "out"
    result = run_cli("ft-matrix", "--loads", tmp_path / "loads.csv", "--raw", tmp_path / "raw.csv", "--out", out)
    assert result.exit_code == 0, result.output  # the mathtext case name draws literally
    cells = pd.read_csv(out / "residuals.csv", dtype={"case": str})["case"].tolist()
    assert "'" + EVIL_CASE in cells and "'-5+3" in cells and "'@SUM(A1)" in cells and "$\\frac{a}$" in cells
    assert not any(str(c).startswith(("=", "+", "-", "@")) for c in cells)
    # the same input, tampered with NUL and ESC, is named escaped in the one-line refusal
    raw.loc[3, "case"] = "\x1b[2J\x00evil"
    raw.to_csv(tmp_path / "raw.csv", index=False)
    result = run_cli("ft-matrix", "--loads", tmp_path / "loads.csv", "--raw", tmp_path / "raw.csv", "--out", out)
    assert result.exit_code == 2 and "\x1b" not in result.stderr and "\x00" not in result.stderr
    assert "\\x1b" in result.stderr


def test_control_characters_in_case_names_are_drawn_and_shown_escaped(sim_ft_dir, tmp_path):
    """A form feed (or a tab, a newline) in a case name has no glyph in any font: the
    figures draw it as its escape, with no matplotlib warning on stderr (the console
    script run with Python's default warnings), and the report shows it escaped (a
    browser would show the raw form feed as a space)."""
    loads = pd.read_csv(sim_ft_dir / "loads.csv", dtype={"case": str})
    raw = pd.read_csv(sim_ft_dir / "raw.csv", dtype={"case": str})
    mapping = {"1": "c\x0c1", "2": "c\t2", "3": "c\n3"}
    loads["case"] = loads["case"].replace(mapping)
    raw["case"] = raw["case"].replace(mapping)
    loads.to_csv(tmp_path / "loads.csv", index=False)
    raw.to_csv(tmp_path / "raw.csv", index=False)
    out = tmp_path / "out"
    env = {key: value for key, value in os.environ.items() if key != "PYTHONWARNINGS"}
    done = subprocess.run([str(Path(sys.executable).with_name("calib")), "ft-matrix", "--loads", "loads.csv",
                           "--raw", "raw.csv", "--serial", "SN1", "--out", str(out)],
                          cwd=tmp_path, capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    page = (out / "report.html").read_text()
    assert "\x0c" not in page and "c\\x0c1" in page


def test_simulate_refuses_a_non_empty_folder_and_its_own_inputs(run_cli, truss_path, tmp_path):
    out = tmp_path / "sim"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert_refused(run_cli("simulate", "ft", "--out", out), "not empty", "--force")
    assert run_cli("simulate", "ft", "--out", out, "--force", "--samples-per-case", "20").exit_code == 0
    assert (out / "notes.txt").read_text() == "mine" and (out / "raw.csv").is_file()
    (out / "truss.yaml").write_bytes(truss_path.read_bytes())
    (out / "loads.csv").write_bytes(truss_path.read_bytes())  # a truss that simulate would overwrite
    assert_refused(run_cli("simulate", "ft", "--out", out, "--force", "--truss", out / "loads.csv"),
                   "overwrite an input")
    assert (out / "loads.csv").read_bytes() == truss_path.read_bytes()
    assert_refused(run_cli("ft-matrix", "--truss", out / "truss.yaml", "--raw", out / "raw.csv", "--out", tmp_path),
                   "inside the output folder")


# ---------------------------------------------------------------------------------------
# an output folder is all of one run or untouched

def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())} if folder.is_dir() else {}


def _complete(folder: Path) -> bool:
    """Every file the run's manifest lists is there, and nothing else; result.json parses."""
    manifest = (folder / ".calib-run").read_text().splitlines()
    names = sorted(p.name for p in folder.iterdir() if p.name != ".calib-run")
    json.loads((folder / "result.json").read_text())
    return names == sorted(manifest)


def test_interrupted_runs_leave_the_previous_complete_run(sim_ft_dir, tmp_path):
    out = tmp_path / "out"
    base = [CALIB, "ft-matrix", "--loads", str(sim_ft_dir / "loads.csv"), "--raw", str(sim_ft_dir / "raw.csv"),
            "--out", str(out)]
    assert subprocess.run(base + ["--serial", "OLD"], capture_output=True).returncode == 0
    previous = _snapshot(out)
    rng = np.random.default_rng(0)
    outcomes = []
    for attempt in range(8):
        process = subprocess.Popen(base + ["--serial", f"NEW{attempt}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        time.sleep(float(rng.uniform(0.3, 3.0)))
        kind = signal.SIGINT if attempt % 2 == 0 else signal.SIGKILL
        process.send_signal(kind)
        _, stderr = process.communicate(timeout=60)
        code = process.returncode
        assert code in (0, 130, -signal.SIGKILL), (code, stderr)  # never a native abort, never a traceback
        if code == 130:
            assert stderr.decode().strip().endswith(f"calib: interrupted; {out} left as it was")
        assert "Traceback" not in stderr.decode()
        now = _snapshot(out)
        assert _complete(out)
        if code != 0 and now != previous:  # killed after the swap: then it is the new complete run
            assert f"matrix_NEW{attempt}.txt" in now
        outcomes.append(code)
        previous = now
    assert not list(tmp_path.glob(".out.calib-partial"))  or outcomes[-1] == -signal.SIGKILL


def test_concurrent_runs_into_one_folder_leave_one_complete_run(sim_ft_dir, tmp_path):
    out = tmp_path / "out"
    base = [CALIB, "ft-matrix", "--loads", str(sim_ft_dir / "loads.csv"), "--raw", str(sim_ft_dir / "raw.csv"),
            "--out", str(out)]
    processes = [subprocess.Popen(base + ["--serial", f"RUN{k}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                 for k in range(3)]
    results = [(p.wait(timeout=120), p.stderr.read().decode()) for p in processes]
    codes = [code for code, _ in results]
    assert codes.count(0) >= 1 and all(code in (0, 2) for code in codes), results
    for code, stderr in results:
        if code == 2:
            assert "another calib run" in stderr and len(stderr.strip().splitlines()) == 1
    assert _complete(out)
    written = [p.name for p in out.glob("matrix_RUN*.txt")]
    assert len(written) == 1
    html = (out / "report.html").read_text()
    assert written[0].removeprefix("matrix_").removesuffix(".txt") in html


def test_a_failure_while_drawing_writes_nothing(run_cli, sim_ft_dir, tmp_path, monkeypatch):
    out = tmp_path / "out"
    assert run_cli("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", sim_ft_dir / "raw.csv",
                   "--out", out, "--serial", "OLD").exit_code == 0
    before = _snapshot(out)
    import calib.report as report

    def fail(*args, **kwargs):
        raise CalibErrorLike("drawing failed")

    class CalibErrorLike(CalibError):
        pass

    monkeypatch.setattr(report, "ft_figures", fail)
    result = run_cli("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", sim_ft_dir / "raw.csv",
                     "--out", out, "--serial", "NEW")
    assert result.exit_code == 2
    assert _snapshot(out) == before
    assert not any(p.name.startswith(".out.calib") for p in tmp_path.iterdir())


def test_a_folder_with_foreign_files_is_refused_before_any_work(run_cli, sim_ft_dir, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert_refused(run_cli("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", sim_ft_dir / "raw.csv",
                           "--out", out), "holds files calib did not write", "thesis.tex")
    assert (out / "thesis.tex").read_text() == "precious"
    assert os.listdir(out) == ["thesis.tex"]


# ---------------------------------------------------------------------------------------
# options: any number is either accepted as meaningful or refused with a CalibError

any_float = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=300, deadline=None)
@given(residual=any_float, loo=any_float, bits=any_float, quant=any_float)
def test_ft_limits_accept_only_meaningful_values(residual, loo, bits, quant):
    from calib.ft import FTLimits

    limits = FTLimits(max_residual_pct=residual, max_loo_pct=loo, min_effective_bits=bits, max_quantization_pct=quant)
    try:
        limits.validate()
    except CalibError:
        return
    assert all(np.isfinite(v) for v in (residual, loo, bits, quant)) and 0 <= bits <= 16


@settings(max_examples=300, deadline=None)
@given(folds=st.integers(-5, 80), lam=st.one_of(st.none(), any_float), tol=any_float, t0=any_float, gap=any_float)
def test_insitu_options_accept_only_meaningful_values(folds, lam, tol, t0, gap):
    from calib.procedures.ft_insitu import InsituOptions

    options = InsituOptions(folds=folds, lam=lam, tolerance_n=tol, tolerance_nm=tol, t0_c=t0, max_gap_s=gap)
    try:
        options.validate()
    except CalibError:
        return
    assert (folds == 0 or 2 <= folds <= 50) and np.isfinite(t0) and tol > 0 and np.isfinite(tol) and gap > 0


@settings(max_examples=300, deadline=None)
@given(text=st.one_of(st.text(max_size=40), st.lists(any_float, min_size=0, max_size=4).map(
    lambda v: ",".join(repr(x) for x in v))))
def test_gravity_option_is_three_bounded_numbers_or_refused(text):
    from calib.procedures.robot_options import parse_gravity

    try:
        gravity = parse_gravity(text)
    except CalibError as error:
        assert "\n" not in str(error)
        return
    assert len(gravity) == 3 and np.all(np.isfinite(gravity)) and np.abs(gravity).max() <= 1000


def test_csv_missing_value_texts_are_pandas_defaults():
    """calib reads CSV with pyarrow's reader; a missing value must mean what it means to
    pandas' own readers (its default na_values), or a file would read differently."""
    from pandas._libs.parsers import STR_NA_VALUES

    from calib.io import NA_STRINGS

    assert set(NA_STRINGS) == set(STR_NA_VALUES)
