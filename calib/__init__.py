"""calib: calibration and validation of strain-gauge sensors of torque-controlled robots."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("calib")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0+unknown"

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")
AXIS_UNITS = ("N", "N", "N", "N m", "N m", "N m")
CHANNELS = tuple(f"ch{i}" for i in range(6))
