"""ATI DAQ calibration files (.cal): the real Nano17 file, its 1.0 form, other units,
writing, `calib firmware show` and `compare` on them, and every refused variant."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from helpers import REAL_ATI_FILE, REAL_MATRIX_FILES, assert_refused, unwrapped, verdict_of
from calib.ati import calibration_matrix_si, format_cal, read_cal, with_matrix, write_cal

TEXT = REAL_ATI_FILE.read_bytes().decode("utf-8")
AXIS_NAMES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
SI = np.array([1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3])  # N, N-mm -> N, N m


def _rows(text: str, tag: str) -> np.ndarray:
    """The values of the six rows of `tag`, read with a regular expression (not calib's reader)."""
    rows = {m.group(1): [float(v) for v in m.group(2).split()]
            for m in re.finditer(rf'<{tag} Name="(\w+)" values="([^"]*)"', text)}
    return np.array([rows[name] for name in AXIS_NAMES])


def _ati_transform(text: str) -> np.ndarray:
    """ATI's own construction (RotMatrix * DispMatrix * WorkingMatrix, as in the MATLAB code
    shipped with its sensors), re-implemented entry by entry, with no rotation."""
    scales = [float(s) for s in re.findall(r'scale="([^"]*)"', text)]
    working = _rows(text, "Axis") / np.array(scales)[:, None]
    d = {k: float(v) for k, v in re.findall(r'(D[xyz])="([^"]*)"', text)}
    disp = np.eye(6)
    disp[3, 1], disp[3, 2] = d["Dz"], -d["Dy"]
    disp[4, 0], disp[4, 2] = -d["Dz"], d["Dx"]
    disp[5, 0], disp[5, 1] = d["Dy"], -d["Dx"]
    return disp @ working


def _variant(tmp_path, text: str, name: str = "variant.cal"):
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8"))
    return path


def test_the_real_file_is_read_exactly():
    cal = read_cal(REAL_ATI_FILE)
    assert (cal.serial, cal.body_style, cal.family, cal.part_number, cal.calibration_date) == (
        "FT14048", "Nano17", "DAQ", "SI-50-0.5", "8/7/2013")
    assert (cal.force_units, cal.torque_units, cal.dist_units, cal.file_version, cal.num_gauges) == (
        "N", "N-mm", "mm", "1.1", 6)
    assert cal.axes[2].values == (22.37878, 0.23095, 22.98927, 0.46139, 21.40526, -0.09148)
    assert cal.axes[5].scale == 0.783306456805324 and cal.axes[3].max == 500
    assert (cal.transform.dx, cal.transform.dy, cal.transform.dz) == (0, 0, 6.096)
    np.testing.assert_array_equal(cal.matrix, _rows(TEXT, "UserAxis") * SI[:, None])
    np.testing.assert_array_equal(calibration_matrix_si(cal), cal.matrix)
    np.testing.assert_array_equal(cal.max_load, [50, 50, 70, 0.5, 0.5, 0.5])


def test_the_real_user_axis_rows_are_atis_transform_of_its_axis_rows():
    """Against an independent implementation: within the rounding of the printed digits
    (UserAxis 0.5e-5, Axis 0.5e-5 / scale, carried by Dz = 6.096 into the torques)."""
    user, derived = _rows(TEXT, "UserAxis"), _ati_transform(TEXT)
    assert np.abs(user - derived).max() < 2e-5
    cal = read_cal(REAL_ATI_FILE)
    np.testing.assert_allclose(cal.axis_matrix, derived * SI[:, None], rtol=1e-12, atol=1e-15)
    consistency = cal.consistency()
    assert consistency.agrees and 0.5 < consistency.ratio <= 1.0  # the digits are used almost to their rounding


def test_a_version_1_0_file_gives_the_user_matrix_from_its_axis_rows(tmp_path, run_cli):
    """The real file without its UserAxis rows: its matrix is the real UserAxis within rounding."""
    text = re.sub(r"\s*<UserAxis [^>]*/>", "", TEXT).replace('CalFileVersion="1.1"', 'CalFileVersion="1.0"')
    cal = read_cal(_variant(tmp_path, text))
    assert cal.user_axes is None and cal.consistency() is None
    user = _rows(TEXT, "UserAxis") * SI[:, None]
    assert np.all(np.abs(cal.matrix - user) <= 0.5e-5 * SI[:, None] + cal.rounding + 1e-15)
    result = run_cli("firmware", "show", _variant(tmp_path, text))
    assert result.exit_code == 0, result.output
    assert "from the Axis rows / scale, moved by the basic transform" in unwrapped(result.stdout)
    assert verdict_of(result.stdout).startswith("PASS: CalFileVersion 1.0")


def _converted(text: str, force: tuple[str, float], torque: tuple[str, float], dist: tuple[str, float]) -> str:
    """The real file in other units: every value multiplied by its unit's factor from N, N-mm, mm."""
    def rows(match):
        name, values, rest = match.group(2), [float(v) for v in match.group(3).split()], match.group(4)
        factor = force[1] if name.startswith("F") else torque[1]
        rest = re.sub(r'max="([^"]*)"', lambda m: f'max="{float(m.group(1)) * factor!r}"', rest)
        return f'{match.group(1)}Name="{name}" values="{" ".join(repr(v * factor) for v in values)}"{rest}'

    text = re.sub(r'(<(?:User)?Axis )Name="(\w+)" values="([^"]*)"([^>]*>)', rows, text)
    text = text.replace('Dz="6.096"', f'Dz="{6.096 * dist[1]!r}"')
    return (text.replace('ForceUnits="N"', f'ForceUnits="{force[0]}"')
            .replace('TorqueUnits="N-mm"', f'TorqueUnits="{torque[0]}"').replace('DistUnits="mm"', f'DistUnits="{dist[0]}"'))


@pytest.mark.parametrize("force, torque, dist", [
    (("N", 1.0), ("N-m", 1e-3), ("m", 1e-3)),
    (("lbf", 1 / 4.4482216152605), ("lbf-in", 1 / (4.4482216152605 * 25.4)), ("in", 1 / 25.4)),
    (("kgf", 1 / 9.80665), ("kgf-cm", 1 / (9.80665 * 10)), ("cm", 0.1)),
])
def test_other_units_give_the_same_si_matrix(tmp_path, run_cli, force, torque, dist):
    cal = read_cal(_variant(tmp_path, _converted(TEXT, force, torque, dist)))
    real = read_cal(REAL_ATI_FILE)
    np.testing.assert_allclose(cal.matrix, real.matrix, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(cal.axis_matrix, real.axis_matrix, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(cal.max_load, real.max_load, rtol=1e-12)
    result = run_cli("firmware", "compare", REAL_ATI_FILE, _variant(tmp_path, _converted(TEXT, force, torque, dist)))
    assert result.exit_code == 0, result.output
    assert "EQUAL" in result.stdout and f"torque units differ (A N-mm, B {torque[0]}): compared in SI" in result.stdout


def test_show_prints_identity_matrix_loads_and_transform_within_100_columns(run_cli):
    result = run_cli("firmware", "show", REAL_ATI_FILE)
    assert result.exit_code == 0, result.output
    text = unwrapped(result.stdout)
    for fragment in ("ATI Nano17 (DAQ), serial FT14048, part number SI-50-0.5, calibrated 8/7/2013",
                     "CalFileVersion 1.1, 6 gauges; units in the file: force N, torque N-mm, distance mm",
                     "maximum loads: fx 50 N, fy 50 N, fz 70 N, tx 0.5 N m, ty 0.5 N m, tz 0.5 N m",
                     "basic transform: Dx 0, Dy 0, Dz 6.096 mm", "tx -1.07922e-03 4.83123e-02 4.41452e-02"):
        assert fragment in text, fragment
    assert verdict_of(result.stdout).startswith("PASS: the UserAxis rows agree with the Axis rows")
    assert max(len(line) for line in result.stdout.splitlines()) <= 100
    document = json.loads(run_cli("firmware", "show", REAL_ATI_FILE, "--json").stdout)
    np.testing.assert_array_equal(document["matrix"], _rows(TEXT, "UserAxis") * SI[:, None])
    assert document["pass"] is True and document["consistency"]["agrees"] is True
    assert document["units"] == {"force": "N", "torque": "N-mm", "distance": "mm"}
    assert document["basic_transform"]["dz"] == 6.096 and document["user_axis_rows"][3]["name"] == "Tx"
    assert document["axis_rows"][0]["scale"] == 5.655108226808 and document["max_load"][3] == 0.5


def test_user_axis_rows_that_disagree_with_the_axis_rows_fail(tmp_path, run_cli):
    text = TEXT.replace("44.14521", "44.15521")  # UserAxis Tx, gauge 2, by 0.01 N mm/V
    result = run_cli("firmware", "show", _variant(tmp_path, text))
    assert result.exit_code == 1, result.output
    verdict = verdict_of(result.stdout)
    assert verdict.startswith("FAIL: the UserAxis rows disagree with the Axis rows: tx/g2 is 44.15521 N-mm/V in "
                              "UserAxis but 44.145"), verdict
    assert json.loads(run_cli("firmware", "show", _variant(tmp_path, text), "--json").stdout)["pass"] is False


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("version", ["1.1", "1.0"])
def test_a_written_file_reads_back_as_the_matrix_given_and_passes_the_check(tmp_path, run_cli, seed, version):
    source = REAL_ATI_FILE
    if version == "1.0":
        source = _variant(tmp_path, re.sub(r"\s*<UserAxis [^>]*/>", "", TEXT).replace('"1.1"', '"1.0"'), "v10.cal")
    cal = read_cal(source)
    rng = np.random.default_rng(seed)
    wanted = cal.matrix * rng.uniform(0.9, 1.1, (6, 6)) + rng.normal(0, 1e-3, (6, 6)) * SI[:, None]
    out = tmp_path / "new.cal"
    written = write_cal(out, cal, wanted, note="recalibrated by a test")
    back = read_cal(out)
    assert back.file_version == version and b"\r\n" in out.read_bytes()
    # the matrix given, to ATI's five decimals in the file's units
    assert np.all(np.abs(back.matrix - wanted) <= 0.5e-5 * SI[:, None] + back.rounding + 1e-15)
    np.testing.assert_array_equal(back.matrix, written.matrix)
    if version == "1.1":
        assert back.consistency().agrees
    assert [a.scale for a in back.axes] == [a.scale for a in cal.axes] and back.serial == cal.serial
    result = run_cli("firmware", "show", out)
    assert result.exit_code == 0, result.output
    compared = run_cli("firmware", "compare", source, out)
    assert compared.exit_code == 1 and "DIFFERENT" in compared.stdout


def test_the_same_matrix_written_again_compares_equal_and_keeps_every_attribute(tmp_path, run_cli):
    cal = read_cal(REAL_ATI_FILE)
    out = tmp_path / "same.cal"
    write_cal(out, cal, cal.matrix)
    back = read_cal(out)
    assert back.sensor_attributes == cal.sensor_attributes and back.calibration_attributes == cal.calibration_attributes
    np.testing.assert_array_equal(back.matrix, cal.matrix)
    result = run_cli("firmware", "compare", REAL_ATI_FILE, out)
    assert result.exit_code == 0 and "EQUAL" in result.stdout, result.output
    assert format_cal(with_matrix(cal, cal.matrix)).count("<UserAxis") == 6


def test_compare_names_what_differs(tmp_path, run_cli):
    text = TEXT.replace("44.14521", "44.24521").replace('Serial="FT14048"', 'Serial="FT1"')
    result = run_cli("firmware", "compare", REAL_ATI_FILE, _variant(tmp_path, text))
    assert result.exit_code == 1, result.output
    lines = result.stdout.splitlines()
    change = 100 * 0.1e-3 / 0.04831227  # of the row's largest |M| (tx/g1, 48.31227 N mm/V)
    assert f"  tx/g2: 0.0441452 vs 0.0442452 ({change:+.3g} % of the row's largest |C|)" in lines
    assert "  serial: FT14048 vs FT1" in lines and "DIFFERENT: 2 entries differ" in lines[2]
    document = json.loads(run_cli("firmware", "compare", REAL_ATI_FILE, _variant(tmp_path, text), "--json").stdout)
    assert [d["entry"] for d in document["differences"]] == ["tx/g2", "serial"]
    assert document["matrix_relative_change"]["fx"] == 0.0


def test_a_cal_and_a_firmware_file_are_not_compared(run_cli):
    assert_refused(run_cli("firmware", "compare", REAL_ATI_FILE, REAL_MATRIX_FILES[0]),
                   "FT14048.cal is an ATI .cal (N and N m per gauge volt)", "an iCub firmware file (per ADC count)")


BOMB = ('<?xml version="1.0"?>\n<!DOCTYPE FTSensor [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;">'
        '<!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;">]>\n<FTSensor Serial="&c;"/>\n')
EXTERNAL = ('<?xml version="1.0"?>\n<!DOCTYPE FTSensor [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n'
            '<FTSensor Serial="&x;"/>\n')


@pytest.mark.parametrize("text, fragments", [
    (TEXT.replace('Rz="0"', 'Rz="90"'), ["BasicTransform: rotated (Rz = 90)", "Rx = Ry = Rz = 0"]),
    (re.sub(r'\s*<UserAxis Name="Ty"[^>]*/>', "", TEXT), ["UserAxis: no UserAxis row for Ty"]),
    (re.sub(r'\s*<Axis Name="Fz"[^>]*/>', "", TEXT), ["Axis: no Axis row for Fz"]),
    (re.sub(r"\s*<UserAxis [^>]*/>", "", TEXT), ["CalFileVersion 1.1 without UserAxis rows"]),
    (TEXT.replace("-38.67259", "-38.6x259"), ["Axis Fx value 4: '-38.6x259' is not a number"]),
    (TEXT.replace("7.91594", "nan"), ["UserAxis Fy value 2: 'nan' is not a finite number"]),
    (TEXT.replace("7.91594", "1e999"), ["UserAxis Fy value 2: '1e999' is not a finite number"]),
    (TEXT.replace("7.91594", "1E+999999"), ["UserAxis Fy value 2: '1E+999999' is not a finite number"]),
    (TEXT.replace('Dz="6.096"', 'Dz="-inf"'), ["BasicTransform Dz: '-inf' is not a finite number"]),
    (TEXT.replace(' -0.16194', ''), ["UserAxis Fy: values holds 5 numbers"]),
    (TEXT.replace(' -0.16194', ' abc -0.16194'), ["UserAxis Fy value 1: 'abc' is not a number"]),  # not "7 numbers"
    (TEXT.replace('scale="2.93250301081869"', 'scale="0"'), ["Axis Fz: scale 0 is not positive"]),
    (TEXT.replace('max="70" scale', 'scale'), ["Axis Fz: attribute max is missing"]),
    (TEXT.replace('NumGages="6"', 'NumGages="7"'), ["NumGages 7", "temperature compensation", "6-gauge files only"]),
    (TEXT.replace('TorqueUnits="N-mm"', 'TorqueUnits="furlong-lb"'), ["TorqueUnits 'furlong-lb' is not a unit"]),
    (TEXT.replace('CalFileVersion="1.1"', 'CalFileVersion="2.0"'), ["CalFileVersion '2.0'"]),
    (TEXT.replace('<UserAxis Name="Tz"', '<UserAxis Name="Tx"'), ["UserAxis Tx: appears twice"]),
    (TEXT.replace("</FTSensor>", ""), ["not well-formed"]),
    (BOMB, ["refused", "entity declarations"]),
    (EXTERNAL, ["refused", "entity declarations"]),
    ("<robot name='r'/>\n", ["the root element is not FTSensor"]),
])
def test_bad_cal_files_are_refused_in_one_line(tmp_path, run_cli, text, fragments):
    path = _variant(tmp_path, text, "bad.cal")
    assert_refused(run_cli("firmware", "show", path), f"ATI calibration file {path}", *fragments)
    assert_refused(run_cli("firmware", "compare", REAL_ATI_FILE, path), *fragments)
