"""Helpers shared by the tests (tests/ is on pytest's pythonpath)."""

from __future__ import annotations

import fcntl
import functools
import os
import pty
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parent.parent
# Real iCub files (public, provenance in tests/data/README.md), part of the repository.
TEST_DATA = Path(__file__).resolve().parent / "data"
# The firmware files in service (matrix_<SN>.txt of three real sensors).
REAL_MATRIX_FILES = sorted(TEST_DATA.glob("icub-ft-matrices/matrix_*.txt"))
assert len(REAL_MATRIX_FILES) == 3, f"tests/data/icub-ft-matrices is incomplete: {REAL_MATRIX_FILES}"
# The calibration file of a real ATI Nano17 (CalFileVersion 1.1).
REAL_ATI_FILE = TEST_DATA / "ati" / "FT14048.cal"
# The first lines of three ports of a real yarpdatadumper log.
DUMPER_SAMPLE = TEST_DATA / "yarpdatadumper-sample"


class Result:
    def __init__(self, exit_code: int, stdout: str, stderr: str, exception: BaseException | None):
        self.exit_code, self.stdout, self.stderr, self.exception = exit_code, stdout, stderr, exception

    @property
    def output(self) -> str:
        return self.stdout + self.stderr


def run_console_script(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run the installed `calib` executable as a user would, outside the source tree."""
    executable = Path(sys.executable).with_name("calib")
    return subprocess.run([str(executable), *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


def run_in_process(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run `calib ARGS` inside this test process, as the console script does after its
    signal handlers (calib.cli.main with sys.argv, usage errors as one line), in `cwd`,
    with stdout and stderr captured by typer's runner: the same exit code, stdout and
    stderr as :func:`run_console_script` without a fresh interpreter's imports. An
    exception the command let escape (a traceback in the console script) is raised here.
    Behaviour that needs a real process (signals, the entry point's exit codes, a
    terminal) is tested through the console script instead."""
    from typer.testing import CliRunner

    import calib.procedures
    from calib import cli

    previous, argv, command_line = Path.cwd(), sys.argv, calib.procedures.COMMAND_LINE
    code = 0
    try:
        os.chdir(cwd)
        sys.argv = ["calib", *map(str, args)]
        with CliRunner().isolation() as (stdout, stderr, _):
            try:
                cli.main()
            except SystemExit as done:
                code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
            out, err = stdout.getvalue().decode(), stderr.getvalue().decode()
    finally:
        os.chdir(previous)
        sys.argv, calib.procedures.COMMAND_LINE = argv, command_line  # as a fresh process leaves them
    return subprocess.CompletedProcess(["calib", *map(str, args)], code, out, err)


def run_on_terminal(args: list[str], cwd: Path, columns: int = 100, rows: int = 40,
                    command: list[str] | None = None) -> tuple[int, str]:
    """Run the installed calib (or `command`) followed by `args` with stdout and stderr on
    a pseudo-terminal of `columns` x `rows`: (exit code, everything the terminal received)."""
    command = command or [str(Path(sys.executable).with_name("calib"))]
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, columns, 0, 0))
    process = subprocess.Popen([*command, *map(str, args)], cwd=cwd, stdin=slave, stdout=slave, stderr=slave,
                               close_fds=True, env={**os.environ, "COLUMNS": str(columns), "LINES": str(rows),
                                                    "PYTHONWARNINGS": "ignore"})
    os.close(slave)
    received = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        received += chunk
    os.close(master)
    return process.wait(), received.decode("utf-8", "replace")


def final_screen(received: str, columns: int, rows: int) -> list[str]:
    """The lines a person reads once the command has ended: `received` replayed through a
    VT100 emulator (pyte), rows that the terminal wrapped joined again."""
    import pyte

    screen = pyte.Screen(columns, rows)
    pyte.Stream(screen).feed(received)
    lines, current = [], ""
    for row in screen.display:
        current += row.rstrip()
        if len(row.rstrip()) < columns:  # a full row is continued by the next one
            lines.append(current)
            current = ""
    return [line for line in lines + [current] if line]


def assert_refused(result: Result, *fragments: str) -> None:
    """Exit 2, one clear line on stderr mentioning every fragment, and no traceback."""
    assert result.exception is None, f"unexpected exception: {result.exception!r}"
    assert result.exit_code == 2, (result.exit_code, result.output)
    message = result.stderr.strip()
    assert "Traceback" not in result.output
    assert len(message.splitlines()) == 1, message
    for fragment in fragments:
        assert fragment in message, (fragment, message)


def write_csv(path: Path, frame: pd.DataFrame) -> Path:
    frame.to_csv(path, index=False)
    return path



@functools.lru_cache(maxsize=None)
def example_robot(relative: str) -> Path:
    """A URDF of the example-robot-data package (a test dependency), e.g.
    'ur_description/urdf/ur5_robot.urdf'; found through the installed distribution's files."""
    from importlib.metadata import distribution

    dist = distribution("example-robot-data")
    for file in dist.files or ():
        if str(file).replace("\\", "/").endswith("robots/" + relative):
            return Path(dist.locate_file(file))
    raise FileNotFoundError(f"example-robot-data has no robots/{relative}")


UR5 = "ur_description/urdf/ur5_robot.urdf"
PANDA = "panda_description/urdf/panda.urdf"
TALOS = "talos_data/robots/talos_reduced.urdf"


def unwrapped(text: str) -> str:
    """Printed text with its line breaks and runs of spaces as single spaces (wrapped
    sentences read whole)."""
    return " ".join(text.split())


def verdict_of(stdout: str) -> str:
    """The final PASS/FAIL sentence of a command's output, unwrapped."""
    lines = stdout.splitlines()
    start = max(k for k, line in enumerate(lines) if line.startswith(("PASS", "FAIL")))
    return unwrapped("\n".join(lines[start:]))


ARM_PAYLOAD_KG, ARM_PAYLOAD_COM_M = 0.5, (0.01, 0.0, -0.05)


def arm_payload_dump(root: Path, offset) -> None:
    """A yarpdatadumper log of iCubGenova04's right arm FT sensor (38 s, seed 3): ten
    random postures inside the middle 80 % of the limits, 3 s still and 1 s moving each,
    a perfect sensor with `offset` (N, N m) carrying ARM_PAYLOAD_KG at ARM_PAYLOAD_COM_M
    beyond the URDF's forearm and hand."""
    import numpy as np

    from calib.robot import load_ft_sensor
    from calib.synth import DumperLogSpec, simulate_dumper_log

    model = load_ft_sensor(sensor="r_arm_ft", fixed_frame="root_link")
    rng = np.random.default_rng(11)
    lower, upper = model.lower_rad, model.upper_rad
    postures = rng.uniform(lower + 0.1 * (upper - lower), upper - 0.1 * (upper - lower), size=(10, len(model.joints)))

    def trajectory(t):
        index = np.clip((t // 4.0).astype(int), 0, len(postures) - 2)
        phase = np.clip((t - index * 4.0 - 3.0) / 1.0, 0.0, 1.0)  # 3 s still, 1 s moving
        blend = 0.5 - 0.5 * np.cos(np.pi * phase)
        return postures[index] + blend[:, None] * (postures[index + 1] - postures[index])

    simulate_dumper_log(root, DumperLogSpec(seed=3, seconds=38.0, sensor="r_arm_ft", fixed_frame="root_link",
                                            secondary=np.eye(6), offset=np.asarray(offset, dtype=float), gap=None,
                                            stale=None, trajectory=trajectory,
                                            payload=(ARM_PAYLOAD_KG, list(ARM_PAYLOAD_COM_M))))
