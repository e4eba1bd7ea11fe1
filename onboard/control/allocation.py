"""Control allocation: body torque and collective thrust to rotor speeds (thesis sec. 3.3).

Thesis eq. 3.17-3.20 for the plus quadrotor, generalised to any rotor layout:

* Mapping II^-1 (eq. 3.21-3.22, the plant side), the effectiveness matrix B (4 x N):
  rotor i at r_i = (x_i, y_i, z_i) in body FRD with thrust F_i along -z_b produces
  r_i x (0, 0, -F_i) = (-y_i F_i, x_i F_i, 0) plus the reaction torque spin_i * km * F_i about
  z_b (spin +1 ccw, -1 cw, see ``onboard.airframe``); so column i of B is

        [L; M; N; T]_i = [-y_i, x_i, spin_i * km, 1] * F_i.

  (z_i drops out: the thrust is parallel to z_b.) For the thesis's plus quad this is eq. 3.13
  divided by kn (its eq. 3.22 prints the last row as 0.25; it is 1, T = sum F_i).
* Mapping II (eq. 3.17-3.18): F = B^+ [L, M, N, T] with B^+ the Moore-Penrose pseudo-inverse
  (the minimum-norm thrust set; for four rotors B^+ = B^-1). For l = 0.17 m, km = 0.016 m the
  plus quad gives eq. 3.18's entries 1/(2l) = 2.9412, 1/(4 km) = 15.625, 1/4.
* Mapping III^-1 (eq. 3.20): n_i = sqrt(F_i / kn); the forward map F_i = kn n_i^2 (eq. 3.19)
  gives ``wrench(n)`` = B kn n^2, the torque measured from ESC speeds (thesis sec. 7.2.1).

Saturation. Rotor thrusts must lie in [kn n_min^2, kn n_max^2]. The pseudo-inverse splits
F = c T + D tau, c = B^+ e_T (the torque-free collective distribution), D = B^+[:, 0:3]. The
collective thrust has priority: if c T is feasible, the torque is scaled by the largest
alpha in [0, 1] with F_min <= c_i T + alpha (D tau)_i <= F_max for every i, so the achieved
torque alpha*tau keeps the commanded direction (B B^+ = I). If even alpha = 0 is infeasible
the collective is shifted to the nearest feasible value (PX4-like) and alpha is found there;
at that boundary alpha is usually 0, which makes the map continuous in T. The caller (the
altitude hold) should therefore keep T below ``thrust_range[1]`` with some margin for torque.

Per-step methods use plain floats only; numpy is used once, at construction.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from onboard.airframe import Airframe
from onboard.rotation import G

__all__ = ["AllocationError", "Allocator", "effectiveness_matrix"]

_isfinite = math.isfinite
_sqrt = math.sqrt


class AllocationError(ValueError):
    """The rotor layout cannot produce independent roll, pitch, yaw torque and thrust."""


def effectiveness_matrix(airframe: Airframe) -> np.ndarray:
    """B (4 x N), rows L, M, N, T, columns rotor thrusts F_i (see module docstring)."""
    b = np.empty((4, airframe.n_rotors))
    for i, (x, y, _z, spin) in enumerate(airframe.rotors):
        b[:, i] = (-y, x, spin * airframe.km, 1.0)
    return b


class Allocator:
    """Torque/thrust allocation for one airframe.

    After each ``allocate`` call, ``alpha`` (torque scale in [0, 1]), ``saturated`` (True if
    the command was changed to fit the rotor limits), ``thrust`` (the collective thrust
    actually allocated, N) and ``invalid_input`` (a NaN/inf input was replaced: torque
    component by 0, thrust by the previous one) describe what was done.
    """

    def __init__(self, airframe: Airframe):
        b = effectiveness_matrix(airframe)
        if np.linalg.matrix_rank(b) < 4:
            raise AllocationError(
                f"airframe {airframe.name!r}: the rotors cannot produce independent L, M, N, T (rank of B < 4)"
            )
        pinv = np.linalg.pinv(b)
        self.airframe = airframe
        self.n_rotors = airframe.n_rotors
        self.kn = float(airframe.kn)
        self.f_min = float(airframe.min_rotor_thrust)
        self.f_max = float(airframe.max_rotor_thrust)
        self.speed_min = float(airframe.min_speed)
        self.speed_max = float(airframe.max_speed)
        self.effectiveness = [[float(v) for v in row] for row in b]
        self.pseudo_inverse = [[float(v) for v in row] for row in pinv]
        # plain-float columns used by the hot path
        self._rows = [tuple(float(v) for v in row) for row in pinv]  # (dL, dM, dN, c) per rotor
        self._b_cols = [tuple(float(v) for v in b[:, i]) for i in range(self.n_rotors)]
        lo, hi = -math.inf, math.inf
        for (_, _, _, c) in self._rows:
            if c > 0.0:
                lo, hi = max(lo, self.f_min / c), min(hi, self.f_max / c)
            elif c < 0.0:
                lo, hi = max(lo, self.f_max / c), min(hi, self.f_min / c)
            elif self.f_min > 0.0:
                lo, hi = math.inf, -math.inf
        self._t_lo, self._t_hi = lo, hi
        self.alpha = 1.0
        self.saturated = False
        self.invalid_input = False
        self.thrust = lo if math.isfinite(lo) else 0.0

    @property
    def thrust_range(self) -> tuple[float, float]:
        """Collective thrusts [N] that are feasible with zero torque, (T_lo, T_hi)."""
        return (self._t_lo, self._t_hi)

    @property
    def max_thrust(self) -> float:
        """Largest torque-free collective thrust [N] (all rotors at their limit for symmetric frames)."""
        return self._t_hi

    def allocate_thrusts(self, L: float, M: float, N: float, T: float) -> list[float]:
        """Rotor thrusts F_i [N] for torque (L, M, N) [N m] and collective T [N], saturated."""
        rows = self._rows
        f_min = self.f_min
        f_max = self.f_max
        if not (_isfinite(L) and _isfinite(M) and _isfinite(N) and _isfinite(T)):
            # never let NaN/inf reach the motors (sqrt(NaN) would read as "stop"): a bad torque
            # component becomes 0, a bad thrust the last allocated one
            L = L if _isfinite(L) else 0.0
            M = M if _isfinite(M) else 0.0
            N = N if _isfinite(N) else 0.0
            T = T if _isfinite(T) else self.thrust
            self.invalid_input = True
        else:
            self.invalid_input = False
        if T < self._t_lo or T > self._t_hi:
            if self._t_lo > self._t_hi:
                # no torque-free collective fits (odd layout): clip each rotor
                out = [min(max(dl * L + dm * M + dn * N + c * T, f_min), f_max) for (dl, dm, dn, c) in rows]
                self.alpha = 0.0
                self.saturated = True
                self.thrust = sum(out)
                return out
            T = self._t_lo if T < self._t_lo else self._t_hi
            shifted = True
        else:
            shifted = False
        alpha = 1.0
        base = []
        delta = []
        for dl, dm, dn, c in rows:
            f0 = c * T
            d = dl * L + dm * M + dn * N
            base.append(f0)
            delta.append(d)
            if d > 0.0:
                room = f_max - f0
                if room < alpha * d:
                    alpha = room / d
            elif d < 0.0:
                room = f0 - f_min
                if room < -alpha * d:
                    alpha = room / -d
        if alpha < 0.0:  # rounding at the boundary
            alpha = 0.0
        out = []
        for f0, d in zip(base, delta):
            f = f0 + alpha * d
            if f < f_min:
                f = f_min
            elif f > f_max:
                f = f_max
            out.append(f)
        self.alpha = alpha
        self.saturated = shifted or alpha < 1.0
        self.thrust = T
        return out

    def allocate(self, L: float, M: float, N: float, T: float) -> list[float]:
        """Rotor speeds n_i [rad/s] for torque (L, M, N) [N m] and collective thrust T [N]."""
        kn = self.kn
        if not (self._t_lo <= T <= self._t_hi and _isfinite(L) and _isfinite(M) and _isfinite(N)):
            return [math.sqrt(f / kn) if f > 0.0 else 0.0 for f in self.allocate_thrusts(L, M, N, T)]
        # The common case (finite input, feasible collective) in one pass instead of four, with the
        # same operations in the same order as allocate_thrusts (tests compare the two): the speeds
        # are computed for alpha = 1 (c T + 1.0 d is c T + d exactly) while alpha is found, and
        # computed again only if the torque had to be scaled.
        rows = self._rows
        f_min = self.f_min
        f_max = self.f_max
        sqrt = _sqrt
        alpha = 1.0
        out = []
        for dl, dm, dn, c in rows:
            d = dl * L + dm * M + dn * N
            f = c * T
            if d > 0.0:
                room = f_max - f
                if room < alpha * d:
                    alpha = room / d
            elif d < 0.0:
                room = f - f_min
                if room < -alpha * d:
                    alpha = room / -d
            f += d
            if f < f_min:
                f = f_min
            elif f > f_max:
                f = f_max
            out.append(sqrt(f / kn) if f > 0.0 else 0.0)
        if alpha < 1.0:
            if alpha < 0.0:  # rounding at the boundary
                alpha = 0.0
            out = []
            for dl, dm, dn, c in rows:
                f = c * T + alpha * (dl * L + dm * M + dn * N)
                if f < f_min:
                    f = f_min
                elif f > f_max:
                    f = f_max
                out.append(sqrt(f / kn) if f > 0.0 else 0.0)
        self.invalid_input = False
        self.alpha = alpha
        self.saturated = alpha < 1.0
        self.thrust = T
        return out

    def wrench_from_thrusts(self, thrusts: Sequence[float]) -> tuple[float, float, float, float]:
        """(L, M, N, T) = B F for rotor thrusts F_i [N]."""
        L = M = N = T = 0.0
        for (bl, bm, bn, _bt), f in zip(self._b_cols, thrusts):
            L += bl * f
            M += bm * f
            N += bn * f
            T += f
        return (L, M, N, T)

    def wrench(self, rotor_speeds: Sequence[float]) -> tuple[float, float, float, float]:
        """(L, M, N, T) [N m, N] produced by rotor speeds n_i [rad/s] (eq. 3.19, 3.22)."""
        kn = self.kn
        L = M = N = T = 0.0
        for (bl, bm, bn, _bt), n in zip(self._b_cols, rotor_speeds):
            f = kn * n * n
            L += bl * f
            M += bm * f
            N += bn * f
            T += f
        return (L, M, N, T)

    def hover_speeds(self, mass: float, g: float = G) -> list[float]:
        """Rotor speeds [rad/s] that hold ``mass`` [kg] level without torque (unsaturated)."""
        weight = mass * g
        return [math.sqrt(max(c * weight, 0.0) / self.kn) for (_, _, _, c) in self._rows]

    def hover_speed(self, mass: float, g: float = G) -> float:
        """Common hover speed sqrt(m g / (N kn)) [rad/s] (exact for symmetric layouts)."""
        return math.sqrt(mass * g / (self.n_rotors * self.kn))
