"""The ARC parameter table: one declarative tuple for the onboard server, the GCS and the docs.

Each :class:`ParamDef` carries name (MAVLink's 16-character limit), type, default,
range, unit and a one-line description; :func:`validate` is the single rule for
accepting a value, used by the parameter server, the GCS editor and file loading.

Values travel as MAVLink PARAM_VALUE floats: REAL32 values are compared and stored
as the float32 they travel as; INT32 values are C-cast to float (ArduPilot's
convention, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), exact for |v| < 2**24.
Equation numbers are the thesis's (T. Hinzmann, "Adaptive Rate Control for
Multirotor UAVs", 2014).
"""
from __future__ import annotations

import math
import numbers
import re
import struct
from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "PARAMS",
    "ParamDef",
    "ParamErrorCode",
    "by_name",
    "coerce",
    "defaults",
    "float32",
    "index_of",
    "validate",
]

PARAM_ID_LEN = 16
_NAME = re.compile(r"^[A-Z][A-Z0-9_]*$")
_F32 = struct.Struct("<f")
MAV_PARAM_TYPE = {"INT32": 6, "REAL32": 9}  # MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32


class ParamErrorCode(IntEnum):
    """Why a value was refused; the values are MAVLink's MAV_PARAM_ERROR."""

    NO_ERROR = 0
    DOES_NOT_EXIST = 1
    VALUE_OUT_OF_RANGE = 2
    PERMISSION_DENIED = 3
    COMPONENT_NOT_FOUND = 4
    READ_ONLY = 5


def float32(x: float) -> float:
    """``x`` rounded to the nearest float32 (+-inf beyond float32's range)."""
    try:
        return _F32.unpack(_F32.pack(x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


@dataclass(frozen=True)
class ParamDef:
    """One parameter. ``choices`` lists (value, label) when only some integers in range are valid."""

    name: str
    type: str  # "REAL32" | "INT32"
    default: float
    min: float
    max: float
    unit: str
    description: str
    read_only: bool = False
    choices: tuple[tuple[int, str], ...] = ()

    def __post_init__(self) -> None:
        if not (len(self.name) <= PARAM_ID_LEN and _NAME.match(self.name)):
            raise ValueError(f"parameter name {self.name!r}: 1..16 characters of A-Z, 0-9, _ starting with a letter")
        if self.type not in MAV_PARAM_TYPE:
            raise ValueError(f"{self.name}: type must be REAL32 or INT32, not {self.type!r}")
        if not self.min <= self.default <= self.max:
            raise ValueError(f"{self.name}: default {self.default} outside [{self.min}, {self.max}]")
        if self.type == "INT32" and not all(float(v).is_integer() for v in (self.default, self.min, self.max)):
            raise ValueError(f"{self.name}: INT32 default and bounds must be integers")
        if self.choices and self.default not in self.allowed:
            raise ValueError(f"{self.name}: default {self.default} is not one of the choices")

    @property
    def mav_type(self) -> int:
        """MAV_PARAM_TYPE of the parameter."""
        return MAV_PARAM_TYPE[self.type]

    @property
    def allowed(self) -> tuple[int, ...]:
        """The values of ``choices`` (empty: every value in range)."""
        return tuple(v for v, _ in self.choices)


def _real(name, default, lo, hi, unit, description, **kw) -> ParamDef:
    return ParamDef(name, "REAL32", default, lo, hi, unit, description, **kw)


def _int(name, default, lo, hi, description, choices=(), **kw) -> ParamDef:
    return ParamDef(name, "INT32", default, lo, hi, "", description, choices=choices, **kw)


PARAMS: tuple[ParamDef, ...] = (
    # Adaptive rate controller
    _real("ARC_K", -1.0, -1.0, 100.0, "Nm/(rad/s)", "Controller gain K of the MRAC control law (eq. 5.21); < 0 (default -1): per axis ARC_K_TIME times the airframe's torque authority on that axis (docs/adaptation.md sec. 7)"),
    _real("ARC_K_TIME", 0.7, 0.01, 10.0, "s", "Automatic K (ARC_K < 0): K_i = ARC_K_TIME x the torque authority on axis i at half the maximum thrust, so a rate error of 1/ARC_K_TIME rad/s asks for the whole authority"),
    _real("ARC_GAMMA", 1.0, 0.0, 1000.0, "", "Adaptation gain Gamma of the adaptation law (eq. 5.20)"),
    _real("ARC_NORM", 0.25, 0.0, 1.0, "", "Normalised adaptation: fraction of the adaptation loop's stability limit (K over the motor lag) the law may use whatever Gamma; 0 the thesis's plain law"),
    _int("ARC_CTRL", 1, 0, 2, "Rate controller", choices=((0, "P baseline"), (1, "MRAC"), (2, "composite"))),
    _real("ARC_THR_MIN", 0.5, 0.0, 1000.0, "N", "Adaptation thrust gate: no adaptation below this total thrust (sec. 5.4)"),
    _real("ARC_REF_TAU", 0.1, 0.005, 5.0, "s", "Time constant of the first-order rate reference model"),
    _real("ARC_MOT_TAU", -1.0, -1.0, 1.0, "s", "Motor time constant the law's actuator model assumes (sec. 5.3.2); < 0 (default -1): learnt in flight (ESC speeds, else the rate response), 0.05 s until identified; 0: no actuator model"),
    _int("ARC_PARAMS", 3, 3, 6, "Adapted inertia parameters", choices=((3, "diagonal"), (6, "full tensor"))),
    _int("ARC_EST", 1, 0, 1, "Estimator of the diagonal inertia, damping and bias the MRAC law uses: the law's own gradient (eq. 5.20), or least squares on the rate response once an axis is identified (docs/adaptation.md sec. 8; MRAC with the diagonal model only)",
         choices=((0, "gradient (eq. 5.20)"), (1, "least squares on the rate response"))),
    _int("ARC_DAMP", 1, 0, 1, "Rotational model: also learn the per-axis rate damping D (Nm s/rad) and torque bias b (Nm) of tau = J w' + w x J w + D w + b",
         choices=((0, "off (eq. 5.1)"), (1, "damping and bias"))),
    _int("ARC_MOD", 0, 0, 4, "Adaptation law modification",
         choices=((0, "none"), (1, "dead-zone"), (2, "sigma"), (3, "e-modification"), (4, "projection"))),
    _real("ARC_DZ", 0.05, 0.0, 10.0, "rad/s", "Dead-zone width on the rate tracking error"),
    _real("ARC_SIGMA", 0.0, 0.0, 100.0, "", "Leakage gain of the sigma and e-modifications"),
    _int("ARC_MON", 2, 0, 2, "Drift and bursting monitor",
         choices=((0, "off"), (1, "warn"), (2, "freeze and restore"))),
    _real("ARC_GAMMA_RLS", 20.0, 0.0, 1000.0, "1/s", "Composite adaptation: pull towards the online estimate (eq. 5.73)"),
    _int("ARC_KF_LAG", 0, 0, 50, "Composite adaptation: angular-acceleration filter lag in samples (0 causal; N fixed-lag smoother)"),
    _int("ARC_CAL_AXES", 7, 1, 7, "Calibration manoeuvre: axes to excite (bit 0 roll, 1 pitch, 2 yaw)"),
    _int("ARC_CAL_SHAPE", 0, 0, 2, "Calibration manoeuvre shape",
         choices=((0, "sine doublets"), (1, "square pulses"), (2, "multisine, all axes (test stand)"))),
    _int("ARC_CAL_LOOP", 0, 0, 1, "Repeat the calibration manoeuvre until stopped", choices=((0, "once"), (1, "repeat"))),
    _real("ARC_J_MIN", 1e-5, 0.0, 100.0, "kg.m^2", "Projection lower bound on each principal inertia"),
    _real("ARC_J_MAX", 1.0, 0.0, 100.0, "kg.m^2", "Projection upper bound on each principal inertia"),
    _real("ARC_JXX_INIT", 0.0, 0.0, 100.0, "kg.m^2", "Initial estimate of Jxx"),
    _real("ARC_JYY_INIT", 0.0, 0.0, 100.0, "kg.m^2", "Initial estimate of Jyy"),
    _real("ARC_JZZ_INIT", 0.0, 0.0, 100.0, "kg.m^2", "Initial estimate of Jzz"),
    # Baseline and high-level controllers
    _real("ARC_P_RATE", 0.05, 0.0, 10.0, "Nm/(rad/s)", "Gain of the P baseline rate controller"),
    _real("ARC_ATT_P", 6.0, 0.0, 50.0, "1/s", "Attitude P gain (attitude error to rate setpoint)"),
    _real("ARC_ALT_P", 1.5, 0.0, 20.0, "1/s", "Altitude P gain (altitude error to climb-rate setpoint)"),
    _real("ARC_VZ_P", 3.0, 0.0, 50.0, "1/s", "Climb-rate P gain (climb-rate error to vertical acceleration)"),
    _real("ARC_VZ_I", 0.5, 0.0, 20.0, "1/s^2", "Climb-rate integral gain (absorbs a wrong mass feed-forward)"),
    # Mass estimator (thesis ch. 6)
    _real("MASS_LAMBDA", 0.998, 0.9, 1.0, "", "Forgetting factor of the mass RLS, per sample (0.998: 0.5 s memory at 1 kHz)"),
    _real("MASS_R", 1e-3, 1e-9, 1e6, "", "Measurement noise variance of the mass RLS"),
    _real("MASS_P0", 1.0, 1e-9, 1e6, "", "Initial covariance of the mass RLS"),
    _int("MASS_MODE", 0, 0, 1, "Mass estimator model", choices=((0, "general"), (1, "hover"))),
    _real("MASS_INIT", 1.0, 0.01, 100.0, "kg", "Initial (and fallback) vehicle mass"),
    _real("MASS_KN", 0.0, 0.0, 1.0, "N/(rad/s)^2", "Thrust constant the mass estimator uses; 0: the airframe's (thesis sec. 6.3 case II)"),
    _real("ARC_KN", 0.0, 0.0, 1.0, "N/(rad/s)^2", "Thrust constant override for allocation and mass (from kn calibration); 0: the airframe file's"),
    # Failsafe and identity
    _real("ARC_FS_LAND_S", 5.0, 0.0, 600.0, "s", "Land after the vehicle link has been lost this long"),
    _int("SYSID_THISMAV", 1, 1, 255, "MAVLink system id of this vehicle"),
)

_INDEX = {p.name: i for i, p in enumerate(PARAMS)}
if len(_INDEX) != len(PARAMS):
    raise ValueError("duplicate parameter names in PARAMS")


def index_of(name: str, table: tuple[ParamDef, ...] = PARAMS) -> int:
    """Position of ``name`` in ``table`` (its PARAM_VALUE ``param_index``); KeyError if unknown."""
    if table is PARAMS:
        return _INDEX[name]
    for i, p in enumerate(table):
        if p.name == name:
            return i
    raise KeyError(name)


def by_name(name: str, table: tuple[ParamDef, ...] = PARAMS) -> ParamDef:
    """The definition of ``name`` in ``table``; KeyError if unknown."""
    return table[index_of(name, table)]


def defaults(table: tuple[ParamDef, ...] = PARAMS) -> dict[str, float | int]:
    """``{name: default}``, with each default in its stored form (see :func:`coerce`)."""
    return {p.name: coerce(p, p.default) for p in table}


def coerce(defn: ParamDef, value: float) -> float | int:
    """The stored form of an accepted value: ``int`` for INT32, the float32 it travels as for REAL32."""
    return int(value) if defn.type == "INT32" else float32(value)


def validate(
    name: str, value, table: tuple[ParamDef, ...] = PARAMS
) -> tuple[bool, ParamErrorCode, str]:
    """Whether ``name`` may be set to ``value``: ``(ok, reason code, human-readable reason)``.

    Refused: unknown names, read-only parameters, non-numbers, NaN and +-inf,
    non-integers for INT32, values outside [min, max] (REAL32 compared as float32)
    and values not among ``choices``.
    """
    try:
        defn = by_name(name, table)
    except (KeyError, TypeError):
        return False, ParamErrorCode.DOES_NOT_EXIST, f"no parameter named {name!r}"
    if defn.read_only:
        return False, ParamErrorCode.READ_ONLY, f"{name} is read-only"
    if not isinstance(value, numbers.Real):
        return False, ParamErrorCode.VALUE_OUT_OF_RANGE, f"{name}: {value!r} is not a number"
    value = float(value)
    if not math.isfinite(value):
        return False, ParamErrorCode.VALUE_OUT_OF_RANGE, f"{name}: {value} is not a finite number"
    if defn.type == "INT32":
        if not value.is_integer():
            return False, ParamErrorCode.VALUE_OUT_OF_RANGE, f"{name} is an integer, not {value:g}"
        lo, hi, v = defn.min, defn.max, value
    else:
        lo, hi, v = float32(defn.min), float32(defn.max), float32(value)
    if not lo <= v <= hi:
        return False, ParamErrorCode.VALUE_OUT_OF_RANGE, f"{name}: {value:g} outside [{defn.min:g}, {defn.max:g}] {defn.unit}".rstrip()
    if defn.choices and int(value) not in defn.allowed:
        labels = ", ".join(f"{v} {label}" for v, label in defn.choices)
        return False, ParamErrorCode.VALUE_OUT_OF_RANGE, f"{name}: {int(value)} is not one of {labels}"
    return True, ParamErrorCode.NO_ERROR, ""


def markdown_table(table: tuple[ParamDef, ...] = PARAMS) -> str:
    """The parameter list as the README shows it (tests/test_readme.py keeps the two equal)."""
    rows = ["| name | type | default | range | unit | description |", "|---|---|---|---|---|---|"]
    for p in table:
        choices = "; ".join(f"{v} {label}" for v, label in p.choices)
        description = p.description + (f" ({choices})" if choices else "")
        rows.append(f"| `{p.name}` | {p.type} | {p.default:g} | {p.min:g} .. {p.max:g} | {p.unit} | {description} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    print(markdown_table(), end="")
