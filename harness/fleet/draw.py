"""The random fleet's generator: a seed and an index -> one physical vehicle file (pure: no I/O).

Every vehicle is built from parts, so that its inertia follows from its mass and size and every
draw is physical (docs/fleet.md has the table of the distribution):

* layout: quad_plus, quad_x, hexa_x, octo_x (rotor tables, every 45 deg from 22.5 deg, spins
  alternating) or quad_long, an asymmetric long-body quad (front arms longer and flatter than the
  rear ones), uniformly;
* total mass m: log-uniform in 0.2 .. 5 kg; arm length (centre to rotor) l = 0.17 m (m / 0.5 kg)^(1/3)
  times a factor uniform in 0.85 .. 1.15 (geometric similarity: length ~ mass^(1/3));
* parts, as fractions of m: motors with propellers and ESCs 15-25 % (point masses at the hubs),
  arms 4-10 % (thin rods from the centre to each hub), battery 22-35 % (a box of LiPo density
  1900 kg/m^3 under the body), payload 0-15 % (a point mass under the battery), the body the rest
  (a box, at least 15 %);
* inertia: the second moment of the parts about their centre of mass, J = tr(S) I - S with
  S = sum m_k p_k p_k^T (+ m (a^2, b^2, c^2) / 12 for a box, + m d d^T / 3 + ... for a rod): S is
  positive semi-definite, so J_xx + J_yy - J_zz = 2 S_zz >= 0 (the triangle inequality) holds by
  construction, for the principal moments too;
* centre of mass: its horizontal offset from the rotors' reference point (what the onboard's
  geometry takes as the CoM) is drawn up to 2 % of the arm in a random direction; the battery is
  placed to put it there; its height follows from the parts (the battery hangs below the rotors);
* rotors: disc loading T_hover / (pi R^2) log-uniform in 25 .. 80 N/m^2 gives the radius R, capped
  at 0.45 of the closest hub spacing (the discs do not touch); thrust coefficient C_T uniform in
  0.012 .. 0.020 gives kn = C_T rho pi R^4; km = (0.10 .. 0.16) R (reaction torque to thrust);
  max_speed so that the least capable motor (its gain included) has thrust-to-weight ratio
  1.6 .. 3.0 relative to its share of the hover thrust;
* motors: time constant log-uniform 5 .. 100 ms, gain uniform 0.8 .. 1.1, per-motor spread of
  both up to 10 % (the vehicle file's time_constant_spread with a drawn seed, and the gains the
  same seed's gain_spread gives, listed as [motors] gains);
* sensors: ESC telemetry on for the even indices (esc_rate_hz log-uniform 10 .. 250 Hz), off
  for the odd ones; gyro noise uniform 0 .. 0.02 rad/s; gyro quantisation one LSB of a 16-bit
  gyro at a full scale of 250, 500, 1000 or 2000 deg/s;
* aerodynamics on ([aero] with the rotor radius; sim/aero.py scales every coefficient from it);
* battery: 3 cells under 0.7 kg, 4 under 1.5 kg, else 6; capacity from 150 Wh/kg; the power
  coefficient from momentum theory, 1 / (0.4 sqrt(2 rho pi R^2)) (figure of merit x efficiency 0.4).

The onboard gets only the [airframe] table (geometry, kn, km, max_speed): no mass, inertia or motor
data. The draw of vehicle ``index`` depends on (seed, index) only: a bigger fleet with the same seed
starts with the same vehicles.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

GRAVITY = 9.80665
AIR_DENSITY = 1.225
LIPO_DENSITY = 1900.0   # kg/m^3, a LiPo pack (a 3S 1500 mAh pack: 130 g in 75 x 35 x 25 mm)
LIPO_WH_PER_KG = 150.0

LAYOUTS = ("quad_plus", "quad_x", "hexa_x", "octo_x", "quad_long")
GYRO_RANGES_DPS = (250.0, 500.0, 1000.0, 2000.0)

MASS_RANGE = (0.2, 5.0)                 # kg, log-uniform
ARM_FACTOR = (0.85, 1.15)
MOTOR_T_RANGE = (0.005, 0.100)          # s, log-uniform
MOTOR_GAIN_RANGE = (0.8, 1.1)
SPREAD_MAX = 0.10
ESC_RATE_RANGE = (10.0, 250.0)          # Hz, log-uniform
GYRO_NOISE_MAX = 0.02                   # rad/s
COM_OFFSET_MAX = 0.02                   # of the arm length
THRUST_TO_WEIGHT = (1.6, 3.0)
DISC_LOADING = (25.0, 80.0)             # N/m^2, log-uniform
THRUST_COEFFICIENT = (0.012, 0.020)
KM_PER_RADIUS = (0.10, 0.16)


@dataclass(frozen=True)
class DrawnVehicle:
    """One drawn vehicle: ``draw`` the drawn quantities (JSON-able), ``text`` its vehicle file, and
    the truth the parts give (inertia about the CoM, products as the tensor's off-diagonal entries
    (Jyz, Jxz, Jxy), the CoM relative to the rotors' reference point)."""

    index: int
    draw: dict
    text: str
    inertia: tuple[float, float, float]
    products: tuple[float, float, float]
    com: tuple[float, float, float]


# ----------------------------------------------------------------------------------------------
# Rotor layouts: (x, y, spin) per rotor, body FRD, relative to the reference point
# ----------------------------------------------------------------------------------------------

def _ring(count: int, arm: float, first_deg: float, spins) -> list[tuple[float, float, str]]:
    out = []
    for k in range(count):
        a = math.radians(first_deg + 360.0 * k / count)
        out.append((arm * math.cos(a), arm * math.sin(a), spins[k % len(spins)]))
    return out


def rotor_layout(layout: str, arm: float, rng: random.Random | None = None) -> tuple[list, dict]:
    """The rotors of a layout with arm length ``arm`` (m): ([(x, y, spin), ...], extra draws).

    quad_plus, quad_x and hexa_x are the sim's and the onboard's named geometries (same order);
    octo_x is a ring of eight; quad_long has front arms of length ``arm`` at 25-35 deg off the
    x axis and rear arms 0.7-0.9 as long at 45-60 deg off it, in quad-x order and spins."""
    if layout == "quad_plus":
        return [(arm, 0.0, "cw"), (0.0, arm, "ccw"), (-arm, 0.0, "cw"), (0.0, -arm, "ccw")], {}
    if layout == "quad_x":
        a = arm / math.sqrt(2.0)
        return [(a, a, "ccw"), (-a, -a, "ccw"), (a, -a, "cw"), (-a, a, "cw")], {}
    if layout == "hexa_x":
        rot = []
        for deg, spin in ((90, "cw"), (270, "ccw"), (330, "cw"), (150, "ccw"), (30, "ccw"), (210, "cw")):
            t = math.radians(deg)
            rot.append((arm * math.cos(t), arm * math.sin(t), spin))
        return rot, {}
    if layout == "octo_x":
        return _ring(8, arm, 22.5, ("ccw", "cw")), {}
    if layout == "quad_long":
        rng = rng or random.Random(0)
        front_deg = rng.uniform(25.0, 35.0)
        rear_deg = rng.uniform(45.0, 60.0)
        rear_ratio = rng.uniform(0.7, 0.9)
        fx, fy = arm * math.cos(math.radians(front_deg)), arm * math.sin(math.radians(front_deg))
        lr = rear_ratio * arm
        rx, ry = lr * math.cos(math.radians(rear_deg)), lr * math.sin(math.radians(rear_deg))
        rotors = [(fx, fy, "ccw"), (-rx, -ry, "ccw"), (fx, -fy, "cw"), (-rx, ry, "cw")]
        return rotors, {"front_arm_deg": front_deg, "rear_arm_deg": rear_deg, "rear_arm_ratio": rear_ratio}
    raise ValueError(f"unknown layout {layout!r}; known: {', '.join(LAYOUTS)}")


GEOMETRY_NAMES = {"quad_plus": "quad_plus", "quad_x": "quad_x", "hexa_x": "hexa_x"}


# ----------------------------------------------------------------------------------------------
# Mass properties from parts
# ----------------------------------------------------------------------------------------------

class Parts:
    """Accumulates mass, first moment and second moment S = sum m p p^T of point masses, boxes and
    rods (body FRD, m, kg); ``properties`` gives (mass, CoM, inertia tensor about the CoM)."""

    def __init__(self):
        self.mass = 0.0
        self.first = [0.0, 0.0, 0.0]
        self.second = [[0.0] * 3 for _ in range(3)]

    def point(self, m: float, p) -> None:
        self.mass += m
        for i in range(3):
            self.first[i] += m * p[i]
            for j in range(3):
                self.second[i][j] += m * p[i] * p[j]

    def box(self, m: float, centre, size) -> None:
        """A homogeneous box of edges ``size`` (along x, y, z) centred at ``centre``: its own second
        moment is m a^2 / 12 along each edge."""
        self.point(m, centre)
        for i in range(3):
            self.second[i][i] += m * size[i] ** 2 / 12.0

    def rod(self, m: float, start, end) -> None:
        """A thin homogeneous rod from ``start`` to ``end``: with p(s) = p0 + s d, s in 0..1,
        int p p^T ds = p0 p0^T + (p0 d^T + d p0^T) / 2 + d d^T / 3."""
        d = [end[i] - start[i] for i in range(3)]
        self.mass += m
        for i in range(3):
            self.first[i] += m * (start[i] + 0.5 * d[i])
            for j in range(3):
                self.second[i][j] += m * (start[i] * start[j] + 0.5 * (start[i] * d[j] + d[i] * start[j])
                                          + d[i] * d[j] / 3.0)

    def properties(self):
        """(mass, com (3,), J (3 x 3) about the CoM): J = tr(S_c) I - S_c, S_c = S - m c c^T."""
        m = self.mass
        c = [f / m for f in self.first]
        sc = [[self.second[i][j] - m * c[i] * c[j] for j in range(3)] for i in range(3)]
        tr = sc[0][0] + sc[1][1] + sc[2][2]
        j = [[(tr if i == k else 0.0) - sc[i][k] for k in range(3)] for i in range(3)]
        return m, c, j


# ----------------------------------------------------------------------------------------------
# The draw
# ----------------------------------------------------------------------------------------------

def _log_uniform(rng: random.Random, lo: float, hi: float) -> float:
    return math.exp(rng.uniform(math.log(lo), math.log(hi)))


def _hover_shares(rotors, com) -> list[float]:
    """Each rotor's share c_i of the hover thrust (sum 1) holding the vehicle level with no torque
    about ``com``: the minimum-norm solution of the allocation's (L, M, N, T) = (0, 0, 0, 1) rows
    (solved with 4 x 4 normal equations, Gauss-Jordan: no numpy in the generator's inner part)."""
    cols = [(-(y - com[1]), (x - com[0]), 1.0 if s == "ccw" else -1.0, 1.0) for x, y, s in rotors]
    # A A^T z = e_T, c = A^T z  (A is 4 x N with the columns above; km scales row 3 and cancels)
    g = [[sum(col[r] * col[k] for col in cols) for k in range(4)] + [1.0 if r == 3 else 0.0] for r in range(4)]
    for p in range(4):
        piv = max(range(p, 4), key=lambda r: abs(g[r][p]))
        g[p], g[piv] = g[piv], g[p]
        for r in range(4):
            if r != p:
                f = g[r][p] / g[p][p]
                g[r] = [a - f * b for a, b in zip(g[r], g[p])]
    z = [g[r][4] / g[r][r] for r in range(4)]
    return [sum(col[r] * z[r] for r in range(4)) for col in cols]


def _min_spacing(rotors) -> float:
    return min(math.dist(p[:2], q[:2]) for i, p in enumerate(rotors) for q in rotors[i + 1:])


def draw_vehicle(seed: int, index: int) -> DrawnVehicle:
    """Vehicle ``index`` of the fleet drawn with ``seed`` (deterministic in both)."""
    rng = random.Random(f"arc-fleet:{seed}:{index}")
    layout = LAYOUTS[rng.randrange(len(LAYOUTS))]
    mass = _log_uniform(rng, *MASS_RANGE)
    arm = 0.17 * (mass / 0.5) ** (1.0 / 3.0) * rng.uniform(*ARM_FACTOR)
    rotors, layout_draws = rotor_layout(layout, arm, rng)
    n_rot = len(rotors)

    # mass fractions of the parts
    f_motor = rng.uniform(0.15, 0.25)
    f_arm = rng.uniform(0.04, 0.10)
    f_battery = rng.uniform(0.22, 0.35)
    f_payload = rng.uniform(0.0, 0.15)
    f_body = 1.0 - f_motor - f_arm - f_battery - f_payload
    m_motor, m_arm = f_motor * mass / n_rot, f_arm * mass / n_rot
    m_battery, m_payload, m_body = f_battery * mass, f_payload * mass, f_body * mass

    if layout == "quad_long":
        body = (rng.uniform(0.9, 1.2) * arm, rng.uniform(0.35, 0.5) * arm, rng.uniform(0.15, 0.25) * arm)
    else:
        side = rng.uniform(0.45, 0.65) * arm
        body = (side, side, rng.uniform(0.15, 0.25) * arm)
    body_z = rng.uniform(0.3, 0.6) * body[2]             # the body's centre below the rotor plane
    bat_len, bat_wid = 0.7 * body[0], 0.45 * body[1]
    bat_h = m_battery / (LIPO_DENSITY * bat_len * bat_wid)
    bat_z = body_z + 0.5 * body[2] + 0.5 * bat_h
    payload_z = bat_z + 0.5 * bat_h + rng.uniform(0.02, 0.10) * arm

    offset = rng.uniform(0.0, COM_OFFSET_MAX) * arm
    heading = rng.uniform(0.0, 2.0 * math.pi)
    target = (offset * math.cos(heading), offset * math.sin(heading))

    # the battery's horizontal place puts the CoM on the target: m c = sum m_k p_k
    parts = Parts()
    for x, y, _ in rotors:
        parts.point(m_motor, (x, y, 0.0))
        parts.rod(m_arm, (0.0, 0.0, 0.0), (x, y, 0.0))
    parts.box(m_body, (0.0, 0.0, body_z), body)
    parts.point(m_payload, (0.0, 0.0, payload_z))
    bat_x = (mass * target[0] - parts.first[0]) / m_battery
    bat_y = (mass * target[1] - parts.first[1]) / m_battery
    parts.box(m_battery, (bat_x, bat_y, bat_z), (bat_len, bat_wid, bat_h))
    total, com, tensor = parts.properties()
    inertia = (tensor[0][0], tensor[1][1], tensor[2][2])
    products = (tensor[1][2], tensor[0][2], tensor[0][1])

    # rotors and motors
    hover_thrust = mass * GRAVITY / n_rot
    disc_loading = _log_uniform(rng, *DISC_LOADING)
    radius_dl = math.sqrt(hover_thrust / (math.pi * disc_loading))
    radius = min(radius_dl, 0.45 * _min_spacing(rotors))
    ct = rng.uniform(*THRUST_COEFFICIENT)
    kn = ct * AIR_DENSITY * math.pi * radius ** 4
    km = rng.uniform(*KM_PER_RADIUS) * radius
    tau = _log_uniform(rng, *MOTOR_T_RANGE)
    gain = rng.uniform(*MOTOR_GAIN_RANGE)
    tau_spread = rng.uniform(0.0, SPREAD_MAX)
    gain_spread = rng.uniform(0.0, SPREAD_MAX)
    spread_seed = rng.randrange(1 << 30)
    if index % 2:
        # No ESC telemetry (odd indices, below): the thrust kn (K n_cmd)^2 is all an integrator can
        # measure (a thrust stand against the command gives kn K^2), and the IMU sees only K^2/m and
        # K^2/J, so a common gain K is not a property of such a vehicle but of its kn: it is folded
        # into kn, which is then the motors' mean thrust constant (the realised gains' mean square
        # is 1: with four motors 5 % apart a plain mean gain of 1 left the mean thrust 3 % off the
        # airframe's kn, and the inertia and mass 3 % off what the vehicle's dynamics determine).
        # The per-motor spread, which no calibration of kn removes, stays.
        unit = motor_gains(1.0, gain_spread, spread_seed, n_rot)
        gain = 1.0 / math.sqrt(sum(k * k for k in unit) / n_rot)
    gains = motor_gains(gain, gain_spread, spread_seed, n_rot)
    tw = rng.uniform(*THRUST_TO_WEIGHT)
    shares = _hover_shares(rotors, com)
    # the least capable motor: kn (K_i n_max)^2 = tw * c_i m g
    worst = max(c * mass * GRAVITY / (kn * k * k) for c, k in zip(shares, gains))
    max_speed = math.sqrt(tw * worst)

    esc_on = index % 2 == 0
    esc_rate = _log_uniform(rng, *ESC_RATE_RANGE) if esc_on else 0.0
    gyro_noise = rng.uniform(0.0, GYRO_NOISE_MAX)
    gyro_range = GYRO_RANGES_DPS[rng.randrange(len(GYRO_RANGES_DPS))]
    gyro_lsb = math.radians(gyro_range) / 32768.0
    cells = 3 if mass < 0.7 else 4 if mass < 1.5 else 6
    capacity = LIPO_WH_PER_KG * m_battery / (3.7 * cells) * 1000.0
    power_k = 1.0 / (0.4 * math.sqrt(2.0 * AIR_DENSITY * math.pi * radius ** 2))

    name = f"fleet-{seed}-{index:03d}-{layout}"
    draw = {
        "index": index, "name": name, "layout": layout, "rotors": n_rot, "mass": total,
        "arm_length": arm, **layout_draws,
        "mass_fractions": {"motors": f_motor, "arms": f_arm, "battery": f_battery, "payload": f_payload,
                           "body": f_body},
        "body_size": list(body), "battery_position": [bat_x, bat_y, bat_z], "payload_z": payload_z,
        "com": list(com), "com_offset_pct_of_arm": 100.0 * offset / arm,
        "rotor_radius": radius, "disc_loading": disc_loading, "thrust_coefficient": ct,
        "kn": kn, "km": km, "max_speed": max_speed, "thrust_to_weight": tw,
        "motor_tau": tau, "motor_tau_spread": tau_spread, "motor_gain": gain, "motor_gain_spread": gain_spread,
        "spread_seed": spread_seed, "esc": esc_on, "esc_rate_hz": esc_rate,
        "gyro_noise": gyro_noise, "gyro_range_dps": gyro_range, "gyro_quantization": gyro_lsb,
        "aero": True, "cells": cells, "capacity_mah": capacity,
    }
    text = vehicle_toml(name=name, mass=total, inertia=inertia, products=products, com=com, tau=tau,
                        gain=gain, gains=gains, tau_spread=tau_spread, spread_seed=spread_seed,
                        gyro_noise=gyro_noise, gyro_lsb=gyro_lsb, esc_rate=esc_rate, cells=cells,
                        capacity=capacity, power_k=power_k, radius=radius, kn=kn, km=km,
                        max_speed=max_speed, layout=layout, arm=arm, rotors=rotors)
    return DrawnVehicle(index, draw, text, inertia, products, tuple(com))


def motor_gains(gain: float, spread: float, seed: int, n_rotors: int) -> list[float]:
    """The per-motor gains the vehicle file's gain_spread gives (sim/vehicle_file.py: all T draws,
    then all K draws from random.Random(spread_seed))."""
    r = random.Random(seed)
    [r.uniform(-1.0, 1.0) for _ in range(n_rotors)]
    return [gain * (1.0 + spread * r.uniform(-1.0, 1.0)) for _ in range(n_rotors)]


def draw_fleet(count: int, seed: int) -> list[DrawnVehicle]:
    """``count`` vehicles drawn with ``seed``."""
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    return [draw_vehicle(seed, i) for i in range(count)]


# ----------------------------------------------------------------------------------------------
# The vehicle file
# ----------------------------------------------------------------------------------------------

def _vec(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def vehicle_toml(*, name, mass, inertia, products, com, tau, gain, gains, tau_spread, spread_seed,
                 gyro_noise, gyro_lsb, esc_rate, cells, capacity, power_k, radius, kn, km, max_speed,
                 layout, arm, rotors) -> str:
    """The vehicle file of a draw (sim/vehicle_file.py's schema).  The motors' gains are listed
    (the realised draw of the spread, ``motor_gains``: the same floats the simulator would draw
    from gain_spread, so the flight is the same) so that a reader of the file, arc-identify
    among them, sees each motor's gain; ``gain`` stays the draw's nominal one."""
    lines = [
        f"# drawn by arc-scenario fleet ({layout}, {len(rotors)} rotors); see docs/fleet.md",
        "[vehicle]", f'name = "{name}"', f"mass = {mass!r}", f"inertia = {_vec(inertia)}",
        f"products = {_vec(products)}", f"com = {_vec(com)}", "",
        "[motors]", f"time_constant = {tau!r}", f"gain = {gain!r}", f"gains = {_vec(gains)}",
        f"time_constant_spread = {tau_spread!r}", f"spread_seed = {spread_seed}", "",
        "[sensors]", f"gyro_noise = {gyro_noise!r}", f"gyro_quantization = {gyro_lsb!r}",
        f"esc_rate_hz = {esc_rate!r}", "",
        "[battery]", f"cells = {cells}", f"capacity_mah = {capacity!r}", f"power_coefficient = {power_k!r}", "",
        "[aero]", "enabled = true", f"rotor_radius = {radius!r}", "",
    ]
    lines += airframe_toml(name=name, kn=kn, km=km, max_speed=max_speed, layout=layout, arm=arm,
                           rotors=rotors).splitlines()
    return "\n".join(lines) + "\n"


def airframe_toml(*, name, kn, km, max_speed, layout, arm, rotors) -> str:
    """The [airframe] table: all the onboard is told (geometry, kn, km, speeds)."""
    lines = ["[airframe]", f'name = "{name}"', f"kn = {kn!r}", f"km = {km!r}", f"max_speed = {max_speed!r}",
             "min_speed = 0.0"]
    if layout in GEOMETRY_NAMES:
        lines += [f'geometry = "{GEOMETRY_NAMES[layout]}"', f"arm_length = {arm!r}"]
    else:
        for x, y, spin in rotors:
            lines += ["", "[[airframe.rotor]]", f"position = {_vec((x, y, 0.0))}", f'spin = "{spin}"']
    return "\n".join(lines) + "\n"


def airframe_text(vehicle: DrawnVehicle) -> str:
    """The [airframe] table of a drawn vehicle's file (the part after its header line)."""
    text = vehicle.text
    return text[text.index("[airframe]"):]
