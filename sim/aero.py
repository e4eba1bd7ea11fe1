"""Rotor and body aerodynamics: rotor drag, thrust change with axial inflow, blade flapping, body drag.

All of it is off unless the vehicle file has an ``[aero]`` table (sim/vehicle_file.py). Frames:
body FRD; every rotor's axis is body z (its thrust along -z). r_i is rotor i's hub relative to the
centre of mass, n_i its speed (rad/s, the mean over the step), v_b = R(q)^T (v - wind) the body's
airspeed in body axes, w the body rates.

Local airspeed of rotor i (the body's airspeed plus the hub's motion on the rotating body):

    v_i = v_b + w x r_i,          v_axial,i = v_i . e_z  (> 0: the rotor moves down, along its thrust's
                                                          opposite),  v_perp,i = (v_i,x, v_i,y, 0)

Loads of rotor i, applied at its hub (so the torque about the CoM is r_i x F_i):

    F_i = (-c_d n_i v_i,x,  -c_d n_i v_i,y,  -c_a n_i v_axial,i)

* rotor drag (the H-force of the rotor in edgewise flow plus the in-plane part of the flapped
  thrust): -c_d n_i v_perp,i. Faessler, Franchi, Scaramuzza, "Differential flatness of quadrotor
  dynamics subject to rotor drag for accurate tracking of high-speed trajectories", IEEE RA-L 2018,
  write its sum over the rotors as -R D R^T v with D = diag(d_x, d_y, d_z); Mahony, Kumar, Corke,
  "Multirotor aerial vehicles: modeling, estimation, and control of quadrotor", IEEE RAM 2012, show
  that induced drag and blade flapping both give a force proportional to n_i v_perp,i (their
  lumped rotor-drag constant). Because the local airspeed includes w x r_i, a yawing body feels
  -c_d n_i |r_i,xy|^2 r per rotor about z (yaw damping), and, with the hubs above or below the
  CoM (r_i,z != 0), a rolling or pitching body feels it too.
* thrust change with axial inflow: T_i = kn n_i^2 + c_a n_i v_axial,i (so F_z = -T_i). A rotor
  moving up (climbing) meets more inflow and loses thrust; one moving down gains it. On a rolling
  body v_axial,i = p r_i,y - q r_i,x, so the rotors on the descending side push harder: roll and
  pitch damping D_x = sum_i c_a n_i r_i,y^2, D_y = sum_i c_a n_i r_i,x^2 (N m s); a body rolling
  with thrust-neutral rotor torques decays as p(t) = p0 exp(-D_x t / Jxx).
* blade flapping: the disc tilts away from the relative wind by a1 = flapping * mu, the advance
  ratio mu = |v_perp| / (n R); the tilted thrust kn n^2 a1 has the in-plane component
  -(flapping kn / R) n_i v_perp,i, the rotor-drag form again, so it adds flapping * kn / R to c_d
  (applied at the hub; the hub moment of a hingeless rotor's stiffness is not modelled).
* body drag at the CoM: F = -(c_lin + c_quad |v_b|) * v_b, per body axis.

Derivation of c_a (Bangura and Mahony, "Nonlinear dynamic modeling for high performance control
of a quadrotor", ACRA 2012; Leishman, "Principles of Helicopter Aerodynamics", ch. 2-3). Blade
element theory for an untwisted blade of pitch theta, solidity sigma, lift slope a, with the inflow
ratio lambda = (v_c + v_i) / (n R) (v_c the climb speed, v_i the induced velocity):

    C_T = (sigma a / 2) (theta / 3 - lambda / 2),      T = C_T rho A (n R)^2,  A = pi R^2   (BET)
    C_T = 2 lambda_i (lambda_c + lambda_i)                                        (momentum theory)

Differentiating both at hover (lambda_c = 0, lambda_h = sqrt(C_T / 2)) at fixed n and eliminating
d lambda_i gives

    dC_T / d lambda_c = -2 sigma a lambda_h / (16 lambda_h + sigma a),
    dT / dv_c = rho A n R dC_T/d lambda_c = -eta sqrt(2 rho A kn) n,   eta = sigma a / (16 lambda_h + sigma a)

with kn = C_T rho A R^2. For stiff blades (sigma a >> 16 lambda_h) eta -> 1 and dT/dv_c = -2 rho A v_h
= -kn n / (v_h / n) = -T / v_h: the momentum-theory limit (v_h = n sqrt(kn / (2 rho A)) the hover
induced velocity). So
c_a = eta sqrt(2 rho pi R^2 kn): it grows with the rotor radius (as R for a given kn).

Derivation of c_d (BET in edgewise flow, small mu, uniform inflow; Leishman ch. 3): the in-plane
force opposite the flow is C_H = (sigma mu / 4) (C_d0 + a theta lambda_h), i.e. per unit of n and
of airspeed

    c_d = (sigma / 4) (C_d0 + a theta lambda_h) rho pi R^3,     theta = 3 (2 C_T / (sigma a) + lambda_h / 2)

(profile drag plus the tilt of the lift by the inflow angle); it grows as R^3 for a given C_T.

Defaults (`default_coefficients`): from the rotor radius R (given, or from kn with a typical
C_T = 0.015, capped so the discs do not overlap and the tip stays below Mach 0.7 at max_speed),
sigma = 0.1, a = 5.7 /rad, C_d0 = 0.02, rho = 1.225 kg/m^3; flapping 0 (an articulated rotor would
have a1 / mu = 2 (4 theta / 3 - lambda_h), typically 0.6-0.9; stiff propellers a fraction of it);
body drag linear 0, quadratic 1/2 rho C_D A with C_D = 1 and frontal areas 0.06 s^2 (x, y) and 0.15
s^2 (z) for the vehicle's span s = 2 (largest hub distance + R). Every number in ``[aero]``
overrides its default.

Not modelled: the change of the rotor's reaction torque with inflow, ground effect, vortex ring
state (the linearisation holds for |v_axial| well below v_h), the hub moment of flapping, tilted
rotor axes, rotor-rotor interference. The loads are evaluated from the state at the start of the
step and held over it (as the rotor loads are), with the rotor speeds' mean over the step.
"""
from __future__ import annotations

import math

AIR_DENSITY = 1.225          # kg/m^3, ISA sea level
TYPICAL_CT = 0.015           # thrust coefficient T / (rho pi R^2 (n R)^2) of small propellers
SOLIDITY = 0.1
LIFT_SLOPE = 5.7             # 1/rad
PROFILE_DRAG = 0.02
SPEED_OF_SOUND = 340.0       # m/s


def default_radius(kn: float, max_speed: float, hub_spacing: float | None = None,
                   air_density: float = AIR_DENSITY) -> float:
    """A plausible rotor radius (m) for the thrust constant kn (N/(rad/s)^2): kn = C_T rho pi R^4
    with C_T = 0.015, at most 0.95 x half the smallest hub distance and at most the radius whose
    tip reaches Mach 0.7 at max_speed."""
    r = (kn / (TYPICAL_CT * air_density * math.pi)) ** 0.25
    if hub_spacing is not None and hub_spacing > 0.0:
        r = min(r, 0.95 * 0.5 * hub_spacing)
    if max_speed > 0.0:
        r = min(r, 0.7 * SPEED_OF_SOUND / max_speed)
    return r


def default_coefficients(rotor_radius: float, kn: float, max_speed: float, *, span: float | None = None,
                         air_density: float = AIR_DENSITY, solidity: float = SOLIDITY,
                         lift_slope: float = LIFT_SLOPE, profile_drag: float = PROFILE_DRAG) -> dict:
    """Default aerodynamic coefficients of one rotor of radius R (m) and thrust constant kn, from
    blade-element / momentum theory (see the module docstring).

    Returns rotor_drag c_d and inflow_thrust c_a (N per (rad/s) per (m/s)), flapping (0), and
    body_drag_linear / body_drag_quadratic (3 per body axis, N/(m/s) and N/(m/s)^2) for a vehicle of
    span `span` (m; default 4 R), plus the intermediate figures (ct, lambda_h, theta, eta, v_h_per_n,
    tip_mach at max_speed).
    """
    r, rho = float(rotor_radius), float(air_density)
    if not (r > 0.0 and kn > 0.0 and rho > 0.0):
        raise ValueError("rotor radius, kn and air density must be > 0")
    area = math.pi * r * r
    ct = kn / (rho * area * r * r)
    lam = math.sqrt(ct / 2.0)
    sa = solidity * lift_slope
    theta = 3.0 * (2.0 * ct / sa + lam / 2.0)
    eta = sa / (16.0 * lam + sa)
    c_a = eta * math.sqrt(2.0 * rho * area * kn)
    c_d = solidity / 4.0 * (profile_drag + lift_slope * theta * lam) * rho * area * r
    s = 4.0 * r if span is None else float(span)
    quad_xy = 0.5 * rho * 1.0 * 0.06 * s * s
    quad_z = 0.5 * rho * 1.0 * 0.15 * s * s
    return {"rotor_drag": c_d, "inflow_thrust": c_a, "flapping": 0.0,
            "body_drag_linear": (0.0, 0.0, 0.0), "body_drag_quadratic": (quad_xy, quad_xy, quad_z),
            "ct": ct, "lambda_h": lam, "theta": theta, "eta": eta,
            "v_h_per_n": math.sqrt(kn / (2.0 * rho * area)),
            "tip_mach": max_speed * r / SPEED_OF_SOUND}


def hover_damping(rotors, *, inflow_thrust: float, rotor_drag: float, flapping: float, rotor_radius: float,
                  kn: float, mass: float, gravity: float = 9.80665, com=(0.0, 0.0, 0.0)) -> tuple[float, float, float]:
    """(D_x, D_y, D_z) N m s/rad: the body-rate damping of the loads above, linearised at hover.

    At hover (no airspeed, equal rotor speeds n_h = sqrt(m g / (N kn)): the rotors' thrusts share
    the weight equally, exact for a CoM at the rotors' centroid) a small body rate w gives each hub
    the local airspeed w x r_i; the inflow term and the in-plane term are linear in it, so the torque
    about the CoM is -D w with

        D_x = n_h sum_i (c_a r_i,y^2 + c_d r_i,z^2),   D_y = n_h sum_i (c_a r_i,x^2 + c_d r_i,z^2),
        D_z = n_h c_d sum_i (r_i,x^2 + r_i,y^2),       c_d = rotor_drag + flapping kn / R,

    the diagonal of the linearisation (the cross terms -n_h c_a sum r_x r_y, -n_h c_d sum r_z r_x ...
    vanish for a symmetric frame).  The truth a learnt D is compared with.
    """
    if not (kn > 0.0 and mass > 0.0 and len(rotors) > 0):
        raise ValueError("hover damping needs kn > 0, mass > 0 and at least one rotor")
    n_h = math.sqrt(mass * gravity / (len(rotors) * kn))
    c_a = float(inflow_thrust)
    c_d = float(rotor_drag) + float(flapping) * kn / float(rotor_radius)
    cx, cy, cz = (float(v) for v in com)
    dx = dy = dz = 0.0
    for rotor in rotors:
        rx, ry, rz = rotor.position[0] - cx, rotor.position[1] - cy, rotor.position[2] - cz
        dx += c_a * ry * ry + c_d * rz * rz
        dy += c_a * rx * rx + c_d * rz * rz
        dz += c_d * (rx * rx + ry * ry)
    return n_h * dx, n_h * dy, n_h * dz


class Aero:
    """The aerodynamic loads of the module docstring for one vehicle (plain floats, per step).

    rotors       the airframe's rotors (positions relative to the reference point)
    rotor_drag   c_d, inflow_thrust c_a (N per rad/s per m/s), flapping (a1/mu), rotor_radius (m), kn
    body_drag_linear, body_drag_quadratic   (3,) per body axis; wind (3,) NED m/s
    com          the CoM relative to the reference point (body FRD, m)
    """

    def __init__(self, rotors, *, rotor_drag: float, inflow_thrust: float, flapping: float,
                 rotor_radius: float, kn: float, body_drag_linear=(0.0, 0.0, 0.0),
                 body_drag_quadratic=(0.0, 0.0, 0.0), wind=(0.0, 0.0, 0.0), com=(0.0, 0.0, 0.0)):
        self.rotors = tuple(rotors)
        self.rotor_drag = float(rotor_drag)
        self.inflow_thrust = float(inflow_thrust)
        self.flapping = float(flapping)
        self.rotor_radius = float(rotor_radius)
        # in-plane coefficient: H-force plus the flapped thrust's in-plane part
        self.c_d = self.rotor_drag + self.flapping * float(kn) / self.rotor_radius
        self.c_a = self.inflow_thrust
        self.body_lin = tuple(float(v) for v in body_drag_linear)
        self.body_quad = tuple(float(v) for v in body_drag_quadratic)
        self.wind = tuple(float(v) for v in wind)
        self.force = (0.0, 0.0, 0.0)
        self.torque = (0.0, 0.0, 0.0)
        self.set_com(com)

    def set_com(self, com) -> None:
        cx, cy, cz = (float(v) for v in com)
        self.arms = tuple((r.position[0] - cx, r.position[1] - cy, r.position[2] - cz) for r in self.rotors)

    def damping(self, speeds) -> tuple[float, float, float]:
        """(D_x, D_y, D_z) N m s: the rate damping about the CoM at these rotor speeds for a body
        with no airspeed (roll and pitch from the inflow term and, with hubs off the CoM's plane,
        from rotor drag; yaw from rotor drag)."""
        dx = dy = dz = 0.0
        for (rx, ry, rz), n in zip(self.arms, speeds):
            dx += self.c_a * n * ry * ry + self.c_d * n * rz * rz
            dy += self.c_a * n * rx * rx + self.c_d * n * rz * rz
            dz += self.c_d * n * (rx * rx + ry * ry)
        return dx, dy, dz

    def loads(self, body, old_speeds, new_speeds):
        """(fx, fy, fz, tx, ty, tz): body force (N) and torque about the CoM (N m), FRD, for the
        state of `body` now and the rotor speeds' mean over the step."""
        qw, qx, qy, qz = body.qw, body.qx, body.qy, body.qz
        wnx, wny, wnz = self.wind
        ux, uy, uz = body.vx - wnx, body.vy - wny, body.vz - wnz
        # v_b = R(q)^T (v - wind): the columns of R(q)
        vbx = (1.0 - 2.0 * (qy * qy + qz * qz)) * ux + 2.0 * (qx * qy + qw * qz) * uy + 2.0 * (qx * qz - qw * qy) * uz
        vby = 2.0 * (qx * qy - qw * qz) * ux + (1.0 - 2.0 * (qx * qx + qz * qz)) * uy + 2.0 * (qy * qz + qw * qx) * uz
        vbz = 2.0 * (qx * qz + qw * qy) * ux + 2.0 * (qy * qz - qw * qx) * uy + (1.0 - 2.0 * (qx * qx + qy * qy)) * uz
        wx, wy, wz = body.wx, body.wy, body.wz
        ncd, nca = -self.c_d, -self.c_a
        fx = fy = fz = tx = ty = tz = 0.0
        for (rx, ry, rz), n0, n1 in zip(self.arms, old_speeds, new_speeds):
            n = 0.5 * (n0 + n1)
            kd = ncd * n
            # local airspeed v_b + w x r_i, and the hub's force (-c_d n v_x, -c_d n v_y, -c_a n v_z)
            gx = kd * (vbx + (wy * rz - wz * ry))
            gy = kd * (vby + (wz * rx - wx * rz))
            gz = nca * n * (vbz + (wx * ry - wy * rx))
            fx += gx
            fy += gy
            fz += gz
            tx += ry * gz - rz * gy
            ty += rz * gx - rx * gz
            tz += rx * gy - ry * gx
        lin, quad = self.body_lin, self.body_quad
        sp = math.sqrt(vbx * vbx + vby * vby + vbz * vbz)
        fx -= (lin[0] + quad[0] * sp) * vbx
        fy -= (lin[1] + quad[1] * sp) * vby
        fz -= (lin[2] + quad[2] * sp) * vbz
        self.force = (fx, fy, fz)
        self.torque = (tx, ty, tz)
        return fx, fy, fz, tx, ty, tz
