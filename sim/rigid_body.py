"""Rigid-body dynamics of the vehicle: Newton-Euler, thesis eq. 3.1-3.3, fixed-step RK4.

State (all plain floats, SI):
    position    p  NED world frame, m (z is down; z = 0 is the ground, z < 0 above it)
    velocity    v  NED world frame, m/s
    attitude    q  unit quaternion (w, x, y, z) rotating body FRD vectors into NED: v_ned = R(q) v_frd
    body rates  w  (p, q, r) in body FRD, rad/s

Equations (eq. 3.1 written with the translational part in the world frame, which is equivalent to the
thesis's body-frame form m v_dot + w x m v = F):

    p_dot = v
    v_dot = R(q) F_b / m + (0, 0, g)                     g = 9.80665 m/s^2 along +z (down)
    q_dot = 1/2 q (x) (0, w)
    w_dot = J^-1 (tau - w x (J w + h_r))                 eq. 3.3 with the FULL cross term

h_r is the angular momentum of the spinning rotors expressed in the body frame (0 unless the propeller
gyroscopic term is enabled); -w x h_r is the gyroscopic torque of eq. 3.4. The reaction torque of
accelerating rotors (-dh_r/dt) is neglected, as in the thesis.

Inertia tensor convention (thesis eq. 5.2): the tensor is given by its entries,

    J = [[Jxx, Jxy, Jxz],
         [Jxy, Jyy, Jyz],
         [Jxz, Jyz, Jzz]]

i.e. the off-diagonal numbers ARE the tensor entries (for a mass distribution Jxy = -integral(x y dm));
they are not "products of inertia" to be negated. The parameter-vector order of eq. 5.3 is
(Jxx, Jyy, Jzz, Jyz, Jxz, Jxy). The inverse is precomputed whenever the mass properties change.

Ground contact: the vehicle rests on z = 0 (no penetration): while `on_ground`, position is held,
velocity and rates are zero and the attitude is level (yaw kept). It lifts off on the first step whose
thrust exceeds its weight. Touching down (z would become > 0) puts it back on the ground.

`rotational_only=True` is the thesis's test stand (simulation cases I-III): position and velocity are
frozen, there is no gravity and no ground; only q and w integrate.

The step is written in plain floats (no numpy): a 1 kHz step cannot afford numpy on
3-vectors (docs/architecture.md sec. 5).
"""
from __future__ import annotations

import math

GRAVITY = 9.80665  # m/s^2, standard gravity, along +z NED

Tensor = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


# ----------------------------------------------------------------------------------------------
# Inertia helpers (setup time; also used by the vehicle-file validation)
# ----------------------------------------------------------------------------------------------

def inertia_tensor(diagonal, products=(0.0, 0.0, 0.0)) -> Tensor:
    """Build the symmetric tensor from (Jxx, Jyy, Jzz) and the entries (Jyz, Jxz, Jxy) (eq. 5.2/5.3)."""
    jxx, jyy, jzz = (float(v) for v in diagonal)
    jyz, jxz, jxy = (float(v) for v in products)
    return ((jxx, jxy, jxz), (jxy, jyy, jyz), (jxz, jyz, jzz))


def tensor_to_vector(j: Tensor) -> tuple[float, float, float, float, float, float]:
    """(Jxx, Jyy, Jzz, Jyz, Jxz, Jxy), the parameter vector of eq. 5.3."""
    return (j[0][0], j[1][1], j[2][2], j[1][2], j[0][2], j[0][1])


def invert_symmetric(j: Tensor) -> Tensor:
    """Inverse of a symmetric 3x3 tensor by the adjugate (plain floats)."""
    a, b, c = j[0]
    _, d, e = j[1]
    f = j[2][2]
    # j = [[a, b, c], [b, d, e], [c, e, f]]
    c00 = d * f - e * e
    c01 = c * e - b * f
    c02 = b * e - c * d
    c11 = a * f - c * c
    c12 = b * c - a * e
    c22 = a * d - b * b
    det = a * c00 + b * c01 + c * c02
    if not det > 0.0:
        raise ValueError(f"inertia tensor is not positive definite (det = {det!r})")
    k = 1.0 / det
    return ((c00 * k, c01 * k, c02 * k), (c01 * k, c11 * k, c12 * k), (c02 * k, c12 * k, c22 * k))


def principal_moments(j: Tensor) -> tuple[float, float, float]:
    """Eigenvalues of the symmetric tensor, ascending (closed form, trigonometric method)."""
    a, b, c = j[0]
    d, e = j[1][1], j[1][2]
    f = j[2][2]
    p1 = b * b + c * c + e * e
    tr = a + d + f
    if p1 <= 1e-30 * max(1.0, tr * tr):
        return tuple(sorted((a, d, f)))  # type: ignore[return-value]
    qm = tr / 3.0
    p2 = (a - qm) ** 2 + (d - qm) ** 2 + (f - qm) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    # B = (J - qm I) / p ; r = det(B) / 2
    ba, bd, bf = (a - qm) / p, (d - qm) / p, (f - qm) / p
    bb, bc, be = b / p, c / p, e / p
    detb = ba * (bd * bf - be * be) - bb * (bb * bf - be * bc) + bc * (bb * be - bd * bc)
    r = max(-1.0, min(1.0, detb / 2.0))
    phi = math.acos(r) / 3.0
    l1 = qm + 2.0 * p * math.cos(phi)
    l3 = qm + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    l2 = tr - l1 - l3
    return tuple(sorted((l1, l2, l3)))  # type: ignore[return-value]


def inertia_problem(j: Tensor, rel_tol: float = 1e-9) -> str | None:
    """Why `j` cannot be the inertia tensor of a physical body, or None if it can.

    Checks: finite, symmetric, positive definite, and the triangle inequality (each moment is at
    most the sum of the other two) on both the diagonal entries and the principal moments.
    Equality is allowed (a flat plate); `rel_tol` absorbs rounding.
    """
    vals = [v for row in j for v in row]
    if not all(math.isfinite(v) for v in vals):
        return "entries must be finite"
    if j[0][1] != j[1][0] or j[0][2] != j[2][0] or j[1][2] != j[2][1]:
        return "tensor must be symmetric"
    diag = (j[0][0], j[1][1], j[2][2])
    if min(diag) <= 0.0:
        return f"diagonal entries must be > 0 kg m^2, got {diag!r}"
    m1 = j[0][0] * j[1][1] - j[0][1] ** 2
    det = (j[0][0] * (j[1][1] * j[2][2] - j[1][2] ** 2)
           - j[0][1] * (j[0][1] * j[2][2] - j[1][2] * j[0][2])
           + j[0][2] * (j[0][1] * j[1][2] - j[1][1] * j[0][2]))
    if m1 <= 0.0 or det <= 0.0:
        return "tensor must be positive definite"
    names = ("Jxx", "Jyy", "Jzz")
    scale = sum(diag)
    for i in range(3):
        others = diag[(i + 1) % 3] + diag[(i + 2) % 3]
        if diag[i] > others + rel_tol * scale:
            return (f"triangle inequality violated: {names[i]} = {diag[i]!r} > "
                    f"{names[(i + 1) % 3]} + {names[(i + 2) % 3]} = {others!r}")
    pm = principal_moments(j)
    if pm[2] > pm[0] + pm[1] + rel_tol * scale:
        return (f"triangle inequality violated by the principal moments {pm!r} "
                "(largest > sum of the other two)")
    return None


def parallel_axis(mass: float, offset) -> Tensor:
    """Inertia of a point mass at `offset` about the origin: m (|d|^2 I - d d^T) (tensor entries)."""
    dx, dy, dz = (float(v) for v in offset)
    d2 = dx * dx + dy * dy + dz * dz
    return ((mass * (d2 - dx * dx), -mass * dx * dy, -mass * dx * dz),
            (-mass * dx * dy, mass * (d2 - dy * dy), -mass * dy * dz),
            (-mass * dx * dz, -mass * dy * dz, mass * (d2 - dz * dz)))


def add_tensors(a: Tensor, b: Tensor, sign: float = 1.0) -> Tensor:
    return tuple(tuple(a[i][k] + sign * b[i][k] for k in range(3)) for i in range(3))  # type: ignore


# ----------------------------------------------------------------------------------------------
# Quaternion helpers (plain floats)
# ----------------------------------------------------------------------------------------------

def quat_to_dcm(q) -> Tensor:
    """R(q) rotating body FRD into NED (rows: N, E, D)."""
    w, x, y, z = q
    return ((1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
            (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
            (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)))


def quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX (yaw, pitch, roll) Euler angles in rad -> quaternion (w, x, y, z), body FRD -> NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quat_to_euler(q) -> tuple[float, float, float]:
    """Quaternion -> (roll, pitch, yaw) ZYX Euler angles, rad."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


# ----------------------------------------------------------------------------------------------
# The rigid body
# ----------------------------------------------------------------------------------------------

class RigidBody:
    """Newton-Euler rigid body (eq. 3.1-3.3) integrated with fixed-step RK4 in plain floats.

    `step(fx, fy, fz, tx, ty, tz, dt, hz)` advances by `dt` with the body force (N, FRD), body torque
    (N m, FRD) and rotor angular momentum `hz` (kg m^2/s along body z; 0 = no gyroscopic term) held
    constant over the step.
    """

    def __init__(self, mass: float, inertia: Tensor, *, position=(0.0, 0.0, 0.0),
                 velocity=(0.0, 0.0, 0.0), quaternion=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0),
                 rotational_only: bool = False, ground: bool = True, gravity: float = GRAVITY):
        self.rotational_only = bool(rotational_only)
        self.ground = bool(ground) and not self.rotational_only
        self.gravity = 0.0 if self.rotational_only else float(gravity)
        self.px, self.py, self.pz = (float(v) for v in position)
        self.vx, self.vy, self.vz = (float(v) for v in velocity)
        n = math.sqrt(sum(float(v) ** 2 for v in quaternion))
        self.qw, self.qx, self.qy, self.qz = (float(v) / n for v in quaternion)
        self.wx, self.wy, self.wz = (float(v) for v in rates)
        # world-frame acceleration over the last step (m/s^2), for the accelerometer
        self.ax = self.ay = self.az = 0.0
        self.set_mass_properties(mass, inertia)
        self.on_ground = False
        if self.ground and self.pz >= 0.0:
            self._rest_on_ground()

    # -- mass properties ------------------------------------------------------------------------
    def set_mass_properties(self, mass: float, inertia: Tensor) -> None:
        """Change mass (kg) and inertia tensor about the CoM (kg m^2, eq. 5.2 entries)."""
        if not mass > 0.0:
            raise ValueError(f"mass must be > 0 kg, got {mass!r}")
        problem = inertia_problem(inertia)
        if problem:
            raise ValueError(f"inertia: {problem}")
        self.mass = float(mass)
        self.inertia = tuple(tuple(float(v) for v in row) for row in inertia)
        self.inertia_inv = invert_symmetric(self.inertia)

    def shift_reference(self, dx: float, dy: float, dz: float) -> None:
        """Move the tracked point (the CoM) by the body vector d: position += R(q) d."""
        r = quat_to_dcm((self.qw, self.qx, self.qy, self.qz))
        self.px += r[0][0] * dx + r[0][1] * dy + r[0][2] * dz
        self.py += r[1][0] * dx + r[1][1] * dy + r[1][2] * dz
        if not self.rotational_only:
            self.pz += r[2][0] * dx + r[2][1] * dy + r[2][2] * dz
        if self.on_ground:
            self.pz = 0.0

    # -- accessors -------------------------------------------------------------------------------
    @property
    def position(self) -> tuple[float, float, float]:
        return (self.px, self.py, self.pz)

    @property
    def velocity(self) -> tuple[float, float, float]:
        return (self.vx, self.vy, self.vz)

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        return (self.qw, self.qx, self.qy, self.qz)

    @property
    def rates(self) -> tuple[float, float, float]:
        return (self.wx, self.wy, self.wz)

    @property
    def acceleration(self) -> tuple[float, float, float]:
        """World-frame (NED) acceleration over the last step, m/s^2."""
        return (self.ax, self.ay, self.az)

    def kinetic_energy(self) -> float:
        """Rotational kinetic energy 1/2 w . J w, J."""
        return 0.5 * sum(w * h for w, h in zip(self.rates, self.body_angular_momentum()))

    def body_angular_momentum(self) -> tuple[float, float, float]:
        j = self.inertia
        w = self.rates
        return tuple(j[i][0] * w[0] + j[i][1] * w[1] + j[i][2] * w[2] for i in range(3))  # type: ignore

    def world_angular_momentum(self) -> tuple[float, float, float]:
        r = quat_to_dcm(self.quaternion)
        h = self.body_angular_momentum()
        return tuple(r[i][0] * h[0] + r[i][1] * h[1] + r[i][2] * h[2] for i in range(3))  # type: ignore

    def set_state(self, *, position=None, velocity=None, quaternion=None, rates=None) -> None:
        if position is not None:
            self.px, self.py, self.pz = (float(v) for v in position)
        if velocity is not None:
            self.vx, self.vy, self.vz = (float(v) for v in velocity)
        if quaternion is not None:
            n = math.sqrt(sum(float(v) ** 2 for v in quaternion))
            self.qw, self.qx, self.qy, self.qz = (float(v) / n for v in quaternion)
        if rates is not None:
            self.wx, self.wy, self.wz = (float(v) for v in rates)
        self.on_ground = False
        if self.ground and self.pz >= 0.0:
            self._rest_on_ground()

    # -- ground ----------------------------------------------------------------------------------
    def _rest_on_ground(self) -> None:
        self.on_ground = True
        self.pz = 0.0
        self.vx = self.vy = self.vz = 0.0
        self.wx = self.wy = self.wz = 0.0
        w, x, y, z = self.qw, self.qx, self.qy, self.qz
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        self.qw, self.qx, self.qy, self.qz = math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)
        self.ax = self.ay = self.az = 0.0

    # -- integration -----------------------------------------------------------------------------
    def step(self, fx: float, fy: float, fz: float, tx: float, ty: float, tz: float,
             dt: float, hz: float = 0.0) -> None:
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

        # RK4 of q_dot = 1/2 q (x) (0, w), w_dot = J^-1 (tau - w x (J w + h_r)), the four stages written
        # out in plain floats (no closure, no tuples: about twice as fast; tests compare the result with
        # the straightforward version bit for bit).
        qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
        wx, wy, wz = self.wx, self.wy, self.wz
        h2 = 0.5 * dt
        # stage 1 (the derivative of the original closure rot(), inlined: same operations, same order)
        dqw1 = -0.5 * (qx * wx + qy * wy + qz * wz)
        dqx1 = 0.5 * (qw * wx + qy * wz - qz * wy)
        dqy1 = 0.5 * (qw * wy - qx * wz + qz * wx)
        dqz1 = 0.5 * (qw * wz + qx * wy - qy * wx)
        hx = j00 * wx + j01 * wy + j02 * wz
        hy = j01 * wx + j11 * wy + j12 * wz
        hzz = j02 * wx + j12 * wy + j22 * wz + hz
        ux = tx - (wy * hzz - wz * hy)
        uy = ty - (wz * hx - wx * hzz)
        uz = tz - (wx * hy - wy * hx)
        dwx1 = i00 * ux + i01 * uy + i02 * uz
        dwy1 = i01 * ux + i11 * uy + i12 * uz
        dwz1 = i02 * ux + i12 * uy + i22 * uz
        # stage 2
        qw2 = qw + h2 * dqw1
        qx2 = qx + h2 * dqx1
        qy2 = qy + h2 * dqy1
        qz2 = qz + h2 * dqz1
        wx2 = wx + h2 * dwx1
        wy2 = wy + h2 * dwy1
        wz2 = wz + h2 * dwz1
        dqw2 = -0.5 * (qx2 * wx2 + qy2 * wy2 + qz2 * wz2)
        dqx2 = 0.5 * (qw2 * wx2 + qy2 * wz2 - qz2 * wy2)
        dqy2 = 0.5 * (qw2 * wy2 - qx2 * wz2 + qz2 * wx2)
        dqz2 = 0.5 * (qw2 * wz2 + qx2 * wy2 - qy2 * wx2)
        hx = j00 * wx2 + j01 * wy2 + j02 * wz2
        hy = j01 * wx2 + j11 * wy2 + j12 * wz2
        hzz = j02 * wx2 + j12 * wy2 + j22 * wz2 + hz
        ux = tx - (wy2 * hzz - wz2 * hy)
        uy = ty - (wz2 * hx - wx2 * hzz)
        uz = tz - (wx2 * hy - wy2 * hx)
        dwx2 = i00 * ux + i01 * uy + i02 * uz
        dwy2 = i01 * ux + i11 * uy + i12 * uz
        dwz2 = i02 * ux + i12 * uy + i22 * uz
        # stage 3
        qw3 = qw + h2 * dqw2
        qx3 = qx + h2 * dqx2
        qy3 = qy + h2 * dqy2
        qz3 = qz + h2 * dqz2
        wx3 = wx + h2 * dwx2
        wy3 = wy + h2 * dwy2
        wz3 = wz + h2 * dwz2
        dqw3 = -0.5 * (qx3 * wx3 + qy3 * wy3 + qz3 * wz3)
        dqx3 = 0.5 * (qw3 * wx3 + qy3 * wz3 - qz3 * wy3)
        dqy3 = 0.5 * (qw3 * wy3 - qx3 * wz3 + qz3 * wx3)
        dqz3 = 0.5 * (qw3 * wz3 + qx3 * wy3 - qy3 * wx3)
        hx = j00 * wx3 + j01 * wy3 + j02 * wz3
        hy = j01 * wx3 + j11 * wy3 + j12 * wz3
        hzz = j02 * wx3 + j12 * wy3 + j22 * wz3 + hz
        ux = tx - (wy3 * hzz - wz3 * hy)
        uy = ty - (wz3 * hx - wx3 * hzz)
        uz = tz - (wx3 * hy - wy3 * hx)
        dwx3 = i00 * ux + i01 * uy + i02 * uz
        dwy3 = i01 * ux + i11 * uy + i12 * uz
        dwz3 = i02 * ux + i12 * uy + i22 * uz
        # stage 4
        qw4 = qw + dt * dqw3
        qx4 = qx + dt * dqx3
        qy4 = qy + dt * dqy3
        qz4 = qz + dt * dqz3
        wx4 = wx + dt * dwx3
        wy4 = wy + dt * dwy3
        wz4 = wz + dt * dwz3
        dqw4 = -0.5 * (qx4 * wx4 + qy4 * wy4 + qz4 * wz4)
        dqx4 = 0.5 * (qw4 * wx4 + qy4 * wz4 - qz4 * wy4)
        dqy4 = 0.5 * (qw4 * wy4 - qx4 * wz4 + qz4 * wx4)
        dqz4 = 0.5 * (qw4 * wz4 + qx4 * wy4 - qy4 * wx4)
        hx = j00 * wx4 + j01 * wy4 + j02 * wz4
        hy = j01 * wx4 + j11 * wy4 + j12 * wz4
        hzz = j02 * wx4 + j12 * wy4 + j22 * wz4 + hz
        ux = tx - (wy4 * hzz - wz4 * hy)
        uy = ty - (wz4 * hx - wx4 * hzz)
        uz = tz - (wx4 * hy - wy4 * hx)
        dwx4 = i00 * ux + i01 * uy + i02 * uz
        dwy4 = i01 * ux + i11 * uy + i12 * uz
        dwz4 = i02 * ux + i12 * uy + i22 * uz

        h6 = dt / 6.0
        nqw = qw + h6 * (dqw1 + 2.0 * (dqw2 + dqw3) + dqw4)
        nqx = qx + h6 * (dqx1 + 2.0 * (dqx2 + dqx3) + dqx4)
        nqy = qy + h6 * (dqy1 + 2.0 * (dqy2 + dqy3) + dqy4)
        nqz = qz + h6 * (dqz1 + 2.0 * (dqz2 + dqz3) + dqz4)
        self.wx = wx + h6 * (dwx1 + 2.0 * (dwx2 + dwx3) + dwx4)
        self.wy = wy + h6 * (dwy1 + 2.0 * (dwy2 + dwy3) + dwy4)
        self.wz = wz + h6 * (dwz1 + 2.0 * (dwz2 + dwz3) + dwz4)
        n = 1.0 / math.sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)
        self.qw, self.qx, self.qy, self.qz = nqw * n, nqx * n, nqy * n, nqz * n

        if self.rotational_only:
            return

        # Translational RK4: v_dot = R(q(t)) F_b / m + g depends on time only through the stage
        # attitudes above (q1, q2, q3, q4), p_dot = v.
        im = 1.0 / self.mass
        g = self.gravity

        if fx == 0.0 and fy == 0.0 and fz == 0.0:
            b1x = b2x = b3x = b4x = 0.0
            b1y = b2y = b3y = b4y = 0.0
            b1z = b2z = b3z = b4z = g
        else:
            # R(q) F_b / m + g at the four stage attitudes (unnormalised; error O(dt^5), renormalised anyway)
            b1x = ((1.0 - 2.0 * (qy * qy + qz * qz)) * fx + 2.0 * (qx * qy - qw * qz) * fy
                   + 2.0 * (qx * qz + qw * qy) * fz) * im
            b1y = (2.0 * (qx * qy + qw * qz) * fx + (1.0 - 2.0 * (qx * qx + qz * qz)) * fy
                   + 2.0 * (qy * qz - qw * qx) * fz) * im
            b1z = (2.0 * (qx * qz - qw * qy) * fx + 2.0 * (qy * qz + qw * qx) * fy
                   + (1.0 - 2.0 * (qx * qx + qy * qy)) * fz) * im + g
            b2x = ((1.0 - 2.0 * (qy2 * qy2 + qz2 * qz2)) * fx + 2.0 * (qx2 * qy2 - qw2 * qz2) * fy
                   + 2.0 * (qx2 * qz2 + qw2 * qy2) * fz) * im
            b2y = (2.0 * (qx2 * qy2 + qw2 * qz2) * fx + (1.0 - 2.0 * (qx2 * qx2 + qz2 * qz2)) * fy
                   + 2.0 * (qy2 * qz2 - qw2 * qx2) * fz) * im
            b2z = (2.0 * (qx2 * qz2 - qw2 * qy2) * fx + 2.0 * (qy2 * qz2 + qw2 * qx2) * fy
                   + (1.0 - 2.0 * (qx2 * qx2 + qy2 * qy2)) * fz) * im + g
            b3x = ((1.0 - 2.0 * (qy3 * qy3 + qz3 * qz3)) * fx + 2.0 * (qx3 * qy3 - qw3 * qz3) * fy
                   + 2.0 * (qx3 * qz3 + qw3 * qy3) * fz) * im
            b3y = (2.0 * (qx3 * qy3 + qw3 * qz3) * fx + (1.0 - 2.0 * (qx3 * qx3 + qz3 * qz3)) * fy
                   + 2.0 * (qy3 * qz3 - qw3 * qx3) * fz) * im
            b3z = (2.0 * (qx3 * qz3 - qw3 * qy3) * fx + 2.0 * (qy3 * qz3 + qw3 * qx3) * fy
                   + (1.0 - 2.0 * (qx3 * qx3 + qy3 * qy3)) * fz) * im + g
            b4x = ((1.0 - 2.0 * (qy4 * qy4 + qz4 * qz4)) * fx + 2.0 * (qx4 * qy4 - qw4 * qz4) * fy
                   + 2.0 * (qx4 * qz4 + qw4 * qy4) * fz) * im
            b4y = (2.0 * (qx4 * qy4 + qw4 * qz4) * fx + (1.0 - 2.0 * (qx4 * qx4 + qz4 * qz4)) * fy
                   + 2.0 * (qy4 * qz4 - qw4 * qx4) * fz) * im
            b4z = (2.0 * (qx4 * qz4 - qw4 * qy4) * fx + 2.0 * (qy4 * qz4 + qw4 * qx4) * fy
                   + (1.0 - 2.0 * (qx4 * qx4 + qy4 * qy4)) * fz) * im + g
        vx, vy, vz = self.vx, self.vy, self.vz
        # k_p stages: v, v + h/2 b1, v + h/2 b2, v + h b3
        self.px += dt * vx + dt * h6 * (b1x + b2x + b3x)
        self.py += dt * vy + dt * h6 * (b1y + b2y + b3y)
        self.pz += dt * vz + dt * h6 * (b1z + b2z + b3z)
        self.ax = (b1x + 2.0 * (b2x + b3x) + b4x) / 6.0
        self.ay = (b1y + 2.0 * (b2y + b3y) + b4y) / 6.0
        self.az = (b1z + 2.0 * (b2z + b3z) + b4z) / 6.0
        self.vx = vx + dt * self.ax
        self.vy = vy + dt * self.ay
        self.vz = vz + dt * self.az

        if self.ground and self.pz > 0.0:
            self._rest_on_ground()
