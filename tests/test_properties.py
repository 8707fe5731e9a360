"""Property tests (hypothesis) of the pieces every command relies on."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from calib.firmware import FirmwareMatrix, format_calibration_dat, format_matrix_txt, parse_calibration_dat, parse_matrix_txt, quantize
from calib.parts import decade_values, snap

entries = st.floats(min_value=-0.05, max_value=0.05, allow_nan=False, allow_subnormal=False)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, (6, 6), elements=entries).filter(lambda m: np.all(np.abs(m).sum(axis=1) > 1e-6)))
def test_quantised_rows_never_overflow_and_files_round_trip(matrix):
    firmware = quantize(matrix)
    assert np.all(firmware.row_abs_sum <= 32767)
    assert np.all((1 <= firmware.full_scale) & (firmware.full_scale <= 65535))
    # within half a Q1.15 step, except where the nearest coefficient is -1 (FFFF, the word of a
    # failed read-back, which calib never writes: calib.firmware_integrity): within one step there
    step = np.broadcast_to(firmware.full_scale[:, None] / 32768**2, (6, 6))
    error, nearest = np.abs(firmware.matrix - matrix), np.round(matrix / step)
    assert np.all(error[nearest != -1] <= 0.5 * step[nearest != -1] + 1e-18)
    assert np.all(error <= step + 1e-18) and not np.any(firmware.q == -1)
    back = parse_matrix_txt(format_matrix_txt(firmware), "matrix_X.txt")
    assert np.array_equal(back.q, firmware.q) and np.array_equal(back.full_scale, firmware.full_scale)
    board = FirmwareMatrix(q=firmware.q, full_scale=firmware.full_scale, serial="X", board_type="strain2",
                           file_version=3, tare=np.zeros(6, dtype=np.int64),
                           amplifier_registers=np.full((6, 6), 0x80, dtype=np.int64))
    dat = parse_calibration_dat(format_calibration_dat(firmware, "X", board), "x.dat")
    assert np.array_equal(dat.q, firmware.q) and np.array_equal(dat.full_scale, firmware.full_scale)


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=1e-2, max_value=1e8), st.sampled_from(["E24", "E48", "E96", "E192"]))
def test_snapping_returns_a_catalogue_value_no_farther_than_half_a_step(value, series):
    snapped = snap(value, series)
    mantissa = snapped / 10 ** np.floor(np.log10(snapped) + 1e-12)
    assert np.isclose(mantissa, decade_values(series)).any()
    # The widest step of the series on a log scale bounds the snapping error.
    values = decade_values(series)
    widest = np.max(np.diff(np.log(np.append(values, 10.0))))
    assert abs(np.log(snapped / value)) <= widest / 2 + 1e-9


json_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-2**70, max_value=2**70), st.floats(), st.text(),
    st.floats(width=32).map(np.float32), st.integers(min_value=-2**31, max_value=2**31).map(np.int64),
    st.booleans().map(np.bool_), st.floats().map(np.float64),
)
json_values = st.recursive(
    json_scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.lists(inner, max_size=4).map(tuple),
        st.dictionaries(st.one_of(st.text(), st.integers(), st.booleans()), inner, max_size=4),
        arrays(np.float64, st.integers(0, 3)), arrays(np.float64, ()),
    ),
    max_leaves=20,
)


@settings(max_examples=300, deadline=None)
@given(json_values)
def test_json_text_is_the_standard_librarys_indented_text(value):
    """dumps_json writes in one pass exactly what json.dumps(jsonable(.), indent=2) writes."""
    import json

    from calib.io import dumps_json, jsonable

    assert dumps_json(value) == json.dumps(jsonable(value), indent=2, allow_nan=False, ensure_ascii=False) + "\n"
