"""Many simulated vehicles at once: the plant of ``sim.vehicle.Vehicle`` vectorised over numpy arrays (N, ...).

For batch sweeps (``harness.sweep``, ``arc-sweep``): N vehicles of one airframe geometry, each with
its own inertia tensor, rotor gain and time constant, gyro bias and noise, stepped together.  The
arithmetic is the scalar code's, operation for operation and in the same order (motors: clamp,
exact PT1 ``n + (K c - n) (-expm1(-dt/T))``, loads from the trapezoid mean of n^2; rigid body:
RK4 of eq. 3.1-3.3 with the full cross term, stage by stage as ``sim.rigid_body``; gyro: truth +
bias + noise, then quantisation), except that the four load sums over the rotors are one matrix
product (an ulp of difference) and, for a batch without products of inertia, the off-diagonal
terms (exact zeros) are left out of J w and J^-1 u; every transcendental coefficient is computed with ``math``
as the scalar code does: a noise-free batch of one follows ``Vehicle`` to ~1e-15 (tests: within
1e-9 over 10 s).  Arrays are laid out (component, vehicle), e.g. the rates are (3, N), rotor
speeds (R, N), so each line below is one numpy operation on N values.

What is not here (yet): translation, gravity and ground contact (the ``Vehicle(rotational_only=
True)`` test stand of the thesis's cases I-III is what the gain studies use), the battery (it does
not act on the dynamics), payload events and the propeller gyroscopic term.  Noise comes from a
seeded numpy generator (``Vehicle`` uses ``random.Random``: a noisy batch is statistically, not
sample-for-sample, the scalar run), drawn in blocks so a run is deterministic for a seed.
Nor the vehicle file's optional effects: a file with an enabled ``[aero]`` table, a motor dead
time, per-motor time constants or gains (lists or a spread), a gyro low-pass or delay, or a
centre-of-mass offset is refused with ValueError naming them (``unsupported_effects``); the ESC
telemetry rate does not concern the plant.

Never imports ``onboard`` (the plant stays independent of the model the controller holds).
"""

from __future__ import annotations

import math

import numpy as np

from sim.rigid_body import inertia_tensor, invert_symmetric
from sim.vehicle_file import VehicleConfig, load_vehicle

__all__ = ["BatchPlant"]

_NOISE_BLOCK = 256  # gyro noise is drawn for this many steps at a time
_YZX = [1, 2, 0]    # row permutations for the cross product w x h
_ZXY = [2, 0, 1]


def unsupported_effects(config: VehicleConfig) -> list[str]:
    """The vehicle-file keys of ``config`` whose effects the batch plant does not model."""
    out = []
    if config.aero_on:
        out.append("[aero]")
    mc, sc = config.motors, config.sensors
    if mc.dead_time > 0.0:
        out.append("motors.dead_time")
    if mc.time_constants is not None:
        out.append("motors.time_constants" if mc.time_constant_spread == 0.0 else "motors.time_constant_spread")
    if mc.gains is not None:
        out.append("motors.gains" if mc.gain_spread == 0.0 else "motors.gain_spread")
    if sc.gyro_lowpass_hz > 0.0:
        out.append("sensors.gyro_lowpass_hz")
    if sc.gyro_delay > 0.0:
        out.append("sensors.gyro_delay")
    if any(config.com):
        out.append("vehicle.com")
    return out


def _per_vehicle(value, n: int, default, name: str) -> np.ndarray:
    """A scalar or an (N,) array of floats, broadcast to (N,)."""
    v = np.asarray(default if value is None else value, dtype=float)
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {v.shape}")
    return v


class BatchPlant:
    """N rotational-dynamics vehicles (the test stand); see the module docstring.

    config        a VehicleConfig (or a shipped vehicle name / path): the geometry, kn, km, speed
                  limits, and the defaults of everything below
    inertia       (N, 3) diagonal or (N, 6) (Jxx, Jyy, Jzz, Jyz, Jxz, Jxy) per vehicle, kg m^2
    motor_gain    K of each vehicle's rotors (N,) ; motor_tau  their time constant T (N,), s
    gyro_noise    1-sigma per sample (N,), rad/s ; gyro_bias (N, 3), rad/s ; gyro_quantization (N,)
    motor_dynamics False: the rotors follow the command at once (thesis case I)
    rates         initial body rates (N, 3), rad/s
    """

    def __init__(self, config, n: int, *, dt: float = 0.001, inertia=None, motor_gain=None, motor_tau=None,
                 gyro_noise=None, gyro_bias=None, gyro_quantization=None, motor_dynamics: bool = True,
                 rates=None, seed: int = 0, rotational_only: bool = True) -> None:
        if not rotational_only:
            raise NotImplementedError("the batch plant integrates rotational dynamics only (the test stand)")
        if not isinstance(config, VehicleConfig):
            config = load_vehicle(config)
        unsupported = unsupported_effects(config)
        if unsupported:
            raise ValueError(f"the batch plant does not model {', '.join(unsupported)} "
                             f"(vehicle {config.name!r}): run such vehicles with sim.vehicle.Vehicle")
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt must be > 0 s and finite, got {dt!r}")
        self.config = config
        self.n = n = int(n)
        af = config.airframe
        self.n_rotors = len(af.rotors)
        self.max_speed = float(af.max_speed)
        self.min_speed = float(af.min_speed)
        self.kn = float(af.kn)
        self.dt = float(dt)
        self.dt_us = int(round(dt * 1e6))
        self.time_us = 0
        self.motor_dynamics = bool(motor_dynamics)

        # Inertia per vehicle: tensor entries and the inverse, as RigidBody.set_mass_properties.
        if inertia is None:
            rows = [tuple(config.inertia) + tuple(config.products)] * n
        else:
            arr = np.asarray(inertia, dtype=float)
            if arr.shape == (n, 3):
                arr = np.hstack([arr, np.zeros((n, 3))])
            if arr.shape != (n, 6):
                raise ValueError(f"inertia must have shape ({n}, 3) or ({n}, 6), got {arr.shape}")
            rows = [tuple(float(x) for x in row) for row in arr]
        j = np.empty((6, n))   # j00, j01, j02, j11, j12, j22
        ji = np.empty((6, n))
        for k, (jxx, jyy, jzz, jyz, jxz, jxy) in enumerate(rows):
            t = inertia_tensor((jxx, jyy, jzz), (jyz, jxz, jxy))
            inv = invert_symmetric(t)
            j[:, k] = (t[0][0], t[0][1], t[0][2], t[1][1], t[1][2], t[2][2])
            ji[:, k] = (inv[0][0], inv[0][1], inv[0][2], inv[1][1], inv[1][2], inv[2][2])
        self.inertia = j
        self.inertia_inv = ji
        # columns of J and J^-1 as (3, N) arrays (the tensors are symmetric: column c = row c)
        self._jcols = [np.array([j[0], j[1], j[2]]), np.array([j[1], j[3], j[4]]), np.array([j[2], j[4], j[5]])]
        self._icols = [np.array([ji[0], ji[1], ji[2]]), np.array([ji[1], ji[3], ji[4]]), np.array([ji[2], ji[4], ji[5]])]
        self._diagonal = not (np.any(j[1]) or np.any(j[2]) or np.any(j[4]))
        self._jdiag = np.array([j[0], j[3], j[5]])
        self._idiag = np.array([ji[0], ji[3], ji[5]])

        # Rotors (sim.motors.Motors): gain, exact-PT1 coefficient, load coefficients about the CoM.
        self.motor_gain = _per_vehicle(motor_gain, n, config.motors.gain, "motor_gain")
        tau = _per_vehicle(motor_tau, n, config.motors.time_constant, "motor_tau")
        if self.motor_dynamics and not np.all(tau > 0.0):
            raise ValueError("motor time constants must be > 0 s")
        self.motor_tau = tau
        self._alpha = np.array([-math.expm1(-self.dt / float(t)) for t in tau]) if self.motor_dynamics else None
        kn, km = self.kn, float(af.km)
        self._cl = [-(r.position[1] - 0.0) * kn for r in af.rotors]
        self._cm = [(r.position[0] - 0.0) * kn for r in af.rotors]
        self._cn = [r.yaw_sign * km * kn for r in af.rotors]
        self._load_matrix = np.array([[1.0] * self.n_rotors, self._cl, self._cm, self._cn])
        self.speeds = np.zeros((self.n_rotors, n))
        self.thrust = np.zeros(n)
        self.torque = np.zeros((3, n))

        # Attitude and rates, stacked: y = (qw, qx, qy, qz, wx, wy, wz) x N.
        self.y = np.zeros((7, n))
        self.y[0] = 1.0
        if rates is not None:
            self.y[4:] = np.asarray(rates, dtype=float).T
        self._k = [np.empty((7, n)) for _ in range(4)]
        self._stage = np.empty((7, n))
        self._scratch = (np.empty(n), np.empty(n))

        # Gyro.
        sc = config.sensors
        self.gyro_noise = _per_vehicle(gyro_noise, n, sc.gyro_noise, "gyro_noise")
        self.gyro_quantization = _per_vehicle(gyro_quantization, n, sc.gyro_quantization, "gyro_quantization")
        bias = np.asarray(sc.gyro_bias if gyro_bias is None else gyro_bias, dtype=float)
        self.gyro_bias = np.broadcast_to(bias.T if bias.ndim == 2 else bias[:, None], (3, n)).copy()
        self._noisy = bool(np.any(self.gyro_noise > 0.0))
        self._quantised = bool(np.any(self.gyro_quantization > 0.0))
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._noise = None
        self._noise_i = _NOISE_BLOCK

    # ------------------------------------------------------------------ sensors
    def gyro(self) -> np.ndarray:
        """(3, N) gyro samples now: truth + bias + N(0, sigma^2), quantised (sim.sensors.Sensors.gyro)."""
        w = self.w
        out = w + self.gyro_bias
        if self._noisy:
            if self._noise_i >= _NOISE_BLOCK:
                self._noise = self._rng.standard_normal((_NOISE_BLOCK, 3, self.n))
                self._noise_i = 0
            out += self._noise[self._noise_i] * self.gyro_noise
            self._noise_i += 1
        if self._quantised:
            qz = self.gyro_quantization
            on = qz > 0.0
            safe = np.where(on, qz, 1.0)
            out = np.where(on, np.floor(out / safe + 0.5) * safe, out)
        return out

    # ------------------------------------------------------------------ the tick
    def step(self, controls) -> None:
        """Advance by dt with normalised commands (R', N), R' >= R (extra rows ignored), in [0, 1]."""
        c = np.asarray(controls, dtype=float)[: self.n_rotors]
        # Vehicle.step's sanitising: NaN and negative -> 0, > 1 -> 1, +inf -> 0 (skipped when all are in range).
        if not (c.min() >= 0.0 and c.max() <= 1.0):
            c = np.where(c >= 0.0, np.where(c > 1.0, np.where(c < math.inf, 1.0, 0.0), c), 0.0)
        c = c * self.max_speed
        lo, hi = self.min_speed, self.max_speed
        old = self.speeds
        cmd = np.minimum(np.maximum(c, lo), hi)  # lo if c < lo else hi if c > hi else c (finite c)
        new = old + (self.motor_gain * cmd - old) * self._alpha if self.motor_dynamics else cmd
        self.speeds = new
        sq = 0.5 * (old * old + new * new)
        # (sum n^2, L, M, N) = C sq, C rows (1, cl_i), (cm_i), (cn_i): Motors.step's four sums as one
        # matrix product (summation order may differ from the scalar loop by an ulp)
        loads = self._load_matrix @ sq
        self.thrust = self.kn * loads[0]
        self._rotate(loads[1:])
        self.time_us += self.dt_us

    def _deriv(self, y, k, tau) -> None:
        """k = d/dt of y = (q, w) (7, N): RigidBody.step's stage derivative (hz = 0), written into k.

        q_dot = 1/2 q (x) (0, w) row by row; h = J w and w_dot = J^-1 (tau - w x h) on (3, N) arrays,
        column by column of J (the scalar code's sums, in its order, for every vehicle at once).
        """
        qw, qx, qy, qz, wx, wy, wz = y
        a, b = self._scratch   # two (N,) rows: every product and sum below is written into them
        mul, add, sub = np.multiply, np.add, np.subtract
        # q_dot rows: -1/2 (qx wx + qy wy + qz wz), 1/2 (qw wx + qy wz - qz wy), 1/2 (qw wy - qx wz + qz wx),
        # 1/2 (qw wz + qx wy - qy wx), summed left to right as written
        add(mul(qx, wx, out=a), mul(qy, wy, out=b), out=a)
        add(a, mul(qz, wz, out=b), out=a)
        mul(-0.5, a, out=k[0])
        add(mul(qw, wx, out=a), mul(qy, wz, out=b), out=a)
        sub(a, mul(qz, wy, out=b), out=a)
        mul(0.5, a, out=k[1])
        sub(mul(qw, wy, out=a), mul(qx, wz, out=b), out=a)
        add(a, mul(qz, wx, out=b), out=a)
        mul(0.5, a, out=k[2])
        add(mul(qw, wz, out=a), mul(qx, wy, out=b), out=a)
        sub(a, mul(qy, wx, out=b), out=a)
        mul(0.5, a, out=k[3])
        w = y[4:]
        if self._diagonal:
            # no products of inertia in the batch: the off-diagonal terms of J w and J^-1 u are
            # exact zeros (x + 0.0 = x), so they are left out; u = tau - w x h row by row
            # (w x h = (wy hz - wz hy, wz hx - wx hz, wx hy - wy hx)), w_dot = J^-1 u
            jx, jy, jz = self._jdiag
            ix, iy, iz = self._idiag
            hx, hy, hz = jx * wx, jy * wy, jz * wz
            tx, ty, tz = tau
            sub(mul(wy, hz, out=a), mul(wz, hy, out=b), out=a)
            mul(ix, sub(tx, a, out=a), out=k[4])
            sub(mul(wz, hx, out=a), mul(wx, hz, out=b), out=a)
            mul(iy, sub(ty, a, out=a), out=k[5])
            sub(mul(wx, hy, out=a), mul(wy, hx, out=b), out=a)
            mul(iz, sub(tz, a, out=a), out=k[6])
            return
        j0, j1, j2 = self._jcols
        h = j0 * wx + j1 * wy + j2 * wz                      # (hx, hy, hz)
        u = tau - (w[_YZX] * h[_ZXY] - w[_ZXY] * h[_YZX])    # tau - w x h
        i0, i1, i2 = self._icols
        np.add(i0 * u[0] + i1 * u[1], i2 * u[2], out=k[4:])

    def _rotate(self, tau) -> None:
        """RigidBody.step, rotational part, for every vehicle: RK4 stages on the stacked state (7, N)."""
        dt = self.dt
        h2 = 0.5 * dt
        y = self.y
        k1, k2, k3, k4 = self._k
        mul, add = np.multiply, np.add
        stage = self._stage  # the stage states y + h k in one buffer (the same sums, no temporaries)
        self._deriv(y, k1, tau)
        add(y, mul(h2, k1, out=stage), out=stage)
        self._deriv(stage, k2, tau)
        add(y, mul(h2, k2, out=stage), out=stage)
        self._deriv(stage, k3, tau)
        add(y, mul(dt, k3, out=stage), out=stage)
        self._deriv(stage, k4, tau)
        h6 = dt / 6.0
        acc = add(k2, k3, out=stage)          # y + h6 (k1 + 2 (k2 + k3) + k4)
        add(k1, mul(2.0, acc, out=acc), out=acc)
        add(acc, k4, out=acc)
        y = add(y, mul(h6, acc, out=acc))
        q = y[:4]
        q *= 1.0 / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        self.y = y

    @property
    def q(self) -> np.ndarray:
        """Attitude quaternions (4, N), (w, x, y, z) body FRD -> NED."""
        return self.y[:4]

    @property
    def w(self) -> np.ndarray:
        """Body rates (3, N), rad/s."""
        return self.y[4:]

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        return self.time_us * 1e-6

    def esc_rpm(self) -> np.ndarray:
        """(R, N) rotor speeds as ESC_STATUS carries them: whole RPM (round half to even, as Python's round)."""
        return np.rint(self.speeds * (60.0 / (2.0 * math.pi)))
