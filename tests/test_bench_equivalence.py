"""The optimised simulator hot path gives bit-identical results to the straightforward code.

``sim.rigid_body.RigidBody.step`` (RK4 stages written out), ``sim.motors.Motors.step`` (one pass),
``sim.vehicle.Vehicle.step`` and ``sim.server.SimServer``'s frames (the lean codec instead of
pymavlink, the truth row written while the autopilot computes) were rewritten for speed.  The
straightforward versions they replaced are kept here, verbatim, as the reference: every state
variable must agree exactly (==, which is stronger than a 1e-12 tolerance), every frame
byte for byte.
"""
import math
import random

import pytest

from protocol.dialect import mavlink
from sim.motors import Motors
from sim.rigid_body import RigidBody, inertia_tensor
from sim.server import SimServer
from sim.vehicle import Vehicle


# ---------------------------------------------------------------- the straightforward reference code
# (sim/rigid_body.py and sim/motors.py before the optimisation, turned into functions of the object)

def reference_body_step(self, fx, fy, fz, tx, ty, tz, dt, hz=0.0):
    """Advance the state by dt (s) with constant body force, torque and rotor momentum."""
    if self.on_ground:
        # level on the ground: R = yaw rotation, so the world vertical force is fz + m g
        if fz + self.mass * self.gravity >= 0.0:
            self.ax = self.ay = self.az = 0.0
            return
        self.on_ground = False

    j = self.inertia
    ji = self.inertia_inv
    j00, j01, j02 = j[0]
    j11, j12 = j[1][1], j[1][2]
    j22 = j[2][2]
    i00, i01, i02 = ji[0]
    i11, i12 = ji[1][1], ji[1][2]
    i22 = ji[2][2]

    def rot(qw, qx, qy, qz, wx, wy, wz):
        # q_dot = 1/2 q (x) (0, w)
        dqw = -0.5 * (qx * wx + qy * wy + qz * wz)
        dqx = 0.5 * (qw * wx + qy * wz - qz * wy)
        dqy = 0.5 * (qw * wy - qx * wz + qz * wx)
        dqz = 0.5 * (qw * wz + qx * wy - qy * wx)
        # h = J w + h_r ; w_dot = J^-1 (tau - w x h)
        hx = j00 * wx + j01 * wy + j02 * wz
        hy = j01 * wx + j11 * wy + j12 * wz
        hzz = j02 * wx + j12 * wy + j22 * wz + hz
        ux = tx - (wy * hzz - wz * hy)
        uy = ty - (wz * hx - wx * hzz)
        uz = tz - (wx * hy - wy * hx)
        return (dqw, dqx, dqy, dqz,
                i00 * ux + i01 * uy + i02 * uz,
                i01 * ux + i11 * uy + i12 * uz,
                i02 * ux + i12 * uy + i22 * uz)

    qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
    wx, wy, wz = self.wx, self.wy, self.wz
    h2 = 0.5 * dt
    a1 = rot(qw, qx, qy, qz, wx, wy, wz)
    q2 = (qw + h2 * a1[0], qx + h2 * a1[1], qy + h2 * a1[2], qz + h2 * a1[3])
    a2 = rot(q2[0], q2[1], q2[2], q2[3], wx + h2 * a1[4], wy + h2 * a1[5], wz + h2 * a1[6])
    q3 = (qw + h2 * a2[0], qx + h2 * a2[1], qy + h2 * a2[2], qz + h2 * a2[3])
    a3 = rot(q3[0], q3[1], q3[2], q3[3], wx + h2 * a2[4], wy + h2 * a2[5], wz + h2 * a2[6])
    q4 = (qw + dt * a3[0], qx + dt * a3[1], qy + dt * a3[2], qz + dt * a3[3])
    a4 = rot(q4[0], q4[1], q4[2], q4[3], wx + dt * a3[4], wy + dt * a3[5], wz + dt * a3[6])
    h6 = dt / 6.0
    nqw = qw + h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0])
    nqx = qx + h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1])
    nqy = qy + h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2])
    nqz = qz + h6 * (a1[3] + 2.0 * (a2[3] + a3[3]) + a4[3])
    self.wx = wx + h6 * (a1[4] + 2.0 * (a2[4] + a3[4]) + a4[4])
    self.wy = wy + h6 * (a1[5] + 2.0 * (a2[5] + a3[5]) + a4[5])
    self.wz = wz + h6 * (a1[6] + 2.0 * (a2[6] + a3[6]) + a4[6])
    n = 1.0 / math.sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)
    self.qw, self.qx, self.qy, self.qz = nqw * n, nqx * n, nqy * n, nqz * n

    if self.rotational_only:
        return

    # Translational RK4: v_dot = R(q(t)) F_b / m + g depends on time only through the stage
    # attitudes above (q1, q2, q3, q4), p_dot = v.
    im = 1.0 / self.mass
    g = self.gravity

    def acc(qw, qx, qy, qz):
        # R(q) F_b / m for an unnormalised stage quaternion (error O(dt^5), renormalised anyway)
        return ((((1.0 - 2.0 * (qy * qy + qz * qz)) * fx + 2.0 * (qx * qy - qw * qz) * fy
                  + 2.0 * (qx * qz + qw * qy) * fz) * im),
                ((2.0 * (qx * qy + qw * qz) * fx + (1.0 - 2.0 * (qx * qx + qz * qz)) * fy
                  + 2.0 * (qy * qz - qw * qx) * fz) * im),
                ((2.0 * (qx * qz - qw * qy) * fx + 2.0 * (qy * qz + qw * qx) * fy
                  + (1.0 - 2.0 * (qx * qx + qy * qy)) * fz) * im + g))

    if fx == 0.0 and fy == 0.0 and fz == 0.0:
        b1 = b2 = b3 = b4 = (0.0, 0.0, g)
    else:
        b1 = acc(qw, qx, qy, qz)
        b2 = acc(*q2)
        b3 = acc(*q3)
        b4 = acc(*q4)
    vx, vy, vz = self.vx, self.vy, self.vz
    # k_p stages: v, v + h/2 b1, v + h/2 b2, v + h b3
    self.px += dt * vx + dt * h6 * (b1[0] + b2[0] + b3[0])
    self.py += dt * vy + dt * h6 * (b1[1] + b2[1] + b3[1])
    self.pz += dt * vz + dt * h6 * (b1[2] + b2[2] + b3[2])
    self.ax = (b1[0] + 2.0 * (b2[0] + b3[0]) + b4[0]) / 6.0
    self.ay = (b1[1] + 2.0 * (b2[1] + b3[1]) + b4[1]) / 6.0
    self.az = (b1[2] + 2.0 * (b2[2] + b3[2]) + b4[2]) / 6.0
    self.vx = vx + dt * self.ax
    self.vy = vy + dt * self.ay
    self.vz = vz + dt * self.az

    if self.ground and self.pz > 0.0:
        self._rest_on_ground()


def reference_motor_step(self, n_cmd, dt):
    """Advance the rotor speeds by dt with the commands n_cmd (rad/s, one per rotor, finite)."""
    lo, hi = self.min_speed, self.max_speed
    old = self.speeds
    if self.dynamics:
        if dt != self._alpha_dt:
            self._alpha_dt = dt
            self._alpha = -math.expm1(-dt / self.time_constant)
        a = self._alpha
        k = self.gain
        new = [n + (k * (lo if c < lo else hi if c > hi else c) - n) * a for n, c in zip(old, n_cmd)]
    else:
        new = [lo if c < lo else hi if c > hi else c for c in n_cmd]
    self.speeds = new
    sq = [0.5 * (a * a + b * b) for a, b in zip(old, new)]
    t = l = m = nn = 0.0
    for s, cl, cm, cn in zip(sq, self._cl, self._cm, self._cn):
        t += s
        l += cl * s
        m += cm * s
        nn += cn * s
    self.thrust = self.kn * t
    self.L, self.M, self.N = l, m, nn
    if self.gyro:
        self.hz = 0.5 * sum(c * (a + b) for c, a, b in zip(self._hcoef, old, new))


# (the optional effects of the vehicle file, in their straightforward vector form)

def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def reference_aero_loads(aero, body, old, new):
    """sim.aero.Aero.loads: F_i = (-c_d n v_x, -c_d n v_y, -c_a n v_z) of the local airspeed
    v_b + w x r_i at each hub, torque r_i x F_i, body drag -(c_lin + c_quad |v_b|) v_b."""
    from sim.rigid_body import quat_to_dcm
    r = quat_to_dcm(body.quaternion)
    u = tuple(a - b for a, b in zip(body.velocity, aero.wind))
    vb = tuple(r[0][i] * u[0] + r[1][i] * u[1] + r[2][i] * u[2] for i in range(3))
    w = body.rates
    force, torque = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    for arm, n0, n1 in zip(aero.arms, old, new):
        n = 0.5 * (n0 + n1)
        local = tuple(a + b for a, b in zip(vb, _cross(w, arm)))
        f = (-aero.c_d * n * local[0], -aero.c_d * n * local[1], -aero.c_a * n * local[2])
        t = _cross(arm, f)
        for i in range(3):
            force[i] += f[i]
            torque[i] += t[i]
    sp = math.sqrt(sum(x * x for x in vb))
    for i in range(3):
        force[i] -= (aero.body_lin[i] + aero.body_quad[i] * sp) * vb[i]
    return (*force, *torque)


def reference_general_motor_step(self, history, n_cmd, dt):
    """Motors with per-motor T_i, K_i and a dead time D = m dt + f dt: the command of step k - m - 1
    for the first f dt of the step, that of step k - m for the rest, the PT1 exact over each part.
    `history` is every clamped command so far, starting with the one that holds the initial speeds."""
    lo, hi = self.min_speed, self.max_speed
    history.append([lo if c < lo else hi if c > hi else c for c in n_cmd])
    steps = self.dead_time / dt
    m = int(math.floor(steps + 1e-9))
    f = steps - m
    if f < 1e-9:
        f = 0.0
    c2 = history[max(0, len(history) - 1 - m)]
    c1 = history[max(0, len(history) - 2 - m)]
    old = self.speeds
    new = []
    for i, n in enumerate(old):
        tau, k = self.time_constants[i], self.gains[i]
        if not self.dynamics:
            new.append(c2[i])
        elif f == 0.0:
            new.append(n + (k * c2[i] - n) * -math.expm1(-dt / tau))
        else:
            v = n + (k * c1[i] - n) * -math.expm1(-f * dt / tau)
            new.append(v + (k * c2[i] - v) * -math.expm1(-(1.0 - f) * dt / tau))
    self.speeds = new
    sq = [0.5 * (a * a + b * b) for a, b in zip(old, new)]
    t = l = mm = nn = 0.0
    for s, cl, cm, cn in zip(sq, self._cl, self._cm, self._cn):
        t += s
        l += cl * s
        mm += cm * s
        nn += cn * s
    self.thrust = self.kn * t
    self.L, self.M, self.N = l, mm, nn
    if self.gyro:
        self.hz = 0.5 * sum(c * (a + b) for c, a, b in zip(self._hcoef, old, new))


def reference_vehicle_step_with_effects(v, history, gyro, controls, dt):
    """Vehicle.step with aero, the general motors and the gyro chain (low-pass, then a delay line
    of whole steps, `gyro` = the list of every filtered sample, starting with the initial rates)."""
    cmd = [min(1.0, max(0.0, c)) * v.max_speed for c in controls]
    m, b = v.motors, v.body
    old = m.speeds
    reference_general_motor_step(m, history, cmd, dt)
    fx, fy, fz, tx, ty, tz = reference_aero_loads(v.aero, b, old, m.speeds)
    reference_body_step(b, fx, fy, fz - m.thrust, m.L + tx, m.M + ty, m.N + tz, dt, m.hz)
    v.battery.step(m.rotor_thrusts(), dt)
    v.time_us += int(round(dt * 1e6))
    sc = v.config.sensors
    a = -math.expm1(-2.0 * math.pi * sc.gyro_lowpass_hz * dt)
    gyro.append(tuple(y + (w - y) * a for y, w in zip(gyro[-1], b.rates)))
    delayed = gyro[max(0, len(gyro) - 1 - int(round(sc.gyro_delay / dt)))]
    return v._sensors.sample(v.time_us, b.quaternion, delayed, b.acceleration, b.pz)


def reference_state_frame(server, t_us):
    v = server.vehicle
    qw, qx, qy, qz = v.quaternion
    p, q, r = v.rates
    x, y, z = v.position
    vx, vy, vz = v.velocity
    lat0, lon0 = 47.3977419, 8.5455938
    lat = lat0 + math.degrees(x / 6378137.0)
    lon = lon0 + math.degrees(y / (6378137.0 * math.cos(math.radians(lat0))))
    acc = v.sensors().accel
    i16 = lambda value: max(-32768, min(32767, int(round(value))))  # noqa: E731
    msg = mavlink.MAVLink_hil_state_quaternion_message(
        t_us, [qw, qx, qy, qz], p, q, r, int(lat * 1e7), int(lon * 1e7), int(round(-z * 1000.0)),
        i16(vx * 100.0), i16(vy * 100.0), i16(vz * 100.0), 0, 0,
        i16(acc[0] / 9.80665 * 1000.0), i16(acc[1] / 9.80665 * 1000.0), i16(acc[2] / 9.80665 * 1000.0))
    return reference_pack(server, msg)


def reference_pack(server, msg):
    server.mav.seq = server._next_seq()
    return msg.pack(server.mav)


def reference_esc_frames(server, t_us):
    speeds = server.vehicle.rotor_speeds
    frames = []
    to_rpm = 60.0 / (2.0 * math.pi)
    for first in range(0, len(speeds), 4):
        chunk = list(speeds[first:first + 4]) + [0.0] * (4 - len(speeds[first:first + 4]))
        msg = mavlink.MAVLink_esc_status_message(first, t_us, [int(round(n * to_rpm)) for n in chunk], [0.0] * 4, [0.0] * 4)
        frames.append(reference_pack(server, msg))
    return frames


def reference_battery_frame(server):
    v = server.vehicle
    cells = [65535] * 10
    cells[0] = min(65534, int(v.battery_voltage * 1000.0))
    msg = mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 2500, cells,
        int(v.battery_current * 100.0), -1, -1, int(round(100.0 * v.battery_remaining)))  # percent (46eba88)
    return reference_pack(server, msg)


def reference_sensor_frames(server):
    from protocol import hil_codec
    v = server.vehicle
    t_us = v.time_us
    s = v.sensors()
    out = []
    step = server.steps
    every = server._every
    if every["state"] and step % every["state"] == 0:
        out.append(reference_state_frame(server, t_us))
    if every["esc"] and step % every["esc"] == 0:
        out.extend(reference_esc_frames(server, t_us))
    if every["battery"] and step % every["battery"] == 0:
        out.append(reference_battery_frame(server))
    out.append(hil_codec.encode_hil_sensor(
        server._next_seq(), 1, 51, t_us, s.accel[0], s.accel[1], s.accel[2], s.gyro[0], s.gyro[1], s.gyro[2],
        s.mag[0], s.mag[1], s.mag[2], s.abs_pressure, 0.0, s.pressure_alt, s.temperature, 0x1FFF, 0))
    return b"".join(out)


# ---------------------------------------------------------------- tests

BODY_FIELDS = ("px", "py", "pz", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz", "ax", "ay", "az", "on_ground")


def body_state(body):
    return tuple(getattr(body, name) for name in BODY_FIELDS)


@pytest.mark.parametrize("rotational_only", [False, True])
def test_rigid_body_step_is_bit_identical_to_the_straightforward_rk4(rotational_only):
    # GIVEN two identical bodies with a full inertia tensor, tumbling, with gyroscopic momentum
    rnd = random.Random(3)
    inertia = inertia_tensor((5.6e-3, 6.1e-3, 8.9e-3), (2e-4, -1e-4, 3e-4))
    kw = dict(position=(0.0, 0.0, -2.0), velocity=(0.3, -0.2, 0.1), quaternion=(0.9, 0.1, -0.2, 0.3),
              rates=(1.0, -2.0, 0.5), rotational_only=rotational_only)
    fast, ref = RigidBody(0.5, inertia, **kw), RigidBody(0.5, inertia, **kw)
    # WHEN both are stepped with the same random loads (some steps with no force at all)
    for k in range(3000):
        force = (0.0, 0.0, 0.0) if k % 7 == 0 else (rnd.uniform(-1, 1), rnd.uniform(-1, 1), -rnd.uniform(0, 12))
        torque = tuple(rnd.uniform(-0.05, 0.05) for _ in range(3))
        hz = rnd.uniform(-0.02, 0.02)
        dt = 0.001 if k % 11 else 0.004
        fast.step(*force, *torque, dt, hz)
        reference_body_step(ref, *force, *torque, dt, hz)
        # THEN every state variable is exactly the same, every step
        assert body_state(fast) == body_state(ref), k
    assert fast.qw != 0.9 / math.sqrt(0.95)  # it really moved
    if not rotational_only:
        assert fast.pz != kw["position"][2]


def test_rigid_body_ground_contact_is_identical():
    inertia = inertia_tensor((5.6e-3, 5.6e-3, 8.9e-3))
    fast, ref = RigidBody(0.3, inertia), RigidBody(0.3, inertia)
    for k in range(2000):
        fz = -4.0 if (k // 300) % 2 == 0 else -1.0  # lift off, fall back, lift off again
        fast.step(0.0, 0.0, fz, 0.001, -0.0005, 0.0, 0.001)
        reference_body_step(ref, 0.0, 0.0, fz, 0.001, -0.0005, 0.0, 0.001)
        assert body_state(fast) == body_state(ref), k


@pytest.mark.parametrize("dynamics,gyro", [(True, False), (True, True), (False, False)])
def test_motor_step_is_bit_identical(dynamics, gyro):
    from sim.vehicle_file import load_vehicle
    af = load_vehicle("hexa").airframe
    make = lambda: Motors(af.rotors, kn=af.kn, km=af.km, time_constant=0.05, gain=0.9, min_speed=50.0,  # noqa: E731
                          max_speed=af.max_speed, dynamics=dynamics, rotor_inertia=2e-5, gyro=gyro, com=(0.01, -0.02, 0.0))
    fast, ref = make(), make()
    rnd = random.Random(5)
    for k in range(2000):
        cmd = [rnd.uniform(-100.0, 1.2 * af.max_speed) for _ in af.rotors]
        dt = 0.001 if k % 5 else 0.0025
        fast.step(cmd, dt)
        reference_motor_step(ref, cmd, dt)
        assert (fast.speeds, fast.thrust, fast.L, fast.M, fast.N, fast.hz) == \
            (ref.speeds, ref.thrust, ref.L, ref.M, ref.N, ref.hz), k


def test_vehicle_step_with_every_effect_on_is_bit_identical_to_the_vector_form():
    # GIVEN quad_aero with everything on: aero (defaults, flapping, wind), a CoM offset below and
    # aside the rotors, per-motor spread, a fractional dead time, a gyro low-pass and delay
    from sim.vehicle_file import load_vehicle_text, resolve_vehicle
    text = resolve_vehicle("quad_aero").read_text()
    text = text.replace("inertia = [3.65e-3, 3.68e-3, 7.03e-3]", "inertia = [3.65e-3, 3.68e-3, 7.03e-3]\ncom = [0.01, -0.005, 0.03]")
    text = text.replace("gain = 1.0", "gain = 1.0\ndead_time = 0.0123\ngain_spread = 0.05\ntime_constant_spread = 0.2\nspread_seed = 3")
    text = text.replace("esc_rate_hz = 0.0", "esc_rate_hz = 0.0\ngyro_lowpass_hz = 90.0\ngyro_delay = 0.002")
    text = text.replace("rotor_radius = 0.0889", "rotor_radius = 0.0889\nflapping = 0.3\nwind = [2.0, -1.0, 0.3]\n"
                        "body_drag_linear = [0.02, 0.03, 0.05]")
    cfg = load_vehicle_text(text)
    kw = dict(seed=5, hovering=True, position=(0.0, 0.0, -3.0), velocity=(1.0, 0.5, -0.2), rates=(0.4, -0.3, 0.2))
    fast, ref = Vehicle(cfg, **kw), Vehicle(cfg, **kw)
    history = [[n / k for n, k in zip(ref.motors.speeds, ref.motors.gains)]]
    gyro = [ref.rates]
    u = fast.hover_controls()
    for k in range(2000):
        c = [x * (1.0 + 0.05 * math.sin(0.013 * k + 1.7 * i)) for i, x in enumerate(u)]
        fast.step(c, 0.001)
        sample = reference_vehicle_step_with_effects(ref, history, gyro, c, 0.001)
        # THEN the body, the rotors and the sensor sample agree exactly, every step
        assert body_state(fast.body) == body_state(ref.body), k
        assert fast.motors.speeds == ref.motors.speeds, k
        assert fast.sensors() == sample, k
    assert fast.aero is not None and fast.motors._general and not fast._plain
    assert abs(fast.aero.force[0]) > 0.01 and fast.position[2] < 0.0


def test_vehicle_controls_sanitising_unchanged():
    # NaN, inf, negative, > 1, non-numbers, numpy floats, too few and too many entries
    import numpy as np
    v = Vehicle("hummingbird", rotational_only=True, motor_dynamics=False)
    cases = [([0.5, float("nan"), -0.1, 2.0], [500.0, 0.0, 0.0, 1000.0]),
             ([float("inf"), float("-inf"), "x", None], [0.0, 0.0, 0.0, 0.0]),
             ([np.float32(0.25), 1, 0.75], [250.0, 1000.0, 750.0, 0.0]),
             ([0.1] * 16, [100.0] * 4)]
    for controls, speeds in cases:
        v.step(controls, 0.001)
        assert [round(s, 9) for s in v.rotor_speeds] == speeds


def test_vehicle_with_effects_sanitises_the_controls_as_the_plain_step():
    # the effects' step has its own copy of step (1): the same speeds for the same bad controls
    import numpy as np
    from sim.vehicle_file import load_vehicle_text, resolve_vehicle
    text = resolve_vehicle("hummingbird").read_text().replace("gyro_noise = 0.005", "gyro_noise = 0.005\ngyro_delay = 0.002")
    plain = Vehicle("hummingbird", rotational_only=True, motor_dynamics=False)
    effects = Vehicle(load_vehicle_text(text), rotational_only=True, motor_dynamics=False)
    assert not effects._plain and plain._plain
    cases = [[0.5, float("nan"), -0.1, 2.0], [float("inf"), float("-inf"), "x", None],
             [np.float32(0.25), 1, 0.75], [0.1] * 16, []]
    for controls in cases:
        plain.step(controls, 0.001)
        effects.step(controls, 0.001)
        assert effects.rotor_speeds == plain.rotor_speeds
        assert effects.state == plain.state


@pytest.mark.parametrize("test_stand", [False, True])
def test_server_frames_are_byte_identical_to_the_pymavlink_version(test_stand):
    # GIVEN two simulators with the same seed and noise, one through the lean frames, one through pymavlink
    make = lambda: Vehicle("hummingbird", seed=4, rotational_only=test_stand, gyro_noise=0.02, accel_noise=0.05,  # noqa: E731
                           hovering=True, position=(0.0, 0.0, -1.0))
    fast = SimServer(make(), "tcpin:127.0.0.1:0", rate_hz=1000.0, battery_hz=50.0)
    ref = SimServer(make(), "tcpin:127.0.0.1:0", rate_hz=1000.0, battery_hz=50.0)
    controls = fast.vehicle.hover_controls()
    for k in range(1200):
        # THEN every sample's frames (state, ESC, battery, HIL_SENSOR, sequence numbers, CRCs) agree
        assert fast.sensor_frames() == reference_sensor_frames(ref), k
        c = [x * (1.0 + 0.01 * math.sin(0.01 * k + i)) for i, x in enumerate(controls)]
        for server in (fast, ref):
            server.controls = c
            server._step()
    assert fast.vehicle.state == ref.vehicle.state


# ---------------------------------------------------------------- onboard hot path (proposed optimisations)
# Reference versions of the onboard's hot path: these tests hold today and must keep holding once the
# optimised MRAC (loops written out for 3 parameters) and allocation (two passes) are applied.

def reference_mrac_update(m, des_x, des_y, des_z, p, q, r, dt, adapt=True):
    """RateMRAC.update as first written (general loops), applied to a copy of the state of ``m``."""
    ref = m.reference
    wrx, wry, wrz = ref.rate_x, ref.rate_y, ref.rate_z
    ref.step(des_x, des_y, des_z, dt)
    ax, ay, az = ref.accel_x, ref.accel_y, ref.accel_z
    if m.n_params == 3:
        f = (ax, -r * q, q * r, r * p, ay, -p * r, -q * p, p * q, az)
    else:
        f = (ax, -r * q, q * r, q * q - r * r, q * p + az, -r * p + ay,
             r * p, ay, -p * r, -p * q + az, r * r - p * p, r * q + ax,
             -q * p, p * q, az, p * r + ay, -q * r + ax, p * p - q * q)
    beta = 1.0 if m.actuator_tau <= 0.0 else 1.0 - math.exp(-dt / m.actuator_tau)
    wm = m.model_rate
    if beta >= 1.0:
        wm[0], wm[1], wm[2] = wrx, wry, wrz
        ff = list(f)
    else:
        ff = m._f_filtered
        for i in range(len(ff)):
            ff[i] += (f[i] - ff[i]) * beta
    ex, ey, ez = p - wm[0], q - wm[1], r - wm[2]
    j, k, n = m.estimate, m.k_gain, m.n_params
    tx, ty, tz = -k[0] * ex, -k[1] * ey, -k[2] * ez
    for c in range(n):
        tx += f[c] * j[c]
        ty += f[n + c] * j[c]
        tz += f[2 * n + c] * j[c]
    if m.damp_enabled:
        # tau += D_hat w_ref + b_hat; the columns' regressor G w_ref, G 1 (the plain law: Gamma as given)
        w, e = (wrx, wry, wrz), (ex, ey, ez)
        tx = tx + m.damping[0] * wrx + m.bias[0]
        ty = ty + m.damping[1] * wry + m.bias[1]
        tz = tz + m.damping[2] * wrz + m.bias[2]
        h = m._w_filtered
        if beta >= 1.0:
            h = [wrx, wry, wrz, 1.0]
        else:
            for i in range(3):
                h[i] += (w[i] - h[i]) * beta
            h[3] += (1.0 - h[3]) * beta
        if adapt:
            from onboard.control.mrac import BIAS_GAMMA, DAMP_GAMMA
            g = m.gamma
            for i in range(3):
                if m.held[i]:     # an outside estimator owns this axis: no gradient step
                    continue
                d = m.damping[i] + -(DAMP_GAMMA * g[i]) * dt * h[i] * e[i]
                b = m.bias[i] + -(BIAS_GAMMA * g[i]) * dt * h[3] * e[i]
                m.damping[i] = min(max(d, 0.0), m.damping_max[i])
                m.bias[i] = min(max(b, -m.bias_max[i]), m.bias_max[i])
    if adapt:
        g = m.gamma
        step = [-g[c] * (ff[c] * ex + ff[n + c] * ey + ff[2 * n + c] * ez) * dt for c in range(n)]
        step = [0.0 if c < 3 and m.held[c] else x for c, x in enumerate(step)]
        if m.modification is None:
            for c in range(n):
                j[c] += step[c]
        else:
            before = list(j)
            m.estimate = [before[c] if c < 3 and m.held[c] else x
                          for c, x in enumerate(m.modification(j, step, ex, ey, ez, dt))]
    if beta < 1.0:  # the exact advance of a752b55
        lead = dt - m.actuator_tau * beta
        wm[0] += (wrx - wm[0]) * beta + ax * lead
        wm[1] += (wry - wm[1]) * beta + ay * lead
        wm[2] += (wrz - wm[2]) * beta + az * lead
    return tx, ty, tz


@pytest.mark.parametrize("n_params,tau,modified,damping,held", [
    (3, 0.05, False, False, None), (3, 0.0, False, False, None), (6, 0.05, False, False, None),
    (3, 0.05, True, False, None), (3, 0.05, False, True, None), (3, 0.0, False, True, None),
    (6, 0.05, False, True, None), (3, 0.05, True, True, None),
    (3, 0.05, False, True, (True, False, True)), (3, 0.05, True, True, (False, True, False))])
def test_mrac_update_is_bit_identical_to_the_general_loops(n_params, tau, modified, damping, held):
    import copy

    from onboard.control.modifications import make_modification
    from onboard.control.mrac import RateMRAC

    rnd = random.Random(11)
    fast = RateMRAC(k_gain=(0.8, 1.0, 1.3), gamma=2.0, ref_tau=0.1, actuator_tau=tau, n_params=n_params,
                    damping=damping)
    if damping:
        fast.set_damping_bounds((0.05, 0.05, 0.02), 0.01)  # small enough that the clamp acts
    moved_d = moved_b = False
    if modified:
        fast.modification = make_modification(2, sigma=0.3, gamma=2.0, n_params=n_params)
    if held:   # axes an outside estimator owns (the rate model): their J, D, b must not move
        fast.set_estimate([4e-3, 5e-3, 6e-3])
        fast.set_damping_estimate((0.01, 0.02, 0.005), (0.001, -0.002, 0.0005))
        fast.set_held(held)
    start = (list(fast.estimate), list(fast.damping), list(fast.bias))
    ref = copy.deepcopy(fast)
    for k in range(3000):
        des = [math.sin(0.003 * k + i) for i in range(3)]
        meas = [rnd.uniform(-2.0, 2.0) for _ in range(3)]
        adapt = k % 5 != 0
        out = fast.update(*des, *meas, 0.001, adapt)
        expected = reference_mrac_update(ref, *des, *meas, 0.001, adapt)
        assert out == expected and fast.estimate == ref.estimate and fast.model_rate == ref.model_rate, k
        assert fast.damping == ref.damping and fast.bias == ref.bias, k
        moved_d = moved_d or any(d != 0.0 for d in fast.damping)
        moved_b = moved_b or any(b != 0.0 for b in fast.bias)
        assert all(0.0 <= d <= hi for d, hi in zip(fast.damping, (0.05, 0.05, 0.02))), k
    if damping:  # the columns learnt something
        assert moved_d and moved_b
    else:
        assert fast.damping == [0.0] * 3 and fast.bias == [0.0] * 3
    if held:  # a held axis kept its J, D and b exactly; the others learnt
        for i in range(3):
            kept = (fast.estimate[i], fast.damping[i], fast.bias[i]) == (start[0][i], start[1][i], start[2][i])
            assert kept == held[i], (i, fast.estimate, fast.damping, fast.bias)


def test_allocation_speeds_are_the_thrusts_through_sqrt_exactly():
    from onboard.control.allocation import Allocator
    from onboard.airframe import load_airframe
    from sim.cli import resolve_vehicle

    rnd = random.Random(2)
    for name in ("hummingbird", "hexa"):
        alloc = Allocator(load_airframe(resolve_vehicle(name)))
        t_lo, t_hi = alloc.thrust_range
        for k in range(4000):
            torque = [rnd.uniform(-0.3, 0.3) for _ in range(3)]
            thrust = rnd.uniform(t_lo - 1.0, t_hi + 1.0) if k % 10 else float("nan")
            if k % 37 == 0:
                torque[k % 3] = float("inf")
            speeds = alloc.allocate(*torque, thrust)
            state = (alloc.alpha, alloc.saturated, alloc.thrust, alloc.invalid_input)
            thrusts = alloc.allocate_thrusts(*torque, thrust)
            assert speeds == [math.sqrt(f / alloc.kn) if f > 0.0 else 0.0 for f in thrusts], k
            assert state == (alloc.alpha, alloc.saturated, alloc.thrust, alloc.invalid_input), k


def test_truth_log_lines_are_json_dumps_of_the_whole_row_across_payload_events(tmp_path):
    import io
    import json

    from sim.vehicle_file import load_vehicle, vehicle_from_dict  # noqa: F401
    from sim.cli import resolve_vehicle

    text = resolve_vehicle("hummingbird").read_text() + (
        '\n[[payload]]\ntime = 0.05\naction = "pickup"\nmass = 0.1\noffset = [0.02, 0.0, 0.01]\n'
        '\n[[payload]]\ntime = 0.12\naction = "drop"\nmass = 0.1\noffset = [0.02, 0.0, 0.01]\n')
    path = tmp_path / "payload.toml"
    path.write_text(text)
    v = Vehicle(str(path), hovering=True, position=(0.0, 0.0, -1.0))
    server = SimServer(v, "tcpin:127.0.0.1:0", rate_hz=1000.0, truth_hz=1000.0)
    server._truth_file = io.StringIO()
    expected = []
    controls = v.hover_controls()
    for _ in range(200):
        row = {"t": v.time_us * 1e-6, "pos": list(v.position), "vel": list(v.velocity),
               "q": list(v.quaternion), "rates": list(v.rates), "on_ground": v.on_ground}
        row.update(v.truth())
        expected.append(json.dumps(row))
        server.controls = controls
        server._step()
    lines = server._truth_file.getvalue().splitlines()
    assert lines == expected
    masses = {json.loads(line)["mass"] for line in lines}
    assert max(masses) > 0.39 and min(masses) < 0.3  # the pick-up and the drop changed the spliced part
