"""The bulk reader of yarpdatadumper state ports (calib.sources.lines, read_state): lines
cut as str.splitlines cuts them, tokens counted as str.split counts them, and every
variant of a stateExt:o log read as a line-by-line parse with float() reads it; a bad
line refused by its number."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import DUMPER_SAMPLE

from calib.errors import InputFileError

SAMPLE = (DUMPER_SAMPLE / "right_leg_stateExt_o" / "data.log").read_text().splitlines()  # 6 joints, 10 groups
GROUPS = ("q", "dq", "ddq", "motor_q", "motor_dq", "motor_ddq", "torque")

TEXTS = ["", "\n", "a", "a\n", "a\nb", "a\r\nb\r\n", "a\rb", "a\n\nb\n", "a\n \n", "a\x0bb\x0cc", "a\x1cb\x1dc\x1ed\n",
         "\t\n\n", "a\r\n\r\n", "1 2\t3\n\x1f4\n", "x\n\n\n"]


@pytest.mark.parametrize("text", TEXTS)
def test_lines_are_cut_as_str_splitlines_cuts_them(text):
    from calib.sources.lines import text_lines

    lines = text_lines(text.encode("ascii"))
    assert [lines.text(k) for k in range(len(lines))] == text.splitlines()


def test_tokens_are_counted_as_str_split_counts_them():
    from calib.sources.lines import token_counts

    rng = np.random.default_rng(4)
    alphabet = np.array(list("0123456789.-e  \t") + ["\x00", "\x1b"])
    pieces = ["".join(rng.choice(alphabet, size=rng.integers(0, 30))) for _ in range(300)]
    for clean, chosen in ((True, [p for p in pieces if "\x00" not in p and "\x1b" not in p]), (False, pieces)):
        buffer = np.frombuffer("".join(p + "\n" for p in chosen).encode("ascii"), np.uint8)
        bounds = np.concatenate([[0], np.cumsum([len(p) + 1 for p in chosen])])
        assert token_counts(buffer, bounds, clean).tolist() == [len(p.split()) for p in chosen]


TOKENS = ["0", "-0", "+1.5", ".5", "5.", "1e5", "1E-5", "1e+05", "1e400", "1e-400", "0." + "1" * 30, "9" * 40, "inf",
          "-Infinity", "INF", "nan", "-NaN", "+nAn", "nan(1)", "in", "infinit", "NA", "null", "None", "True", "false",
          "1_0", "0x10", "1d5", "1,5", "1.5.", "+-1", "--1", ".", "-", "e5", "1e", '"1"', "#1", "1#", "1.#IND", "NaT"]


def test_a_token_is_read_as_a_number_exactly_when_float_reads_it():
    """parse_rows (pandas' C parser) against float(), the old reader's conversion (which
    also took '1_0', a form no dumper writes)."""
    from calib.sources.lines import parse_rows

    for token in TOKENS:
        parsed = parse_rows(bytearray(f"1 {token}\n2 3\n".encode("ascii")), (2,))
        try:
            expected = float(token) if "_" not in token else None
        except ValueError:
            expected = None
        if expected is None:
            assert parsed is None, token
        else:
            np.testing.assert_array_equal(parsed[0], [[1.0, expected], [2.0, 3.0]], err_msg=token)


@pytest.mark.parametrize("text, fits", [("1 2\n3 4 5\n6 7\n8 9 10\n", True), ("1 2\n3 4 5\n6 7 1\n8 9 10\n", False),
                                         ("1 2\n3 4 5\n6\n8 9 10\n", False), ("1 2\n3 4\n6 7\n8 9 10\n", False),
                                         ("1 2\n3 4 5\n6 7\n8 9 10 11\n", False), ("1 2\n3 4 5\n6 7\n", False)])
@pytest.mark.parametrize("spelled_nan", [False, True])
def test_lines_taken_in_turns_must_each_hold_their_count(text, fits, spelled_nan):
    """Heads of 2 and groups of 3 in turns; with a NaN spelled out the tokens are counted,
    without one pandas' filled places tell a short line."""
    from calib.sources.lines import parse_rows

    text = text.replace("1 2\n", "nan 2\n", 1) if spelled_nan else text
    parsed = parse_rows(bytearray(text.encode("ascii")), (2, 3))
    if not fits:
        assert parsed is None
        return
    heads, groups = parsed
    np.testing.assert_array_equal(heads, [[np.nan if spelled_nan else 1, 2], [6, 7]])
    np.testing.assert_array_equal(groups, [[3, 4, 5], [8, 9, 10]])


def _reference(lines: list[str], n_joints: int, groups: tuple[str, ...]):
    """The line-by-line parse: split at the parentheses, float() each value."""
    times, out = [], {g: [] for g in groups}
    for line in lines:
        head, *rest = line.split("(")
        times.append(float(head.split()[1]))
        values = [part.split(")")[0].split() for part in rest]
        for group in groups:
            out[group].append([float(v) for v in values[GROUPS.index(group)][:n_joints]])
    return np.array(times), {g: np.array(v) for g, v in out.items()}


def _tx_time(line: str) -> str:
    sequence, time, rest = line.split(" ", 2)
    return f"{sequence} {time} {float(time) - 0.002:.6f} {rest}"


def _nan_unread(line: str) -> str:
    """NaN as the sequence number and in the last group (interaction modes), neither read."""
    return "nan " + line.split(" ", 1)[1].replace("(1718187123", "(NaN", 1)


VARIANTS = {  # name -> (file text, the lines a line-by-line parse reads)
    "as dumped": ("\n".join(SAMPLE) + "\n", SAMPLE),
    "no final line break": ("\n".join(SAMPLE), SAMPLE),
    "sender time (--txTime)": ("\n".join(map(_tx_time, SAMPLE)) + "\n", list(map(_tx_time, SAMPLE))),
    "CRLF": ("\r\n".join(SAMPLE) + "\r\n", SAMPLE),
    "tabs and runs of spaces": ("\n".join(line.replace(" ", " \t ") for line in SAMPLE) + "\n",
                                [line.replace(" ", " \t ") for line in SAMPLE]),
    "closing blank lines": ("\n".join(SAMPLE[:2] + ["", SAMPLE[2]]) + "\n \n\n", SAMPLE),
    "NaN where it is not read": ("\n".join(map(_nan_unread, SAMPLE)) + "\n", list(map(_nan_unread, SAMPLE))),
    "half-written last line": ("\n".join(SAMPLE + [SAMPLE[0][:60]]), SAMPLE),
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("n_joints, groups", [(6, ("q",)), (4, ("q", "dq", "torque"))])
def test_every_variant_is_read_as_a_line_by_line_parse_reads_it(tmp_path, variant, n_joints, groups):
    from calib.sources.dumper import read_state

    text, expected_lines = VARIANTS[variant]
    path = tmp_path / "data.log"
    path.write_bytes(text.encode("ascii"))
    state = read_state(path, n_joints, groups=groups)
    times, values = _reference(expected_lines, n_joints, groups)
    np.testing.assert_array_equal(state.time_s, times)
    for group in groups:
        np.testing.assert_array_equal(state.groups[group], values[group])
    np.testing.assert_array_equal(state.values, values["q"])
    assert bool(state.notes) == (variant == "half-written last line")


def _broken(line: int, old: str, new: str) -> str:
    lines = list(SAMPLE)
    assert old in lines[line - 1]
    lines[line - 1] = lines[line - 1].replace(old, new, 1)
    return "\n".join(lines + [SAMPLE[0]]) + "\n"


REFUSED = [  # (file text, groups, the message's fragments)
    (_broken(2, "(", "["), ("q",), ["line 2", "expected '<sequence> <time> (positions)"]),
    (_broken(3, "-0.203248", "-0.2o3248"), ("q",), ["line 3", "'-0.2o3248' is not a number"]),
    (_broken(2, ")", " 1.0)"), ("q",), ["line 2", "group 1 (q) has 7 values where the first line has 6"]),
    (_broken(3, "-0.060425 ", ""), ("q",), ["line 3", "group 1 (q) has 5 values, expected at least 6"]),
    (_broken(2, "-0.203248", "inf"), ("q",), ["line 2", "a value is not finite"]),
    (_broken(3, "1457614036.803345", "nan"), ("q",), ["line 3", "time is not finite"]),
    (_broken(2, ")", " "), ("q",), ["line 2", "'[ok]' is not a number"]),
    (_broken(3, "29013 ", "29013 1457614036.0 "), ("q",), ["line 3", "expected '<sequence> <time> (positions) ...'"]),
    (_broken(3, "-0.203248", "NA"), ("q",), ["line 3", "'NA' is not a number"]),
    (_broken(2, "(0.83 ", "(0.8_3 "), ("q", "torque"), ["line 2", "'0.8_3' is not a number"]),
    ("\n".join(SAMPLE[:2] + [")".join(SAMPLE[2].split(")")[:2])] + SAMPLE[:1]) + "\n", ("q", "dq"),
     ["line 3", "group 2 (dq) is missing or not closed"]),
    ("\n".join(SAMPLE[:1] + [""] + SAMPLE[1:]) + "\n", ("q",), ["line 2", "(positions) [ok] ...'"]),  # blank, not last
    ("\n \n", ("q",), ["has no samples"]),
]


@pytest.mark.parametrize("text, groups, fragments", REFUSED)
def test_a_bad_line_is_refused_by_its_number(tmp_path, text, groups, fragments):
    from calib.sources.dumper import read_state

    path = tmp_path / "data.log"
    path.write_bytes(text.encode("ascii"))
    with pytest.raises(InputFileError) as refused:
        read_state(path, 6, groups=groups)
    message = str(refused.value)
    assert message.startswith(f"dumper log {path}") and len(message.splitlines()) == 1
    for fragment in fragments:
        assert fragment in message, message


def test_a_sender_time_that_is_no_number_is_refused_by_its_line(tmp_path):
    """The reader before the bulk one raised an AttributeError (exit 3) here."""
    from calib.sources.dumper import read_state

    lines = list(map(_tx_time, SAMPLE))
    sequence, time, sender, rest = lines[1].split(" ", 3)
    lines[1] = " ".join([sequence, time, "1457x" + sender, rest])
    path = tmp_path / "data.log"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match="line 2: '29012 1457614036.793401 1457x1457614036.79"):
        read_state(path, 6)


def test_a_non_ascii_byte_is_refused_by_its_line(tmp_path):
    from calib.sources.dumper import read_state

    path = tmp_path / "data.log"
    path.write_bytes(("\n".join(SAMPLE[:2]) + "\n").encode("ascii") + "(é)\n".encode("utf-8"))
    with pytest.raises(InputFileError, match="line 3: not a text line"):
        read_state(path, 6)


@pytest.mark.parametrize("token, why", [('"7"', "'\"7\"' is not a number"), ("1_0", "'1_0' is not a number"),
                                        ("NA", "'NA' is not a number"), ("inf", "'inf' is not a finite number")])
def test_an_analog_reading_float_would_not_give_is_refused_by_its_line(tmp_path, token, why):
    """A quoted token is a Bottle's string (the C parser took "7" for 7), and '1_0' was
    refused as 'no samples'."""
    from calib.sources.dumper import read_analog

    line = "29010 1457614036.921366 23.101776 -23.477356 -200.092743 4.283997 -1.444946 0.083496"
    path = tmp_path / "data.log"
    path.write_text("\n".join([line, line.replace(" 4.283997 ", f" {token} "), line]) + "\n")
    with pytest.raises(InputFileError, match=f"line 2: {why}"):
        read_analog(path)
