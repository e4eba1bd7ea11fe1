"""Parameter projection onto a convex set (thesis sec. 4.4.2, fig. 4.3; Lavretsky & Wise, "Robust
and Adaptive Control", 2013, sec. 11.4), as a ``RateMRAC.modification`` hook.

Operator.  For a convex (or quasi-convex, with convex sublevel sets) function f with
Omega_0 = {f <= 0} (inside: the law is untouched) and Omega_1 = {f <= 1} (the hard set), and the
plain adaptation increment y = -Gamma F^T e dt,

    Proj_Gamma(theta, y) = y - Gamma grad_f grad_f^T y f(theta) / (grad_f^T Gamma grad_f)
                                              if f(theta) > 0 and grad_f^T y > 0,
                         = y                  otherwise.

In the boundary layer 0 < f <= 1 the outward component of the step is scaled down by (1 - f), so
the step is continuous (Lipschitz) in theta, Omega_1 is invariant in continuous time, and for a
true parameter theta* in Omega_0 the Lyapunov derivative does not increase:
(theta - theta*)^T Gamma^-1 (Proj - y) <= 0, because convexity of the sublevel set gives
(theta* - theta)^T grad_f <= 0.  Sequential application handles several constraints.

Discrete time.  An Euler step can still jump over the boundary layer (a large step in one
sample).  After the operator, if the new estimate is outside the hard set, it is moved back along
the segment towards the previous estimate (or, if that is outside too, towards an interior point
chosen at construction): by convexity the feasible part of the segment is an interval, found by
bisection.  Hence the estimate is in the hard set after EVERY call, for ANY input (the property
the tests check with hypothesis).

Sets.
* Diagonal law (3 parameters): per axis Jii in [lo_i, hi_i] (ARC_J_MIN, ARC_J_MAX).  Per bound
  f is linear: f = (lo + d_lo - theta)/d_lo near the lower bound, (theta - hi + d_hi)/d_hi near the
  upper, with boundary layers d_lo = epsilon lo and d_hi = epsilon hi / (1 + epsilon), so a wide
  box [1e-5, 1] does not put a 5e-3 kg m^2 vehicle in the layer (the quadratic ball function of
  fig. 4.3 would, its layer being epsilon times the half-width).
* Full tensor (6 parameters Jxx, Jyy, Jzz, Jyz, Jxz, Jxy, eq. 5.3): the diagonal box plus

      lambda_max(J) <= (1 - mu) tr(J) / 2.                                  (S)

  lambda_max is convex in J (a supremum of v^T J v) and tr is linear, so (S) is convex, and it is
  the physical set itself, not an inner approximation: it is the triangle inequality of the
  principal moments, lambda_3 <= lambda_1 + lambda_2 (lambda_3 the largest), tightened by mu.
  It implies positive definiteness: from lambda_3 (1 + mu) <= (1 - mu)(lambda_1 + lambda_2),
  lambda_1 >= lambda_3 (1 + mu)/(1 - mu) - lambda_2 >= lambda_3 * 2 mu / (1 - mu) > 0 (and
  lambda_3 >= tr/3 > 0 from the box).  All triangle inequalities follow (lambda_3 is the binding
  one).  The conservatism is only mu (default 1 %: bodies flatter than lambda_3 = 0.99 (lambda_1 +
  lambda_2) are excluded) and the box; polyhedral alternatives were rejected: diagonal dominance
  (Gershgorin) of tr/2 I - J would need |Jxz| + |Jyz| <= (Jxx + Jyy - Jzz)/2, which for the
  Hummingbird is 1.15e-3 kg m^2 and excludes the products vehicle (|Jxz| + |Jyz| = 2e-3), because a
  multirotor is nearly flat (Jzz close to Jxx + Jyy).  Boundary layer: with
  rho(J) = lambda_max / (tr / 2), f = (rho - (1 - mu)(1 - epsilon)) / ((1 - mu) epsilon), a
  quasi-convex function (its sublevel sets are sets (S) with a smaller constant) whose gradient
  direction is grad lambda_max - (lambda_max / tr) grad tr, grad lambda_max = (vx^2, vy^2, vz^2,
  2 vy vz, 2 vx vz, 2 vx vy) for the unit eigenvector v.  Products are bounded through positive
  definiteness: |Jij| < sqrt(Jii Jjj) <= max(hi).

Per-step code: plain floats.  The 3x3 eigenvalue problem is solved in closed form (trigonometric
method), and skipped when Gershgorin's bound already proves f <= 0.
"""

from __future__ import annotations

import math

__all__ = [
    "BoxProjection",
    "InertiaTensorProjection",
    "make_projection",
    "sym3_eigenvalues",
    "sym3_max_eigenpair",
]

_sqrt = math.sqrt
_isfinite = math.isfinite
_BISECT = 50


def _per_axis(value, name: str) -> list[float]:
    if hasattr(value, "__len__"):
        out = [float(v) for v in value]
        if len(out) != 3:
            raise ValueError(f"{name} needs 3 entries (x, y, z), got {len(out)}")
    else:
        out = [float(value)] * 3
    return out


def _check_bounds(lo, hi):
    for a, b in zip(lo, hi):
        if not (_isfinite(a) and _isfinite(b) and 0.0 <= a < b):
            raise ValueError(f"projection bounds need 0 <= J_MIN < J_MAX (finite), got {lo}, {hi}")


def _layers(lo, hi, epsilon):
    d_lo = []
    d_hi = []
    for a, b in zip(lo, hi):
        width = b - a
        dl = epsilon * a if a > 0.0 else 1e-3 * epsilon * width
        dh = epsilon * b / (1.0 + epsilon)
        # the two layers must not overlap: keep each within a third of the interval
        d_lo.append(min(dl, width / 3.0))
        d_hi.append(min(dh, width / 3.0))
    return d_lo, d_hi


# ---------------------------------------------------------------------------------------------
# 3x3 symmetric eigenvalues in plain floats
def sym3_eigenvalues(a11, a22, a33, a23, a13, a12):
    """Eigenvalues (ascending) of the symmetric matrix [[a11,a12,a13],[a12,a22,a23],[a13,a23,a33]]."""
    p1 = a12 * a12 + a13 * a13 + a23 * a23
    if p1 == 0.0:
        lo, mid, hi = sorted((a11, a22, a33))
        return lo, mid, hi
    q = (a11 + a22 + a33) / 3.0
    b11, b22, b33 = a11 - q, a22 - q, a33 - q
    p2 = b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * p1
    p = _sqrt(p2 / 6.0)
    # det(B) / 2 with B = (A - q I) / p
    det = (b11 * (b22 * b33 - a23 * a23) - a12 * (a12 * b33 - a23 * a13) + a13 * (a12 * a23 - b22 * a13))
    r = det / (2.0 * p * p * p)
    if r <= -1.0:
        phi = math.pi / 3.0
    elif r >= 1.0:
        phi = 0.0
    else:
        phi = math.acos(r) / 3.0
    hi = q + 2.0 * p * math.cos(phi)
    lo = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    mid = 3.0 * q - hi - lo
    return lo, mid, hi


def sym3_max_eigenpair(a11, a22, a33, a23, a13, a12):
    """(lambda_max, vx, vy, vz, ok): largest eigenvalue and a unit eigenvector; ok False if the
    eigenvector is not well defined (lambda_max numerically repeated)."""
    _, mid, lam = sym3_eigenvalues(a11, a22, a33, a23, a13, a12)
    # rows of A - lam I; the eigenvector is orthogonal to all of them
    r0 = (a11 - lam, a12, a13)
    r1 = (a12, a22 - lam, a23)
    r2 = (a13, a23, a33 - lam)
    best = None
    best_n = -1.0
    for u, w in ((r0, r1), (r0, r2), (r1, r2)):
        cx = u[1] * w[2] - u[2] * w[1]
        cy = u[2] * w[0] - u[0] * w[2]
        cz = u[0] * w[1] - u[1] * w[0]
        n = cx * cx + cy * cy + cz * cz
        if n > best_n:
            best_n, best = n, (cx, cy, cz)
    scale = max(abs(a11), abs(a22), abs(a33), abs(a12), abs(a13), abs(a23), 1e-300)
    gap = lam - mid
    if best_n <= 0.0 or gap <= 1e-9 * scale:
        return lam, 0.0, 0.0, 0.0, False
    inv = 1.0 / _sqrt(best_n)
    return lam, best[0] * inv, best[1] * inv, best[2] * inv, True


# ---------------------------------------------------------------------------------------------
class BoxProjection:
    """Per-parameter bounds [lo_c, hi_c] with Lavretsky's operator (diagonal law, or any parameters).

    ``lo``/``hi``: one value per parameter or a scalar.  ``epsilon``: relative boundary layer.
    """

    def __init__(self, lo, hi, epsilon: float = 0.1, n_params: int = 3) -> None:
        n = int(n_params)
        lo = [float(v) for v in lo] if hasattr(lo, "__len__") else [float(lo)] * n
        hi = [float(v) for v in hi] if hasattr(hi, "__len__") else [float(hi)] * n
        if len(lo) != n or len(hi) != n:
            raise ValueError(f"bounds need {n} entries")
        if not (_isfinite(epsilon) and 0.0 < epsilon < 1.0):
            raise ValueError(f"epsilon must be in (0, 1), got {epsilon}")
        for a, b in zip(lo, hi):
            if not (_isfinite(a) and _isfinite(b) and a < b):
                raise ValueError(f"projection bounds need lo < hi (finite), got {lo}, {hi}")
        self.n_params = n
        self.lo = lo
        self.hi = hi
        self.epsilon = float(epsilon)
        if min(lo) >= 0.0:
            self._d_lo, self._d_hi = _layers(lo, hi, epsilon)
        else:  # signed parameters: layers relative to the width
            self._d_lo = [epsilon * (b - a) / 2.0 for a, b in zip(lo, hi)]
            self._d_hi = list(self._d_lo)
        self.active = False  # the last call changed the step

    def contains(self, theta) -> bool:
        return all(a <= t <= b for t, a, b in zip(theta, self.lo, self.hi))

    def __call__(self, estimate, step, ex=0.0, ey=0.0, ez=0.0, dt=0.0):
        out = []
        active = False
        for t, s, a, b, dl, dh in zip(estimate, step, self.lo, self.hi, self._d_lo, self._d_hi):
            if s < 0.0:
                f = (a + dl - t) / dl
                if f > 0.0:
                    s = s * (1.0 - f) if f < 1.0 else 0.0
                    active = True
            elif s > 0.0:
                f = (t - b + dh) / dh
                if f > 0.0:
                    s = s * (1.0 - f) if f < 1.0 else 0.0
                    active = True
            v = t + s
            # discrete-time safeguard (and entry from outside): the exact projection onto the box
            if v < a:
                v = a
                active = True
            elif v > b:
                v = b
                active = True
            out.append(v)
        self.active = active
        return out


class InertiaTensorProjection:
    """Six-parameter law: diagonal box plus lambda_max(J) <= (1 - mu) tr(J)/2 (positive definite,
    triangle inequalities), see the module docstring.  Parameter order Jxx, Jyy, Jzz, Jyz, Jxz, Jxy.

    ``lo``/``hi``: bounds of the diagonal entries (per axis or scalar).  ``gamma``: the law's
    adaptation gains (the operator is Gamma-weighted so that it never increases V of eq. 5.30).
    """

    def __init__(self, lo, hi, epsilon: float = 0.05, margin: float = 0.01, gamma=None) -> None:
        lo = _per_axis(lo, "lo")
        hi = _per_axis(hi, "hi")
        _check_bounds(lo, hi)
        if not (_isfinite(epsilon) and 0.0 < epsilon < 1.0):
            raise ValueError(f"epsilon must be in (0, 1), got {epsilon}")
        if not (_isfinite(margin) and 0.0 < margin < 1.0):
            raise ValueError(f"margin mu must be in (0, 1), got {margin}")
        g = [1.0] * 6 if gamma is None else (
            [float(x) for x in gamma] if hasattr(gamma, "__len__") else [float(gamma)] * 6)
        if len(g) == 3:
            g = g + g
        if len(g) != 6 or not all(_isfinite(x) and x > 0.0 for x in g):
            raise ValueError(f"gamma needs 6 (or 3) positive entries, got {gamma!r}")
        self.n_params = 6
        self.lo = lo
        self.hi = hi
        self.epsilon = float(epsilon)
        self.margin = float(margin)
        self.gamma = g
        self._hard = 1.0 - self.margin                       # rho <= hard on the hard set
        self._inner = self._hard * (1.0 - self.epsilon)      # f = 0 here
        self._box = BoxProjection(lo, hi, epsilon=0.1, n_params=3)
        self.center = self._find_center()
        self.active = False
        self.clipped = False

    def _find_center(self):
        # a diagonal interior point: d_i = clip(m, lo_i, hi_i) for a common m, checked against (S)
        lo, hi = self.lo, self.hi
        candidates = sorted(set(lo + hi + [_sqrt(a * b) for a, b in zip(lo, hi) if a > 0.0]
                                + [(a + b) / 2.0 for a, b in zip(lo, hi)]))
        for m in candidates:
            d = [min(max(m, a), b) for a, b in zip(lo, hi)]
            if self.rho(d + [0.0, 0.0, 0.0]) < self._inner and all(a < x < b for x, a, b in zip(d, lo, hi)):
                return d + [0.0, 0.0, 0.0]
        for m in candidates:  # interior of the hard set is enough
            d = [min(max(m, a), b) for a, b in zip(lo, hi)]
            if self.rho(d + [0.0, 0.0, 0.0]) < self._hard:
                return d + [0.0, 0.0, 0.0]
        raise ValueError(f"the projection set is empty: no inertia in the box {lo}..{hi} satisfies the "
                         "triangle inequality with margin")

    # -- set membership ---------------------------------------------------------------------
    @staticmethod
    def rho(theta) -> float:
        """lambda_max(J) / (tr(J)/2); the triangle inequality is rho <= 1 (inf if tr <= 0)."""
        jxx, jyy, jzz, jyz, jxz, jxy = theta
        tr = jxx + jyy + jzz
        if not tr > 0.0:
            return math.inf
        lam = sym3_eigenvalues(jxx, jyy, jzz, jyz, jxz, jxy)[2]
        return lam / (0.5 * tr)

    def contains(self, theta) -> bool:
        """In the hard set: box on the diagonal and lambda_max <= (1 - mu) tr/2."""
        if not all(_isfinite(t) for t in theta):
            return False
        if not all(a <= t <= b for t, a, b in zip(theta[:3], self.lo, self.hi)):
            return False
        jxx, jyy, jzz, jyz, jxz, jxy = theta
        half = 0.5 * (jxx + jyy + jzz)
        gersh = max(jxx + abs(jxy) + abs(jxz), jyy + abs(jxy) + abs(jyz), jzz + abs(jxz) + abs(jyz))
        if half > 0.0 and gersh <= self._hard * half:
            return True  # Gershgorin proves lambda_max <= (1 - mu) tr/2 without an eigensolve
        return self.rho(theta) <= self._hard

    # -- operator ---------------------------------------------------------------------------
    def __call__(self, estimate, step, ex=0.0, ey=0.0, ez=0.0, dt=0.0):
        jxx, jyy, jzz, jyz, jxz, jxy = estimate
        s = list(step)
        active = False
        tr = jxx + jyy + jzz
        half = 0.5 * tr
        # Gershgorin: lambda_max <= max_i (Jii + sum_j |Jij|); if that is inside Omega_0, skip the eigensolve
        gersh = max(jxx + abs(jxy) + abs(jxz), jyy + abs(jxy) + abs(jyz), jzz + abs(jxz) + abs(jyz))
        if tr > 0.0 and gersh > self._inner * half:
            lam, vx, vy, vz, ok = sym3_max_eigenpair(jxx, jyy, jzz, jyz, jxz, jxy)
            rho = lam / half
            f = (rho - self._inner) / (self._hard - self._inner)
            if f > 0.0 and ok:
                c = lam / tr
                n = (vx * vx - c, vy * vy - c, vz * vz - c, 2.0 * vy * vz, 2.0 * vx * vz, 2.0 * vx * vy)
                ns = n[0] * s[0] + n[1] * s[1] + n[2] * s[2] + n[3] * s[3] + n[4] * s[4] + n[5] * s[5]
                if ns > 0.0:
                    g = self.gamma
                    ngn = sum(gi * ni * ni for gi, ni in zip(g, n))
                    if ngn > 0.0:
                        k = ns * f / ngn
                        s = [si - gi * ni * k for si, gi, ni in zip(s, g, n)]
                        active = True
        # diagonal box (1-D operators, exact clip included)
        diag = self._box(estimate[:3], s[:3])
        active = active or self._box.active
        new = diag + [estimate[3] + s[3], estimate[4] + s[4], estimate[5] + s[5]]
        self.clipped = False
        if not self.contains(new):
            new = self._pull_back(estimate, new)
            self.clipped = True
            active = True
        self.active = active
        return new

    def _pull_back(self, old, new):
        """The point of the segment [anchor, new] in the hard set that is nearest to ``new``."""
        anchor = old if self.contains(old) else self.center
        if not all(_isfinite(x) for x in new):
            return list(anchor)
        lo_t, hi_t = 0.0, 1.0
        for _ in range(_BISECT):
            mid = 0.5 * (lo_t + hi_t)
            if self.contains([a + mid * (b - a) for a, b in zip(anchor, new)]):
                lo_t = mid
            else:
                hi_t = mid
        return [a + lo_t * (b - a) for a, b in zip(anchor, new)]


def make_projection(n_params: int, j_min, j_max, *, epsilon: float | None = None, margin: float = 0.01,
                    gamma=None):
    """The projection for the diagonal (3) or full-tensor (6) law from ARC_J_MIN/ARC_J_MAX."""
    if int(n_params) == 3:
        return BoxProjection(_per_axis(j_min, "j_min"), _per_axis(j_max, "j_max"),
                             epsilon=0.1 if epsilon is None else epsilon, n_params=3)
    if int(n_params) == 6:
        return InertiaTensorProjection(j_min, j_max, epsilon=0.05 if epsilon is None else epsilon,
                                       margin=margin, gamma=gamma)
    raise ValueError(f"n_params must be 3 or 6, got {n_params}")
