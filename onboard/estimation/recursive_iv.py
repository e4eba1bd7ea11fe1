"""Recursive instrumental variables for the torque regression of composite adaptation (thesis
sec. 5.3.5; Soederstroem & Stoica, "System Identification", ch. 8).

Euler's equation is linear in the inertia parameters, tau = Y(w, w_dot) J_bar (eq. 5.7-5.13);
``torque_regressor`` is Y.  w_dot_hat is a derivative of the noisy gyro, so ordinary least
squares on it is biased towards zero; the instrument z is the same regressor built from the
noise-free reference signals (``onboard.control.composite`` explains the choice), and per scalar
row (phi = Y_i, z = Z_i, y = tau_i):

    u = P z,  s = lambda R + phi^T u,  theta += u (y - phi^T theta) / s,  P = (P - u phi^T P / s) / lambda
"""

from __future__ import annotations

import math

__all__ = ["RecursiveIV", "torque_regressor"]

_isfinite = math.isfinite


def torque_regressor(p, q, r, ax, ay, az, n_params: int = 3):
    """Y(w, w_dot) with tau = Y J_bar (rows x, y, z), same structure as F of eq. 5.19."""
    if n_params == 3:
        return ((ax, -r * q, q * r),
                (r * p, ay, -p * r),
                (-q * p, p * q, az))
    return ((ax, -r * q, q * r, q * q - r * r, q * p + az, -r * p + ay),
            (r * p, ay, -p * r, -p * q + az, r * r - p * p, r * q + ax),
            (-q * p, p * q, az, p * r + ay, -q * r + ax, p * p - q * q))


class RecursiveIV:
    """Recursive instrumental-variable estimator, plain floats (see the module docstring).

    Same conventions as ``onboard.estimation.rls.RecursiveLeastSquares``: theta0, P0 (scalar: P0 I), R the
    output noise variance, forgetting lambda, and after every update the diagonal of P kept at or
    below p_max (P scaled) and at or above p_min.  P is not symmetric; raising its diagonal
    (p_min > 0) breaks the recursion's consistency with the batch solution, so p_min defaults to 0
    (with six parameters a 1e-12 floor made the estimate diverge).
    """

    def __init__(self, n_params: int, theta0, P0: float, R: float, forgetting: float = 1.0,
                 p_min: float = 0.0, p_max: float = 1e6) -> None:
        if not (_isfinite(R) and R > 0.0):
            raise ValueError(f"R must be finite and > 0, got {R!r}")
        if not (_isfinite(forgetting) and 0.0 < forgetting <= 1.0):
            raise ValueError(f"forgetting must be in (0, 1], got {forgetting!r}")
        if not (_isfinite(P0) and P0 > 0.0):
            raise ValueError(f"P0 must be finite and > 0, got {P0!r}")
        self.n_params = int(n_params)
        self.R = float(R)
        self.forgetting = float(forgetting)
        self.P0 = float(P0)
        self.p_min = float(p_min)
        self.p_max = float(p_max)
        self.reset(theta0)

    def reset(self, theta0=None, P0=None) -> None:
        n = self.n_params
        if theta0 is not None:
            t = [float(v) for v in theta0]
            if len(t) != n or not all(_isfinite(v) for v in t):
                raise ValueError(f"theta0 needs {n} finite values")
            self._theta0 = t
        if P0 is not None:
            self.P0 = float(P0)
        self._theta = list(self._theta0)
        self._P = [[self.P0 if i == j else 0.0 for j in range(n)] for i in range(n)]
        self.innovation = 0.0
        self.n_updates = 0

    @property
    def theta(self):
        return list(self._theta)

    @property
    def P(self):
        return [list(row) for row in self._P]

    def update(self, phi, z, y: float) -> bool:
        """One scalar measurement y = phi^T theta with instrument z; False (no change) if rejected."""
        if not _isfinite(y):
            return False
        if self.n_params == 3:
            return self._update3(phi, z, y)
        P = self._P
        u = [sum([a * b for a, b in zip(row, z)]) for row in P]           # P z
        s = self.forgetting * self.R + sum([a * b for a, b in zip(phi, u)])
        if not (_isfinite(s) and s > 0.0):
            return False
        theta = self._theta
        e = y - sum([a * b for a, b in zip(phi, theta)])
        g = e / s
        new_theta = [t + ui * g for t, ui in zip(theta, u)]
        if not _isfinite(sum(new_theta)):
            return False
        n = self.n_params
        v = [sum(phi[i] * P[i][j] for i in range(n)) for j in range(n)]   # phi^T P
        inv_lam = 1.0 / self.forgetting
        inv_s = 1.0 / s
        new_P = [[(pij - ui * vj * inv_s) * inv_lam for pij, vj in zip(row, v)] for row, ui in zip(P, u)]
        largest = max(new_P[i][i] for i in range(n))
        if largest > self.p_max:
            k = self.p_max / largest
            new_P = [[x * k for x in row] for row in new_P]
        for i in range(n):
            if new_P[i][i] < self.p_min:
                new_P[i][i] = self.p_min
        self._theta = new_theta
        self._P = new_P
        self.innovation = e
        self.n_updates += 1
        return True


    def update_rows3(self, rows, zrows, ys) -> int:
        """``update`` of each (phi, z, y) of three parameters in turn, P and theta held in locals
        between the rows (the same operations as three ``_update3`` calls); the number accepted."""
        (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = self._P
        t0, t1, t2 = self._theta
        lam_r = self.forgetting * self.R
        il = 1.0 / self.forgetting
        p_max = self.p_max
        p_min = self.p_min
        accepted = 0
        for (f0, f1, f2), (z0, z1, z2), y in zip(rows, zrows, ys):
            if not _isfinite(y):
                continue
            u0 = p00 * z0 + p01 * z1 + p02 * z2
            u1 = p10 * z0 + p11 * z1 + p12 * z2
            u2 = p20 * z0 + p21 * z1 + p22 * z2
            s = lam_r + f0 * u0 + f1 * u1 + f2 * u2
            if not (_isfinite(s) and s > 0.0):
                continue
            inn = y - (f0 * t0 + f1 * t1 + f2 * t2)
            g = inn / s
            n0, n1, n2 = t0 + u0 * g, t1 + u1 * g, t2 + u2 * g
            if not _isfinite(n0 + n1 + n2):
                continue
            v0 = f0 * p00 + f1 * p10 + f2 * p20
            v1 = f0 * p01 + f1 * p11 + f2 * p21
            v2 = f0 * p02 + f1 * p12 + f2 * p22
            k = 1.0 / s
            a0, a1, a2 = u0 * k, u1 * k, u2 * k
            q00, q01, q02 = (p00 - a0 * v0) * il, (p01 - a0 * v1) * il, (p02 - a0 * v2) * il
            q10, q11, q12 = (p10 - a1 * v0) * il, (p11 - a1 * v1) * il, (p12 - a1 * v2) * il
            q20, q21, q22 = (p20 - a2 * v0) * il, (p21 - a2 * v1) * il, (p22 - a2 * v2) * il
            largest = max(q00, q11, q22)
            if largest > p_max:
                c = p_max / largest
                q00, q01, q02, q10, q11, q12, q20, q21, q22 = (
                    x * c for x in (q00, q01, q02, q10, q11, q12, q20, q21, q22))
            if q00 < p_min:
                q00 = p_min
            if q11 < p_min:
                q11 = p_min
            if q22 < p_min:
                q22 = p_min
            p00, p01, p02, p10, p11, p12, p20, p21, p22 = q00, q01, q02, q10, q11, q12, q20, q21, q22
            t0, t1, t2 = n0, n1, n2
            self.innovation = inn
            accepted += 1
        if accepted:
            self._P = [[p00, p01, p02], [p10, p11, p12], [p20, p21, p22]]
            self._theta = [t0, t1, t2]
            self.n_updates += accepted
        return accepted

    def _update3(self, phi, z, y) -> bool:
        # the same recursion written out for three parameters (the diagonal law's hot path)
        (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = self._P
        f0, f1, f2 = phi
        z0, z1, z2 = z
        u0 = p00 * z0 + p01 * z1 + p02 * z2
        u1 = p10 * z0 + p11 * z1 + p12 * z2
        u2 = p20 * z0 + p21 * z1 + p22 * z2
        s = self.forgetting * self.R + f0 * u0 + f1 * u1 + f2 * u2
        if not (_isfinite(s) and s > 0.0):
            return False
        t0, t1, t2 = self._theta
        g = (y - (f0 * t0 + f1 * t1 + f2 * t2)) / s
        n0, n1, n2 = t0 + u0 * g, t1 + u1 * g, t2 + u2 * g
        if not _isfinite(n0 + n1 + n2):
            return False
        v0 = f0 * p00 + f1 * p10 + f2 * p20
        v1 = f0 * p01 + f1 * p11 + f2 * p21
        v2 = f0 * p02 + f1 * p12 + f2 * p22
        k = 1.0 / s
        il = 1.0 / self.forgetting
        a0, a1, a2 = u0 * k, u1 * k, u2 * k
        q00, q01, q02 = (p00 - a0 * v0) * il, (p01 - a0 * v1) * il, (p02 - a0 * v2) * il
        q10, q11, q12 = (p10 - a1 * v0) * il, (p11 - a1 * v1) * il, (p12 - a1 * v2) * il
        q20, q21, q22 = (p20 - a2 * v0) * il, (p21 - a2 * v1) * il, (p22 - a2 * v2) * il
        largest = max(q00, q11, q22)
        if largest > self.p_max:
            c = self.p_max / largest
            q00, q01, q02, q10, q11, q12, q20, q21, q22 = (
                x * c for x in (q00, q01, q02, q10, q11, q12, q20, q21, q22))
        p_min = self.p_min
        if q00 < p_min:
            q00 = p_min
        if q11 < p_min:
            q11 = p_min
        if q22 < p_min:
            q22 = p_min
        self._P = [[q00, q01, q02], [q10, q11, q12], [q20, q21, q22]]
        self._theta = [n0, n1, n2]
        self.innovation = y - (f0 * t0 + f1 * t1 + f2 * t2)
        self.n_updates += 1
        return True
