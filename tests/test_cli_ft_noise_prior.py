"""`calib ft-matrix` when the noise cannot be measured (one sample per case), when it
barely can (two), when a case's samples are all identical, and with a prior of another
sensor."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd

from helpers import REAL_MATRIX_FILES, run_console_script, write_csv
from calib import CHANNELS

SN026 = next(path for path in REAL_MATRIX_FILES if path.name == "matrix_SN026.txt")
# simulated noise: N(0, 4^2) counts, rounded to whole counts (+ 1/12 count^2)
TRUE_NOISE_BITS = float(np.log2(np.sqrt(16 + 1 / 12)))


def _simulate(run_cli, out, samples_per_case: int):
    assert run_cli("simulate", "ft", "--out", out, "--seed", "5", "--samples-per-case",
                   str(samples_per_case)).exit_code == 0
    return out / "loads.csv", out / "raw.csv"


def _effective_checks(result_json: dict) -> list[dict]:
    return [check for check in result_json["checks"] if check["name"].startswith("effective resolution")]


def test_one_sample_per_case_fails_the_effective_resolution_checks_and_says_why(run_cli, tmp_path):
    loads, raw = _simulate(run_cli, tmp_path / "few", 1)
    out = tmp_path / "r"
    result = run_cli("ft-matrix", "--loads", loads, "--raw", raw, "--serial", "N1", "--out", out)
    assert result.exit_code == 1, result.output
    lines = result.stdout.splitlines()
    assert any(line.startswith("note: the noise is not estimable: every case and tare has one sample")
               for line in lines), result.stdout
    verdict = next(line for line in lines if line.startswith(("PASS", "FAIL")))
    assert verdict.startswith("FAIL: 6 of 24 checks failed: effective resolution ch0: not computable "
                              "(one sample per case)")
    document = json.loads((out / "result.json").read_text())
    assert len(document["checks"]) == 24 and document["pass"] is False
    noise_checks = _effective_checks(document)
    assert [c["name"] for c in noise_checks] == [f"effective resolution {ch}" for ch in CHANNELS]
    assert all(c["value"] is None and c["pass"] is False and c["detail"] == "one sample per case"
               for c in noise_checks)
    # only the noise fails: the fit itself is fine
    assert all(c["pass"] for c in document["checks"] if c not in noise_checks)
    assert document["noise_counts"] == [None] * 6
    assert document["noise_note"].startswith("the noise is not estimable")
    assert document["firmware_files"] == []  # a failed check withholds the firmware files
    html = (out / "report.html").read_text()
    assert "The noise is not estimable: every case and tare has one sample" in html
    assert "Channel noise (not estimable)" in html and "No bars: every case (and the tare) has one sample" in html
    # the figure holds its text, not empty axes: dark pixels in the middle of the panel
    from PIL import Image

    pixels = np.asarray(Image.open(out / "noise.png").convert("L"))
    height, width = pixels.shape
    assert (pixels[int(0.4 * height):int(0.6 * height), int(0.3 * width):int(0.7 * width)] < 128).any()


def test_two_samples_per_case_measure_the_noise(run_cli, tmp_path):
    loads, raw = _simulate(run_cli, tmp_path / "two", 2)
    out = tmp_path / "r"
    result = run_cli("ft-matrix", "--loads", loads, "--raw", raw, "--serial", "N2", "--out", out)
    assert result.exit_code == 0, result.output
    assert "PASS: all 24 checks passed" in result.stdout and "not estimable" not in result.stdout
    document = json.loads((out / "result.json").read_text())
    assert document["noise_note"] is None
    # 25 degrees of freedom (24 cases and the tare, 2 samples each): the pooled sigma's relative
    # standard error is 1 / sqrt(2 x 25) = 0.14, i.e. 0.20 bits; 4 of them allowed
    np.testing.assert_allclose(document["noise_bits"], TRUE_NOISE_BITS, atol=0.8)
    assert [c["value"] for c in _effective_checks(document)] == [16 - b for b in document["noise_bits"]]


def test_a_case_of_identical_samples_is_named_and_counts_as_noise_below_one_count(run_cli, sim_ft_dir, tmp_path):
    raw = pd.read_csv(sim_ft_dir / "raw.csv", dtype={"case": str})
    rows = raw.index[raw["case"] == "7"]
    raw.loc[rows, list(CHANNELS)] = raw.loc[rows[0], list(CHANNELS)].to_numpy()
    raw_path = write_csv(tmp_path / "raw.csv", raw)
    out = tmp_path / "r"
    result = run_cli("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", raw_path, "--serial", "N3",
                     "--out", out)
    assert result.exit_code == 0, result.output
    assert ("note: case 7: every sample identical on every channel (std 0 counts, counted as noise below one "
            "count); a stuck or repeated reading looks the same: check the acquisition") in result.stdout
    document = json.loads((out / "result.json").read_text())
    assert document["noise_note"].startswith("case 7: every sample identical")
    k = document["cases"].index("7")
    assert document["case_std_counts"][k] == [0.0] * 6 and document["case_effective_bits"][k] == [16.0] * 6
    # one case in 25 of zero scatter lowers the pooled noise by sqrt(24/25): still about 14 bits
    np.testing.assert_allclose(document["noise_bits"], TRUE_NOISE_BITS, atol=0.3)
    assert "Case 7: every sample identical" in (out / "report.html").read_text()


def test_a_prior_of_another_serial_is_warned_not_refused(sim_ft_dir, tmp_path):
    out = tmp_path / "r"
    result = run_console_script("ft-matrix", "--loads", str(sim_ft_dir / "loads.csv"), "--raw",
                                str(sim_ft_dir / "raw.csv"), "--prior", str(SN026), "--serial", "SIM",
                                "--out", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    warning = ("the prior matrix_SN026.txt is of serial SN026 (from its file name), this calibration of serial SIM "
               "(--serial): the comparison with the prior is between two sensors, not a recalibration of one")
    warnings = [line for line in result.stdout.splitlines() if line.startswith("warning:")]
    assert warnings == [f"warning: {warning}"]
    document = json.loads((out / "result.json").read_text())
    assert document["prior"]["serial"] == "SN026" and document["prior"]["serial_warning"] == warning
    assert document["parameters"]["serial"] == "SIM" and (out / "matrix_SIM.txt").is_file()
    html = (out / "report.html").read_text()
    assert f"Prior of another sensor: {warning}." in html
    assert "Comparison with the prior matrix matrix_SN026.txt (serial SN026: another sensor)" in html


def test_the_serial_of_a_register_file_against_a_prior_of_another_sensor(run_cli, sim_ft_dir, tmp_path):
    from calib.resources import datasets_dir

    registers = datasets_dir() / "ft" / "workbench" / "calibrationDataSIM.dat"
    result = run_cli("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", sim_ft_dir / "raw.csv",
                     "--prior", SN026, "--amplifier-registers", registers, "--out", tmp_path / "r")
    assert result.exit_code == 0, result.output
    assert ("warning: the prior matrix_SN026.txt is of serial SN026 (from its file name), this calibration of "
            "serial SIM (from calibrationDataSIM.dat): the comparison") in result.stdout


def test_a_prior_of_the_same_serial_or_that_gives_the_serial_is_not_warned(run_cli, sim_ft_dir, tmp_path):
    same = shutil.copy(SN026, tmp_path / "matrix_SN042.txt")
    for extra, name in ((["--serial", "SN042"], "same"), ([], "taken")):
        out = tmp_path / name
        result = run_cli("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", sim_ft_dir / "raw.csv",
                         "--prior", same, *extra, "--out", out)
        assert result.exit_code == 0, result.output
        assert "warning:" not in result.stdout
        document = json.loads((out / "result.json").read_text())
        assert document["prior"]["serial_warning"] is None and document["parameters"]["serial"] == "SN042"
    assert "serial SN042 taken from --prior matrix_SN042.txt" in result.stdout  # documented: serial_from


def test_one_sample_per_case_with_a_long_tare_is_measured_by_the_tare():
    """The noise is pooled over cases and tares: a tare of 400 samples measures it alone."""
    from calib.ft import noise_note, reduce_samples

    rng = np.random.default_rng(11)
    labels = ["tare"] * 400 + [str(k) for k in range(8)]
    counts = np.round(rng.normal(0.0, 4.0, (len(labels), 6)) + 1000.0)
    means = reduce_samples(labels, counts)
    assert noise_note(means) is None
    # 399 degrees of freedom: relative standard error 1 / sqrt(798) = 3.5 %, 4 of them allowed
    np.testing.assert_allclose(means.pooled_noise_counts, np.sqrt(16 + 1 / 12), rtol=0.14)
    single = reduce_samples(labels[399:], counts[399:])  # one tare sample, one per case
    assert np.isnan(single.pooled_noise_counts).all() and noise_note(single).startswith("the noise is not estimable")
