"""A CSV row with the wrong number of fields is refused naming its row and line.

The two common cases in a lab: a log cut mid-line (a logger killed while writing: the last
line is short and has no line end), and a row with a field too many or too few in the
middle of a file (hand-edited, or two writers interleaved). Each is refused with exit 2
and one line naming the file, the row and the line an editor shows (header = line 1, blank
lines counted); a cut last line is called truncated. A complete last line without its line
end reads as if it had one. The expected line is counted here from the bytes written, not
by the code under test.
"""

from __future__ import annotations

import pytest

from helpers import assert_refused, run_console_script


@pytest.fixture(scope="module")
def sweep_bytes() -> bytes:
    """The shipped thermal sweep (7,560 rows of six fields, quoted text, LF line ends)."""
    from calib.resources import datasets_dir

    return (datasets_dir() / "thermal" / "sweep.csv").read_bytes()


@pytest.fixture(scope="module")
def raw_bytes(sim_ft_dir) -> bytes:
    """The raw ADC samples of a simulated truss calibration (seven fields a row)."""
    return (sim_ft_dir / "raw.csv").read_bytes()


def _command(kind: str, path, tmp_path, sim_ft_dir) -> list:
    """The command that reads `path` as its `kind` of table ("sweep" or "raw")."""
    if kind == "sweep":
        return ["fit-temperature", path, "--out", tmp_path / "out", "--no-report"]
    return ["ft-matrix", "--raw", path, "--loads", sim_ft_dir / "loads.csv", "--out", tmp_path / "out", "--no-report"]


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True)


def _with_line(data: bytes, number: int, line: bytes) -> bytes:
    """`data` with its 1-based line `number` replaced by `line` (which keeps its line end)."""
    lines = _lines(data)
    lines[number - 1] = line + lines[number - 1][len(lines[number - 1].rstrip(b"\r\n")):]
    return b"".join(lines)


@pytest.fixture
def table(sweep_bytes, raw_bytes, request):
    return {"sweep": sweep_bytes, "raw": raw_bytes}[request.param]


KINDS = pytest.mark.parametrize("kind, table", [("sweep", "sweep"), ("raw", "raw")], indirect=["table"])


@KINDS
@pytest.mark.parametrize("fraction", [0.0, 0.5, 1.0])
def test_a_file_cut_mid_line_is_called_truncated_at_its_last_line(run_cli, tmp_path, sim_ft_dir, kind, table,
                                                                   fraction):
    lines = _lines(table)
    last = 2 + round(fraction * (len(lines) - 2))  # the line the cut falls in: the first data line .. the last
    start = sum(len(line) for line in lines[:last - 1])
    cut = table[:start + len(lines[last - 1]) // 2]  # half of that line: at least one field short
    assert not cut.endswith(b"\n") and cut.count(b"\n") == last - 1
    fields = cut[start:].count(b",") + 1  # no quoted commas in these files
    header_fields = lines[0].count(b",") + 1
    assert fields < header_fields
    path = tmp_path / f"{kind}.csv"
    path.write_bytes(cut)
    result = run_cli(*_command(kind, path, tmp_path, sim_ft_dir))
    assert_refused(result, f"{kind} file {path}, row {last - 1} (line {last}): ",
                   f"{fields} field{'s' if fields > 1 else ''} where the header has {header_fields}",
                   "looks truncated (cut mid-line)", f"remove or complete line {last}")
    assert not (tmp_path / "out").exists()


@KINDS
def test_a_short_row_in_the_middle_names_its_line(run_cli, tmp_path, sim_ft_dir, kind, table):
    line = _lines(table)[100].rstrip(b"\r\n")
    short = line[:line.rindex(b",")]  # the last field dropped
    path = tmp_path / f"{kind}.csv"
    path.write_bytes(_with_line(table, 101, short))
    header_fields = table.split(b"\n", 1)[0].count(b",") + 1
    result = run_cli(*_command(kind, path, tmp_path, sim_ft_dir))
    assert_refused(result, f"row 100 (line 101): {header_fields - 1} fields where the header has {header_fields}",
                   "give line 101 one value per header column")
    assert "truncated" not in result.stderr


@KINDS
def test_a_long_row_in_the_middle_names_its_line(run_cli, tmp_path, sim_ft_dir, kind, table):
    lines = _lines(table)
    number = len(lines) // 2
    path = tmp_path / f"{kind}.csv"
    path.write_bytes(_with_line(table, number, lines[number - 1].rstrip(b"\r\n") + b",7"))
    header_fields = lines[0].count(b",") + 1
    result = run_cli(*_command(kind, path, tmp_path, sim_ft_dir))
    assert_refused(result, f"row {number - 1} (line {number}): {header_fields + 1} fields where the header has "
                   f"{header_fields}", f"give line {number} one value per header column")
    assert "truncated" not in result.stderr


@KINDS
def test_a_complete_last_line_without_its_line_end_reads_as_with_it(run_cli, tmp_path, sim_ft_dir, kind, table):
    assert table.endswith(b"\n")
    outputs = {}
    for name, data in (("with", table), ("without", table.rstrip(b"\n"))):
        path = tmp_path / name / f"{kind}.csv"
        path.parent.mkdir()
        path.write_bytes(data)
        result = run_cli(*_command(kind, path, tmp_path / name, sim_ft_dir))
        assert result.exit_code in (0, 1), result.output  # read and checked (the shipped sweep fails 3 checks)
        written = "resistors.csv" if kind == "sweep" else "calibration_matrix.csv"
        outputs[name] = (result.exit_code, (tmp_path / name / "out" / written).read_bytes())
    assert outputs["with"] == outputs["without"]


def test_a_short_last_line_with_its_line_end_is_not_called_truncated(run_cli, tmp_path, sweep_bytes, sim_ft_dir):
    lines = _lines(sweep_bytes)
    path = tmp_path / "sweep.csv"
    path.write_bytes(_with_line(sweep_bytes, len(lines), lines[-1].rstrip(b"\n").rsplit(b",", 1)[0]))
    assert path.read_bytes().endswith(b"\n")
    result = run_cli(*_command("sweep", path, tmp_path, sim_ft_dir))
    assert_refused(result, f"row {len(lines) - 1} (line {len(lines)}): 5 fields where the header has 6")
    assert "truncated" not in result.stderr


def test_a_cut_inside_a_quoted_field_after_blank_lines_and_crlf_counts_every_line(run_cli, tmp_path, sweep_bytes,
                                                                                  sim_ft_dir):
    """CRLF line ends, a BOM and two blank lines (skipped by the reader, counted by an
    editor): the cut falls inside the quoted sensor name of the last line."""
    lines = [line.replace(b"\n", b"\r\n") for line in _lines(sweep_bytes)[:40]]
    lines[10:10] = [b"\r\n", b"\r\n"]
    data = b"\xef\xbb\xbf" + b"".join(lines) + b'"joint_sho'
    path = tmp_path / "sweep.csv"
    path.write_bytes(data)
    result = run_cli(*_command("sweep", path, tmp_path, sim_ft_dir))
    assert_refused(result, "row 40 (line 43): 1 field where the header has 6", "looks truncated",
                   "remove or complete line 43")


def test_the_installed_command_refuses_a_truncated_raw_file_in_one_line(tmp_path, raw_bytes, sim_ft_dir):
    """The console script itself (a fresh process): exit 2, one line on stderr, nothing on stdout."""
    path = tmp_path / "raw.csv"
    path.write_bytes(raw_bytes[:-20])  # inside the last line of 25,001
    lines = raw_bytes[:-20].count(b"\n") + 1
    done = run_console_script(*_command("raw", path, tmp_path, sim_ft_dir), cwd=tmp_path)
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert f"row {lines - 1} (line {lines}): " in done.stderr and "looks truncated (cut mid-line)" in done.stderr
    assert done.stdout == ""


def test_a_bad_value_after_blank_lines_names_the_line_an_editor_shows(run_cli, tmp_path, sweep_bytes, sim_ft_dir):
    """The readers skip blank lines; the line named counts them (here two, before the value)."""
    lines = _lines(sweep_bytes)
    lines[5:5] = [b"\n", b"\n"]
    number = 21  # the 18th data row, two blank lines above it
    lines[number - 1] = lines[number - 1].replace(b",20,", b",abc,", 1)
    assert b",abc," in lines[number - 1]
    path = tmp_path / "sweep.csv"
    path.write_bytes(b"".join(lines))
    assert_refused(run_cli(*_command("sweep", path, tmp_path, sim_ft_dir)),
                   f"row {number - 3} (line {number}), column temperature_c: 'abc' is not a number")
