"""Rotors: actuator dynamics (thesis sec. 3.4), thrust, torques and rotor angular momentum.

Actuator dynamics: each rotor is a first-order lag (PT1) with gain K and time constant T,

    n_dot = (K n_cmd - n) / T                      (Hummingbird: T = 0.05 s, K = 0.9, fig. 3.4)

integrated exactly for a command held over the step: n += (K n_cmd - n) (1 - exp(-dt / T)).
n_cmd is clamped to [min_speed, max_speed] first. With `dynamics=False` (thesis simulation case I)
the rotor follows the command instantly and exactly, n = n_cmd: the gain is ignored as well, so that
case I is an ideal actuator.

Loads (eq. 3.7-3.13 generalised to any rotor layout, see sim/airframe.py for the derivation):
    thrust of rotor i  T_i = kn n_i^2 along body -z
    torque             r_i x (0, 0, -T_i) = (-(y_i - c_y) T_i, (x_i - c_x) T_i, 0) about the CoM c
    reaction torque    +km T_i about body z for a ccw rotor, -km T_i for a cw rotor

Propeller gyroscopic effect (eq. 3.4): a rotor spinning at n about body z has angular momentum
Jr n along +z (down) if it turns clockwise seen from above and along -z if counter-clockwise, so
the rotors carry h_r = (0, 0, Jr sum_i d_i n_i), d_i = +1 cw, -1 ccw, and the body feels
-w x h_r = Jr (sum_ccw n - sum_cw n) w x e_z. For the quad-plus (rotors 2, 4 ccw) that is
eq. 3.4: tau = Jr w x (0, 0, 1) sum_i (-1)^i n_i, i.e. L = +Jr q Omega, M = -Jr p Omega with
Omega = -n1 + n2 - n3 + n4 (the thesis prints eq. 3.5 with the opposite sign of L; eq. 3.4 and 3.6
agree with the physics used here). The rigid body applies it (sim/rigid_body.py, h_r).

Loads for the rigid-body step are averaged over the step: thrust and torques from the mean of
n_i^2 at the start and end of the step (trapezoid), h_r from the mean of n_i.

Optional (off by default; the step is then the plain one above, bit for bit):
* per-motor time constants T_i and gains K_i (`time_constants`, `gains`);
* a dead time D (transport delay of the command before the lag, as an ESC's input filter and
  PWM/DShot frame add): the command issued for the step starting at t acts over [t + D, t + D + dt].
  With D = m dt + f dt (m whole steps, 0 <= f < 1) the step starting at t_k sees the command of
  step k - m - 1 for its first f dt and that of step k - m for the rest; the PT1 is integrated
  exactly over both parts: n' = n + (K c1 - n)(1 - exp(-f dt / T)), then
  n'' = n' + (K c2 - n')(1 - exp(-(1 - f) dt / T)). Before the first command arrives the rotors
  are held at their initial speeds (the queue is filled with the commands that hold them).
"""
from __future__ import annotations

import math
from collections import deque


class Motors:
    """The vehicle's rotors: speeds (rad/s) with PT1 lag, and the loads they produce."""

    def __init__(self, rotors, *, kn: float, km: float, time_constant: float, gain: float,
                 min_speed: float, max_speed: float, dynamics: bool = True,
                 rotor_inertia: float = 0.0, gyro: bool = False, com=(0.0, 0.0, 0.0),
                 initial_speeds=None, time_constants=None, gains=None, dead_time: float = 0.0):
        self.rotors = tuple(rotors)
        self.n = len(self.rotors)
        self.kn = float(kn)
        self.km = float(km)
        self.time_constant = float(time_constant)
        self.gain = float(gain)
        self.min_speed = float(min_speed)
        self.max_speed = float(max_speed)
        self.dynamics = bool(dynamics)
        self.rotor_inertia = float(rotor_inertia)
        self.gyro = bool(gyro)
        if self.dynamics and not self.time_constant > 0.0:
            raise ValueError("time_constant must be > 0 s")
        self.dead_time = float(dead_time)
        if not (self.dead_time >= 0.0 and math.isfinite(self.dead_time)):
            raise ValueError(f"dead_time must be >= 0 s, got {dead_time!r}")
        n_r = len(self.rotors)
        self.time_constants = [self.time_constant] * n_r if time_constants is None else [float(v) for v in time_constants]
        self.gains = [self.gain] * n_r if gains is None else [float(v) for v in gains]
        if len(self.time_constants) != n_r or len(self.gains) != n_r:
            raise ValueError(f"time_constants and gains need {n_r} values")
        if self.dynamics and not min(self.time_constants) > 0.0:
            raise ValueError("time_constants must be > 0 s")
        # the general step (per-motor lag, dead time) only when something needs it: the plain
        # step below stays the hot path, untouched
        self._general = time_constants is not None or gains is not None or self.dead_time > 0.0
        self._gdt = None
        self._queue = None
        if self._general:
            self.step = self._step_general
        self._alpha_dt = None
        self._alpha = 0.0
        if initial_speeds is None:
            self.speeds = [0.0] * self.n
        else:
            self.speeds = [float(v) for v in initial_speeds]
            if len(self.speeds) != self.n:
                raise ValueError(f"initial_speeds needs {self.n} values")
        # spin sign for h_r: +1 cw (momentum along +z FRD), -1 ccw; times Jr
        self._hcoef = [(-r.yaw_sign) * self.rotor_inertia for r in self.rotors]
        self.set_com(com)
        # loads of the last step (mean over the step)
        self.thrust = self.L = self.M = self.N = self.hz = 0.0
        self.update_loads_now()

    def set_com(self, com) -> None:
        """Rotor lever arms are taken about `com` (body FRD, m, relative to the reference point)."""
        cx, cy, _ = (float(v) for v in com)
        self.com = (cx, cy, float(com[2]))
        self._cl = [-(r.position[1] - cy) * self.kn for r in self.rotors]
        self._cm = [(r.position[0] - cx) * self.kn for r in self.rotors]
        self._cn = [r.yaw_sign * self.km * self.kn for r in self.rotors]

    def steady_speed(self, n_cmd: float, i: int = 0) -> float:
        """The speed a held command settles at (rad/s): K_i clamp(n_cmd), or clamp(n_cmd) without dynamics."""
        c = min(self.max_speed, max(self.min_speed, n_cmd))
        return self.gains[i] * c if self.dynamics else c

    def _loads(self, sq):
        t = l = m = nn = 0.0
        kn = self.kn
        for s, cl, cm, cn in zip(sq, self._cl, self._cm, self._cn):
            t += s
            l += cl * s
            m += cm * s
            nn += cn * s
        return kn * t, l, m, nn

    def update_loads_now(self) -> None:
        """Set the load outputs from the current speeds (no averaging)."""
        sp = self.speeds
        self.thrust, self.L, self.M, self.N = self._loads([s * s for s in sp])
        self.hz = sum(c * s for c, s in zip(self._hcoef, sp)) if self.gyro else 0.0

    def step(self, n_cmd, dt: float) -> None:
        """Advance the rotor speeds by dt with the commands n_cmd (rad/s, one per rotor, finite)."""
        lo, hi = self.min_speed, self.max_speed
        old = self.speeds
        if self.dynamics:
            if dt != self._alpha_dt:
                self._alpha_dt = dt
                self._alpha = -math.expm1(-dt / self.time_constant)
            a = self._alpha
            k = self.gain
        new = []
        append = new.append
        t = l = m = nn = 0.0
        # One pass: new speed (exact PT1), then the step's mean n^2 (trapezoid) into the loads;
        # the same operations in the same order as a pass per quantity.
        for n, c, cl, cm, cn in zip(old, n_cmd, self._cl, self._cm, self._cn):
            c = lo if c < lo else hi if c > hi else c
            v = n + (k * c - n) * a if self.dynamics else c
            append(v)
            s = 0.5 * (n * n + v * v)
            t += s
            l += cl * s
            m += cm * s
            nn += cn * s
        self.speeds = new
        self.thrust = self.kn * t
        self.L, self.M, self.N = l, m, nn
        if self.gyro:
            self.hz = 0.5 * sum(c * (a + b) for c, a, b in zip(self._hcoef, old, new))

    def _holding_commands(self) -> list[float]:
        """The commands that hold the current speeds (n_i / K_i; n_i without dynamics)."""
        if not self.dynamics:
            return list(self.speeds)
        return [n / k for n, k in zip(self.speeds, self.gains)]

    def _prepare_general(self, dt: float) -> None:
        self._gdt = dt
        steps = self.dead_time / dt
        m = int(math.floor(steps + 1e-9))
        f = steps - m
        if f < 1e-9:
            f = 0.0
        self._delay_steps, self._delay_frac = m, f
        if self.dynamics:
            self._a_full = [-math.expm1(-dt / t) for t in self.time_constants]
            self._a_first = [-math.expm1(-f * dt / t) for t in self.time_constants]
            self._a_rest = [-math.expm1(-(1.0 - f) * dt / t) for t in self.time_constants]
        size = m + 2
        old = self._queue
        if old is None:
            hold = self._holding_commands()
            self._queue = deque([hold] * size, maxlen=size)
        elif size != old.maxlen:
            items = list(old)[-size:]
            items = [items[0]] * (size - len(items)) + items
            self._queue = deque(items, maxlen=size)

    def _step_general(self, n_cmd, dt: float) -> None:
        """The step with per-motor T_i, K_i and the dead time (see the module docstring)."""
        if dt != self._gdt:
            self._prepare_general(dt)
        lo, hi = self.min_speed, self.max_speed
        queue = self._queue
        queue.append([lo if c < lo else hi if c > hi else c for c in n_cmd[:self.n]])
        m, f = self._delay_steps, self._delay_frac
        c_rest = queue[-1 - m]
        old = self.speeds
        if not self.dynamics:
            new = list(c_rest)
        elif f == 0.0:
            new = [n + (k * c - n) * a for n, c, k, a in zip(old, c_rest, self.gains, self._a_full)]
        else:
            c_first = queue[-2 - m]
            new = []
            for n, c1, c2, k, a1, a2 in zip(old, c_first, c_rest, self.gains, self._a_first, self._a_rest):
                n = n + (k * c1 - n) * a1
                new.append(n + (k * c2 - n) * a2)
        t = l = m_ = nn = 0.0
        for n, v, cl, cm, cn in zip(old, new, self._cl, self._cm, self._cn):
            s = 0.5 * (n * n + v * v)
            t += s
            l += cl * s
            m_ += cm * s
            nn += cn * s
        self.speeds = new
        self.thrust = self.kn * t
        self.L, self.M, self.N = l, m_, nn
        if self.gyro:
            self.hz = 0.5 * sum(c * (a + b) for c, a, b in zip(self._hcoef, old, new))

    def rotor_thrusts(self) -> list[float]:
        """Thrust of each rotor now (N)."""
        kn = self.kn
        return [kn * s * s for s in self.speeds]
