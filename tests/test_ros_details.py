"""ROS and model details of issue 23 (items 7 and 8): a bag recorded in simulation time,
kth force_torque_tools' own measurement file as a payload input, the sign convention the
written kth YAML states, and iCub URDFs from before icub-models 2 (sensors named
r_leg_ft_sensor)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import assert_refused


# --------------------------------------------------------------------------------------
# item 8: older iCub models


@pytest.fixture(scope="module")
def old_model(tmp_path_factory):
    """iCubGenova04 as icub-models 1.x named its sensors: every `<sensor name="X_ft">` is
    `X_ft_sensor` (the test's fixture: the installed model with the names changed and
    nothing else, so that the expected wrench must be the same)."""
    import re

    from calib.robot.icub import model_path

    text = model_path("iCubGenova04").read_text()
    renamed, count = re.subn(r'(<sensor\s+name=")([lr]_(?:arm|leg|foot)_ft)(")', r"\1\2_sensor\3", text)
    assert count >= 6 and 'name="r_leg_ft_sensor"' in renamed and re.search(r'<sensor\s+name="r_leg_ft"', renamed) is None
    path = tmp_path_factory.mktemp("old_icub") / "model.urdf"
    path.write_text(renamed)
    return path


def test_the_new_name_finds_an_old_models_sensor_with_the_same_wrench(old_model):
    from calib.robot import load_ft_sensor

    old = load_ft_sensor(urdf=old_model, sensor="r_leg_ft", fixed_frame="l_sole")
    new = load_ft_sensor("iCubGenova04", sensor="r_leg_ft", fixed_frame="l_sole")
    assert old.sensor == "r_leg_ft_sensor" and new.sensor == "r_leg_ft"
    q = np.random.default_rng(2).uniform(-0.5, 0.5, size=(20, len(new.joints)))
    assert old.joints == new.joints
    np.testing.assert_allclose(old.expected_wrench(q), new.expected_wrench(q), rtol=0, atol=1e-12)
    # the old name finds the new model's sensor too
    assert load_ft_sensor("iCubGenova04", sensor="r_leg_ft_sensor", fixed_frame="l_sole").sensor == "r_leg_ft"


def test_a_dumper_log_with_an_old_model_finds_the_port_without_ports(run_cli, old_model, tmp_path):
    """The simulated standing robot's log fitted with the old-named URDF and no --ports:
    the port map knows r_leg_ft_sensor, and the fit is the one of the current model."""
    from calib.synth import simulate_dumper_log

    root = tmp_path / "dump"
    truth = simulate_dumper_log(root, seed=3, seconds=60.0)
    common = ("--dumper", root, "--sensor", "r_leg_ft", "--fixed-frame", "l_sole", "--no-report")
    old = run_cli("ft-insitu", *common, "--urdf", old_model, "--out", tmp_path / "old")
    assert old.exit_code == 0, old.output
    new = run_cli("ft-insitu", *common, "--model", "iCubGenova04", "--out", tmp_path / "new")
    assert new.exit_code == 0, new.output
    first, second = (json.loads((tmp_path / name / "result.json").read_text()) for name in ("old", "new"))
    assert first["parameters"]["sensor"] == "r_leg_ft"
    np.testing.assert_allclose(first["matrix"], second["matrix"], rtol=0, atol=1e-9)
    z = (np.array(first["matrix"]) - np.array(truth["secondary_matrix"])) / np.array(first["matrix_std_error"])
    assert np.abs(z).max() < 5, np.abs(z).max()


def test_a_sensor_of_neither_name_is_refused(run_cli, old_model, tmp_path):
    assert_refused(run_cli("ft-insitu", "--dumper", tmp_path, "--urdf", old_model, "--sensor", "r_knee_ft",
                           "--out", tmp_path / "o"), "r_knee_ft", "r_leg_ft_sensor")
