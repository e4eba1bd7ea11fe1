"""Recursive least squares with exponential forgetting (thesis sec. 4.3, eq. 4.4-4.9).

Measurement model (eq. 4.1): y = theta^T phi + v, v ~ (0, R). Eq. 4.4-4.6 (lambda = 1):

    K(k)     = P(k-1) phi / (R + phi^T P(k-1) phi)                        (4.4)
    theta(k) = theta(k-1) + K (y - phi^T theta(k-1))                     (4.5)
    P(k)     = (I - K phi^T) P(k-1)                                       (4.6)

Forgetting (eq. 4.7-4.9). The thesis prints the gain as P phi (lambda + R + phi^T P phi)^-1,
which cannot be right: lambda is dimensionless while R and phi^T P phi carry the units of
y^2, and for lambda = 1 it does not reduce to eq. 4.4. Derivation used here: minimise

    J_k(theta) = sum_j lambda^(k-j) (y_j - phi_j^T theta)^2 / R
                 + lambda^k (theta - theta0)^T P0^-1 (theta - theta0).

Its information matrix obeys A_k = lambda A_(k-1) + phi phi^T / R, P_k = A_k^-1. The matrix
inversion lemma gives

    P_k = (P_(k-1) - P_(k-1) phi phi^T P_(k-1) / (lambda R + phi^T P_(k-1) phi)) / lambda   (4.9)
    K   = P_k phi / R = P_(k-1) phi / (lambda R + phi^T P_(k-1) phi)                         (4.7)
    theta_k = theta_(k-1) + K (y - phi^T theta_(k-1))                                        (4.8)

i.e. the gain's denominator is lambda*R + phi^T P phi (Ljung's form with R = 1 reads
lambda + phi^T P phi, which is probably what the thesis's text mixed with eq. 4.4). The same
recursion is a Kalman filter for a constant state whose prior covariance is inflated by
1/lambda each step (filterpy's fading memory alpha^2 = 1/lambda); the tests check both.

Covariance bounds. Without excitation (phi = 0) and lambda < 1, P grows as lambda^-k without
bound ("covariance wind-up"): the next excitation then produces a huge gain. With lambda = 1
and rich excitation P shrinks towards 0 and the estimator stops tracking. Hence after every
update P is kept inside [p_min, p_max] on its diagonal:
  * if the largest diagonal entry exceeds p_max, the whole P is scaled by p_max / max_diag
    (a positive scale keeps P symmetric positive definite and keeps its correlations);
  * every diagonal entry below p_min is raised to p_min (adding a non-negative diagonal
    matrix keeps P positive definite; it acts like a little process noise).
With the defaults (1e-9, 1e6) neither bound touches a run of minutes; in a long run with
lambda = 1 the floor keeps the gain from vanishing (the estimate still follows slow changes).

Rejected samples: ``update`` returns False and leaves the state untouched if phi or y is
NaN/inf or the innovation variance lambda R + phi^T P phi is not finite and positive.

Per-step code is plain floats; numpy is only used at construction to validate P0.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["RecursiveLeastSquares", "ScalarRLS"]

_isfinite = math.isfinite


def _check_common(R: float, forgetting: float, p_min: float, p_max: float) -> None:
    if not (_isfinite(R) and R > 0.0):
        raise ValueError(f"R must be finite and > 0, got {R!r}")
    if not (_isfinite(forgetting) and 0.0 < forgetting <= 1.0):
        raise ValueError(f"forgetting must be in (0, 1], got {forgetting!r}")
    if not (_isfinite(p_min) and _isfinite(p_max) and 0.0 <= p_min < p_max):
        raise ValueError(f"need 0 <= p_min < p_max (finite), got {p_min!r}, {p_max!r}")


class RecursiveLeastSquares:
    """Vector RLS with forgetting and bounded covariance (eq. 4.4-4.9, see module docstring).

    ``theta0`` is a sequence of ``n_params`` floats; ``P0`` a scalar (P0 * I), a sequence of
    ``n_params`` diagonal entries or an ``n_params x n_params`` symmetric positive definite
    matrix; ``R`` the measurement noise variance of y; ``forgetting`` lambda in (0, 1].
    """

    def __init__(
        self,
        n_params: int,
        theta0: Sequence[float],
        P0,
        R: float,
        forgetting: float = 1.0,
        p_min: float = 1e-9,
        p_max: float = 1e6,
    ):
        if int(n_params) != n_params or n_params < 1:
            raise ValueError(f"n_params must be a positive integer, got {n_params!r}")
        _check_common(R, forgetting, p_min, p_max)
        self.n_params = int(n_params)
        self.R = float(R)
        self.forgetting = float(forgetting)
        self.p_min = float(p_min)
        self.p_max = float(p_max)
        self._theta0 = self._validate_theta(theta0)
        self._P0 = self._validate_P(P0)
        self._theta = list(self._theta0)
        self._P = [list(row) for row in self._P0]
        self.innovation = 0.0
        self.n_updates = 0

    # -- construction helpers (numpy allowed) ------------------------------------------
    def _validate_theta(self, theta0: Sequence[float]) -> list[float]:
        t = np.asarray(theta0, dtype=float).reshape(-1)
        if t.shape != (self.n_params,) or not np.all(np.isfinite(t)):
            raise ValueError(f"theta0 must be {self.n_params} finite numbers, got {theta0!r}")
        return [float(v) for v in t]

    def _validate_P(self, P0) -> list[list[float]]:
        n = self.n_params
        p = np.asarray(P0, dtype=float)
        if p.ndim == 0:
            p = np.eye(n) * float(p)
        elif p.ndim == 1 and p.shape == (n,):
            p = np.diag(p)
        if p.shape != (n, n) or not np.all(np.isfinite(p)):
            raise ValueError(f"P0 must be a scalar, {n} diagonal entries or an {n}x{n} matrix")
        if not np.allclose(p, p.T, rtol=1e-12, atol=0.0):
            raise ValueError("P0 must be symmetric")
        if np.min(np.linalg.eigvalsh(p)) <= 0.0:
            raise ValueError("P0 must be positive definite")
        return [[float(v) for v in row] for row in p]

    # -- state -------------------------------------------------------------------------
    @property
    def theta(self) -> list[float]:
        """Parameter estimate (a copy)."""
        return list(self._theta)

    @property
    def P(self) -> list[list[float]]:
        """Covariance of the estimate (a copy)."""
        return [list(row) for row in self._P]

    def predict(self, phi: Sequence[float]) -> float:
        """Predicted output theta^T phi (eq. 4.2)."""
        return sum(t * f for t, f in zip(self._theta, phi))

    def reset(self, theta0: Sequence[float] | None = None, P0=None) -> None:
        """Back to the initial estimate and covariance (or to new ones, which become the initial)."""
        if theta0 is not None:
            self._theta0 = self._validate_theta(theta0)
        if P0 is not None:
            self._P0 = self._validate_P(P0)
        self._theta = list(self._theta0)
        self._P = [list(row) for row in self._P0]
        self.innovation = 0.0
        self.n_updates = 0

    # -- per-step ----------------------------------------------------------------------
    def update(self, phi: Sequence[float], y: float) -> bool:
        """One RLS step with regressor ``phi`` and output ``y``; False (and no change) if rejected."""
        n = self.n_params
        if len(phi) != n:
            raise ValueError(f"phi must have {n} entries, got {len(phi)}")
        if not _isfinite(y):
            return False
        for f in phi:
            if not _isfinite(f):
                return False
        P = self._P
        lam = self.forgetting
        # u = P phi
        u = [sum([a * b for a, b in zip(row, phi)]) for row in P]
        s = lam * self.R + sum([a * b for a, b in zip(phi, u)])  # innovation variance (x lambda)
        if not (_isfinite(s) and s > 0.0):
            return False
        theta = self._theta
        e = y - sum([a * b for a, b in zip(theta, phi)])
        g = e / s
        new_theta = [t + ui * g for t, ui in zip(theta, u)]
        if not _isfinite(sum(new_theta)):
            return False
        inv_lam = 1.0 / lam
        # (P - u u^T / s) / lambda = P / lambda - w w^T with w = u / sqrt(lambda s); w_i w_j is
        # bitwise equal to w_j w_i, so the result stays exactly symmetric
        r = 1.0 / math.sqrt(lam * s)
        w = [ui * r for ui in u]
        new_P = [[pij * inv_lam - wi * wj for pij, wj in zip(row, w)] for row, wi in zip(P, w)]
        self._bound(new_P)
        self._theta = new_theta
        self._P = new_P
        self.innovation = e
        self.n_updates += 1
        return True

    def _bound(self, P: list[list[float]]) -> None:
        n = self.n_params
        largest = max(P[i][i] for i in range(n))
        if largest > self.p_max:
            scale = self.p_max / largest
            for row in P:
                for j in range(n):
                    row[j] *= scale
        p_min = self.p_min
        for i in range(n):
            if P[i][i] < p_min:
                P[i][i] = p_min


class ScalarRLS:
    """One-parameter RLS (the mass estimator's hot path), plain floats, same equations."""

    __slots__ = ("R", "forgetting", "p_min", "p_max", "theta0", "P0", "theta", "P", "innovation", "n_updates")

    def __init__(
        self,
        theta0: float,
        P0: float,
        R: float,
        forgetting: float = 1.0,
        p_min: float = 1e-9,
        p_max: float = 1e6,
    ):
        _check_common(R, forgetting, p_min, p_max)
        self.R = float(R)
        self.forgetting = float(forgetting)
        self.p_min = float(p_min)
        self.p_max = float(p_max)
        self.theta0 = 0.0
        self.P0 = 1.0
        self.theta = 0.0
        self.P = 1.0
        self.reset(theta0, P0)

    def reset(self, theta0: float | None = None, P0: float | None = None) -> None:
        """Back to the initial estimate and variance (or to new ones, which become the initial)."""
        if theta0 is not None:
            if not _isfinite(theta0):
                raise ValueError(f"theta0 must be finite, got {theta0!r}")
            self.theta0 = float(theta0)
        if P0 is not None:
            if not (_isfinite(P0) and P0 > 0.0):
                raise ValueError(f"P0 must be finite and > 0, got {P0!r}")
            self.P0 = float(P0)
        self.theta = self.theta0
        self.P = self.P0
        self.innovation = 0.0
        self.n_updates = 0

    def update(self, phi: float, y: float) -> bool:
        """One RLS step; False (and no change) for NaN/inf input or a non-positive innovation variance."""
        if not (_isfinite(phi) and _isfinite(y)):
            return False
        P = self.P
        lam = self.forgetting
        u = P * phi
        s = lam * self.R + phi * u
        if not (s > 0.0 and _isfinite(s)):
            return False
        e = y - self.theta * phi
        theta = self.theta + u / s * e
        if not _isfinite(theta):
            return False
        # (P - P phi phi P / s) / lambda = P (s - phi^2 P) / (s lambda) = P R / s: no cancellation
        P = P * self.R / s
        if P > self.p_max:
            P = self.p_max
        elif P < self.p_min:
            P = self.p_min
        self.theta = theta
        self.P = P
        self.innovation = e
        self.n_updates += 1
        return True
