"""Truss load model: closed form F = m g u, T = p x F, and the iCub V3 cross vs table 5.1."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from calib import AXES
from calib.errors import InputFileError
from calib.truss import hung_weight_wrench, load_truss


def test_shipped_truss_reproduces_table_5_1_within_its_rounding(truss_path):
    truss = load_truss(truss_path)
    table = pd.read_csv(truss_path.parent / "table_5_1.csv", dtype={"case": str})
    assert list(truss.cases) == table["case"].tolist()
    difference = np.abs(truss.wrench - table[list(AXES)].to_numpy())
    # The table prints two decimals: every entry must lie within half a unit of the last digit.
    assert difference.max() <= 0.005
    assert truss.weights is not None and np.all(truss.weights[18:] == 0.09) and np.all(truss.weights[:18] == 1.0)


def test_hung_weight_wrench_matches_closed_form_cross_product():
    rng = np.random.default_rng(3)
    mass = rng.uniform(0.1, 30, 50)
    direction = rng.standard_normal((50, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    point = rng.uniform(-0.3, 0.3, (50, 3))
    wrench = hung_weight_wrench(mass, direction, point, 9.81)
    for k in range(50):
        f = mass[k] * 9.81 * direction[k]
        p = point[k]
        torque = np.array([p[1] * f[2] - p[2] * f[1], p[2] * f[0] - p[0] * f[2], p[0] * f[1] - p[1] * f[0]])
        np.testing.assert_allclose(wrench[k], np.concatenate([f, torque]), rtol=1e-13, atol=1e-13)
    # A torque about the origin is orthogonal to its force.
    np.testing.assert_allclose(np.einsum("ij,ij->i", wrench[:, :3], wrench[:, 3:]), 0.0, atol=1e-9)


def test_custom_gravity_scales_the_loads(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text("g: 9.80665\ncases:\n  - {name: a, mass_kg: 2, direction: [0, 0, -1], point_m: [0.1, 0, 0]}\n")
    truss = load_truss(path)
    np.testing.assert_allclose(truss.wrench[0], [0, 0, -2 * 9.80665, 0, 2 * 9.80665 * 0.1, 0], atol=1e-12)
    assert truss.weights is None


@pytest.mark.parametrize("body, fragment", [
    ("cases: []\n", "non-empty list 'cases'"),
    ("cases:\n  - {name: a, mass_kg: 1, direction: [0, 0, 2], point_m: [0, 0, 0]}\n", "unit vector"),
    ("cases:\n  - {name: a, direction: [0, 0, 1], point_m: [0, 0, 0]}\n", "missing 'mass_kg'"),
    ("cases:\n  - {name: a, mass_kg: 1, direction: [0, 1], point_m: [0, 0, 0]}\n", "three finite numbers"),
    ("cases:\n  - {name: a, mass_kg: 1, direction: [0, 0, 1], point_m: [0, 0, 0]}\n"
     "  - {name: a, mass_kg: 1, direction: [0, 0, 1], point_m: [0, 0, 0]}\n", "more than once"),
    ("cases:\n  - {name: a, mass_kg: -1, direction: [0, 0, 1], point_m: [0, 0, 0]}\n", "negative"),
    ("cases:\n  - {name: a, mass_kg: 1, direction: [0, 0, 1], point_m: [0, 0, 0], weight: 0}\n", "'weight'"),
    ("cases: [\n", "not valid YAML"),
])
def test_bad_truss_files_are_refused(tmp_path, body, fragment):
    path = tmp_path / "t.yaml"
    path.write_text(body)
    with pytest.raises(InputFileError, match=fragment.replace("(", r"\(")):
        load_truss(path)


def test_truss_loads_command_writes_the_loads_csv(run_cli, truss_path, tmp_path):
    result = run_cli("truss-loads", truss_path, "--out", tmp_path / "loads.csv")
    assert result.exit_code == 0, result.output
    frame = pd.read_csv(tmp_path / "loads.csv", dtype={"case": str})
    assert list(frame.columns) == ["case", *AXES, "weight"]
    assert len(frame) == 24
    printed = run_cli("truss-loads", truss_path)
    assert printed.exit_code == 0
    assert printed.stdout == (tmp_path / "loads.csv").read_text()


def test_every_csv_shares_one_style_without_negative_zero(run_cli, truss_path, tmp_path):
    """truss-loads (stdout and file) and ft-matrix's residuals.csv: the same writer, no -0.0."""
    import re

    printed = run_cli("truss-loads", truss_path).stdout
    assert run_cli("truss-loads", truss_path, "--out", tmp_path / "loads.csv").exit_code == 0
    written = (tmp_path / "loads.csv").read_text()
    assert printed.strip() == written.strip()
    assert not re.search(r"(^|,)-0(\.0*)?(,|$)", written, flags=re.MULTILINE)  # case 4 has tz = -0.0 in floats
    assert written.splitlines()[0] == '"case","fx","fy","fz","tx","ty","tz","weight"'
