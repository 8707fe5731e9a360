"""Corrupted read-backs of board matrices (FFFF, rows not normalised for their full scale),
the factory identity, and `firmware show` within 100 columns."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import REAL_ATI_FILE, REAL_MATRIX_FILES, unwrapped, verdict_of
from calib.firmware import FirmwareMatrix, format_calibration_dat, format_matrix_txt, quantize, read_firmware_file
from calib.firmware_integrity import minimum_row_sum, row_integrity
from calib.synth import three_spoke_matrix

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


def _lines(path) -> list[str]:
    return path.read_bytes().decode("ascii").splitlines()


def _write(tmp_path, lines, name="matrix_READBACK.txt"):
    path = tmp_path / name
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode("ascii"))
    return path


@pytest.mark.parametrize("path", REAL_MATRIX_FILES, ids=lambda p: p.name)
def test_every_real_file_is_normalised_with_a_margin_and_holds_no_ffff(path, run_cli):
    firmware = read_firmware_file(path)
    for row in row_integrity(firmware):
        assert row.passed
        # the MATLAB tool's FS = ceil(32767 sum |C|): sum |q| >= 32767 (FS - 1) / FS without the slack
        assert row.row_sum >= 32767 * (row.full_scale - 1) / row.full_scale
    result = run_cli("firmware", "show", path)
    assert result.exit_code == 0 and verdict_of(result.stdout).endswith(
        "integrity: every row normalised for its full scale, no FFFF"), result.output


@pytest.mark.parametrize("path", REAL_MATRIX_FILES, ids=lambda p: p.name)
def test_ffff_in_place_of_any_coefficient_of_a_real_file_fails_naming_it(path, tmp_path, run_cli):
    original = read_firmware_file(path)
    for k in range(36):
        lines = _lines(path)
        lines[k] = "FFFF"
        result = run_cli("firmware", "show", _write(tmp_path, lines))
        row, channel = divmod(k, 6)
        assert result.exit_code == 1, (k, result.output)
        verdict = verdict_of(result.stdout)
        assert verdict.startswith(f"FAIL: integrity: row {AXES[row]}: {AXES[row]}/ch{channel} FFFF (-1), the word of a "
                                  "failed read"), (k, verdict)
        lost = abs(int(original.q[row, channel])) - 1
        minimum = minimum_row_sum(int(original.full_scale[row]))
        # a large coefficient lost also breaks the row's normalisation, and the message says by how much
        if int(original.row_abs_sum[row]) - lost < minimum:
            assert (f", and sum |q| {int(original.row_abs_sum[row]) - lost}, below the {minimum} its full scale "
                    f"{int(original.full_scale[row])} implies") in verdict
        assert "calib firmware compare FLASHED FILE" in verdict


@pytest.mark.parametrize("path", REAL_MATRIX_FILES, ids=lambda p: p.name)
def test_a_coefficient_read_back_wrong_breaks_the_normalisation_of_its_row(path, tmp_path, run_cli):
    """#181: "a different element wrong at each read": the largest coefficient of row tz read as 0."""
    firmware = read_firmware_file(path)
    channel = int(np.argmax(np.abs(firmware.q[5])))
    lines = _lines(path)
    lines[30 + channel] = "0"
    result = run_cli("firmware", "show", _write(tmp_path, lines))
    assert result.exit_code == 1
    remaining = int(firmware.row_abs_sum[5]) - abs(int(firmware.q[5, channel]))
    assert verdict_of(result.stdout).startswith(
        f"FAIL: integrity: row tz: sum |q| {remaining}, below the {minimum_row_sum(int(firmware.full_scale[5]))} its "
        f"full scale {int(firmware.full_scale[5])} implies")
    document = json.loads(run_cli("firmware", "show", _write(tmp_path, lines), "--json").stdout)
    assert document["checks"]["integrity"]["rows"] == ["tz"] and document["pass"] is False


def test_a_dat_read_back_with_ffff_fails_too(tmp_path, run_cli):
    q = quantize(three_spoke_matrix(seed=3)).q.copy()
    q[1, 4] = -1
    board = FirmwareMatrix(q=q, full_scale=quantize(three_spoke_matrix(seed=3)).full_scale, serial="SN1",
                           board_type="strain2", file_version=3, tare=np.zeros(6, dtype=np.int64),
                           amplifier_registers=np.tile([0x00, 0x80, 0x02, 0x64, 0x29, 0x62], (6, 1)))
    path = tmp_path / "calibrationDataSN1.dat"
    path.write_text(format_calibration_dat(board, "SN1", board))
    assert "\nffff\n" in path.read_text()
    result = run_cli("firmware", "show", path)
    assert result.exit_code == 1 and verdict_of(result.stdout).startswith("FAIL: integrity: row fy: fy/ch4 FFFF")


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.05, 20.0))
def test_a_matrix_calib_quantises_always_passes_the_integrity_check(seed, gain):
    """Random matrices with tiny entries, so that many round to -1: calib never writes FFFF
    and its rows always meet sum |q| >= 32767 (FS - 1) / FS - 12."""
    rng = np.random.default_rng(seed)
    matrix = three_spoke_matrix(seed=seed % 1000) * rng.uniform(0.2, 3.0, (6, 1)) * gain
    tiny = rng.random((6, 6)) < 0.3
    matrix[tiny] = rng.uniform(-3, 1, tiny.sum()) * np.abs(matrix).sum(axis=1, keepdims=True).repeat(6, 1)[tiny] / 32767
    try:
        firmware = quantize(matrix)
    except Exception as error:  # a full scale beyond 16 bits: refused, nothing to check
        assert "does not fit 16 bits" in str(error)
        return
    assert not np.any(firmware.q == -1)
    assert all(row.passed for row in row_integrity(firmware)), [r.summary() for r in row_integrity(firmware)]


def test_the_factory_identity_passes_and_is_named_uncalibrated(tmp_path, run_cli):
    identity = FirmwareMatrix(q=32767 * np.eye(6, dtype=np.int64), full_scale=np.full(6, 32767))
    path = tmp_path / "matrix_FACTORY.txt"
    path.write_text(format_matrix_txt(identity))
    result = run_cli("firmware", "show", path)
    assert result.exit_code == 0, result.output
    assert verdict_of(result.stdout).startswith(
        "PASS (uncalibrated: the factory identity matrix, 7FFF on the diagonal: the board passes its channels through)")
    assert json.loads(run_cli("firmware", "show", path, "--json").stdout)["uncalibrated"] is True
    real = json.loads(run_cli("firmware", "show", REAL_MATRIX_FILES[0], "--json").stdout)
    assert real["uncalibrated"] is False and real["checks"]["integrity"]["pass"] is True


def test_show_and_compare_fit_100_columns(tmp_path, run_cli):
    lines = _lines(REAL_MATRIX_FILES[0])
    lines[7] = "FFFF"
    lines[3] = "10000"
    read_back = _write(tmp_path, lines)
    coarse = FirmwareMatrix(q=np.array([[3, 1, 2, 5, 11, 1]] * 6), full_scale=np.full(6, 32767))
    coarse_path = tmp_path / "matrix_COARSE.txt"
    coarse_path.write_text(format_matrix_txt(coarse))
    outputs = [run_cli("firmware", "show", path).stdout for path in (*REAL_MATRIX_FILES, read_back, coarse_path,
                                                                       REAL_ATI_FILE)]
    outputs.append(run_cli("firmware", "compare", REAL_MATRIX_FILES[0], read_back.name).stdout)
    for text in outputs:
        assert text and max(len(line) for line in text.splitlines()) <= 100, text
    assert "read as 0, the low 16 bits the firmware updater sends" in unwrapped(outputs[3])
