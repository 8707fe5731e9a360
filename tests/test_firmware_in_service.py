"""Firmware files as they exist in service: variants, the MATLAB tool's rows, the 10000
token, the three overflow verdicts, strict reading, and `calib firmware compare`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import REAL_MATRIX_FILES, assert_refused, unwrapped, verdict_of
from calib.errors import InputFileError
from calib.firmware import (
    CAN_OVERFLOW,
    SAFE_ANY_INPUT,
    SAFE_UNSATURATED,
    FirmwareMatrix,
    format_calibration_dat,
    format_matrix_txt,
    read_firmware_file,
    row_verdicts,
)

REGISTERS = np.tile(np.array([0x00, 0x80, 0x02, 0x64, 0x29, 0x62]), (6, 1))


def _board(q, full_scale, tare=None, registers=REGISTERS, serial="SN1") -> FirmwareMatrix:
    return FirmwareMatrix(q=np.asarray(q, dtype=np.int64), full_scale=np.asarray(full_scale, dtype=np.int64),
                          serial=serial, board_type="strain2", file_version=3,
                          tare=np.zeros(6, dtype=np.int64) if tare is None else np.asarray(tare, dtype=np.int64),
                          amplifier_registers=np.asarray(registers, dtype=np.int64))


def _lines(path) -> list[str]:
    return path.read_bytes().decode("ascii").splitlines()


@pytest.mark.parametrize("path", REAL_MATRIX_FILES, ids=lambda p: p.name)
@pytest.mark.parametrize("variant", ["lf", "crlf_lower", "trailing_blank", "lf_lower_trailing"])
def test_variants_in_service_read_as_the_original(path, variant, tmp_path, run_cli):
    lines = _lines(path)
    if "lower" in variant:
        lines = [line.lower() for line in lines]
    newline = "\r\n" if variant.startswith("crlf") else "\n"
    text = newline.join(lines) + newline
    if "trailing" in variant:
        text += newline * 3
    copy = tmp_path / path.name
    copy.write_bytes(text.encode("ascii"))
    original, back = read_firmware_file(path), read_firmware_file(copy)
    np.testing.assert_array_equal(back.q, original.q)
    np.testing.assert_array_equal(back.full_scale, original.full_scale)
    assert back.warnings == ()
    result = run_cli("firmware", "compare", path, copy)
    assert result.exit_code == 0, result.output
    assert "EQUAL" in result.stdout


def test_the_matlab_token_10000_reads_as_zero_with_a_warning_naming_its_line(tmp_path, run_cli):
    lines = _lines(REAL_MATRIX_FILES[0])
    small = min(range(36), key=lambda k: abs(np.int16(np.uint16(int(lines[k], 16)))))
    lines[small] = "10000"
    path = tmp_path / "matrix_SN900.txt"
    path.write_text("\r\n".join(lines) + "\r\n")
    firmware = read_firmware_file(path)
    assert firmware.q.ravel()[small] == 0
    assert len(firmware.warnings) == 1 and f"line {small + 1}:" in firmware.warnings[0]
    result = run_cli("firmware", "show", path)
    assert result.exit_code == 0, result.output
    assert f"line {small + 1}: '10000'" in unwrapped(result.stdout) and "read as 0" in unwrapped(result.stdout)


def _matlab_like(firmware: FirmwareMatrix) -> np.ndarray:
    """The real file with rows fx and fy pushed to sum |q| = 32768 and 32769, the rows the
    reference MATLAB tool leaves (FS = ceil(32767 sum |C|) with q = round(32768^2 C / FS))."""
    q = firmware.q.copy()
    for row, target in ((0, 32768), (1, 32769)):
        j = int(np.argmax(np.abs(q[row])))
        q[row, j] += np.sign(q[row, j]) * (target - np.abs(q[row]).sum())
    return q


@pytest.mark.parametrize("path", REAL_MATRIX_FILES, ids=lambda p: p.name)
def test_files_of_the_matlab_tool_are_safe_within_the_unsaturated_range(path, tmp_path, run_cli):
    firmware = read_firmware_file(path)
    q = _matlab_like(firmware)
    out = tmp_path / "matrix_MATLAB.txt"
    out.write_bytes(format_matrix_txt(FirmwareMatrix(q=q, full_scale=firmware.full_scale)).replace("\n", "\r\n").encode())
    back = read_firmware_file(out)
    assert back.verdicts == [SAFE_UNSATURATED] * 2 + [SAFE_ANY_INPUT] * 4
    result = run_cli("firmware", "show", out)
    assert result.exit_code == 0, result.output
    assert "MATLAB" in result.stdout and SAFE_UNSATURATED in result.stdout and verdict_of(result.stdout).startswith("PASS")
    document = json.loads(run_cli("firmware", "show", out, "--json").stdout)
    assert document["q15"] == q.tolist() and document["full_scale"] == firmware.full_scale.tolist()
    assert document["overflow_rows"] == [] and document["row_verdict"][:3] == ["safe_unsaturated"] * 2 + ["safe_any_input"]


def test_the_matlab_tool_quantiser_leaves_rows_just_above_32767():
    """Why such files exist: FS = ceil(32767 sum |C|) makes sum |q| = 32769 (1 - slack / FS)."""
    rng = np.random.default_rng(3)
    sums = []
    for _ in range(200):
        row = rng.normal(0, 1e-2, 6)
        full_scale = np.ceil(32767 * np.abs(row).sum())
        sums.append(int(np.abs(np.round(row * 32768**2 / full_scale)).sum()))
    assert max(sums) >= 32768 and all(verdict != CAN_OVERFLOW for verdict in row_verdicts(
        np.array([[s, 0, 0, 0, 0, 0] for s in sums[:6]])))


@pytest.mark.parametrize("row_sum, verdict", [(32767, SAFE_ANY_INPUT), (32768, SAFE_UNSATURATED),
                                              (33798, SAFE_UNSATURATED), (33799, CAN_OVERFLOW)])
def test_the_three_verdicts_at_their_boundaries(row_sum, verdict):
    q = np.zeros((6, 6), dtype=np.int64)
    q[:, 0] = -(row_sum // 2)
    q[:, 1] = row_sum - row_sum // 2
    assert row_verdicts(q) == [verdict] * 6


def _board_output_extremes(row: np.ndarray, low: int, high: int, tare: np.ndarray) -> tuple[int, int]:
    """Brute force over the vertices of the input box: the strain2 arithmetic
    floor(sum_j q_j x_j / 32768) with x_j = adc_j - 32768 - tare_j, adc_j in low..high."""
    best_high, best_low = -10**12, 10**12
    for corner in range(64):
        adc = np.array([high if corner >> j & 1 else low for j in range(6)])
        value = int(np.floor(int(np.dot(row, adc - 32768 - tare)) / 32768))
        best_high, best_low = max(best_high, value), min(best_low, value)
    return best_low, best_high


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(-32768, 32767), min_size=6, max_size=6),
       st.lists(st.integers(-3000, 3000), min_size=6, max_size=6), st.integers(1, 4))
def test_a_row_judged_safe_never_overflows_the_board_output(row, tare, scale_down):
    row = np.array(row, dtype=np.int64) // scale_down
    tare = np.array(tare, dtype=np.int64)
    verdict = row_verdicts(np.tile(row, (6, 1)), tare)[0]
    lo_any, hi_any = _board_output_extremes(row, 0, 65535, tare)
    lo_uns, hi_uns = _board_output_extremes(row, 1000, 64000, tare)
    if verdict == SAFE_ANY_INPUT:
        assert -32768 <= lo_any and hi_any <= 32767
    if verdict in (SAFE_ANY_INPUT, SAFE_UNSATURATED):
        assert -32768 <= lo_uns and hi_uns <= 32767


def test_compare_names_a_flipped_coefficient_by_row_and_channel(tmp_path, run_cli):
    lines = _lines(REAL_MATRIX_FILES[-1])
    original = lines[7]  # fy/ch1
    lines[7] = "FFFF"
    read_back = tmp_path / "matrix_readback.txt"
    read_back.write_text("\n".join(lines) + "\n")
    result = run_cli("firmware", "compare", REAL_MATRIX_FILES[-1], read_back)
    assert result.exit_code == 1, result.output
    assert f"fy/ch1: {original} vs FFFF" in result.stdout
    assert "1 entries differ" in result.stdout and "fy" in result.stdout.splitlines()[-1]
    document = json.loads(run_cli("firmware", "compare", REAL_MATRIX_FILES[-1], read_back, "--json").stdout)
    (difference,) = document["differences"]
    firmware = read_firmware_file(REAL_MATRIX_FILES[-1])
    # the change of C[fy, ch1] as a share of the row's largest |C| (not of the cell itself)
    expected_change = 100 * (-1 - firmware.q[1, 1]) / np.abs(firmware.q[1]).max()
    assert difference["entry"] == "fy/ch1" and difference["change"] == pytest.approx(expected_change)
    assert difference["change_unit"] == "%"
    assert f"fy/ch1: {original} vs FFFF ({expected_change:+.3g} % of the row's largest |C|)" in result.stdout
    assert document["matrix_relative_change"]["fx"] == 0.0
    assert document["warnings"] == ["A is of serial SN192 (from its file name), B of serial readback (from its file "
                                    "name): compare the files of one sensor"]


def test_compare_of_two_dat_files_names_registers_tare_and_full_scales(tmp_path, run_cli):
    q = np.arange(36).reshape(6, 6) * 100 - 1800
    a = _board(q, [100] * 6, tare=[0, 1, 2, 3, 4, 5])
    registers = REGISTERS.copy()
    registers[2, 3] = 0x65
    b = _board(q, [100, 100, 101, 100, 100, 100], tare=[0, 1, 2, 3, 4, -5], registers=registers)
    path_a, path_b = tmp_path / "calibrationDataA.dat", tmp_path / "calibrationDataB.dat"
    path_a.write_text(format_calibration_dat(a, "SN1", a))
    path_b.write_text(format_calibration_dat(b, "SN1", b).upper().replace("0X", "0x").replace("FILE VERSION:", "File version:"))
    path_b.write_text(format_calibration_dat(b, "SN1", b))
    result = run_cli("firmware", "compare", path_a, path_b)
    assert result.exit_code == 1, result.output
    for text in ("full scale fz: 100 vs 101", "tare ch5: 5 vs -5", "amplifier register ch2 byte 3: 0x64 vs 0x65"):
        assert text in result.stdout, (text, result.stdout)
    same = run_cli("firmware", "compare", path_a, path_a)
    assert same.exit_code == 0 and "every register, offset and tare" in same.stdout


def test_compare_of_a_txt_with_a_dat_says_what_it_could_not_compare(tmp_path, run_cli):
    q = np.arange(36).reshape(6, 6) * 100 - 1800
    board = _board(q, [100] * 6)
    dat, txt = tmp_path / "calibrationDataSN1.dat", tmp_path / "matrix_SN1.txt"
    dat.write_text(format_calibration_dat(board, "SN1", board))
    txt.write_text(format_matrix_txt(board))
    result = run_cli("firmware", "compare", txt, dat)
    assert result.exit_code == 0, result.output
    assert "not compared: tares (only B has them)" in result.stdout


def test_compare_refuses_an_unreadable_file(tmp_path, run_cli):
    good = tmp_path / "matrix_A.txt"
    good.write_text("0\n" * 36 + "1\n" + "10\n" * 6)
    bad = tmp_path / "matrix_B.txt"
    bad.write_text("0\n" * 20)
    assert_refused(run_cli("firmware", "compare", good, bad), "matrix_B.txt", "expected 43")
    assert_refused(run_cli("firmware", "compare", good, tmp_path / "none.txt"), "does not exist")


def _dat_lines(**changes) -> list[str]:
    board = _board(np.arange(36).reshape(6, 6) - 18, [100] * 6)
    lines = format_calibration_dat(board, "SN1", board).splitlines()
    for index, value in changes.items():
        lines[int(index[1:])] = value
    return lines


@pytest.mark.parametrize("lines, fragment", [
    (_dat_lines() + ["garbage"], "line 67: unexpected 'garbage' after the last section"),
    (_dat_lines(l7="0x1ff 0x80 0x02 0x64 0x29 0x62"), "line 8: expected six register bytes"),
    (_dat_lines(l3="strain9"), "line 4: board type 'strain9'"),
    (_dat_lines(l14="0x1F"), "line 15: '0x1F' is not a 16-bit hexadecimal"),
    (_dat_lines(l51="1.0"), "line 52: matrix gain '1.0' is not a whole number"),
    (_dat_lines(l53="40000"), "line 54: tare 40000 does not fit"),
])
def test_dat_files_are_read_strictly(lines, fragment, tmp_path):
    path = tmp_path / "calibrationDataSN1.dat"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match=fragment):
        read_firmware_file(path)


def test_a_dat_with_a_byte_order_mark_is_read(tmp_path):
    board = _board(np.arange(36).reshape(6, 6) - 18, [100] * 6)
    path = tmp_path / "calibrationDataSN1.dat"
    path.write_bytes(b"\xef\xbb\xbf" + format_calibration_dat(board, "SN1", board).encode())
    np.testing.assert_array_equal(read_firmware_file(path).amplifier_registers, REGISTERS)


def test_a_huge_file_is_refused_without_reading_it(tmp_path, run_cli):
    path = tmp_path / "matrix_HUGE.txt"
    with open(path, "wb") as handle:
        handle.truncate(1 << 30)  # a sparse 1 GiB file
    assert_refused(run_cli("firmware", "show", path), "larger than")


@pytest.mark.parametrize("gain", ["0", "2", "-1"])
def test_a_matrix_gain_other_than_1_is_refused_naming_its_line(tmp_path, run_cli, gain):
    path = tmp_path / "matrix_G.txt"
    path.write_text("100\n" * 36 + f"{gain}\n" + "10\n" * 6)
    assert_refused(run_cli("firmware", "show", path),
                   f"firmware file {path}, line 37: matrix gain {gain}: the iCub firmware uses gain 1 only")
    dat = tmp_path / "calibrationDataG.dat"
    dat.write_text("\n".join(_dat_lines(l51=gain)) + "\n")
    assert_refused(run_cli("firmware", "show", dat), "line 52: matrix gain", "uses gain 1 only")


def test_a_dat_of_an_unconfigured_board_with_an_empty_serial_is_read(tmp_path):
    board = _board(np.arange(36).reshape(6, 6) - 18, [100] * 6)
    lines = format_calibration_dat(board, "SN1", board).splitlines()
    lines[5] = ""  # Serial number: (blank)
    path = tmp_path / "calibrationData.dat"
    path.write_text("\n".join(lines) + "\n")
    firmware = read_firmware_file(path)
    assert firmware.serial == "" and firmware.amplifier_registers.tolist() == REGISTERS.tolist()


# ---------------------------------------------------------------------------------------
# precision: a file judged on what its integers can hold (issue 17)

def _coarse_file(tmp_path):
    """Like the file in service the issue reports: full scale 32767 on every row, force rows
    of 1 to 11 counts (sum |q| 23, 12, 38), torque rows using the Q1.15 range."""
    q = np.array([[3, 1, 2, 5, 11, 1], [2, 1, 1, 3, 4, 1], [7, 3, 1, 9, 11, 7],
                  [5000, -5000, 5000, -5000, 5000, -5000], [4000] * 6, [-3000] * 6])
    path = tmp_path / "matrix_SN900.txt"
    path.write_bytes(format_matrix_txt(FirmwareMatrix(q=q, full_scale=np.full(6, 32767))).replace("\n", "\r\n").encode())
    return path, q


def test_the_quantisation_error_follows_from_rounding_statistics():
    """Ground truth by simulation: exact rows rounded to integers, inputs uniform over +-X.
    E_x[(delta . x)^2] = X^2 sum delta_j^2 / 3 exactly; averaged over many rows it must be
    X^2 / 6, the value quantization_error_pct rests on."""
    from calib.firmware import quantization_error_pct

    rng = np.random.default_rng(7)
    exact = rng.uniform(-40, 40, size=(40000, 6))
    delta = np.round(exact) - exact
    mean_square = np.mean(np.sum(delta**2, axis=1) / 3)  # X = 1
    assert mean_square == pytest.approx(1 / 6, rel=0.01)  # standard error ~0.3 %
    q = np.round(exact[:6]).astype(np.int64)
    expected = 100 * np.sqrt(1 / 6) / (2 * np.abs(q).sum(axis=1))
    np.testing.assert_allclose(quantization_error_pct(q), expected, rtol=1e-12)
    assert quantization_error_pct(np.zeros((6, 6), dtype=np.int64)).tolist() == [np.inf] * 6


def test_show_fails_a_file_whose_rows_keep_a_few_bits(tmp_path, run_cli):
    path, q = _coarse_file(tmp_path)
    result = run_cli("firmware", "show", path)
    assert result.exit_code == 1, result.output
    pct = 100 / (2 * np.sqrt(6) * np.abs(q).sum(axis=1))
    assert f"quant. {pct[1]:>8.2g} %" in result.stdout  # 1.7 % for fy, sum |q| = 12
    integrity = ("; ".join(f"row {axis}: sum |q| {total}, below the 32754 its full scale 32767 implies"
                           for axis, total in zip(("fx", "fy", "fz", "tx", "ty", "tz"), np.abs(q).sum(axis=1)))
                 + " (a coefficient read back wrong, or a full scale larger than the row needs: compare with the file "
                   "flashed, calib firmware compare FLASHED FILE)")
    assert verdict_of(result.stdout) == (
        f"FAIL: quantisation: row(s) fx {pct[0]:.3g} %, fy {pct[1]:.3g} %, fz {pct[2]:.3g} % above 0.1 % of their "
        "range: their coefficients keep too few significant bits; re-quantise the matrix with smaller full scales; "
        f"integrity: {integrity}; overflow passed: no row can overflow")
    # a file in service of this kind (full scale 32767 on every row) fails the integrity check as well
    relaxed = run_cli("firmware", "show", path, "--max-quantization-pct", "2")
    assert relaxed.exit_code == 1, relaxed.output
    assert verdict_of(relaxed.stdout) == (
        f"FAIL: integrity: {integrity}; overflow passed: no row can overflow; quantisation passed: every row within "
        "2 % of its range (largest fy 1.7 %)")
    document = json.loads(run_cli("firmware", "show", path, "--json").stdout)
    assert document["pass"] is False and document["checks"]["quantisation"]["rows"] == ["fx", "fy", "fz"]
    np.testing.assert_allclose(document["quantization_error_pct"], pct)


@pytest.mark.parametrize("value", ["0", "-1", "nan", "101"])
def test_show_refuses_a_meaningless_quantisation_limit(tmp_path, run_cli, value):
    path, _ = _coarse_file(tmp_path)
    assert_refused(run_cli("firmware", "show", path, "--max-quantization-pct", value),
                   "--max-quantization-pct must be a number in (0, 100]")


def _normalised(q) -> np.ndarray:
    """Rows scaled to sum |q| within 6 of 32767, as the iCub tools write them."""
    q = np.asarray(q, dtype=float)
    return np.trunc(q * 32767 / np.abs(q).sum(axis=1, keepdims=True)).astype(np.int64)


def test_show_of_a_dat_prints_its_registers_offsets_and_tare(tmp_path, run_cli):
    q = _normalised(np.arange(36).reshape(6, 6) * 100 - 1800)
    board = _board(q, [100] * 6, tare=[0, 1, 2, 3, 4, -5])
    path = tmp_path / "calibrationDataSN1.dat"
    path.write_text(format_calibration_dat(board, "SN1", board))
    result = run_cli("firmware", "show", path)
    assert result.exit_code == 0, result.output
    assert "  ch2  0x00 0x80 0x02 0x64 0x29 0x62" in result.stdout
    assert "tare [counts]: ch0 0, ch1 1, ch2 2, ch3 3, ch4 4, ch5 -5" in result.stdout
    strain1 = FirmwareMatrix(q=q, full_scale=np.full(6, 100), serial="SN2", file_version=2,
                             tare=np.zeros(6, dtype=np.int64), dac_offsets=np.array([511, 500, 511, 511, 511, 0x3FF]))
    old = tmp_path / "calibrationDataSN2.dat"
    old.write_text(format_calibration_dat(strain1, "SN2", strain1))
    assert "DAC offsets: ch0 511, ch1 500, ch2 511, ch3 511, ch4 511, ch5 1023" in run_cli("firmware", "show", old).stdout


def test_compare_gives_full_scales_in_their_units_no_none_and_no_empty_heading(tmp_path, run_cli):
    q = np.arange(36).reshape(6, 6) * 100 - 1800
    strain2 = _board(q, [100] * 6, serial="SN1")
    strain1 = FirmwareMatrix(q=q, full_scale=np.array([100, 100, 100, 100, 100, 90]), serial="SN2", file_version=2,
                             tare=np.zeros(6, dtype=np.int64), dac_offsets=np.full(6, 511))
    a, b = tmp_path / "calibrationDataSN1.dat", tmp_path / "calibrationDataSN2.dat"
    a.write_text(format_calibration_dat(strain2, "SN1", strain2))
    b.write_text(format_calibration_dat(strain1, "SN2", strain1))
    result = run_cli("firmware", "compare", a, b)
    assert result.exit_code == 1, result.output
    lines = result.stdout.splitlines()
    assert "  full scale tz: 100 vs 90 N m (-10 N m)" in lines
    assert "  board type: strain2 vs not given" in lines and "  file version: 3 vs 2" in lines
    assert "None" not in result.stdout and not [line for line in lines if line.rstrip().endswith(":")
                                                and not line.startswith("DIFFERENT")]
    assert ("warning: A is of serial SN1 (in the file), B of serial SN2 (in the file): compare the files of one sensor"
            in unwrapped(result.stdout))
    assert "physical matrix change per row" in lines[-1]  # the tz row changed with its full scale


def test_compare_of_files_differing_only_in_tare_has_no_matrix_heading(tmp_path, run_cli):
    q = np.arange(36).reshape(6, 6) * 100 - 1800
    a, b = tmp_path / "calibrationDataA.dat", tmp_path / "calibrationDataB.dat"
    a.write_text(format_calibration_dat(_board(q, [100] * 6), "SN1", _board(q, [100] * 6)))
    b.write_text(format_calibration_dat(_board(q, [100] * 6, tare=[0, 0, 0, 0, 0, 7]), "SN1",
                                        _board(q, [100] * 6, tare=[0, 0, 0, 0, 0, 7])))
    result = run_cli("firmware", "compare", a, b)
    assert result.exit_code == 1 and result.stdout.splitlines()[-2:] == ["DIFFERENT: 1 entries differ:",
                                                                          "  tare ch5: 0 vs 7"]
