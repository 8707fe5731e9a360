"""calib: calibration and validation of strain-gauge sensors of torque-controlled robots."""

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")
AXIS_UNITS = ("N", "N", "N", "N m", "N m", "N m")
CHANNELS = tuple(f"ch{i}" for i in range(6))


def __getattr__(name: str):
    # The version is read from the installed metadata on first use only: importing
    # importlib.metadata costs ~50 ms that `calib --help` should not pay.
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("calib")
        except PackageNotFoundError:  # a source tree that was not installed
            value = "0+unknown"
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module 'calib' has no attribute {name!r}")
