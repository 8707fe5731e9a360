"""Calibration truss load model: weights hung on a cross bolted to an FT sensor.

A hung weight of mass m pulling along the unit direction u, applied at the point p of
the sensor frame, loads the sensor with the wrench (domain.md section 3)

    F = m g u            [N]
    T = p x F            [N m], about the sensor-frame origin.

A truss file (YAML) lists the cases::

    g: 9.81                      # optional, m/s^2
    cases:
      - name: "1"
        mass_kg: 5.2
        direction: [0, 0, 1]     # unit vector of the weight's force, sensor frame
        point_m: [0, -0.1475, 0] # application point, sensor frame, m
        weight: 1.0              # optional, for weighted least squares
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import AXES
from .errors import InputFileError
from .io import read_yaml

DEFAULT_G = 9.81
UNIT_TOLERANCE = 1e-3  # a typed-in direction such as (0.5, 0.866, 0) is accepted and normalised


@dataclass(frozen=True)
class TrussLoads:
    """The wrench of every case: `wrench` is (cases x 6), fx fy fz in N, tx ty tz in N m."""

    cases: tuple[str, ...]
    wrench: np.ndarray
    weights: np.ndarray | None
    g_m_per_s2: float

    def to_frame(self) -> pd.DataFrame:
        frame = pd.DataFrame(self.wrench, columns=list(AXES))
        frame.insert(0, "case", list(self.cases))
        if self.weights is not None:
            frame["weight"] = self.weights
        return frame


def hung_weight_wrench(mass_kg: np.ndarray, direction: np.ndarray, point_m: np.ndarray, g: float) -> np.ndarray:
    """Wrench [F, p x F] of hung weights; arrays are (n,), (n, 3), (n, 3); returns (n, 6)."""
    force_n = (np.asarray(mass_kg, dtype=float) * g)[:, None] * np.asarray(direction, dtype=float)
    torque_nm = np.cross(np.asarray(point_m, dtype=float), force_n)
    return np.hstack([force_n, torque_nm])


def _vector(case: dict, key: str, path: Path, label: str) -> np.ndarray:
    value = case.get(key)
    if value is None:
        raise InputFileError(f"truss file {path}, case {label}: missing '{key}'")
    try:
        vector = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputFileError(f"truss file {path}, case {label}: '{key}' must be three numbers, got {value!r}") from None
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise InputFileError(f"truss file {path}, case {label}: '{key}' must be three finite numbers, got {value!r}")
    return vector


def _number(case: dict, key: str, path: Path, label: str, default: float | None = None) -> float:
    value = case.get(key, default)
    if value is None:
        raise InputFileError(f"truss file {path}, case {label}: missing '{key}'")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InputFileError(f"truss file {path}, case {label}: '{key}' must be a finite number, got {value!r}")
    return float(value)


def load_truss(path: Path) -> TrussLoads:
    """Read a truss YAML file and compute the wrench of each case."""
    document = read_yaml(path, "truss")
    if not isinstance(document, dict) or not isinstance(document.get("cases"), list) or not document["cases"]:
        raise InputFileError(f"truss file {path}: expected a mapping with a non-empty list 'cases'")
    g = document.get("g", DEFAULT_G)
    if isinstance(g, bool) or not isinstance(g, (int, float)) or not g > 0:
        raise InputFileError(f"truss file {path}: 'g' must be a positive number (m/s^2), got {g!r}")
    names, masses, directions, points, weights = [], [], [], [], []
    for index, case in enumerate(document["cases"]):
        if not isinstance(case, dict):
            raise InputFileError(f"truss file {path}, case #{index + 1}: expected a mapping")
        if "name" not in case or str(case["name"]).strip() == "":
            raise InputFileError(f"truss file {path}, case #{index + 1}: missing 'name'")
        label = str(case["name"]).strip()
        if label in names:
            raise InputFileError(f"truss file {path}: case name '{label}' appears more than once")
        if label.lower() == "tare":
            raise InputFileError(f"truss file {path}: 'tare' is reserved for the unloaded sensor")
        mass = _number(case, "mass_kg", path, label)
        if mass < 0:
            raise InputFileError(f"truss file {path}, case {label}: 'mass_kg' must not be negative")
        direction = _vector(case, "direction", path, label)
        norm = float(np.linalg.norm(direction))
        if abs(norm - 1.0) > UNIT_TOLERANCE:
            raise InputFileError(
                f"truss file {path}, case {label}: 'direction' must be a unit vector (its norm is {norm:.6g})"
            )
        names.append(label)
        masses.append(mass)
        directions.append(direction / norm)
        points.append(_vector(case, "point_m", path, label))
        weights.append(case.get("weight"))
    has_weights = [w is not None for w in weights]
    if any(has_weights):
        weights = [1.0 if w is None else w for w in weights]
        for label, w in zip(names, weights):
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not w > 0:
                raise InputFileError(f"truss file {path}, case {label}: 'weight' must be a positive number")
        weight_array = np.asarray(weights, dtype=float)
    else:
        weight_array = None
    wrench = hung_weight_wrench(np.asarray(masses), np.asarray(directions), np.asarray(points), float(g))
    return TrussLoads(cases=tuple(names), wrench=wrench, weights=weight_array, g_m_per_s2=float(g))
