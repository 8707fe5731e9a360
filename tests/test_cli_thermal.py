"""`calib fit-temperature` end to end: outputs, both demo paths, determinism, refusals."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from helpers import assert_refused, write_csv


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    from calib.procedures.fit_temperature import run_simulate_thermal

    root = tmp_path_factory.mktemp("thermal")
    run_simulate_thermal(root / "plain", seed=1)
    run_simulate_thermal(root / "series", seed=1, time_series=True)
    return root


@pytest.fixture
def sweep(sweeps):
    return pd.read_csv(sweeps / "plain" / "sweep.csv", dtype={"channel": str})


def _fit(run_cli, tmp_path, frame, *extra):
    path = write_csv(tmp_path / "sweep.csv", frame)
    return run_cli("fit-temperature", path, "--out", tmp_path / "out", *extra)


def test_simulated_sweep_shows_the_infeasible_channel_and_the_hysteretic_gauge(run_cli, sweeps, tmp_path):
    result = run_cli("fit-temperature", sweeps / "plain" / "sweep.csv", "--out", tmp_path / "out",
                     "--amp-gain", "100", "--sensitivity-uv-per-v-per-unit", "ft=2.0",
                     "--sensitivity-uv-per-v-per-unit", "joint_elbow/bridge=50")
    assert result.exit_code == 1, result.output
    assert "ft/ch4 infeasible" in result.stdout and "joint_elbow/bridge sg2 hysteresis" in result.stdout
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    assert document["schema"] == "calib.fit-temperature/1" and document["pass"] is False
    by_name = {(c["sensor"], c["channel"]): c for c in document["channels"]}
    assert len(by_name) == 9
    assert by_name[("ft", "ch4")]["feasible"] is False and by_name[("ft", "ch4")]["reason"]
    assert by_name[("joint_elbow", "bridge")]["gauges"]["sg2"]["ok"] is False
    assert by_name[("joint_elbow", "bridge")]["gauges"]["sg2"]["hysteresis_max_c"] > 0.1
    for key, channel in by_name.items():
        for field in ("gauges", "compensated_gauge", "feasible", "reason", "rs_ohm", "rp_ohm", "rs_series_ohm",
                      "rp_series_ohm", "drift_before_uv_per_v_per_c", "drift_after_uv_per_v_per_c",
                      "drift_after_series_uv_per_v_per_c", "drift_p95_tolerance_uv_per_v_per_c", "span_factor", "solver"):
            assert field in channel, (key, field)
        assert channel["solver"]["method"] == "trf" and channel["solver"]["status"] > 0
        if channel["feasible"]:
            assert abs(channel["drift_after_uv_per_v_per_c"]) < 0.05 * abs(channel["drift_before_uv_per_v_per_c"])
        assert channel["adc_counts_per_c_after"] is not None
    # Apparent load drift = drift with parts / sensitivity.
    ft0 = by_name[("ft", "ch0")]
    assert ft0["load_drift_per_c"] == pytest.approx(ft0["drift_after_series_uv_per_v_per_c"] / 2.0)
    elbow = by_name[("joint_elbow", "bridge")]
    assert elbow["load_drift_per_c"] == pytest.approx(elbow["drift_after_series_uv_per_v_per_c"] / 50.0)
    assert by_name[("joint_shoulder_roll", "bridge")]["load_drift_per_c"] is None
    bom = pd.read_csv(tmp_path / "out" / "resistors.csv", dtype={"channel": str})
    assert {"sensor", "channel", "position", "value_ohm", "series", "tolerance_pct", "power_w"} <= set(bom.columns)
    from calib.parts import decade_values

    # what is built on the infeasible channel is the recommended drift-objective shunt, never the
    # infeasible match solution (which drifted twice as much as the bare bridge, the other way)
    ch4 = bom[(bom.sensor == "ft") & (bom.channel == "ch4")]
    channel = by_name[("ft", "ch4")]
    assert ch4.position.tolist() == [f"Rp across gauge {channel['compensated_gauge']}"]
    assert ch4.built.iloc[0].startswith("drift objective")
    assert channel["built"].startswith("drift objective") and channel["rs_series_ohm"] == 0.0
    assert abs(channel["drift_after_series_uv_per_v_per_c"]) < 0.05 * abs(channel["drift_before_uv_per_v_per_c"])
    for channel in by_name.values():  # nothing built may drift more, or bow more, than the bare bridge
        assert abs(channel["drift_after_series_uv_per_v_per_c"]) <= abs(channel["drift_before_uv_per_v_per_c"])
        assert channel["peak_to_peak_after_series_uv_per_v"] <= channel["peak_to_peak_before_uv_per_v"]
    e96 = decade_values("E96")
    mantissa = bom.value_ohm / 10 ** np.floor(np.log10(bom.value_ohm))
    assert all(np.isclose(m, e96).any() for m in mantissa)
    html = (tmp_path / "out" / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 10 and "cannot be compensated" in html  # overview + 9 channels
    assert (tmp_path / "out" / "thermal_ft_ch4.png").is_file()


def test_time_series_sweep_settles_and_gives_the_same_gauges(run_cli, sweeps, tmp_path):
    result = run_cli("fit-temperature", sweeps / "series" / "sweep.csv", "--out", tmp_path / "ts", "--no-report")
    plain = run_cli("fit-temperature", sweeps / "plain" / "sweep.csv", "--out", tmp_path / "plain", "--no-report")
    assert result.exit_code == plain.exit_code == 1
    series_doc = json.loads((tmp_path / "ts" / "result.json").read_text())
    plain_doc = json.loads((tmp_path / "plain" / "result.json").read_text())
    truth = json.loads((sweeps / "series" / "truth.json").read_text())
    taus = {(c["sensor"], c["channel"], g): p["tau_s"] for c in truth["channels"] for g, p in c["gauges"].items()}
    for series_channel, plain_channel in zip(series_doc["channels"], plain_doc["channels"]):
        for name, gauge in series_channel["gauges"].items():
            assert gauge["steps_settled"] is True
            # Same gauges (same seed): R0 agree within a few noise standard errors (0.01 ohm per
            # reading, 7 points plain; the time series averages 60 samples per step).
            assert gauge["r0_ohm"] == pytest.approx(plain_channel["gauges"][name]["r0_ohm"], abs=5 * 0.01 / np.sqrt(7) * 1.5)
            key = (series_channel["sensor"], series_channel["channel"], name)
            for step in series_channel["steps"][name]:
                if step["tau_s"] is not None:
                    assert step["tau_s"] == pytest.approx(taus[key], rel=0.1)
    checks = [c for c in series_doc["checks"] if c["name"].endswith("steps settled")]
    assert len(checks) == 18 and all(c["pass"] for c in checks)


def test_same_input_gives_byte_identical_result_json(run_cli, sweeps, tmp_path):
    for name in ("a", "b"):
        run_cli("fit-temperature", sweeps / "plain" / "sweep.csv", "--out", tmp_path / name, "--no-report")
    assert (tmp_path / "a" / "result.json").read_bytes() == (tmp_path / "b" / "result.json").read_bytes()
    assert (tmp_path / "a" / "resistors.csv").read_bytes() == (tmp_path / "b" / "resistors.csv").read_bytes()


def test_a_clean_sweep_passes_and_series_none_keeps_the_fitted_values(run_cli, sweep, tmp_path):
    good = sweep[(sweep.sensor != "ft") & (sweep.sensor != "joint_elbow")]
    result = _fit(run_cli, tmp_path, good, "--series", "none", "--no-report")
    assert result.exit_code == 0, result.output
    document = json.loads((tmp_path / "out" / "result.json").read_text())
    for channel in document["channels"]:
        assert channel["rs_series_ohm"] == channel["rs_ohm"] and channel["rp_series_ohm"] == channel["rp_ohm"]


def test_series_shunt_topology_and_drift_objective(run_cli, sweep, tmp_path):
    for extra in (("--topology", "series-shunt"), ("--objective", "drift")):
        result = _fit(run_cli, tmp_path, sweep[sweep.sensor == "joint_shoulder_pitch"], *extra, "--no-report")
        assert result.exit_code == 0, result.output
        channel = json.loads((tmp_path / "out" / "result.json").read_text())["channels"][0]
        assert channel["topology" if extra[0] == "--topology" else "objective"] == extra[1]
        assert abs(channel["drift_after_uv_per_v_per_c"]) < 0.05 * abs(channel["drift_before_uv_per_v_per_c"])
        if extra[1] == "drift":
            assert channel["rs_ohm"] == 0.0


def test_explicit_legs_are_used(run_cli, sweep, tmp_path):
    frame = sweep[sweep.sensor == "joint_shoulder_pitch"].copy()
    frame["leg"] = np.tile(["up"] * 4 + ["down"] * 3, len(frame) // 7)
    shuffled = frame.sample(frac=1.0, random_state=0)  # with explicit legs, row order does not matter
    a = _fit(run_cli, tmp_path, shuffled, "--no-report")
    assert a.exit_code == 0, a.output


# ---------------------------------------------------------------------------------------
# refusals


def test_missing_column(run_cli, sweep, tmp_path):
    assert_refused(_fit(run_cli, tmp_path, sweep.drop(columns=["gauge"])), "missing column(s) gauge")


def test_channel_with_other_than_two_gauges(run_cli, sweep, tmp_path):
    frame = sweep.copy()
    frame.loc[(frame.sensor == "ft") & (frame.channel == "ch2") & (frame.gauge == "sg2"), "gauge"] = "sg1"
    assert_refused(_fit(run_cli, tmp_path, frame), "sensor ft channel ch2 has 1 gauge(s)", "exactly two")
    extra = sweep[(sweep.sensor == "ft") & (sweep.channel == "ch2") & (sweep.gauge == "sg2")].assign(gauge="sg3")
    assert_refused(_fit(run_cli, tmp_path, pd.concat([sweep, extra])), "3 gauge(s) (sg1, sg2, sg3)")


def test_fewer_than_three_temperatures(run_cli, sweep, tmp_path):
    frame = sweep[sweep.temperature_c <= 30]
    assert_refused(_fit(run_cli, tmp_path, frame), "2 distinct temperature(s)", "at least 3")


@pytest.mark.parametrize("value, fragment", [(-5.0, "must be positive"), (0.0, "must be positive")])
def test_non_positive_resistance(run_cli, sweep, tmp_path, value, fragment):
    frame = sweep.copy()
    frame.loc[12, "resistance_ohm"] = value
    assert_refused(_fit(run_cli, tmp_path, frame), "row 13 (line 14)", "resistance_ohm", fragment)


def test_non_numeric_and_nan(run_cli, sweep, tmp_path):
    frame = sweep.astype({"resistance_ohm": object})
    frame.loc[3, "resistance_ohm"] = "1k"
    assert_refused(_fit(run_cli, tmp_path, frame), "row 4", "resistance_ohm", "'1k' is not a number")
    frame = sweep.copy()
    frame.loc[5, "temperature_c"] = np.nan
    assert_refused(_fit(run_cli, tmp_path, frame), "row 6", "temperature_c", "NaN")


def test_temperature_out_of_range(run_cli, sweep, tmp_path):
    frame = sweep.copy()
    frame["temperature_c"] += 273.15  # kelvin by mistake
    assert_refused(_fit(run_cli, tmp_path, frame), "row 1", "outside -60..200 C", "kelvin")


def test_unknown_series_and_options(run_cli, sweep, tmp_path):
    assert_refused(_fit(run_cli, tmp_path, sweep, "--series", "E77"), "unknown resistor series 'E77'")
    assert_refused(_fit(run_cli, tmp_path, sweep, "--topology", "bridge"), "--topology")
    assert_refused(_fit(run_cli, tmp_path, sweep, "--objective", "zero"), "--objective")
    assert_refused(_fit(run_cli, tmp_path, sweep, "--sensitivity-uv-per-v-per-unit", "ft"), "SENSOR=VALUE")
    assert_refused(_fit(run_cli, tmp_path, sweep, "--sensitivity-uv-per-v-per-unit", "nope=3"), "nope", "not in")


def test_bad_leg_value(run_cli, sweep, tmp_path):
    frame = sweep.assign(leg="up")
    frame.loc[7, "leg"] = "sideways"
    assert_refused(_fit(run_cli, tmp_path, frame), "row 8", "column leg", "'sideways'")


def test_gauges_measured_at_different_steps(run_cli, sweep, tmp_path):
    frame = sweep.drop(index=sweep.index[(sweep.sensor == "ft") & (sweep.channel == "ch1") & (sweep.gauge == "sg2")][2])
    assert_refused(_fit(run_cli, tmp_path, frame), "ft channel ch1", "not measured at the same steps")


def test_missing_file(run_cli, tmp_path):
    assert_refused(run_cli("fit-temperature", tmp_path / "nope.csv"), "does not exist")


def test_a_small_slope_does_not_hide_a_bow(run_cli, tmp_path):
    """The shipped sweep's ft/ch0 is left with 1.6 uV/V/C of slope but bows about 214 uV/V
    over 20-50 C: the peak-to-peak check judges the bow."""
    from calib.resources import datasets_dir

    out = tmp_path / "out"
    result = run_cli("fit-temperature", datasets_dir() / "thermal" / "sweep.csv", "--out", out, "--no-report",
                     "--max-residual-drift-uv-per-v", "150")
    assert result.exit_code == 1
    document = json.loads((out / "result.json").read_text())
    checks = {c["name"]: c for c in document["checks"]}
    ch0 = next(c for c in document["channels"] if (c["sensor"], c["channel"]) == ("ft", "ch0"))
    assert abs(ch0["drift_after_series_uv_per_v_per_c"]) < 2.0
    assert ch0["peak_to_peak_after_series_uv_per_v"] == pytest.approx(214, abs=5)
    assert ch0["peak_to_peak_before_uv_per_v"] == pytest.approx(8019, abs=50)
    assert not checks["ft/ch0 residual drift peak-to-peak"]["pass"]
    assert checks["ft/ch3 residual drift peak-to-peak"]["pass"]  # about 41 uV/V
    # in counts and load units when the amplifier gain and the sensitivity are given
    result = run_cli("fit-temperature", datasets_dir() / "thermal" / "sweep.csv", "--out", tmp_path / "u",
                     "--no-report", "--amp-gain", "100", "--sensitivity-uv-per-v-per-unit", "ft=2.0")
    ch0 = next(c for c in json.loads((tmp_path / "u" / "result.json").read_text())["channels"]
               if (c["sensor"], c["channel"]) == ("ft", "ch0"))
    counts_per_uv_per_v = 5.0 * 100 * 2**16 / 5.0 / 1e6
    assert ch0["peak_to_peak_after_series_counts"] == pytest.approx(ch0["peak_to_peak_after_series_uv_per_v"]
                                                                    * counts_per_uv_per_v)
    assert ch0["peak_to_peak_after_series_load"] == pytest.approx(ch0["peak_to_peak_after_series_uv_per_v"] / 2.0)
