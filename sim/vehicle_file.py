"""Vehicle files: TOML descriptions of the true vehicle (mass, inertia, motors, sensors, battery,
airframe, payload events), validated strictly.

The keys are a contract (tests and users write them). Required keys are marked *; everything else
has the default shown. Units SI, body frame FRD (x forward, y right, z down), world NED.

    [vehicle]
    name*            str
    mass*            kg, > 0                       mass of the empty vehicle
    inertia*         [Jxx, Jyy, Jzz] kg m^2, each > 0, triangle inequality (Jxx + Jyy >= Jzz, ...)
    products         [Jyz, Jxz, Jxy] kg m^2, default [0, 0, 0]: the off-diagonal ENTRIES of the
                     tensor J = [[Jxx, Jxy, Jxz], [Jxy, Jyy, Jyz], [Jxz, Jyz, Jzz]] (thesis eq. 5.2,
                     order of eq. 5.3), not negated products; J must be positive definite and its
                     principal moments must satisfy the triangle inequality
    com              [3] m body FRD, each within +-1 m, default [0, 0, 0]: the centre of mass
                     relative to the reference point the rotor (and payload) positions are given
                     in; `inertia` is about the CoM. The rotors' torques are taken about the CoM
                     (the onboard, which reads only [airframe], sees the rotors displaced); the
                     rotors must be able to hover the vehicle level (no negative thrust)

    [motors]         (sec. 3.4: n_dot = (gain n_cmd - n) / time_constant)
    time_constant*   s, 0 < T <= 10
    gain*            -, 0 < K <= 2
    dead_time        s, 0 .. 1, transport delay of the command before the lag   default 0
    time_constants   [one per rotor] s, each 0 < T <= 10: per-motor T (replaces time_constant)
    gains            [one per rotor], each 0 < K <= 2: per-motor K (replaces gain)
    time_constant_spread  -, 0 .. 0.9: T_i = T (1 + s u_i), u_i uniform in [-1, 1]   default 0
    gain_spread      -, 0 .. 0.9: K_i = K (1 + s u_i), likewise                      default 0
    spread_seed      int >= 0, seed of the u_i (random.Random(seed): all T draws, then all K)  default 0
    (a per-motor list and the spread of the same quantity are exclusive)

    [sensors]        (optional table)
    gyro_noise       rad/s, >= 0, 1-sigma white noise per sample         default 0
    gyro_bias        [3] rad/s, |b| <= 10, constant                       default [0, 0, 0]
    gyro_quantization rad/s, >= 0, quantisation step (0 = off)            default 0
    accel_noise      m/s^2, >= 0, 1-sigma per sample                      default 0
    accel_bias       [3] m/s^2, |b| <= 100                                default [0, 0, 0]
    mag_noise        gauss, >= 0, 1-sigma per sample                      default 0
    mag_field        [3] gauss NED, |B| <= 10, earth field                default Zurich (0.216, 0.008, 0.424)
    baro_noise       m, >= 0, 1-sigma of pressure altitude per sample     default 0
    home_altitude    m AMSL of z = 0, -500 .. 10000                       default 0
    esc_rate_hz      Hz, 0 .. 4000, ESC_STATUS rate (0 = no ESC telemetry)  default 250
    gyro_lowpass_hz  Hz, >= 0, first-order low-pass of the gyro before the noise (0 = off)  default 0
    gyro_delay       s, 0 .. 0.1, gyro delay, rounded to whole physics steps            default 0

    [battery]        (optional table; see sim/battery.py)
    cells            int, 1 .. 24, LiPo cells in series                   default 3
    capacity_mah     mAh, > 0                                             default 2100
    internal_resistance  ohm (whole pack), >= 0                           default 0.045
    power_coefficient    W/N^1.5, >= 0: P = k sum_i T_i^1.5 + idle_power  default 15
    idle_power       W, >= 0 (avionics)                                   default 1
    initial_charge   -, 0 < soc <= 1                                      default 1

    [airframe]       (the onboard reads this table too, onboard/airframe.py: keep them compatible)
    name*            str
    kn*              N/(rad/s)^2, > 0: thrust of one rotor T = kn n^2
    km*              m, > 0: reaction torque = km * thrust
    max_speed*       rad/s, > min_speed: HIL_ACTUATOR_CONTROLS controls[i] = n_cmd,i / max_speed
    min_speed*       rad/s, >= 0, the command is clamped to [min_speed, max_speed]
    rotor_inertia    kg m^2, >= 0, Jr of eq. 3.4 (used with Vehicle(propeller_gyro=True)) default 0
    geometry         "quad_plus" | "quad_x" | "hexa_x"  (with arm_length; instead of rotor tables)
    arm_length       m, > 0, centre to rotor
    [[airframe.rotor]]   one table per rotor, in actuator output order (error keys count from 0:
                         airframe.rotor[0] is the first table)
    position*        [3] m body FRD, relative to the reference point (the empty vehicle's CoM)
    spin*            "cw" | "ccw" seen from above; a ccw rotor's reaction torque on the body is
                     +km*thrust about body z (down)
    Exactly one of `geometry` (+ `arm_length`) or the rotor tables must be given; the rotors must
    control roll, pitch, yaw and thrust independently (allocation matrix of rank 4).

    [aero]           (optional table; the model, its sources and the defaults: sim/aero.py)
    enabled          bool, default true (false: the table is validated, nothing acts)
    rotor_radius     m, > 0                  default from kn (C_T = 0.015), capped by the hub spacing
    air_density      kg/m^3, 0 < rho <= 5    default 1.225
    solidity, lift_slope, profile_drag   blade figures for the defaults: 0.1, 5.7 /rad, 0.02
    rotor_drag       N/((rad/s)(m/s)), >= 0  in-plane force -c_d n v_perp at each hub (BET default)
    inflow_thrust    N/((rad/s)(m/s)), >= 0  dT = c_a n v_axial (momentum/BET default)
    flapping         -, >= 0, disc tilt per advance ratio a1/mu (adds flapping kn/R to c_d)  default 0
    body_drag_linear     [3] N/(m/s), >= 0, per body axis                  default [0, 0, 0]
    body_drag_quadratic  [3] N/(m/s)^2, >= 0, per body axis                default from the span
    wind             [3] m/s NED, each within +-50, constant               default [0, 0, 0]

    [[payload]]      (optional, any number; applied in time order, cf. thesis fig. 7.2/7.3)
    time*            s, >= 0, simulation time of the event
    action*          "pickup" | "drop"
    mass*            kg, > 0, mass picked up or dropped
    inertia          [3] kg m^2, >= 0, the payload's own (Jxx, Jyy, Jzz) about its CoM  default [0, 0, 0]
    offset           [3] m body FRD, the payload's CoM relative to the reference point  default [0, 0, 0]
    A drop removes exactly what the same (mass, inertia, offset) added; the vehicle must stay
    physical (mass > 0, valid inertia) after every event.

A file with an unknown key (at any level), a value of the wrong type, a value outside its range or a
missing required value is refused with VehicleFileError naming the key, e.g.
"vehicle.mass: must be > 0 kg, got -1".
"""
from __future__ import annotations

import atexit
import math
import random
import shutil
import tempfile
import tomllib
from dataclasses import replace
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

import numpy as np

from sim import aero as _aero
from sim.airframe import GEOMETRIES, SPINS, Rotor, allocation_matrix, build_geometry
from sim.rigid_body import inertia_problem, inertia_tensor
# The configuration dataclasses and the reader live apart; their names are this module's API too.
from sim.vehicle_config import (AeroConfig, AirframeConfig, BatteryConfig, MassComposition,
                                MassProperties, MotorConfig, PayloadEvent, SensorConfig,
                                VehicleConfig)
from sim.vehicle_table import VehicleFileError, _Table

__all__ = ["VEHICLES", "VehicleFileError", "MotorConfig", "SensorConfig", "BatteryConfig",
           "AirframeConfig", "AeroConfig", "PayloadEvent", "MassProperties", "VehicleConfig",
           "MassComposition", "vehicle_from_dict", "load_vehicle_text", "load_vehicle",
           "shipped_vehicles", "shipped_vehicle", "resolve_vehicle"]

# The shipped vehicle files are package data of sim (pyproject's [tool.setuptools.package-data]),
# found through importlib.resources so that they load from an installed wheel as from a checkout.
VEHICLES: Traversable = resources.files("sim") / "vehicles"


# ----------------------------------------------------------------------------------------------
# Parsing
# ----------------------------------------------------------------------------------------------

def _parse_vehicle(t: _Table):
    v = t.table("vehicle", required=True)
    name = v.string("name")
    mass = v.number("mass", "kg", gt=0.0)
    inertia = v.vector("inertia", 3, "kg m^2", gt=0.0)
    products = v.vector("products", 3, "kg m^2", default=(0.0, 0.0, 0.0))
    com = v.vector("com", 3, "m", default=(0.0, 0.0, 0.0), max_abs=1.0)
    v.done()
    diag_problem = inertia_problem(inertia_tensor(inertia))
    if diag_problem:
        raise v.err("inertia", diag_problem)
    problem = inertia_problem(inertia_tensor(inertia, products))
    if problem:
        raise v.err("products", f"with these products the inertia tensor is not physical: {problem}")
    return name, mass, inertia, products, com


def _parse_motors(t: _Table) -> MotorConfig:
    m = t.table("motors", required=True)
    cfg = MotorConfig(time_constant=m.number("time_constant", "s", gt=0.0, le=10.0),
                      gain=m.number("gain", "", gt=0.0, le=2.0),
                      dead_time=m.number("dead_time", "s", default=0.0, ge=0.0, le=1.0),
                      time_constants=m.numbers("time_constants", "s", default=None, gt=0.0, le=10.0),
                      gains=m.numbers("gains", "", default=None, gt=0.0, le=2.0),
                      time_constant_spread=m.number("time_constant_spread", "", default=0.0, ge=0.0, le=0.9),
                      gain_spread=m.number("gain_spread", "", default=0.0, ge=0.0, le=0.9),
                      spread_seed=m.integer("spread_seed", "", default=0, ge=0))
    m.done()
    for lst, spread in (("time_constants", "time_constant_spread"), ("gains", "gain_spread")):
        if getattr(cfg, lst) is not None and getattr(cfg, spread) > 0.0:
            raise m.err(spread, f"give either motors.{lst} or motors.{spread}, not both")
    return cfg


def _resolve_motors(t: _Table, cfg: MotorConfig, n_rotors: int) -> MotorConfig:
    """Check the per-motor lists' length and draw the spread into per-motor lists."""
    m = _Table({}, "motors", t.source)
    for lst in ("time_constants", "gains"):
        values = getattr(cfg, lst)
        if values is not None and len(values) != n_rotors:
            raise m.err(lst, f"must have one value per rotor ({n_rotors}), got {len(values)}")
    if cfg.time_constant_spread > 0.0 or cfg.gain_spread > 0.0:
        rng = random.Random(cfg.spread_seed)
        u_t = [rng.uniform(-1.0, 1.0) for _ in range(n_rotors)]
        u_k = [rng.uniform(-1.0, 1.0) for _ in range(n_rotors)]
        if cfg.time_constant_spread > 0.0:
            cfg = replace(cfg, time_constants=tuple(
                cfg.time_constant * (1.0 + cfg.time_constant_spread * u) for u in u_t))
        if cfg.gain_spread > 0.0:
            gains = tuple(cfg.gain * (1.0 + cfg.gain_spread * u) for u in u_k)
            if max(gains) > 2.0:
                raise m.err("gain_spread", f"gives a motor gain of {max(gains):g} (must stay <= 2)")
            cfg = replace(cfg, gains=gains)
    return cfg


def _parse_sensors(t: _Table) -> SensorConfig:
    s = t.table("sensors")
    d = SensorConfig()
    cfg = SensorConfig(
        gyro_noise=s.number("gyro_noise", "rad/s", default=d.gyro_noise, ge=0.0),
        gyro_bias=s.vector("gyro_bias", 3, "rad/s", default=d.gyro_bias, max_abs=10.0),
        gyro_quantization=s.number("gyro_quantization", "rad/s", default=d.gyro_quantization, ge=0.0),
        accel_noise=s.number("accel_noise", "m/s^2", default=d.accel_noise, ge=0.0),
        accel_bias=s.vector("accel_bias", 3, "m/s^2", default=d.accel_bias, max_abs=100.0),
        mag_noise=s.number("mag_noise", "gauss", default=d.mag_noise, ge=0.0),
        mag_field=s.vector("mag_field", 3, "gauss", default=d.mag_field, max_abs=10.0),
        baro_noise=s.number("baro_noise", "m", default=d.baro_noise, ge=0.0),
        home_altitude=s.number("home_altitude", "m", default=d.home_altitude, ge=-500.0, le=10000.0),
        esc_rate_hz=s.number("esc_rate_hz", "Hz", default=d.esc_rate_hz, ge=0.0, le=4000.0),
        gyro_lowpass_hz=s.number("gyro_lowpass_hz", "Hz", default=d.gyro_lowpass_hz, ge=0.0),
        gyro_delay=s.number("gyro_delay", "s", default=d.gyro_delay, ge=0.0, le=0.1),
    )
    s.done()
    return cfg


def _parse_battery(t: _Table) -> BatteryConfig:
    b = t.table("battery")
    d = BatteryConfig()
    cfg = BatteryConfig(
        cells=b.integer("cells", "cells", default=d.cells, ge=1, le=24),
        capacity_mah=b.number("capacity_mah", "mAh", default=d.capacity_mah, gt=0.0),
        internal_resistance=b.number("internal_resistance", "ohm", default=d.internal_resistance,
                                     ge=0.0),
        power_coefficient=b.number("power_coefficient", "W/N^1.5", default=d.power_coefficient,
                                   ge=0.0),
        idle_power=b.number("idle_power", "W", default=d.idle_power, ge=0.0),
        initial_charge=b.number("initial_charge", "", default=d.initial_charge, gt=0.0, le=1.0),
    )
    b.done()
    return cfg


def _parse_airframe(t: _Table) -> AirframeConfig:
    a = t.table("airframe", required=True)
    kn = a.number("kn", "N/(rad/s)^2", gt=0.0)
    km = a.number("km", "m", gt=0.0)
    max_speed = a.number("max_speed", "rad/s", gt=0.0)
    min_speed = a.number("min_speed", "rad/s", ge=0.0)
    if not max_speed > min_speed:
        raise a.err("max_speed", f"must be > airframe.min_speed ({min_speed:g} rad/s), got {max_speed!r}")
    rotor_inertia = a.number("rotor_inertia", "kg m^2", default=0.0, ge=0.0)
    geometry = a.string("geometry", default=None, choices=tuple(GEOMETRIES))
    arm_length = a.number("arm_length", "m", default=None, gt=0.0)
    rotor_tables = a.tables("rotor")
    name = a.string("name")
    rotors = []
    for rt in rotor_tables:
        pos = rt.vector("position", 3, "m")
        spin = rt.string("spin", choices=SPINS)
        rt.done()
        rotors.append(Rotor(pos, spin))
    a.done()
    if geometry is not None and rotor_tables:
        raise a.err("geometry", "give either geometry (+ arm_length) or [[airframe.rotor]] tables, not both")
    if geometry is not None:
        if arm_length is None:
            raise a.err("arm_length", f"missing (required with geometry = \"{geometry}\": a number in m)")
        rotors = list(build_geometry(geometry, arm_length))
    elif arm_length is not None:
        raise a.err("arm_length", "only meaningful with airframe.geometry")
    if not rotors:
        raise a.err("rotor", "missing: give [[airframe.rotor]] tables or airframe.geometry + arm_length")
    rank = int(np.linalg.matrix_rank(allocation_matrix(rotors, 1.0, 1.0)))
    if rank < 4:
        raise a.err("rotor", f"the rotors cannot control roll, pitch, yaw and thrust independently "
                             f"(allocation matrix rank {rank} < 4)")
    return AirframeConfig(name=name, kn=kn, km=km, max_speed=max_speed, rotors=tuple(rotors),
                          min_speed=min_speed, rotor_inertia=rotor_inertia, geometry=geometry,
                          arm_length=arm_length)


def _parse_aero(t: _Table, airframe: AirframeConfig) -> AeroConfig | None:
    if not t.has("aero"):
        t.seen.add("aero")
        return None
    a = t.table("aero")
    enabled = a.boolean("enabled", default=True)
    rho = a.number("air_density", "kg/m^3", default=_aero.AIR_DENSITY, gt=0.0, le=5.0)
    hubs = [r.position for r in airframe.rotors]
    spacing = min(math.dist(p, q) for i, p in enumerate(hubs) for q in hubs[i + 1:])
    radius = a.number("rotor_radius", "m", default=None, gt=0.0, le=5.0)
    if radius is None:
        radius = _aero.default_radius(airframe.kn, airframe.max_speed, spacing, rho)
    blade = dict(solidity=a.number("solidity", "", default=_aero.SOLIDITY, gt=0.0, le=1.0),
                 lift_slope=a.number("lift_slope", "1/rad", default=_aero.LIFT_SLOPE, gt=0.0, le=10.0),
                 profile_drag=a.number("profile_drag", "", default=_aero.PROFILE_DRAG, ge=0.0, le=1.0))
    span = 2.0 * (max(math.hypot(p[0], p[1]) for p in hubs) + radius)
    d = _aero.default_coefficients(radius, airframe.kn, airframe.max_speed, span=span, air_density=rho, **blade)
    cfg = AeroConfig(
        enabled=enabled, rotor_radius=radius, air_density=rho,
        rotor_drag=a.number("rotor_drag", "N/((rad/s)(m/s))", default=d["rotor_drag"], ge=0.0),
        inflow_thrust=a.number("inflow_thrust", "N/((rad/s)(m/s))", default=d["inflow_thrust"], ge=0.0),
        flapping=a.number("flapping", "", default=0.0, ge=0.0, le=10.0),
        body_drag_linear=a.vector("body_drag_linear", 3, "N/(m/s)", default=d["body_drag_linear"], ge=0.0),
        body_drag_quadratic=a.vector("body_drag_quadratic", 3, "N/(m/s)^2", default=d["body_drag_quadratic"],
                                     ge=0.0),
        wind=a.vector("wind", 3, "m/s", default=(0.0, 0.0, 0.0), max_abs=50.0))
    a.done()
    return cfg


def _check_com(t: _Table, com, mass, airframe: AirframeConfig) -> None:
    """The rotors must hold the vehicle level with the CoM where it is (minimum-norm hover n^2 >= 0)."""
    if not any(com):
        return
    a = allocation_matrix(airframe.rotors, airframe.kn, airframe.km, com)
    n2, *_ = np.linalg.lstsq(a, np.array([0.0, 0.0, 0.0, mass * 9.80665]), rcond=None)
    if float(n2.min()) < 0.0:
        k = int(n2.argmin())
        raise VehicleFileError("vehicle.com", f"the rotors cannot hold the vehicle level with the centre of "
                                              f"mass at {list(com)!r} m (rotor {k} would need negative thrust)",
                               t.source)


def _parse_payload(t: _Table, mass, inertia, products, com=(0.0, 0.0, 0.0)) -> tuple[PayloadEvent, ...]:
    events = []
    for pt in t.tables("payload"):
        ev = PayloadEvent(time=pt.number("time", "s", ge=0.0),
                          action=pt.string("action", choices=("pickup", "drop")),
                          mass=pt.number("mass", "kg", gt=0.0),
                          inertia=pt.vector("inertia", 3, "kg m^2", default=(0.0, 0.0, 0.0), ge=0.0),
                          offset=pt.vector("offset", 3, "m", default=(0.0, 0.0, 0.0)))
        pt.done()
        if any(ev.inertia):
            problem = inertia_problem(inertia_tensor(ev.inertia)) if min(ev.inertia) > 0 else None
            if problem:
                raise pt.err("inertia", problem)
        events.append((ev, pt))
    events.sort(key=lambda e: e[0].time)
    comp = MassComposition(mass, inertia_tensor(inertia, products), com)
    for ev, pt in events:
        comp.apply(ev)
        props = comp.properties()
        if not props.mass > 0.0:
            raise pt.err("mass", f"after this {ev.action} at t = {ev.time:g} s the vehicle's mass "
                                 f"would be {props.mass:g} kg (must stay > 0)")
        problem = inertia_problem(props.inertia, rel_tol=1e-6)
        if problem:
            raise pt.err("inertia", f"after this {ev.action} at t = {ev.time:g} s the vehicle's "
                                    f"inertia would not be physical: {problem}")
    return tuple(e for e, _ in events)


def vehicle_from_dict(data: dict, source: str = "") -> VehicleConfig:
    """Validate a parsed TOML document (a dict) into a VehicleConfig; raises VehicleFileError."""
    if not isinstance(data, dict):
        raise VehicleFileError("", "a vehicle description must be a table", source)
    top = _Table(data, "", source)
    name, mass, inertia, products, com = _parse_vehicle(top)
    motors = _parse_motors(top)
    sensors = _parse_sensors(top)
    battery = _parse_battery(top)
    airframe = _parse_airframe(top)
    motors = _resolve_motors(top, motors, len(airframe.rotors))
    _check_com(top, com, mass, airframe)
    aero = _parse_aero(top, airframe)
    payload = _parse_payload(top, mass, inertia, products, com)
    top.done()
    return VehicleConfig(name=name, mass=mass, inertia=inertia, products=products, motors=motors,
                         airframe=airframe, sensors=sensors, battery=battery, payload=payload,
                         source=source, com=com, aero=aero)


def load_vehicle_text(text: str, source: str = "<text>") -> VehicleConfig:
    """Parse and validate a vehicle description given as TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise VehicleFileError("", f"TOML syntax error: {e}", source) from None
    return vehicle_from_dict(data, source)


def shipped_vehicles() -> list[str]:
    """Names of the vehicle files shipped with the package ("hummingbird", "hexa", ...)."""
    return sorted(e.name[:-len(".toml")] for e in VEHICLES.iterdir() if e.name.endswith(".toml"))


_extracted: Path | None = None


def _as_path(entry: Traversable) -> Path:
    """A file system path of a shipped file: the file itself when the package is installed as files
    (a checkout, a wheel that pip unpacked), else a copy in a temporary directory removed at exit
    (a zip import), because the other processes (arc-sim, arc-onboard) are given a path."""
    global _extracted
    if isinstance(entry, Path):
        return entry
    if _extracted is None:
        _extracted = Path(tempfile.mkdtemp(prefix="arc-vehicles-"))
        atexit.register(shutil.rmtree, _extracted, True)
    out = _extracted / entry.name
    if not out.exists():
        out.write_bytes(entry.read_bytes())
    return out


def shipped_vehicle(name: str) -> Path:
    """The path of a shipped vehicle file by name ("hummingbird"); VehicleFileError if there is none."""
    entry = VEHICLES / (name if name.endswith(".toml") else f"{name}.toml")
    if not entry.is_file():
        raise VehicleFileError("", f"no shipped vehicle {name!r} (shipped vehicles: {', '.join(shipped_vehicles())})")
    return _as_path(entry)


def resolve_vehicle(name_or_path) -> Path:
    """A path to a vehicle file: an existing path, or the name of a shipped vehicle."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    if len(p.parts) == 1 and p.suffix in ("", ".toml") and (VEHICLES / f"{p.stem}.toml").is_file():
        return shipped_vehicle(p.stem)
    raise VehicleFileError("", f"no vehicle file {str(name_or_path)!r} "
                               f"(shipped vehicles: {', '.join(shipped_vehicles())})")


def load_vehicle(path) -> VehicleConfig:
    """Load and validate a vehicle file (a path, or the name of a shipped vehicle, e.g. "hummingbird")."""
    p = resolve_vehicle(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise VehicleFileError("", f"cannot read: {e}", str(p)) from None
    return load_vehicle_text(text, source=str(p))
