"""`calib ft-matrix` end to end: outputs, determinism, pass/fail, and every refusal."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from helpers import assert_refused, run_console_script, write_csv
from calib import AXES, CHANNELS


@pytest.fixture
def data(sim_ft_dir):
    """Fresh copies of the simulated loads and raw frames for a test to spoil."""
    loads = pd.read_csv(sim_ft_dir / "loads.csv", dtype={"case": str})
    raw = pd.read_csv(sim_ft_dir / "raw.csv", dtype={"case": str})
    return loads, raw


def _ft(run_cli, tmp_path, loads, raw, *extra):
    loads_path = write_csv(tmp_path / "loads.csv", loads)
    raw_path = write_csv(tmp_path / "raw.csv", raw)
    return run_cli("ft-matrix", "--loads", loads_path, "--raw", raw_path, "--out", tmp_path / "out", *extra)


def test_ft_matrix_writes_every_output_and_recovers_the_truth(run_cli, sim_ft_dir, tmp_path):
    out = tmp_path / "out"
    result = run_cli("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", sim_ft_dir / "raw.csv",
                     "--serial", "SN042", "--out", out)
    assert result.exit_code == 0, result.output
    assert "PASS" in result.stdout
    assert not (out / "calibrationDataSN042.dat").exists()  # no register source: no .dat
    assert "calibrationDataSN042.dat not written" in result.stdout
    for name in ("result.json", "calibration_matrix.csv", "residuals.csv", "matrix_SN042.txt",
                 "report.html", "loads_residuals.png", "residual_squared.png",
                 "matrix_heatmap.png", "noise.png"):
        assert (out / name).is_file(), name
    result_json = json.loads((out / "result.json").read_text())
    truth = json.loads((sim_ft_dir / "truth.json").read_text())
    assert result_json["schema"] == "calib.ft-matrix/1"
    assert set(result_json["residual_rms"]) == set(AXES)
    for key in ("version", "inputs", "matrix", "matrix_std_error", "offset", "full_scale", "q15", "residual_max_abs",
                "loo_rms", "quantization_rms", "condition_number", "rank_loads", "n_cases", "noise_bits"):
        assert key in result_json, key
    assert result_json["n_cases"] == 24 and result_json["rank_loads"] == 6
    # 200 samples of N(0, 4^2) (+ rounding) per case: std within +-20 % and about 14 effective bits.
    assert np.allclose(result_json["case_std_counts"], 4.01, rtol=0.2)
    assert np.allclose(result_json["case_effective_bits"], 14.0, atol=0.3)
    z = (np.array(result_json["matrix"]) - np.array(truth["matrix"])) / np.array(result_json["matrix_std_error"])
    assert np.abs(z).max() < 4.0
    assert [item["name"] for item in result_json["inputs"]] == ["loads.csv", "raw.csv"]
    # The firmware file read back gives the result's integers.
    from calib.firmware import read_firmware_file

    firmware = read_firmware_file(out / "matrix_SN042.txt")
    assert firmware.q.tolist() == result_json["q15"]
    assert firmware.full_scale.tolist() == result_json["full_scale"]
    assert (out / "matrix_SN042.txt").read_bytes().count(b"\r\n") == 43
    # The CSV matrix is the JSON matrix.
    csv_matrix = pd.read_csv(out / "calibration_matrix.csv")
    assert csv_matrix["component"].tolist() == list(AXES)
    np.testing.assert_array_equal(csv_matrix[list(CHANNELS)].to_numpy(), np.array(result_json["matrix"]))
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and result_json["inputs"][1]["sha256"] in html


def test_without_any_serial_the_files_are_named_unknown_and_the_run_says_how_to_name_them(run_cli, sim_ft_dir,
                                                                                         tmp_path):
    out = tmp_path / "out"
    result = run_cli("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", sim_ft_dir / "raw.csv", "--out", out,
                     "--no-report")
    assert result.exit_code == 0, result.output
    assert (out / "matrix_UNKNOWN.txt").is_file()
    assert "note: no serial given or found" in result.stdout and "pass --serial with the sensor's serial" in result.stdout
    assert "named UNKNOWN" in json.loads((out / "result.json").read_text())["serial_from"]


def test_same_input_gives_byte_identical_result_json(run_cli, sim_ft_dir, tmp_path):
    outputs = []
    for name in ("a", "b"):
        result = run_cli("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", sim_ft_dir / "raw.csv",
                         "--out", tmp_path / name)
        assert result.exit_code == 0, result.output
        outputs.append((tmp_path / name / "result.json").read_bytes())
    assert outputs[0] == outputs[1]


def test_simulate_is_deterministic_for_a_seed(run_cli, tmp_path):
    for name in ("a", "b"):
        assert run_cli("simulate", "ft", "--out", tmp_path / name, "--seed", "3", "--samples-per-case", "20").exit_code == 0
    for name in ("loads.csv", "raw.csv", "truth.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert run_cli("simulate", "ft", "--out", tmp_path / "c", "--seed", "4", "--samples-per-case", "20").exit_code == 0
    assert (tmp_path / "a" / "raw.csv").read_bytes() != (tmp_path / "c" / "raw.csv").read_bytes()


def test_a_failed_check_exits_1(run_cli, data, tmp_path):
    loads, raw = data
    result = _ft(run_cli, tmp_path, loads, raw, "--max-residual-pct", "0.00001", "--no-report")
    assert result.exit_code == 1, result.output
    assert "FAIL" in result.stdout and "residual RMS" in result.stdout
    assert json.loads((tmp_path / "out" / "result.json").read_text())["pass"] is False


def test_a_wrong_weight_shows_up_in_its_case_and_fails(run_cli, data, tmp_path):
    loads, raw = data
    loads.loc[loads["case"] == "6", list(AXES)] *= 1.5  # 7.8 kg hung where 5.2 kg was declared
    result = _ft(run_cli, tmp_path, loads, raw, "--no-report")
    assert result.exit_code == 1
    residuals = pd.read_csv(tmp_path / "out" / "residuals.csv", dtype={"case": str}).set_index("case")
    worst = residuals[[f"loo_residual_{a}" for a in AXES]].abs().max(axis=1).idxmax()
    assert worst == "6"


def test_prior_comparison_of_the_truth_matrix(run_cli, sim_ft_dir, tmp_path):
    from calib.firmware import format_matrix_txt, quantize

    truth = json.loads((sim_ft_dir / "truth.json").read_text())
    prior = tmp_path / "matrix_PRIOR.txt"
    prior.write_text(format_matrix_txt(quantize(np.array(truth["matrix"]))))
    result = run_cli("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", sim_ft_dir / "raw.csv",
                     "--prior", prior, "--out", tmp_path / "out", "--no-report")
    assert result.exit_code == 0, result.output
    result_json = json.loads((tmp_path / "out" / "result.json").read_text())
    summary = result_json["prior"]
    assert summary["file"] == "matrix_PRIOR.txt"
    # The quantised truth explains these loads as well as the new fit does, up to its own
    # quantisation: its residual stays within the fit's residual plus the Q1.15 error.
    for axis in AXES:
        bound = 3 * (result_json["residual_rms"][axis] + result_json["quantization_rms"][axis])
        assert summary["prior_residual_rms"][axis] < bound
        assert summary["prediction_difference_rms"][axis] < bound


def test_offset_modes(run_cli, data, tmp_path):
    loads, raw = data
    fitted = _ft(run_cli, tmp_path, loads, raw[raw["case"] != "tare"], "--no-report")
    assert fitted.exit_code == 0, fitted.output
    assert json.loads((tmp_path / "out" / "result.json").read_text())["parameters"]["offset"] == "fit"
    assert_refused(_ft(run_cli, tmp_path, loads, raw[raw["case"] != "tare"], "--offset", "tare"), "tare")
    assert_refused(_ft(run_cli, tmp_path, loads, raw, "--offset", "bogus"), "--offset")


def test_console_script_runs_outside_the_source_tree(sim_ft_dir, tmp_path):
    done = run_console_script("ft-matrix", "--loads", sim_ft_dir / "loads.csv", "--raw", sim_ft_dir / "raw.csv",
                              "--out", tmp_path / "out", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    bad = run_console_script("ft-matrix", "--loads", tmp_path / "missing.csv", "--raw", sim_ft_dir / "raw.csv",
                             cwd=tmp_path)
    assert bad.returncode == 2 and "does not exist" in bad.stderr and "Traceback" not in bad.stderr


# ---------------------------------------------------------------------------------------
# refusals: exit 2, one line naming the problem


def test_missing_file(run_cli, data, tmp_path):
    loads, raw = data
    raw_path = write_csv(tmp_path / "raw.csv", raw)
    assert_refused(run_cli("ft-matrix", "--loads", tmp_path / "nope.csv", "--raw", raw_path), "nope.csv", "does not exist")


def test_empty_file(run_cli, data, tmp_path):
    loads, raw = data
    (tmp_path / "empty.csv").write_text("")
    raw_path = write_csv(tmp_path / "raw.csv", raw)
    assert_refused(run_cli("ft-matrix", "--loads", tmp_path / "empty.csv", "--raw", raw_path), "empty")
    (tmp_path / "header.csv").write_text("case,fx,fy,fz,tx,ty,tz\n")
    assert_refused(run_cli("ft-matrix", "--loads", tmp_path / "header.csv", "--raw", raw_path), "no data rows")


def test_missing_column(run_cli, data, tmp_path):
    loads, raw = data
    assert_refused(_ft(run_cli, tmp_path, loads.drop(columns=["ty"]), raw), "loads.csv", "missing column(s) ty")
    assert_refused(_ft(run_cli, tmp_path, loads, raw.drop(columns=["ch3"])), "raw.csv", "missing column(s) ch3")


def test_non_numeric_value_names_row_and_column(run_cli, data, tmp_path):
    loads, raw = data
    raw = raw.astype({"ch2": object})
    raw.loc[57, "ch2"] = "oops"
    assert_refused(_ft(run_cli, tmp_path, loads, raw), "raw.csv", "row 58 (line 59)", "column ch2", "'oops'")


def test_nan_names_row_and_column(run_cli, data, tmp_path):
    loads, raw = data
    loads.loc[3, "fz"] = np.nan
    assert_refused(_ft(run_cli, tmp_path, loads, raw), "loads.csv", "row 4 (line 5)", "column fz", "NaN")


def test_infinite_value(run_cli, data, tmp_path):
    loads, raw = data
    loads.loc[0, "tx"] = np.inf
    assert_refused(_ft(run_cli, tmp_path, loads, raw), "row 1", "column tx", "infinite")


def test_saturated_samples_name_case_and_channel(run_cli, data, tmp_path):
    loads, raw = data
    index = raw.index[raw["case"] == "17"][:3]
    raw.loc[index, "ch4"] = 32767
    assert_refused(_ft(run_cli, tmp_path, loads, raw), "saturated", "case 17 ch4 (3 samples, first row", "--allow-saturated")
    allowed = _ft(run_cli, tmp_path, loads, raw, "--allow-saturated", "--no-report")
    assert allowed.exit_code in (0, 1), allowed.output


def test_value_outside_the_adc_range(run_cli, data, tmp_path):
    loads, raw = data
    raw.loc[10, "ch0"] = 40000
    assert_refused(_ft(run_cli, tmp_path, loads, raw), "row 11", "ch0", "16-bit")


def test_cases_in_one_file_only(run_cli, data, tmp_path):
    loads, raw = data
    assert_refused(_ft(run_cli, tmp_path, loads[loads["case"] != "5"], raw), "case(s) 5 are in", "raw.csv but not in")
    assert_refused(_ft(run_cli, tmp_path, loads, raw[raw["case"] != "9"]), "case(s) 9 are in", "loads.csv but not in")


def test_duplicate_load_case(run_cli, data, tmp_path):
    loads, raw = data
    loads = pd.concat([loads, loads.iloc[[2]]], ignore_index=True)
    assert_refused(_ft(run_cli, tmp_path, loads, raw), "case '3' appears twice")


def test_fewer_than_six_cases(run_cli, data, tmp_path):
    loads, raw = data
    keep = ["1", "2", "3", "4", "5"]
    assert_refused(_ft(run_cli, tmp_path, loads[loads["case"].isin(keep)], raw[raw["case"].isin(keep + ["tare"])]),
                   "only 5 load case(s)", "at least 6")


def test_rank_deficient_loads_name_the_missing_direction(run_cli, data, tmp_path):
    loads, raw = data
    no_tz = loads[loads["tz"].abs() < 1e-9]  # drop every case with a z torque
    cases = no_tz["case"].tolist() + ["tare"]
    assert_refused(_ft(run_cli, tmp_path, no_tz, raw[raw["case"].isin(cases)]), "rank(F) = 5", "no case excites: tz")


def test_dead_channel(run_cli, data, tmp_path):
    loads, raw = data
    raw["ch3"] = 120
    assert_refused(_ft(run_cli, tmp_path, loads, raw), "ch3", "dead or disconnected")


def test_unknown_extension_and_bad_serial(run_cli, data, tmp_path):
    loads, raw = data
    other = tmp_path / "loads.xlsx"
    other.write_text("x")
    raw_path = write_csv(tmp_path / "raw.csv", raw)
    assert_refused(run_cli("ft-matrix", "--loads", other, "--raw", raw_path), "unknown extension")
    assert_refused(_ft(run_cli, tmp_path, loads, raw, "--serial", "../evil"), "serial")


def test_bad_prior_file(run_cli, data, tmp_path):
    loads, raw = data
    prior = tmp_path / "prior.txt"
    prior.write_text("hello\n")
    assert_refused(_ft(run_cli, tmp_path, loads, raw, "--prior", prior), "prior.txt", "expected 43")


def test_output_never_overwrites_an_input(run_cli, data, tmp_path):
    loads, raw = data
    out = tmp_path / "out"
    out.mkdir()
    loads_path = write_csv(out / "residuals.csv", loads)
    raw_path = write_csv(tmp_path / "raw.csv", raw)
    before = loads_path.read_bytes()
    assert_refused(run_cli("ft-matrix", "--loads", loads_path, "--raw", raw_path, "--out", out), "overwrite")
    assert loads_path.read_bytes() == before


def test_parquet_input_gives_the_same_result(run_cli, data, tmp_path):
    loads, raw = data
    loads.to_parquet(tmp_path / "loads.parquet")
    raw.to_parquet(tmp_path / "raw.parquet")
    a = run_cli("ft-matrix", "--loads", tmp_path / "loads.parquet", "--raw", tmp_path / "raw.parquet", "--out",
                tmp_path / "pq", "--no-report")
    b = _ft(run_cli, tmp_path, loads, raw, "--no-report")
    assert a.exit_code == b.exit_code == 0
    pq = json.loads((tmp_path / "pq" / "result.json").read_text())
    csv = json.loads((tmp_path / "out" / "result.json").read_text())
    assert pq["matrix"] == csv["matrix"]


def test_report_escapes_case_names(run_cli, data, tmp_path):
    loads, raw = data
    evil = "<script>alert(1)</script>"
    loads.loc[loads["case"] == "1", "case"] = evil
    raw.loc[raw["case"] == "1", "case"] = evil
    result = _ft(run_cli, tmp_path, loads, raw)
    assert result.exit_code == 0, result.output
    html = (tmp_path / "out" / "report.html").read_text()
    assert evil not in html and "&lt;script&gt;" in html


def test_demo_runs_on_the_shipped_data(demo_run):
    code, stdout, reports = demo_run
    assert code == 0, stdout
    index = (reports / "index.html").read_text()
    assert "ft-matrix/report.html" in index
    # the demo calibrates the shipped workbench archive, with the sensor's own .dat as prior
    for name in ("matrix_SIM.txt", "calibrationDataSIM.dat"):
        assert (reports / "ft-matrix" / name).is_file(), name
    # "wrote" only for files in place (said once the demo is committed; issue 24)
    assert [line for line in stdout.splitlines() if "wrote" in line] == [
        f"truss-loads: wrote {reports / 'truss' / 'loads.csv'} from truss_icub_v3.yaml",
        f"wrote {reports / 'index.html'}"]


def test_an_output_folder_that_is_a_file_is_refused(run_cli, data, tmp_path, truss_path):
    loads, raw = data
    blocker = tmp_path / "blocker"
    blocker.write_text("not a folder")
    assert_refused(_ft(run_cli, tmp_path, loads, raw, "--out", blocker), "blocker is a file")
    assert_refused(run_cli("truss-loads", truss_path, "--out", tmp_path), "is a folder")
