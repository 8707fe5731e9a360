"""Property tests (hypothesis) of the pieces every command relies on."""

from __future__ import annotations

import numpy as np
import pytest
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
    st.floats(min_value=-1e-3, max_value=1e-3),  # where orjson's exponents differ from repr's
)
json_values = st.recursive(
    json_scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.lists(inner, max_size=4).map(tuple),
        st.dictionaries(st.text(), inner, max_size=4),
        arrays(np.float64, st.integers(0, 3)), arrays(np.float64, ()),
    ),
    max_leaves=20,
)


def _plain(value):
    """The oracle's conversion, independent of calib: numpy values as Python ones, NaN and
    infinities as None."""
    import math

    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


@settings(max_examples=300, deadline=None)
@given(json_values)
def test_json_text_is_the_standard_librarys_indented_text(value):
    """dumps_json (orjson) writes exactly what json.dumps(., indent=2) writes: the bytes of
    every result.json written before orjson, floats as repr, NaN as null."""
    import json

    from calib.io import dumps_json

    assert dumps_json(value) == json.dumps(_plain(value), indent=2, allow_nan=False, ensure_ascii=False) + "\n"


@pytest.mark.parametrize("document", [{False: None, "False": None}, {1: "a", "1": "b"}, {"ok": {2.5: 1}},
                                      {None: 0}, [{(1, 2): "x"}]], ids=repr)
def test_a_key_that_is_not_a_string_is_an_internal_error_never_a_duplicate_key(document):
    from calib.io import dumps_json

    with pytest.raises(TypeError, match="not a string"):
        dumps_json(document)


def test_json_of_numpy_values_and_non_finite_numbers():
    import json

    from calib.io import dumps_json

    text = dumps_json({"a": np.array([[1.5, np.nan], [-np.inf, 1e-05]]), "n": np.int64(-3), "b": np.bool_(False),
                       "f": np.float32(0.5), "z": -0.0, "s": np.str_("x\n\"y\""), "big": 2**70})
    assert text.endswith("}\n") and not text.endswith("\n\n")
    assert '1e-05' in text and '-0.0' in text  # as repr writes them
    assert json.loads(text) == {"a": [[1.5, None], [None, 1e-05]], "n": -3, "b": False, "f": 0.5, "z": 0.0,
                                "s": 'x\n"y"', "big": 2**70}
