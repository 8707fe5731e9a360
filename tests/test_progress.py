"""Progress: the library announces its steps; the command line draws bars on a terminal
only (issue 11), and nothing when the output is a pipe or with --quiet."""

from __future__ import annotations

import html
import re
import subprocess
import sys
from pathlib import Path

from calib import progress
from calib.resources import datasets_dir
from helpers import final_screen, run_on_terminal


class Recorder:
    """A progress listener keeping every call."""

    def __init__(self):
        self.events: list[tuple] = []
        self.totals: dict[int, tuple[str, int | None]] = {}
        self.done: dict[int, float] = {}

    def start(self, description, total):
        handle = len(self.totals)
        self.totals[handle] = (description, total)
        self.done[handle] = 0
        self.events.append(("start", description))
        return handle

    def advance(self, handle, amount):
        self.done[handle] += amount

    def finish(self, handle):
        self.events.append(("finish", self.totals[handle][0]))

    def step_named(self, prefix):
        found = [h for h, (d, _) in self.totals.items() if d.startswith(prefix)]
        assert found, (prefix, self.totals)
        return found[0]


def test_nothing_listens_by_default():
    with progress.step("anything", total=3):
        progress.advance()  # no listener: nothing happens, nothing fails
    assert list(progress.track([1, 2], "items")) == [1, 2]


def test_steps_nest_and_advance_the_innermost():
    recorder = Recorder()
    with progress.listening(recorder):
        with progress.step("outer", total=2):
            for _ in progress.track(range(3), "inner"):
                pass
            progress.advance()
    outer, inner = recorder.step_named("outer"), recorder.step_named("inner")
    assert recorder.totals[inner] == ("inner", 3) and recorder.done[inner] == 3
    assert recorder.done[outer] == 1
    assert recorder.events == [("start", "outer"), ("start", "inner"), ("finish", "inner"), ("finish", "outer")]


def test_ft_matrix_announces_reading_and_each_figure(tmp_path):
    from calib.procedures.ft_matrix import FtMatrixRequest, run_ft_matrix

    archive = datasets_dir() / "ft" / "workbench"
    recorder = Recorder()
    with progress.listening(recorder):
        run_ft_matrix(FtMatrixRequest(workbench_dir=archive, prior_path=archive / "calibrationDataSIM.dat"), out_dir=tmp_path / "out")
    reading = recorder.step_named("Reading the workbench archive")
    assert recorder.totals[reading][1] == 13 and recorder.done[reading] == 13
    drawing = recorder.step_named("Drawing the figures")
    figures = sorted(p.name for p in (tmp_path / "out").glob("*.png"))
    assert recorder.totals[drawing][1] == len(figures) == 5 and recorder.done[drawing] == 5
    assert ("finish", "Writing report.html") in recorder.events


def test_a_terminal_shows_bars_a_pipe_and_quiet_show_nothing(tmp_path):
    archive = datasets_dir() / "ft" / "workbench"
    args = ["ft-matrix", "--workbench", str(archive), "--out", str(tmp_path / "out")]
    code, seen = run_on_terminal(args, tmp_path)
    assert code == 0, seen
    plain = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", seen)
    assert re.search(r"Reading the workbench archive \(files\)\s+━+.*\d+/13", plain), plain[-2000:]
    assert re.search(r"Drawing the figures\s+━+.*\d/4", plain)
    assert "PASS" in plain  # the verdict line still prints, below the (transient) bars

    piped = subprocess.run([str(Path(sys.executable).with_name("calib")), *args], cwd=tmp_path,
                           capture_output=True, text=True)
    assert piped.returncode == 0
    assert "Drawing" not in piped.stdout + piped.stderr and "\x1b" not in piped.stdout + piped.stderr

    code, seen = run_on_terminal(["--quiet", *args], tmp_path)
    assert code == 0 and seen.strip() == "", seen


_LINES_BETWEEN_STEPS = """
import sys, time
import rich.live
from calib import progress
from calib.terminal import ProgressBars

cursor_reset = rich.live.Live.process_renderables


def slow_reset(self, renderables):  # widens the race's window: the test's instrument
    moved = cursor_reset(self, renderables)
    time.sleep(0.005)
    return moved


rich.live.Live.process_renderables = slow_reset
ProgressBars.REFRESH_PER_SECOND = 100
with ProgressBars("race") as bars:
    for k in range(int(sys.argv[1])):
        with progress.step(f"step {k}", total=3):
            for _ in range(1 + k % 3):
                with progress.step("inner", total=None):
                    pass
        bars.say(f"line {k} " + "x" * (1 + k % 80))
"""


def test_a_line_printed_as_a_step_ends_stays_whole(tmp_path):
    """The demo prints each verdict as a procedure's steps end. rich's remove_task does not
    redraw; the line printed next and rich's refresh thread then moved the cursor up by
    different heights of the bars: a CI run kept a bar among the verdicts, and the line
    above can be erased too. The script widens the window between rich's cursor reset and
    its write (a sleep) so that the race is met every time: without the redraw in
    ProgressBars.finish, three runs of 20 lines left 7, 1 and 2 of them on screen. With
    it, the screen holds the 20 lines, in order, and nothing else."""
    code, received = run_on_terminal(["20"], tmp_path, command=[sys.executable, "-c", _LINES_BETWEEN_STEPS])
    assert code == 0, received[-2000:]
    assert final_screen(received, 100, 1000) == [f"line {k} " + "x" * (1 + k % 80) for k in range(20)]


def test_the_demo_on_a_terminal_keeps_every_result_line(demo_terminal):
    """Issue 24: the transient bars used to erase the verdict lines printed while they
    were drawn (only fragments glued to a bar remained). After the run, the screen holds
    exactly the demo's lines, in order, each whole (100 columns: the long ones wrap).
    The session's one demo runs on a pseudo-terminal of 100 x 40 (tests/conftest.py)."""
    code, seen, screen, out = demo_terminal  # screen: helpers.final_screen of what the terminal received
    assert code == 0, seen[-2000:]
    assert "━" in seen  # the bars were drawn meanwhile ...
    # ... and are gone: what stays is each procedure's verdict with its summary (from the
    # index page the same run wrote), then the files in place: the truss line and the index line
    index = (out / "index.html").read_text()
    entries = re.findall(r'<a href="([\w-]+)/report.html">.*?</a></td>\n<td class="text"><span[^>]*>(PASS|FAIL)</span>'
                         r'</td>\n<td class="text">(.*?)</td>', index, flags=re.S)
    assert [name for name, _, _ in entries] == ["ft-matrix", "fit-temperature", "check-joints", "ft-insitu", "payload"]
    verdicts = [f"{name}: {verdict}: {html.unescape(summary)}" for name, verdict, summary in entries]
    assert len(screen) == len(verdicts) + 2, screen
    for line, verdict in zip(screen[:-2], verdicts):
        assert line in (verdict, verdict + " (on purpose, see index.html)"), (line, verdict)
    assert screen[-2] == f"truss-loads: wrote {out / 'truss' / 'loads.csv'} from truss_icub_v3.yaml"
    assert screen[-1] == f"wrote {out / 'index.html'}"
