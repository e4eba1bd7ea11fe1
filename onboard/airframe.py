"""Airframe geometry and rotor constants, read from the ``[airframe]`` table of a vehicle file.

The onboard process knows the vehicle's geometry and rotor constants (thesis sec. 3.2-3.3,
eq. 3.7-3.13, 3.19) but never its mass or inertia: those it estimates (ch. 5, ch. 6). This
module therefore reads ONLY the ``[airframe]`` table of a vehicle TOML file (``[vehicle]``,
``[motors]``, ... are ignored entirely) or a file that holds only that table (with or without
the ``[airframe]`` header).

Keys of the ``[airframe]`` table::

    name          str                    vehicle name
    kn            float > 0              thrust coefficient, F_i = kn * n_i^2      [N/(rad/s)^2] (eq. 3.19)
    km            float > 0              drag-to-thrust ratio, yaw torque = +-km*F_i [m]          (eq. 3.9)
    max_speed     float > 0              largest rotor speed                        [rad/s]
    min_speed     0 <= float < max_speed smallest rotor speed while armed           [rad/s]
    rotor_inertia float >= 0, optional   rotor inertia J_r (eq. 3.4; the onboard neglects it, eq. 3.10)
    [[airframe.rotor]]                   one table per rotor, in actuator order:
        position  [x, y, z]              rotor hub in body FRD                      [m]
        spin      "cw" | "ccw"           seen from above
  or, instead of the rotor list:
    geometry      "quad_plus" | "quad_x" | "hexa_x"
    arm_length    float > 0              hub distance from the centre               [m]

Sign conventions (body FRD, z down). A rotor at r = (x, y, z) produces the force
(0, 0, -F) and the torque r x (0, 0, -F) = (-y F, x F, 0) plus its reaction (drag) torque
about body z: a rotor spinning counter-clockwise seen from above pushes the body clockwise
seen from above, which is +z in FRD (right-hand rule about the down axis), so

    ccw: +km*F about z  (spin_sign = +1)        cw: -km*F about z  (spin_sign = -1).

Shorthand geometries (rotor i is column i of the allocation, i.e. actuator output i):

* ``quad_plus`` follows the thesis, fig. 3.1 and eq. 3.13:
  L = l kn (n4^2 - n2^2), M = l kn (n1^2 - n3^2), N = km kn (-n1^2 + n2^2 - n3^2 + n4^2).
  With L_i = -y_i F_i and M_i = x_i F_i: M = l(F1 - F3) puts rotor 1 at x = +l (front) and
  rotor 3 at x = -l (rear); L = l(F4 - F2) needs -y4 = +l and -y2 = -l, so rotor 4 is at
  y = -l (left) and rotor 2 at y = +l (right). N has -km on rotors 1 and 3 (cw) and +km on
  rotors 2 and 4 (ccw). Hence: 1 (l, 0, 0) cw, 2 (0, l, 0) ccw, 3 (-l, 0, 0) cw, 4 (0, -l, 0) ccw.
* ``quad_x`` and ``hexa_x`` follow PX4's actuator order (its ``quad_x``/``hexa_x``
  geometries), so that the onboard can fly PX4 SITL airframes; a = l / sqrt(2), c = cos 30 deg:
  quad_x: 1 (a, a) ccw, 2 (-a, -a) ccw, 3 (a, -a) cw, 4 (-a, a) cw;
  hexa_x: 1 (0, l) cw, 2 (0, -l) ccw, 3 (c l, -l/2) cw, 4 (-c l, l/2) ccw,
  5 (c l, l/2) ccw, 6 (-c l, -l/2) cw.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from os import PathLike
from typing import Any, Mapping

__all__ = [
    "Airframe",
    "AirframeError",
    "GEOMETRIES",
    "geometry_rotors",
    "load_airframe",
    "loads_airframe",
    "parse_airframe",
]

SPIN_SIGN = {"ccw": 1.0, "cw": -1.0}

_KNOWN_KEYS = frozenset(
    {"name", "kn", "km", "max_speed", "min_speed", "rotor", "geometry", "arm_length", "rotor_inertia"}
)
_ROTOR_KEYS = frozenset({"position", "spin"})
_REQUIRED_KEYS = ("name", "kn", "km", "max_speed", "min_speed")


class AirframeError(ValueError):
    """The airframe description is missing, malformed or out of range."""


@dataclass(frozen=True)
class Airframe:
    """Geometry and rotor constants the onboard controller may know.

    ``rotors`` holds one ``(x, y, z, spin_sign)`` per rotor in actuator order, position in
    body FRD [m], ``spin_sign`` +1 for ccw and -1 for cw (yaw torque = spin_sign * km * F).
    """

    name: str
    kn: float
    km: float
    max_speed: float
    min_speed: float
    rotors: tuple[tuple[float, float, float, float], ...]
    rotor_inertia: float | None = None

    @property
    def n_rotors(self) -> int:
        return len(self.rotors)

    @property
    def max_rotor_thrust(self) -> float:
        """Largest thrust of one rotor, kn * max_speed^2 [N]."""
        return self.kn * self.max_speed * self.max_speed

    @property
    def min_rotor_thrust(self) -> float:
        """Smallest thrust of one rotor, kn * min_speed^2 [N]."""
        return self.kn * self.min_speed * self.min_speed


def _quad_plus(arm: float) -> list[tuple[float, float, float, float]]:
    return [
        (arm, 0.0, 0.0, -1.0),
        (0.0, arm, 0.0, 1.0),
        (-arm, 0.0, 0.0, -1.0),
        (0.0, -arm, 0.0, 1.0),
    ]


def _quad_x(arm: float) -> list[tuple[float, float, float, float]]:
    a = arm / math.sqrt(2.0)
    return [
        (a, a, 0.0, 1.0),
        (-a, -a, 0.0, 1.0),
        (a, -a, 0.0, -1.0),
        (-a, a, 0.0, -1.0),
    ]


def _hexa_x(arm: float) -> list[tuple[float, float, float, float]]:
    c = arm * math.cos(math.radians(30.0))
    h = 0.5 * arm
    return [
        (0.0, arm, 0.0, -1.0),
        (0.0, -arm, 0.0, 1.0),
        (c, -h, 0.0, -1.0),
        (-c, h, 0.0, 1.0),
        (c, h, 0.0, 1.0),
        (-c, -h, 0.0, -1.0),
    ]


GEOMETRIES = {"quad_plus": _quad_plus, "quad_x": _quad_x, "hexa_x": _hexa_x}


def geometry_rotors(geometry: str, arm_length: float) -> tuple[tuple[float, float, float, float], ...]:
    """Rotor tuples ``(x, y, z, spin_sign)`` of a shorthand geometry (see the module docstring)."""
    try:
        build = GEOMETRIES[geometry]
    except KeyError:
        raise AirframeError(
            f"airframe.geometry: unknown geometry {geometry!r} (known: {', '.join(sorted(GEOMETRIES))})"
        ) from None
    return tuple(build(float(arm_length)))


def _number(table: Mapping[str, Any], key: str, where: str) -> float:
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise AirframeError(f"{where}.{key}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise AirframeError(f"{where}.{key}: must be finite, got {value!r}")
    return value


def _parse_rotor(index: int, rotor: Any, where: str) -> tuple[float, float, float, float]:
    here = f"{where}.rotor[{index}]"
    if not isinstance(rotor, Mapping):
        raise AirframeError(f"{here}: expected a table, got {rotor!r}")
    for key in rotor:
        if key not in _ROTOR_KEYS:
            raise AirframeError(f"{here}: unknown key {key!r} (known: position, spin)")
    for key in ("position", "spin"):
        if key not in rotor:
            raise AirframeError(f"{here}: missing key {key!r}")
    position = rotor["position"]
    if not isinstance(position, (list, tuple)) or len(position) != 3:
        raise AirframeError(f"{here}.position: expected [x, y, z], got {position!r}")
    xyz = []
    for k, c in enumerate(position):
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(float(c)):
            raise AirframeError(f"{here}.position[{k}]: expected a finite number, got {c!r}")
        xyz.append(float(c))
    spin = rotor["spin"]
    if spin not in SPIN_SIGN:
        raise AirframeError(f"{here}.spin: expected \"cw\" or \"ccw\", got {spin!r}")
    return (xyz[0], xyz[1], xyz[2], SPIN_SIGN[spin])


def parse_airframe(table: Mapping[str, Any], where: str = "airframe") -> Airframe:
    """Validate one ``[airframe]`` table (a mapping as tomllib returns it) into an Airframe."""
    if not isinstance(table, Mapping):
        raise AirframeError(f"{where}: expected a table, got {type(table).__name__}")
    for key in table:
        if key not in _KNOWN_KEYS:
            raise AirframeError(f"{where}: unknown key {key!r} (known: {', '.join(sorted(_KNOWN_KEYS))})")
    for key in _REQUIRED_KEYS:
        if key not in table:
            raise AirframeError(f"{where}: missing key {key!r}")

    name = table["name"]
    if not isinstance(name, str) or not name:
        raise AirframeError(f"{where}.name: expected a non-empty string, got {name!r}")
    kn = _number(table, "kn", where)
    km = _number(table, "km", where)
    max_speed = _number(table, "max_speed", where)
    min_speed = _number(table, "min_speed", where)
    if kn <= 0.0:
        raise AirframeError(f"{where}.kn: must be > 0, got {kn!r}")
    if km <= 0.0:
        raise AirframeError(f"{where}.km: must be > 0, got {km!r}")
    if max_speed <= 0.0:
        raise AirframeError(f"{where}.max_speed: must be > 0, got {max_speed!r}")
    if min_speed < 0.0 or min_speed >= max_speed:
        raise AirframeError(f"{where}.min_speed: must be >= 0 and < max_speed ({max_speed!r}), got {min_speed!r}")

    rotor_inertia = None
    if "rotor_inertia" in table:
        rotor_inertia = _number(table, "rotor_inertia", where)
        if rotor_inertia < 0.0:
            raise AirframeError(f"{where}.rotor_inertia: must be >= 0, got {rotor_inertia!r}")

    has_list = "rotor" in table
    has_geometry = "geometry" in table or "arm_length" in table
    if has_list and has_geometry:
        raise AirframeError(f"{where}: give either the rotor list or geometry + arm_length, not both")
    if has_list:
        rotor_list = table["rotor"]
        if not isinstance(rotor_list, list) or not rotor_list:
            raise AirframeError(f"{where}.rotor: expected a non-empty list of tables ([[{where}.rotor]])")
        rotors = tuple(_parse_rotor(i, r, where) for i, r in enumerate(rotor_list))
    elif has_geometry:
        if "geometry" not in table:
            raise AirframeError(f"{where}: arm_length given without geometry")
        if "arm_length" not in table:
            raise AirframeError(f"{where}: geometry given without arm_length")
        geometry = table["geometry"]
        if not isinstance(geometry, str):
            raise AirframeError(f"{where}.geometry: expected a string, got {geometry!r}")
        arm = _number(table, "arm_length", where)
        if arm <= 0.0:
            raise AirframeError(f"{where}.arm_length: must be > 0, got {arm!r}")
        rotors = geometry_rotors(geometry, arm)
    else:
        raise AirframeError(f"{where}: missing the rotor list ([[{where}.rotor]]) or geometry + arm_length")

    return Airframe(
        name=name,
        kn=kn,
        km=km,
        max_speed=max_speed,
        min_speed=min_speed,
        rotors=rotors,
        rotor_inertia=rotor_inertia,
    )


def _select_table(document: Mapping[str, Any], where: str) -> Mapping[str, Any]:
    if "airframe" in document:
        table = document["airframe"]
        if not isinstance(table, Mapping):
            raise AirframeError(f"{where}: 'airframe' must be a table")
        return table
    if "kn" in document:
        # a file that holds only the airframe table, without the [airframe] header
        return document
    raise AirframeError(f"{where}: no [airframe] table")


def loads_airframe(text: str, where: str = "<string>") -> Airframe:
    """Parse the airframe from TOML text (a whole vehicle file or just the airframe table)."""
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"{where}: not valid TOML: {exc}") from None
    return parse_airframe(_select_table(document, where), "airframe")


def load_airframe(path: str | PathLike[str]) -> Airframe:
    """Read the ``[airframe]`` table of a vehicle TOML file; all other tables are ignored."""
    try:
        with open(path, "rb") as handle:
            document = tomllib.load(handle)
    except OSError as exc:
        raise AirframeError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"{path}: not valid TOML: {exc}") from None
    try:
        return parse_airframe(_select_table(document, str(path)), "airframe")
    except AirframeError as exc:
        raise AirframeError(f"{path}: {exc}") from None
