"""Conservative upper bound on the MRAC torque (thesis sec. 5.2, eq. 5.39-5.51, after [17]) and the
torque the airframe can deliver at its rotor limits.

Bounds (eq. 5.39-5.44):

    ||e(0)|| <= m1,  ||J~(0)|| <= m2,  ||w_des|| <= eta1,  ||w_dot_des|| <= eta2,  ||J_bar|| <= m_J,
    sigma_J_sup >= sigma_max(J) >= sigma_min(J) >= sigma_J_inf.

Q.  The extracted text uses sigma(Q) without defining Q.  It is the weight of the parameter error
in the Lyapunov function: with V = 1/2 (e^T J e + J~^T Q^-1 J~) the law of eq. 5.20 makes
V' = -e^T K e <= 0 exactly when Q = Gamma (eq. 5.30-5.36), so for the law as implemented

    Q = Gamma   (diagonal, the per-parameter adaptation gains).

Derivation of m1_bar, m2_bar (eq. 5.46-5.47).  V(t) <= V(0) <= 1/2 (sigma_J_sup m1^2 + m2^2 / sigma_min(Q)),
and V >= 1/2 sigma_J_inf ||e||^2, V >= 1/2 ||J~||^2 / sigma_max(Q), hence for all t >= 0

    ||e(t)||  <= m1_bar = sqrt( sigma_J_sup m1^2 / sigma_J_inf + m2^2 / (sigma_min(Q) sigma_J_inf) )   (5.46, 5.48)
    ||J~(t)|| <= m2_bar = sqrt( sigma_J_sup sigma_max(Q) m1^2 + sigma_max(Q) / sigma_min(Q) m2^2 )     (5.47, 5.49)

(the extracted eq. 5.46 lost the factor m1^2 of its first term: without it m1_bar would not carry
the units of a rate.)  Then ||tau|| <= sigma_max(K) ||e|| + ||F|| ||J_hat|| with ||w|| <= m1_bar + eta1,
||J_hat|| <= m2_bar + m_J, and

    full tensor (T of eq. 5.4, ||T(w)|| <= sqrt(6) ||w||, ||w^x|| = ||w||):
        M = sigma_max(K) m1_bar + sqrt(6) (m1_bar + eta1)^2 (m2_bar + m_J) + sqrt(6) (m2_bar + m_J) eta2   (5.45)
    diagonal (T = diag(w), ||T(w)|| <= ||w||):
        M = sigma_max(K) m1_bar + ((m1_bar + eta1)^2 + eta2) (m2_bar + m_J)                               (5.51)

and ||tau(t)|| <= M for all t >= 0 (eq. 5.50).  Online, the current instant is taken as t = 0:
m1 = ||e(now)||, m2 = the largest ||J_hat(now) - J|| over the prior box of J (the truth is
unknown), so the bound tightens as the estimate converges only through ||e||; the prior box is
what the caller believes (ARC_J_MIN/ARC_J_MAX, or a tighter box once calibrated).  The bound is
for the continuous-time law with ideal actuators (Lyapunov argument of sec. 5.2); the discrete,
actuator-aware law follows it to O(dt) and the lag, and modifications only make V smaller.

Capacity.  With the allocation F = c T + D tau (``onboard.control.allocation``: D = B^+[:, :3], c = B^+ e_T)
and rotor thrusts in [f_min, f_max], a torque tau is delivered unscaled iff
f_min - c_i T <= D_i tau <= f_max - c_i T for every rotor i.  Every tau with
||tau||_2 <= r(T) = min_i min(f_max - c_i T, c_i T - f_min) / ||D_i|| is feasible (the largest ball),
and about a single axis a the limit is min_i room_i / |D_ia|.  A bound M > r(T) means the
reference may drive the rotors into saturation: ``would_saturate``.

Plain floats per call; numpy only at construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["torque_bound", "TorqueBound", "TorqueBoundResult", "TorqueCapacity", "reference_bounds"]

_sqrt = math.sqrt
_SQRT6 = math.sqrt(6.0)


def torque_bound(m1, m2, eta1, eta2, m_j, sigma_j_sup, sigma_j_inf, q_min, q_max, k_max, n_params=3):
    """(M, m1_bar, m2_bar) of eq. 5.45-5.51 (see the module docstring)."""
    if not (sigma_j_inf > 0.0 and q_min > 0.0):
        raise ValueError("sigma_J_inf and sigma_min(Q) must be > 0")
    m1_bar = _sqrt(sigma_j_sup * m1 * m1 / sigma_j_inf + m2 * m2 / (q_min * sigma_j_inf))
    m2_bar = _sqrt(sigma_j_sup * q_max * m1 * m1 + q_max / q_min * m2 * m2)
    w = m1_bar + eta1
    jh = m2_bar + m_j
    if n_params == 3:
        m = k_max * m1_bar + (w * w + eta2) * jh
    elif n_params == 6:
        m = k_max * m1_bar + _SQRT6 * w * w * jh + _SQRT6 * jh * eta2
    else:
        raise ValueError(f"n_params must be 3 or 6, got {n_params}")
    return m, m1_bar, m2_bar


@dataclass(frozen=True)
class TorqueBoundResult:
    bound: float            # M, Nm
    available: float        # r(T): radius of the torque ball the rotors can deliver, Nm
    available_axes: tuple   # (L, M, N) limits about each axis alone, Nm
    would_saturate: bool    # bound > available
    error_bound: float      # m1_bar, rad/s
    estimate_error_bound: float  # m2_bar, kg m^2


class TorqueCapacity:
    """Torque the allocation can deliver at collective thrust T within the rotor thrust limits.

    ``effectiveness``: B (4 x N, rows L, M, N, T; ``Allocator.effectiveness``), f_min/f_max: rotor
    thrust limits (N; kn n_min^2, kn n_max^2).  ``from_allocator`` takes them from an Allocator.
    """

    def __init__(self, effectiveness, f_min: float, f_max: float) -> None:
        import numpy as np

        b = np.asarray(effectiveness, dtype=float)
        if b.ndim != 2 or b.shape[0] != 4 or b.shape[1] < 4:
            raise ValueError("effectiveness must be 4 x N (N >= 4)")
        if not (math.isfinite(f_min) and math.isfinite(f_max) and 0.0 <= f_min < f_max):
            raise ValueError(f"need 0 <= f_min < f_max, got {f_min}, {f_max}")
        pinv = np.linalg.pinv(b)
        self.f_min = float(f_min)
        self.f_max = float(f_max)
        self._rows = [(float(r[0]), float(r[1]), float(r[2]), float(r[3])) for r in pinv]
        self._norms = [_sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) for r in self._rows]

    @classmethod
    def from_allocator(cls, allocator) -> "TorqueCapacity":
        return cls(allocator.effectiveness, allocator.f_min, allocator.f_max)

    def _rooms(self, thrust):
        out = []
        for (_, _, _, c) in self._rows:
            f0 = c * thrust
            out.append(min(self.f_max - f0, f0 - self.f_min))
        return out

    def ball(self, thrust: float) -> float:
        """Largest r such that every torque with ||tau||_2 <= r is delivered at collective ``thrust``."""
        r = math.inf
        for room, nrm in zip(self._rooms(thrust), self._norms):
            if room <= 0.0:
                return 0.0
            if nrm > 0.0:
                r = min(r, room / nrm)
        return r

    def per_axis(self, thrust: float) -> tuple:
        """(L_max, M_max, N_max): torque about each axis alone (either sign) at ``thrust``."""
        rooms = self._rooms(thrust)
        out = []
        for a in range(3):
            lim = math.inf
            for room, row in zip(rooms, self._rows):
                d = abs(row[a])
                if d > 0.0:
                    lim = min(lim, max(room, 0.0) / d)
            out.append(lim)
        return tuple(out)


class TorqueBound:
    """Eq. 5.45/5.51 online from the current error, estimate and a prior box of the inertia.

    k_gain: K per axis; gamma: Gamma per parameter (Q = Gamma); j_lo/j_hi: prior box of the true
    parameters (3 or 6 entries; for products a symmetric interval); sigma_j_inf/sigma_j_sup: bounds
    on the eigenvalues of J (default: from the box, Gershgorin for the full tensor).
    """

    def __init__(self, k_gain, gamma, j_lo, j_hi, n_params: int = 3, capacity: TorqueCapacity | None = None,
                 sigma_j_inf: float | None = None, sigma_j_sup: float | None = None) -> None:
        if n_params not in (3, 6):
            raise ValueError(f"n_params must be 3 or 6, got {n_params}")
        k = [float(x) for x in k_gain] if hasattr(k_gain, "__len__") else [float(k_gain)] * 3
        g = [float(x) for x in gamma] if hasattr(gamma, "__len__") else [float(gamma)] * n_params
        if len(g) == 3 and n_params == 6:
            g = g + g
        lo = [float(x) for x in j_lo] if hasattr(j_lo, "__len__") else [float(j_lo)] * 3
        hi = [float(x) for x in j_hi] if hasattr(j_hi, "__len__") else [float(j_hi)] * 3
        if n_params == 6 and len(lo) == 3:
            p = 0.5 * max(hi)  # |Jij| < sqrt(Jii Jjj); the triangle inequality gives |Jij| <= max(J)/2
            lo = lo + [-p, -p, -p]
            hi = hi + [p, p, p]
        if len(lo) != n_params or len(hi) != n_params or len(g) != n_params:
            raise ValueError(f"prior box and gamma need {n_params} entries")
        if min(g) <= 0.0:
            raise ValueError("the bound needs Gamma > 0 on every parameter")
        self.n_params = n_params
        self.k_max = max(k)
        self.q_min = min(g)
        self.q_max = max(g)
        self.lo = lo
        self.hi = hi
        self.m_j = _sqrt(sum(max(abs(a), abs(b)) ** 2 for a, b in zip(lo, hi)))
        if n_params == 3:
            sup = max(hi)
            inf = min(lo)
        else:
            pmax = [max(abs(lo[c]), abs(hi[c])) for c in range(3, 6)]  # |Jyz|, |Jxz|, |Jxy|
            off = (pmax[2] + pmax[1], pmax[2] + pmax[0], pmax[1] + pmax[0])  # rows x, y, z
            sup = max(hi[i] + off[i] for i in range(3))
            inf = min(lo[i] - off[i] for i in range(3))
        self.sigma_j_sup = float(sigma_j_sup) if sigma_j_sup is not None else sup
        self.sigma_j_inf = float(sigma_j_inf) if sigma_j_inf is not None else inf
        if not self.sigma_j_inf > 0.0:
            raise ValueError("sigma_J_inf must be > 0: pass sigma_j_inf or a prior box that proves it")
        self.capacity = capacity
        self.last = None

    def estimate_error_prior(self, estimate, box=None) -> float:
        """m2: the largest ||J_hat - J|| over J in the prior box (or in ``box`` = (lo, hi))."""
        lo, hi = box if box is not None else (self.lo, self.hi)
        s = 0.0
        for jh, a, b in zip(estimate, lo, hi):
            d = max(abs(jh - a), abs(b - jh))
            s += d * d
        return _sqrt(s)

    def bound(self, error_norm: float, estimate, eta1: float, eta2: float, box=None):
        """(M, m1_bar, m2_bar) from the current ||e|| and estimate and the reference bounds.

        ``box`` = (lo, hi), 3 entries each: a tighter box of the principal moments than the prior
        (what the caller has learnt, e.g. a band around a converged estimate); it narrows m2 and,
        for the diagonal law, the eigenvalue bounds sigma_J_inf/sup, and m_J.  Products keep the prior."""
        sup, inf, m_j = self.sigma_j_sup, self.sigma_j_inf, self.m_j
        if box is not None:
            lo3, hi3 = [float(x) for x in box[0]], [float(x) for x in box[1]]
            box = (lo3 + self.lo[3:], hi3 + self.hi[3:])
            m_j = _sqrt(sum(max(abs(a), abs(b)) ** 2 for a, b in zip(*box)))
            if self.n_params == 3 and min(lo3) > 0.0:
                sup, inf = max(hi3), min(lo3)
        return torque_bound(error_norm, self.estimate_error_prior(estimate, box), eta1, eta2, m_j,
                            sup, inf, self.q_min, self.q_max, self.k_max, self.n_params)

    def check(self, error_norm: float, estimate, eta1: float, eta2: float, thrust: float,
              box=None) -> TorqueBoundResult:
        """The bound against the capacity at collective ``thrust``; ``would_saturate`` before it happens."""
        m, m1b, m2b = self.bound(error_norm, estimate, eta1, eta2, box)
        if self.capacity is None:
            avail, axes = math.inf, (math.inf, math.inf, math.inf)
        else:
            avail, axes = self.capacity.ball(thrust), self.capacity.per_axis(thrust)
        res = TorqueBoundResult(m, avail, axes, m > avail, m1b, m2b)
        self.last = res
        return res


def reference_bounds(rate_fn, duration: float, dt: float = 1e-3):
    """(eta1, eta2): max ||w|| and max ||w_dot|| of a planned reference ``rate_fn(t) -> (p, q, r)``
    over [0, duration], the acceleration by finite differences (batch helper, not per step)."""
    eta1 = eta2 = 0.0
    prev = None
    n = int(math.ceil(duration / dt))
    for k in range(n + 1):
        w = rate_fn(k * dt)
        eta1 = max(eta1, _sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]))
        if prev is not None:
            a = [(x - y) / dt for x, y in zip(w, prev)]
            eta2 = max(eta2, _sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]))
        prev = w
    return eta1, eta2
