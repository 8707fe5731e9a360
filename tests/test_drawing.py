"""The figure server (calib.drawing): figures drawn by forked workers are the same bytes as
in-process ones, errors come back to the caller, and no worker outlives its command.

The server is only ever forked from a console command, never from a host program such as
pytest, so these tests run their scenario in a fresh interpreter."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import textwrap
from pathlib import Path

from helpers import run_console_script

from calib.resources import datasets_dir


def _script(body: str, tmp_path: Path) -> dict:
    """Run `body` in a fresh interpreter; it prints one JSON line, returned."""
    code = textwrap.dedent("""
        import json, os, sys, time
        from pathlib import Path
        from calib import drawing
        from calib.errors import DataError

        def whoami(seconds):
            time.sleep(seconds)
            return os.getpid()

        def fails(seconds):
            time.sleep(seconds)
            raise DataError("figure job failed on purpose")
        """) + textwrap.dedent(body)
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_jobs_run_in_two_worker_processes_and_in_order(tmp_path):
    seen = _script("""
        drawing.prestart_server()
        with drawing.figure_pool():
            pids = drawing.draw_figures([drawing.job(whoami, 0.2) for _ in range(6)])
        print(json.dumps({"me": os.getpid(), "pids": pids}))
        """, tmp_path)
    assert seen["me"] not in seen["pids"]
    assert len(set(seen["pids"])) == 2  # side by side, on both CPUs


def test_without_a_prestarted_server_the_jobs_run_here(tmp_path):
    seen = _script("""
        with drawing.figure_pool():
            pids = drawing.draw_figures([drawing.job(whoami, 0.0) for _ in range(3)])
        print(json.dumps({"me": os.getpid(), "pids": pids}))
        """, tmp_path)
    assert set(seen["pids"]) == {seen["me"]}


def test_a_failing_job_raises_in_the_caller_after_every_job_answered_and_the_workers_are_gone(tmp_path):
    seen = _script("""
        import signal
        drawing.prestart_server()
        server = drawing._PRESTARTED[0]
        jobs = [drawing.job(fails, 0.0), drawing.job(whoami, 0.5), drawing.job(whoami, 0.5)]
        start = time.monotonic()
        try:
            with drawing.figure_pool():
                drawing.draw_figures(jobs)
            error = None
        except DataError as caught:
            error = str(caught)
        waited = time.monotonic() - start
        try:
            os.killpg(server.process.pid, 0)
            group_alive = True
        except ProcessLookupError:
            group_alive = False
        print(json.dumps({"error": error, "waited": waited, "group_alive": group_alive}))
        """, tmp_path)
    assert seen["error"] == "figure job failed on purpose"
    assert seen["waited"] >= 0.5  # the other jobs answered before the error was raised
    assert not seen["group_alive"]  # server and workers killed with their process group


def test_an_unused_server_is_stopped(tmp_path):
    seen = _script("""
        drawing.prestart_server()
        server = drawing._PRESTARTED[0]
        drawing.stop_prestarted()
        try:
            os.killpg(server.process.pid, 0)
            alive = True
        except ProcessLookupError:
            alive = False
        print(json.dumps({"alive": alive, "left": len(drawing._PRESTARTED)}))
        """, tmp_path)
    assert seen == {"alive": False, "left": 0}


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.png"))}


def test_console_figures_are_the_bytes_of_in_process_figures(tmp_path):
    """The console run draws with the figure server; the library draws in-process."""
    from calib.procedures.ft_matrix import run_ft_matrix

    archive = datasets_dir() / "ft" / "workbench"
    done = run_console_script("ft-matrix", "--workbench", archive, "--prior", archive / "calibrationDataSIM.dat",
                              "--out", tmp_path / "console", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    run_ft_matrix(workbench_dir=archive, prior_path=archive / "calibrationDataSIM.dat", out_dir=tmp_path / "library")
    console, library = _digests(tmp_path / "console"), _digests(tmp_path / "library")
    assert len(console) == 5 and console == library
    result = json.loads((tmp_path / "console" / "result.json").read_text())
    assert result["command_line"][:2] == ["calib", "ft-matrix"]


def test_a_server_that_died_leaves_the_figures_to_this_process(tmp_path):
    seen = _script("""
        import signal
        drawing.prestart_server()
        server = drawing._PRESTARTED[0]
        time.sleep(1.0)
        os.killpg(server.process.pid, signal.SIGKILL)  # as the out-of-memory killer would
        server.process.join()
        with drawing.figure_pool():
            pids = drawing.draw_figures([drawing.job(whoami, 0.0) for _ in range(3)])
        print(json.dumps({"me": os.getpid(), "pids": pids}))
        """, tmp_path)
    assert seen["pids"] == [seen["me"]] * 3


def test_the_console_entry_starts_the_server_only_for_a_report():
    from calib._entry import writes_report

    assert writes_report(["ft-matrix", "--raw", "r.csv", "--loads", "l.csv"])
    assert writes_report(["-q", "demo"]) and writes_report(["--quiet", "fit-temperature", "s.csv"])
    assert not writes_report(["ft-matrix", "--raw", "r.csv", "--no-report"])
    assert not writes_report(["ft-insitu", "--help"]) and not writes_report(["--version"]) and not writes_report([])
    assert not writes_report(["firmware", "show", "demo"]) and not writes_report(["simulate", "ft"])
