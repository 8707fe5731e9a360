"""The payloads file of an in-situ log (YAML): label -> mass, frame and centre of mass,
read into the point masses the robot model adds beyond the sensor."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..io import read_yaml, shown

NO_PAYLOAD = "none"  # the label of the rows without a payload


def read_payloads(path: Path | None, load) -> dict[str, list]:
    """Payload file: label -> {mass_kg, frame, com_m}; returns label -> point masses."""
    payloads: dict[str, list] = {NO_PAYLOAD: []}
    if path is None:
        return payloads
    document = read_yaml(Path(path), "payloads")
    if not isinstance(document, dict) or not document:
        raise InputFileError(f"payloads file {path}: expected a mapping label -> {{mass_kg, frame, com_m}}")
    for label, spec in document.items():
        label = shown(str(label).strip())
        if label == NO_PAYLOAD:
            raise InputFileError(f"payloads file {path}: '{NO_PAYLOAD}' is the label of the rows without a payload; "
                                 "name the payload otherwise")
        if not isinstance(spec, dict):
            raise InputFileError(f"payloads file {path}, payload {label}: expected mass_kg, frame and com_m")
        unknown = sorted(str(k) for k in spec if k not in ("mass_kg", "frame", "com_m"))
        if unknown:
            raise InputFileError(f"payloads file {path}, payload {label}: unknown key '{shown(unknown[0])}'; the keys "
                                 "are mass_kg, frame, com_m")
        mass = spec.get("mass_kg")
        if isinstance(mass, bool) or not isinstance(mass, (int, float)) or not 0 < mass <= 1000:
            raise InputFileError(f"payloads file {path}, payload {label}: 'mass_kg' must be a positive number (kg, at "
                                 "most 1000)")
        frame = spec.get("frame")
        if not isinstance(frame, str):
            raise InputFileError(f"payloads file {path}, payload {label}: 'frame' must name a URDF frame")
        com = spec.get("com_m", [0.0, 0.0, 0.0])
        try:
            com = np.asarray(com, dtype=float)
        except (TypeError, ValueError):
            com = np.array([])
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise InputFileError(f"payloads file {path}, payload {label}: 'com_m' must be three numbers (m)")
        try:
            payloads[label] = [load.point_mass_in_frame(frame, float(mass), com)]
        except InputFileError as exc:
            raise InputFileError(f"payloads file {path}, payload {label}: {exc}") from None
    return payloads
