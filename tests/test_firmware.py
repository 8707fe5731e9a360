"""iCub firmware files: Q1.15 quantisation, the overflow rule, both formats, real files."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import REAL_MATRIX_FILES, verdict_of
from calib.errors import DataError, InputFileError
from calib.firmware import (
    FirmwareMatrix,
    format_calibration_dat,
    format_matrix_txt,
    parse_calibration_dat,
    parse_matrix_txt,
    quantize,
    read_firmware_file,
)
from calib.synth import three_spoke_matrix



def _random_firmware(seed: int) -> FirmwareMatrix:
    rng = np.random.default_rng(seed)
    return quantize(three_spoke_matrix(seed=seed) * rng.uniform(0.5, 2.0, (6, 1)))


@pytest.mark.parametrize("seed", range(20))
def test_quantisation_never_overflows_and_uses_the_smallest_safe_full_scale(seed):
    matrix = three_spoke_matrix(seed=seed)
    firmware = quantize(matrix)
    assert np.all(firmware.row_abs_sum <= 32767)
    # One count less of full scale would let the exact (unrounded) row sum exceed 32767.
    smaller = firmware.full_scale - 1
    assert np.all(32768**2 * np.abs(matrix).sum(axis=1) / smaller > 32767)
    # The implied physical matrix is C within half a Q1.15 step, except where the nearest
    # coefficient is -1 (FFFF, the word of a failed read-back): there within one step, never -1.
    step = firmware.full_scale[:, None] / 32768**2
    nearest = np.round(matrix / step)
    error = np.abs(firmware.matrix - matrix)
    assert np.all(error[nearest != -1] <= 0.5 * np.broadcast_to(step, error.shape)[nearest != -1] + 1e-18)
    assert np.all(error <= step + 1e-18) and not np.any(firmware.q == -1)


def test_full_scale_that_does_not_fit_16_bits_is_refused():
    with pytest.raises(DataError, match="does not fit 16 bits"):
        quantize(three_spoke_matrix() * 100)


@pytest.mark.parametrize("seed", range(5))
def test_matrix_txt_round_trip_gives_back_the_same_integers(seed, tmp_path):
    firmware = _random_firmware(seed)
    text = format_matrix_txt(firmware)
    for newline in ("\n", "\r\n"):
        path = tmp_path / "matrix_X.txt"
        path.write_bytes(text.replace("\n", newline).encode())
        back = read_firmware_file(path)
        np.testing.assert_array_equal(back.q, firmware.q)
        np.testing.assert_array_equal(back.full_scale, firmware.full_scale)
        assert back.gain == 1 and back.serial == "X"


def test_matrix_txt_hex_is_upper_case_twos_complement_without_leading_zeros():
    firmware = FirmwareMatrix(q=np.array([[0xA9, -9, 0x3BE0, 0, -32768, 1]] * 6), full_scale=np.arange(1, 7))
    lines = format_matrix_txt(firmware).splitlines()
    assert lines[:6] == ["A9", "FFF7", "3BE0", "0", "8000", "1"]
    assert lines[36] == "1" and lines[37:] == ["1", "2", "3", "4", "5", "6"]


@pytest.mark.parametrize("seed", range(5))
def test_calibration_dat_round_trip(seed, tmp_path):
    firmware = _random_firmware(seed)
    registers = np.arange(36).reshape(6, 6) % 256
    tare = np.array([-5, 0, 7, 32767, -32768, 1])
    path = tmp_path / "calibrationDataSN1.dat"
    board = FirmwareMatrix(q=np.zeros((6, 6), dtype=np.int64), full_scale=np.ones(6, dtype=np.int64), serial="SN1",
                           board_type="strain2", file_version=3, tare=tare, amplifier_registers=registers)
    path.write_text(format_calibration_dat(firmware, "SN1", board))
    back = read_firmware_file(path)
    np.testing.assert_array_equal(back.q, firmware.q)
    np.testing.assert_array_equal(back.full_scale, firmware.full_scale)
    np.testing.assert_array_equal(back.amplifier_registers, registers)
    np.testing.assert_array_equal(back.tare, tare)
    assert (back.serial, back.board_type, back.file_version) == ("SN1", "strain2", 3)
    text = path.read_text()
    assert "\r" not in text and text.startswith("File version:\n3\nBoard type:\nstrain2\nSerial number:\nSN1\n")


def test_version_2_dat_is_read():
    q = np.arange(36).reshape(6, 6) - 18
    lines = ["File version:", "2", "Serial number:", "SN9", "Offsets:", *["511"] * 6, "Calibration matrix:",
             *[f"{v & 0xFFFF:x}" for v in q.ravel()], "Matrix gain:", "1", "Tare:", *["0"] * 6,
             "Full scale values:", *["100"] * 6]
    firmware = parse_calibration_dat("\n".join(lines) + "\n", "x.dat")
    np.testing.assert_array_equal(firmware.q, q)
    np.testing.assert_array_equal(firmware.dac_offsets, [511] * 6)
    assert firmware.file_version == 2


@pytest.mark.parametrize("text, fragment", [
    ("A9\n" * 10, "expected 43"),
    ("ZZ\n" + "0\n" * 42, "line 1: 'ZZ' is not a 16-bit hexadecimal"),
    ("0\n" * 5 + "0x1F\n" + "0\n" * 30 + "1\n" + "10\n" * 6, "line 6: '0x1F' is not a 16-bit hexadecimal"),
    ("1_2AB\n" + "0\n" * 35 + "1\n" + "10\n" * 6, "'1_2AB' is not a 16-bit hexadecimal"),
    ("12345\n" + "0\n" * 35 + "1\n" + "10\n" * 6, "'12345' is not a 16-bit hexadecimal"),
    ("0\n" * 36 + "1.5\n" + "10\n" * 6, "line 37: matrix gain '1.5' is not a whole number"),
    ("0\n" * 36 + "1\n" + "0\n" * 6, "outside 1..65535"),
])
def test_malformed_matrix_txt_is_refused(text, fragment):
    with pytest.raises(InputFileError, match=fragment):
        parse_matrix_txt(text, "m.txt")


def test_overflowing_file_is_detected():
    q = np.full((6, 6), 6000)
    firmware = FirmwareMatrix(q=q, full_scale=np.full(6, 100))
    assert firmware.overflow_rows.tolist() == [0, 1, 2, 3, 4, 5]


@pytest.mark.parametrize("path", REAL_MATRIX_FILES, ids=lambda p: p.name)
def test_real_icub_files_are_read_and_requantised_identically(path):
    firmware = read_firmware_file(path)
    assert firmware.gain == 1
    assert firmware.overflow_rows.size == 0
    # Forces about 0.02 N per count, torques about 0.0002 N m per count.
    assert 0.01 < np.abs(firmware.matrix[:3]).max() < 0.04
    assert 5e-5 < np.abs(firmware.matrix[3:]).max() < 1e-3
    # Our quantiser, given the physical matrix, chooses exactly the same full scales and integers.
    again = quantize(firmware.matrix)
    np.testing.assert_array_equal(again.full_scale, firmware.full_scale)
    np.testing.assert_array_equal(again.q, firmware.q)
    # Writing it back reproduces the file's content (line endings aside).
    assert format_matrix_txt(firmware).splitlines() == path.read_text().splitlines()


def test_firmware_show_prints_a_real_file(run_cli):
    result = run_cli("firmware", "show", REAL_MATRIX_FILES[0])
    assert result.exit_code == 0, result.output
    verdict = verdict_of(result.stdout)
    assert verdict.startswith("PASS: overflow: no row can overflow; quantisation: every row within 0.1 % of its range")
    assert verdict.endswith("integrity: every row normalised for its full scale, no FFFF")
    assert "FS" in result.stdout
    import json

    document = json.loads(run_cli("firmware", "show", REAL_MATRIX_FILES[0], "--json").stdout)
    assert document["overflow_rows"] == [] and len(document["full_scale"]) == 6
    np.testing.assert_allclose(document["matrix"], read_firmware_file(REAL_MATRIX_FILES[0]).matrix)


def test_firmware_show_exits_1_on_an_overflowing_file(run_cli, tmp_path):
    path = tmp_path / "matrix_BAD.txt"
    path.write_text("\n".join(["1770"] * 36 + ["1"] + ["100"] * 6) + "\n")  # 6 x 0x1770 = 36000 > 33798
    result = run_cli("firmware", "show", path)
    assert result.exit_code == 1
    verdict = verdict_of(result.stdout)
    assert verdict.startswith("FAIL: overflow: row(s) fx, fy, fz, tx, ty, tz can overflow")
    assert verdict.endswith("; quantisation passed: every row within 0.1 % of its range (largest fx 0.00057 %); "
                            "integrity passed: every row normalised for its full scale, no FFFF")


def test_firmware_show_refuses_a_missing_file(run_cli, tmp_path):
    from helpers import assert_refused

    assert_refused(run_cli("firmware", "show", tmp_path / "nope.txt"), "does not exist")
