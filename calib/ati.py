"""ATI DAQ F/T calibration files (``.cal``, XML): read, check, write (docs/formats.md,
ATI DAQ calibration files).

A DAQ sensor (Nano, Mini, Gamma, ...) gives six bridge voltages; its calibration file
converts the bias-removed voltages v (V) to a wrench in the file's units, w = M v.

    <FTSensor Serial BodyStyle Family NumGages CalFileVersion>
      <Calibration PartNumber CalDate ForceUnits TorqueUnits DistUnits ...>
        six <Axis Name values max scale/>     (Fx .. Tz)
        <BasicTransform Dx Dy Dz Rx Ry Rz/>
        six <UserAxis Name values max/>       (CalFileVersion 1.1)

The file's own comment says to use the UserAxis rows; the Axis rows are "a scaled and
transformed version" for ATI's use. In real files UserAxis = D (Axis / scale), D moving
the torques by the basic transform's displacement (ATI's DispMatrix):

    Tx += Dz Fy - Dy Fz,  Ty += Dx Fz - Dz Fx,  Tz += Dy Fx - Dx Fy

(the distance in DistUnits, converted here so that any unit pair is consistent). A 1.0
file has Axis rows only: its matrix is D (Axis / scale). A 1.1 file's two forms are
checked against each other within the rounding of the printed digits.

Read with defusedxml: entity declarations (XML bombs) and external entities are refused.
Refused as well, each with one line naming the element: a rotated basic transform (Rx,
Ry, Rz not 0: ATI's rotation convention is not documented in the file, so calib does not
guess it), missing or repeated rows, non-numeric or non-finite values, unknown units, a
version other than 1.0 and 1.1, and 7 gauges (a sensor with ATI's software temperature
compensation, whose thermistor terms calib does not apply).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from decimal import Decimal, InvalidOperation
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .errors import DataError, InputFileError
from .firmware_compare import Difference

AXIS_NAMES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
GAUGES = tuple(f"g{j}" for j in range(6))
VERSIONS = ("1.0", "1.1")
MAX_CAL_BYTES = 256 * 1024  # a real file is under 3 KiB

# Unit factors to SI, with the spellings of ATI's software (ftconfig: lb, klb, N, kN, g,
# kg; in-lb, ft-lb, N-m, N-mm, kN-m, g-cm, kg-cm) and the lbf forms.
LBF_N = 4.4482216152605
KGF_N = 9.80665
FORCE_UNITS = {"N": 1.0, "kN": 1e3, "lb": LBF_N, "lbf": LBF_N, "klb": 1e3 * LBF_N, "klbf": 1e3 * LBF_N,
               "g": KGF_N * 1e-3, "gf": KGF_N * 1e-3, "kg": KGF_N, "kgf": KGF_N}
TORQUE_UNITS = {"N-m": 1.0, "N-mm": 1e-3, "N-cm": 1e-2, "kN-m": 1e3,
                "in-lb": LBF_N * 0.0254, "lb-in": LBF_N * 0.0254, "lbf-in": LBF_N * 0.0254,
                "ft-lb": LBF_N * 0.3048, "lb-ft": LBF_N * 0.3048, "lbf-ft": LBF_N * 0.3048,
                "g-cm": KGF_N * 1e-5, "gf-cm": KGF_N * 1e-5, "kg-cm": KGF_N * 1e-2, "kgf-cm": KGF_N * 1e-2}
DIST_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "in": 0.0254, "ft": 0.3048}


@dataclass(frozen=True)
class AtiAxis:
    """One Axis or UserAxis row: the six gauge coefficients (file units per volt), the
    axis's rated load `max` (file units), and for an Axis row its `scale`. `half_steps`
    is half a unit of the last printed digit of each value (the file's rounding)."""

    name: str
    values: tuple[float, ...]
    max: float
    scale: float | None = None
    half_steps: tuple[float, ...] = ()


@dataclass(frozen=True)
class Transform:
    """The BasicTransform: displacement (DistUnits) and rotation (all zero, else refused)."""

    dx: float
    dy: float
    dz: float
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0


@dataclass(frozen=True)
class Consistency:
    """How far the UserAxis rows are from D (Axis / scale), entry by entry, in units of
    the rounding both can carry (`ratio` <= 1: they agree to the printed digits)."""

    ratio: float
    entry: str
    user_value: float
    axis_value: float

    @property
    def agrees(self) -> bool:
        return self.ratio <= 1.0

    def summary(self) -> dict:
        return {"agrees": self.agrees, "largest_ratio_to_rounding": self.ratio, "entry": self.entry,
                "user_axis_value": self.user_value, "axis_derived_value": self.axis_value}


@dataclass(frozen=True)
class AtiCalibration:
    """An ATI DAQ calibration file as read. Values in the file's units; :attr:`matrix`
    in SI. `sensor_attributes` and `calibration_attributes` keep every attribute of the
    two elements (in file order) so that a file written back says what the original said."""

    serial: str
    body_style: str
    family: str
    part_number: str
    calibration_date: str
    force_units: str
    torque_units: str
    dist_units: str
    file_version: str
    num_gauges: int
    axes: tuple[AtiAxis, ...]
    user_axes: tuple[AtiAxis, ...] | None
    transform: Transform
    sensor_attributes: tuple[tuple[str, str], ...] = ()
    calibration_attributes: tuple[tuple[str, str], ...] = ()
    source: str | None = None

    @property
    def kind(self) -> str:
        return "ati"

    @property
    def row_units_si(self) -> np.ndarray:
        """SI factor of each row: force rows to N, torque rows to N m."""
        return np.array([FORCE_UNITS[self.force_units]] * 3 + [TORQUE_UNITS[self.torque_units]] * 3)

    @property
    def axis_matrix(self) -> np.ndarray:
        """D (Axis / scale) in SI (N and N m per V): the matrix a 1.0 file defines."""
        working = np.array([a.values for a in self.axes]) / np.array([a.scale for a in self.axes])[:, None]
        return displacement_matrix(self.transform, DIST_UNITS[self.dist_units]) @ (working * self.row_units_si[:, None])

    @property
    def matrix(self) -> np.ndarray:
        """The 6x6 user matrix in N and N m per gauge volt: the UserAxis rows, or for a 1.0
        file D (Axis / scale)."""
        if self.user_axes is None:
            return self.axis_matrix
        return np.array([a.values for a in self.user_axes]) * self.row_units_si[:, None]

    @property
    def max_load(self) -> np.ndarray:
        """Rated load of each axis in N and N m (the UserAxis max, else the Axis max)."""
        rows = self.user_axes if self.user_axes is not None else self.axes
        return np.array([a.max for a in rows]) * self.row_units_si

    @property
    def rounding(self) -> np.ndarray:
        """Half a unit of the last printed digit of each entry of :attr:`matrix`, in SI."""
        if self.user_axes is not None:
            return np.array([a.half_steps for a in self.user_axes]) * self.row_units_si[:, None]
        return self._axis_rounding()

    def _axis_rounding(self) -> np.ndarray:
        """The rounding of the Axis values carried into D (Axis / scale), SI."""
        half = np.array([a.half_steps for a in self.axes]) / np.array([a.scale for a in self.axes])[:, None]
        disp = np.abs(displacement_matrix(self.transform, DIST_UNITS[self.dist_units]))
        return disp @ (half * self.row_units_si[:, None])

    def consistency(self) -> Consistency | None:
        """UserAxis against D (Axis / scale), None for a 1.0 file (nothing to compare).

        An entry agrees when |UserAxis - D (Axis / scale)| is within the sum of both
        roundings (half a unit of each printed last digit, carried through the scale and
        the displacement) plus 1e-9 of the entry for the float arithmetic."""
        if self.user_axes is None:
            return None
        user, derived = self.matrix, self.axis_matrix
        allowed = self.rounding + self._axis_rounding() + 1e-9 * np.abs(user)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(allowed > 0, np.abs(user - derived) / allowed, np.where(user == derived, 0.0, np.inf))
        i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        factor = self.row_units_si[i]
        return Consistency(float(ratio[i, j]), f"{AXIS_NAMES[i]}/{GAUGES[j]}", float(user[i, j] / factor),
                           float(derived[i, j] / factor))

    def summary(self) -> dict:
        consistency = self.consistency()
        return {
            "file": self.source, "kind": "ati-cal", "serial": self.serial, "body_style": self.body_style,
            "family": self.family, "part_number": self.part_number, "calibration_date": self.calibration_date,
            "file_version": self.file_version, "num_gauges": self.num_gauges,
            "units": {"force": self.force_units, "torque": self.torque_units, "distance": self.dist_units},
            "matrix": self.matrix.tolist(), "matrix_unit": "N (rows fx, fy, fz) or N m (rows tx, ty, tz) per V",
            "matrix_source": "UserAxis" if self.user_axes is not None else "Axis / scale moved by BasicTransform",
            "max_load": self.max_load.tolist(), "max_load_unit": "N (fx, fy, fz), N m (tx, ty, tz)",
            "basic_transform": {"dx": self.transform.dx, "dy": self.transform.dy, "dz": self.transform.dz,
                                "rx": self.transform.rx, "ry": self.transform.ry, "rz": self.transform.rz,
                                "unit": self.dist_units},
            "axis_rows": [_row_summary(a) for a in self.axes],
            "user_axis_rows": None if self.user_axes is None else [_row_summary(a) for a in self.user_axes],
            "consistency": None if consistency is None else consistency.summary(),
        }


def _row_summary(axis: AtiAxis) -> dict:
    return {"name": axis.name, "values": list(axis.values), "max": axis.max, "scale": axis.scale}


def displacement_matrix(transform: Transform, dist_to_m: float = 1.0) -> np.ndarray:
    """ATI's DispMatrix for SI rows: T += d x F with d the displacement in metres
    (Tx += Dz Fy - Dy Fz, Ty += Dx Fz - Dz Fx, Tz += Dy Fx - Dx Fy)."""
    dx, dy, dz = (v * dist_to_m for v in (transform.dx, transform.dy, transform.dz))
    disp = np.eye(6)
    disp[3:, :3] = [[0.0, dz, -dy], [-dz, 0.0, dx], [dy, -dx, 0.0]]
    return disp


def calibration_matrix_si(calibration: AtiCalibration) -> np.ndarray:
    """The 6x6 matrix (N and N m per gauge volt) that a prior of a fit starts from."""
    return calibration.matrix.copy()


# --------------------------------------------------------------------------------------
# reading


class _Reader:
    """Attribute access of one file, every refusal naming the file and the element."""

    def __init__(self, path: Path):
        self.path = path

    def error(self, where: str, message: str) -> InputFileError:
        from .io import shown

        return InputFileError(f"ATI calibration file {self.path}, {shown(where)}: {message}")

    def text(self, element, name: str, where: str) -> str:
        value = element.get(name)
        if value is None:
            raise self.error(where, f"attribute {name} is missing")
        return value

    def number(self, element, name: str, where: str) -> tuple[float, float]:
        """A finite number and half a unit of its last printed digit."""
        return self._number(self.text(element, name, where), f"{where} {name}")

    def _number(self, token: str, where: str) -> tuple[float, float]:
        from .io import shown

        try:
            exact = Decimal(token.strip())
        except InvalidOperation:
            raise self.error(where, f"'{shown(token)}' is not a number") from None
        value = float(exact) if exact.is_finite() else math.inf
        if not math.isfinite(value) or exact.as_tuple().exponent > 300:
            raise self.error(where, f"'{shown(token)}' is not a finite number")
        return value, 0.5 * 10.0 ** max(exact.as_tuple().exponent, -300)

    def numbers(self, element, where: str, count: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        tokens = self.text(element, "values", where).split()
        pairs = [self._number(t, f"{where} value {k + 1}") for k, t in enumerate(tokens)]  # a non-number first
        if len(tokens) != count:
            raise self.error(where, f"values holds {len(tokens)} numbers; a file of {count} gauges has {count}")
        return tuple(p[0] for p in pairs), tuple(p[1] for p in pairs)


def _unit(reader: _Reader, element, name: str, table: dict) -> str:
    from .io import shown

    value = reader.text(element, name, "Calibration")
    if value not in table:
        raise reader.error("Calibration", f"{name} '{shown(value)}' is not a unit calib knows "
                                          f"({', '.join(table)})")
    return value


def _rows(reader: _Reader, calibration, tag: str, gauges: int, scaled: bool) -> tuple[AtiAxis, ...] | None:
    """The six rows named Fx .. Tz of one tag (Axis or UserAxis), in that order."""
    from .io import shown

    found: dict[str, AtiAxis] = {}
    for element in calibration.findall(tag):
        name = reader.text(element, "Name", tag)
        where = f"{tag} {name}"
        if name not in AXIS_NAMES:
            raise reader.error(where, f"unknown axis name '{shown(name)}' (expected {', '.join(AXIS_NAMES)})")
        if name in found:
            raise reader.error(where, "appears twice")
        values, half = reader.numbers(element, where, gauges)
        maximum = reader.number(element, "max", where)[0]
        scale = reader.number(element, "scale", where)[0] if scaled else None
        if scale is not None and not scale > 0:
            raise reader.error(where, f"scale {scale:g} is not positive")
        found[name] = AtiAxis(name, values, maximum, scale, half)
    if not found:
        return None
    missing = [n for n in AXIS_NAMES if n not in found]
    if missing:
        raise reader.error(tag, f"no {tag} row for {', '.join(missing)}; a calibration has the six rows "
                                f"{', '.join(AXIS_NAMES)}")
    return tuple(found[n] for n in AXIS_NAMES)


def _transform(reader: _Reader, calibration, dist_units: str) -> Transform:
    elements = calibration.findall("BasicTransform")
    if len(elements) != 1:
        raise reader.error("Calibration", f"{len(elements)} BasicTransform elements; a file has one")
    values = {k: reader.number(elements[0], k, "BasicTransform")[0] for k in ("Dx", "Dy", "Dz", "Rx", "Ry", "Rz")}
    rotated = [f"{k} = {values[k]:g}" for k in ("Rx", "Ry", "Rz") if values[k] != 0]
    if rotated:
        raise reader.error("BasicTransform", f"rotated ({', '.join(rotated)}): calib reads only a displacement "
                                             "(Rx = Ry = Rz = 0), since the file does not say its rotation "
                                             "convention; ask ATI for the matrix in the frame you use")
    return Transform(values["Dx"], values["Dy"], values["Dz"])


def parse_cal(text: str, path: Path) -> AtiCalibration:
    """Read the text of an ATI .cal file strictly (see the module's docstring)."""
    import defusedxml.ElementTree as ET

    reader = _Reader(Path(path))
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise reader.error("XML", f"not well-formed ({exc})") from None
    except Exception as exc:  # defusedxml's refusals: entity declarations, external entities, DTDs
        raise reader.error("XML", f"refused ({type(exc).__name__}): entity declarations and external "
                                  "references are not accepted in a calibration file") from None
    if root.tag != "FTSensor":
        raise reader.error(root.tag, "the root element is not FTSensor: not an ATI calibration file")
    version = reader.text(root, "CalFileVersion", "FTSensor")
    if version not in VERSIONS:
        raise reader.error("FTSensor", f"CalFileVersion '{version[:20]}' (calib reads {' and '.join(VERSIONS)})")
    gauges = _gauges(reader, root)
    calibrations = root.findall("Calibration")
    if len(calibrations) != 1:
        raise reader.error("FTSensor", f"{len(calibrations)} Calibration elements; a file has one")
    calibration = calibrations[0]
    units = {name: _unit(reader, calibration, name, table)
             for name, table in (("ForceUnits", FORCE_UNITS), ("TorqueUnits", TORQUE_UNITS), ("DistUnits", DIST_UNITS))}
    axes = _rows(reader, calibration, "Axis", gauges, scaled=True)
    if axes is None:
        raise reader.error("Calibration", "no Axis rows")
    user_axes = _rows(reader, calibration, "UserAxis", gauges, scaled=False)
    if user_axes is None and version == "1.1":
        raise reader.error("Calibration", "CalFileVersion 1.1 without UserAxis rows")
    return AtiCalibration(
        serial=reader.text(root, "Serial", "FTSensor"), body_style=root.get("BodyStyle", ""),
        family=root.get("Family", ""), part_number=calibration.get("PartNumber", ""),
        calibration_date=calibration.get("CalDate", ""), force_units=units["ForceUnits"],
        torque_units=units["TorqueUnits"], dist_units=units["DistUnits"], file_version=version,
        num_gauges=gauges, axes=axes, user_axes=user_axes,
        transform=_transform(reader, calibration, units["DistUnits"]),
        sensor_attributes=tuple(root.attrib.items()), calibration_attributes=tuple(calibration.attrib.items()),
        source=Path(path).name)


def _gauges(reader: _Reader, root) -> int:
    token = reader.text(root, "NumGages", "FTSensor")
    if token.strip() == "7":
        raise reader.error("FTSensor", "NumGages 7: a sensor with ATI's software temperature compensation "
                                       "(a thermistor gauge); calib reads 6-gauge files only, since it does not "
                                       "apply the thermistor terms")
    if token.strip() != "6":
        raise reader.error("FTSensor", f"NumGages '{token[:20]}': calib reads 6-gauge files")
    return 6


def read_cal(path: Path) -> AtiCalibration:
    from .io import read_small_text

    return parse_cal(read_small_text(Path(path), "ATI calibration", MAX_CAL_BYTES), Path(path))


# --------------------------------------------------------------------------------------
# comparing

AXES_LOWER = tuple(name.lower() for name in AXIS_NAMES)  # fx .. tz, calib's names of the rows
UNITS_SI = ("N", "N", "N", "N m", "N m", "N m")


def _shown(value) -> str:
    from .io import shown

    return shown(value)


def ati_differences(a: AtiCalibration, b: AtiCalibration) -> tuple[list[Difference], np.ndarray]:
    """Matrix entries that differ by more than both files' rounding (SI), maximum loads,
    the basic transform and the identity fields; and each row's largest change relative
    to A's largest entry of the row."""
    ma, mb = a.matrix, b.matrix
    allowed = a.rounding + b.rounding + 1e-9 * np.maximum(np.abs(ma), np.abs(mb))
    scale = np.abs(ma).max(axis=1)
    differences = []
    for i, j in zip(*np.nonzero(np.abs(mb - ma) > allowed)):
        change = 100.0 * float((mb[i, j] - ma[i, j]) / scale[i]) if scale[i] > 0 else None
        differences.append(Difference(f"{AXES_LOWER[i]}/{GAUGES[j]}", f"{ma[i, j]:.6g}", f"{mb[i, j]:.6g}", change,
                                      "%" if change is not None else ""))
    for i in np.flatnonzero(~np.isclose(a.max_load, b.max_load, rtol=1e-9, atol=0.0)):
        differences.append(Difference(f"maximum load {AXES_LOWER[i]}", f"{a.max_load[i]:.6g}", f"{b.max_load[i]:.6g}",
                                      float(b.max_load[i] - a.max_load[i]), UNITS_SI[i]))
    for name in ("dx", "dy", "dz"):
        va = getattr(a.transform, name) * _metres(a)
        vb = getattr(b.transform, name) * _metres(b)
        if not np.isclose(va, vb, rtol=1e-9, atol=0.0):
            differences.append(Difference(f"basic transform {name.capitalize()}", f"{va:.6g}", f"{vb:.6g}",
                                          float(vb - va), "m"))
    for name in ("serial", "body_style", "part_number", "calibration_date", "file_version"):
        va, vb = getattr(a, name), getattr(b, name)
        if va != vb:
            differences.append(Difference(name.replace("_", " "), _shown(va) or "empty", _shown(vb) or "empty"))
    with np.errstate(divide="ignore", invalid="ignore"):
        change = np.abs(mb - ma).max(axis=1)
        relative = np.where(scale > 0, change / scale, np.where(change > 0, np.inf, 0.0))
    return differences, relative


def _metres(cal: AtiCalibration) -> float:
    return DIST_UNITS[cal.dist_units]


# --------------------------------------------------------------------------------------
# writing

DECIMALS = 5  # the digits ATI prints


def with_matrix(calibration: AtiCalibration, matrix_si: np.ndarray) -> AtiCalibration:
    """The calibration with a new user matrix (N and N m per V), rounded to ATI's five
    decimals in the file's units. A 1.1 file gets new UserAxis rows and Axis rows
    recomputed as scale D^-1 (UserAxis) so that the two still agree; a 1.0 file, which has
    Axis rows only, gets those. The scales, maxima and transform are kept."""
    matrix_si = np.asarray(matrix_si, dtype=float)
    if matrix_si.shape != (6, 6) or not np.all(np.isfinite(matrix_si)):
        raise DataError("a calibration matrix for a .cal file must be 6x6 and finite")
    factors = calibration.row_units_si[:, None]
    half = (0.5 * 10.0**-DECIMALS,) * 6
    user = np.round(matrix_si / factors, DECIMALS)
    # a 1.1 file's Axis rows follow its printed UserAxis rows (so that the two agree); a 1.0
    # file's, which are all it has, follow the matrix itself (one rounding, not two)
    target = user * factors if calibration.user_axes is not None else matrix_si
    disp = displacement_matrix(calibration.transform, DIST_UNITS[calibration.dist_units])
    working = np.linalg.solve(disp, target) / factors  # file units per V, before the displacement
    scales = np.array([a.scale for a in calibration.axes])
    axis_values = np.round(working * scales[:, None], DECIMALS)
    axes = tuple(replace(a, values=tuple(map(float, axis_values[i])), half_steps=half)
                 for i, a in enumerate(calibration.axes))
    if calibration.user_axes is None:
        return replace(calibration, axes=axes)
    user_axes = tuple(replace(a, values=tuple(map(float, user[i])), half_steps=half)
                      for i, a in enumerate(calibration.user_axes))
    return replace(calibration, axes=axes, user_axes=user_axes)


def _attributes(pairs) -> str:
    return " ".join(f"{name}={quoteattr(str(value))}" for name, value in pairs)


def _values(values) -> str:
    return " " + " ".join(f"{v:9.{DECIMALS}f}" for v in values) + " "


def format_cal(calibration: AtiCalibration, note: str = "") -> str:
    """The text of a .cal file (LF line ends; ATI's files use CRLF) in ATI's layout."""
    t = calibration.transform
    lines = ['<?xml version="1.0" encoding="utf-8"?>',
             '<!-- NOTE: To parse this file for your own software, use the "UserAxis" elements -->'
             if calibration.user_axes is not None else "<!-- ATI DAQ F/T calibration file -->"]
    if note:
        lines.append(f"<!-- {note.replace('--', '- -')} -->")
    lines.append(f"<FTSensor {_attributes(calibration.sensor_attributes)}>")
    lines.append(f"\t<Calibration {_attributes(calibration.calibration_attributes)}>")
    for a in calibration.axes:
        fields = [("Name", a.name), ("values", _values(a.values)), ("max", _g(a.max)), ("scale", repr(a.scale))]
        lines.append(f"\t\t<Axis {_attributes(fields)}/>")
    transform = zip(("Dx", "Dy", "Dz", "Rx", "Ry", "Rz"), (t.dx, t.dy, t.dz, t.rx, t.ry, t.rz))
    lines.append(f"\t\t<BasicTransform {_attributes([(k, _g(v)) for k, v in transform])}/>")
    for a in calibration.user_axes or ():
        fields = [("Name", a.name), ("values", _values(a.values)), ("max", _g(a.max))]
        lines.append(f"\t\t<UserAxis {_attributes(fields)}/>")
    lines += ["\t</Calibration>", "</FTSensor>"]
    return "\n".join(lines) + "\n"


def _g(value: float) -> str:
    """A number as short as it reads back exactly (50, 6.096)."""
    return f"{int(value)}" if float(value).is_integer() and abs(value) < 1e15 else repr(float(value))


def write_cal(path: Path, calibration: AtiCalibration, matrix_si: np.ndarray, note: str = "") -> AtiCalibration:
    """Write `calibration` with a new user matrix as a .cal file (CRLF, as ATI's); returns
    what was written, as :func:`read_cal` will read it."""
    from .files import write_text

    written = with_matrix(calibration, matrix_si)
    write_text(Path(path), format_cal(written, note), newline="\r\n")
    return written


def is_cal_text(text: str) -> bool:
    """An XML document (the firmware formats are plain lines of numbers and headers)."""
    return text.lstrip().startswith("<")
