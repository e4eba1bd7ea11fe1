"""Robust modifications of the adaptation law (thesis sec. 4.4.2, eq. 4.10-4.14).

The plain law (eq. 4.10 = eq. 5.20) integrates the tracking error for ever:

    J_hat' = -Gamma F^T e.

Under measurement noise, quantisation and unmodelled dynamics, and without persistent excitation,
the estimate then wanders ("drift") and may end in a sudden divergence ("bursting", sec. 5.3.4).
Each modification below is a small class whose instance is the ``RateMRAC.modification`` hook::

    modification(estimate, step, ex, ey, ez, dt) -> new estimate

with ``step[c] = -Gamma_c (F_f^T e)_c dt`` the plain forward-Euler increment of eq. 5.20 for each
parameter (3 or 6) and (ex, ey, ez) the rate tracking error (rad/s).  Per-step code is plain
floats; the classes hold no clock and no I/O.

Dead-zone (sec. 4.4.2, thesis p. 22 and eq. in sec. 5.3.4)::

    J_hat' = 0                 if ||e||_2 < Delta_DZ
           = -Gamma F^T e      otherwise

The switch is discontinuous in e; the smooth (Lipschitz) variant scales the step by the ramp
s(e) = clip((||e|| - Delta)/Delta, 0, 1): zero inside the zone, full adaptation beyond 2 Delta.
Because the step is linear in e, s(e) * step is Lipschitz in e (bounded slope 1/Delta times a
bounded step), so the closed loop keeps unique solutions (Ioannou & Sun, sec. 8.4.4).

Sigma-modification (eq. 4.11 towards zero, eq. 4.12 towards a nominal J0).  Sign: the thesis prints

    J_hat' = -Gamma F^T e + sigma Gamma J_hat                               (4.11 as printed)

With V = 1/2 (e^T J e + J~^T Gamma^-1 J~) (eq. 5.30) and J~ = J_hat - J this gives
V' = -e^T K e + sigma J~^T J_hat = -e^T K e + sigma (|J~|^2 + J~^T J): positive, and growing, for a
large estimate error, i.e. the "+" pushes the estimate away from zero and makes it diverge.  The
leakage must pull towards zero (or J0):

    J_hat' = -Gamma F^T e - sigma Gamma (J_hat - J0)                        (4.11/4.12, corrected)

for which V' = -e^T K e - sigma J~^T (J~ + J - J0) <= -e^T K e - sigma/2 |J~|^2 + sigma/2 |J - J0|^2:
V decreases whenever |J~| > |J - J0|, so e and J~ stay bounded for any bounded disturbance, at the
price of a bias towards J0 (the "spring" of sec. 4.4.2) and of "unlearning" when e is small
(eq. 4.13).  Discretisation: the linear leak is integrated exactly, J0 + (J_hat - J0) exp(-sigma
Gamma dt), the gradient step by Euler as in the plain law, so the leak is stable for any dt.

e-modification (eq. 4.14, Narendra & Annaswamy), same sign correction::

    J_hat' = -Gamma F^T e - sigma ||e||_2 Gamma (J_hat - J0)

The leak vanishes with the tracking error, so a converged estimate is not unlearned when the
vehicle tracks well.

Projection (sec. 4.4.2, fig. 4.3): ``onboard.control.projection`` (Lavretsky & Wise's smooth operator).

``make_modification`` builds one from the ARC_MOD parameter (0 none, 1 dead-zone, 2 sigma,
3 e-modification, 4 projection).
"""

from __future__ import annotations

import math

__all__ = [
    "MOD_NONE",
    "MOD_DEADZONE",
    "MOD_SIGMA",
    "MOD_EMOD",
    "MOD_PROJECTION",
    "DeadZone",
    "SigmaModification",
    "EModification",
    "make_modification",
]

MOD_NONE = 0
MOD_DEADZONE = 1
MOD_SIGMA = 2
MOD_EMOD = 3
MOD_PROJECTION = 4

_sqrt = math.sqrt
_exp = math.exp


def _per_param(value, n: int, name: str) -> list[float]:
    if hasattr(value, "__len__"):
        out = [float(v) for v in value]
        if len(out) == 3 and n == 6:
            out = out + out
        if len(out) != n:
            raise ValueError(f"{name} needs {n} entries, got {len(out)}")
    else:
        out = [float(value)] * n
    for v in out:
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v}")
    return out


def _nominal(nominal, n: int) -> list[float]:
    if nominal is None:
        return [0.0] * n
    values = [float(v) for v in nominal]
    if len(values) == 3 and n == 6:
        values = values + [0.0, 0.0, 0.0]
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise ValueError(f"nominal estimate needs {n} finite values, got {nominal!r}")
    return values


class DeadZone:
    """Dead-zone on ||e||_2 (sec. 4.4.2): no adaptation while the error is inside ``width`` (rad/s).

    ``smooth`` True: the step is scaled by the continuous ramp clip((||e|| - w)/w, 0, 1).
    ``active`` tells whether the last call adapted (scale > 0); ``scale`` the factor applied.
    """

    __slots__ = ("width", "smooth", "active", "scale")

    def __init__(self, width: float, smooth: bool = False) -> None:
        if not (math.isfinite(width) and width >= 0.0):
            raise ValueError(f"dead-zone width must be finite and >= 0 rad/s, got {width}")
        self.width = float(width)
        self.smooth = bool(smooth)
        self.active = False
        self.scale = 0.0

    def __call__(self, estimate, step, ex, ey, ez, dt):
        w = self.width
        norm = _sqrt(ex * ex + ey * ey + ez * ez)
        if self.smooth and w > 0.0:
            s = (norm - w) / w
            s = 0.0 if s <= 0.0 else (1.0 if s >= 1.0 else s)
        else:
            s = 0.0 if norm < w else 1.0
        self.scale = s
        if s == 0.0:
            self.active = False
            return estimate
        self.active = True
        if s == 1.0:
            return [j + d for j, d in zip(estimate, step)]
        return [j + s * d for j, d in zip(estimate, step)]


class SigmaModification:
    """Fixed sigma-modification (eq. 4.11 with J0 = 0, eq. 4.12 with a nominal J0), leak towards J0.

    ``gamma`` is the adaptation gain per parameter (the same Gamma as the law's: the leak rate of
    parameter c is sigma * gamma[c]).  See the module docstring for the sign.
    """

    __slots__ = ("sigma", "gamma", "nominal", "n_params", "_dt", "_decay")

    def __init__(self, sigma: float, gamma, nominal=None, n_params: int = 3) -> None:
        if not (math.isfinite(sigma) and sigma >= 0.0):
            raise ValueError(f"sigma must be finite and >= 0, got {sigma}")
        self.n_params = int(n_params)
        self.sigma = float(sigma)
        self.gamma = _per_param(gamma, self.n_params, "gamma")
        self.nominal = _nominal(nominal, self.n_params)
        self._dt = -1.0
        self._decay = [1.0] * self.n_params

    def set_nominal(self, nominal) -> None:
        self.nominal = _nominal(nominal, self.n_params)

    def __call__(self, estimate, step, ex, ey, ez, dt):
        if dt != self._dt:
            self._dt = dt
            s = self.sigma
            self._decay = [_exp(-s * g * dt) for g in self.gamma]
        return [j0 + (j - j0) * a + d for j, d, j0, a in zip(estimate, step, self.nominal, self._decay)]


class EModification:
    """e-modification (eq. 4.14): leak sigma ||e||_2 Gamma (J_hat - J0), vanishing with the error."""

    __slots__ = ("sigma", "gamma", "nominal", "n_params", "leak_rate")

    def __init__(self, sigma: float, gamma, nominal=None, n_params: int = 3) -> None:
        if not (math.isfinite(sigma) and sigma >= 0.0):
            raise ValueError(f"sigma must be finite and >= 0, got {sigma}")
        self.n_params = int(n_params)
        self.sigma = float(sigma)
        self.gamma = _per_param(gamma, self.n_params, "gamma")
        self.nominal = _nominal(nominal, self.n_params)
        self.leak_rate = 0.0  # sigma ||e|| of the last call (1/s per unit of Gamma)

    def set_nominal(self, nominal) -> None:
        self.nominal = _nominal(nominal, self.n_params)

    def __call__(self, estimate, step, ex, ey, ez, dt):
        rate = self.sigma * _sqrt(ex * ex + ey * ey + ez * ez)
        self.leak_rate = rate
        if rate == 0.0:
            return [j + d for j, d in zip(estimate, step)]
        k = -rate * dt
        return [j0 + (j - j0) * _exp(k * g) + d for j, d, j0, g in zip(estimate, step, self.nominal, self.gamma)]


def make_modification(kind: int, *, deadzone: float = 0.05, sigma: float = 0.0, nominal=None, gamma=1.0,
                      j_min=1e-5, j_max=1.0, smooth: bool = False, n_params: int = 3, **projection_kw):
    """The modification selected by ARC_MOD (0 none -> None, 1 dead-zone, 2 sigma, 3 e-mod, 4 projection).

    deadzone: ARC_DZ (rad/s); sigma: ARC_SIGMA; nominal: J0 of eq. 4.12/4.14 (None: zero);
    gamma: the law's Gamma (per parameter or scalar); j_min/j_max: ARC_J_MIN/ARC_J_MAX (per axis or
    scalar) for the projection; smooth: the Lipschitz dead-zone.  Extra keywords go to the
    projection (``epsilon``, ``margin``, ``product_max``).
    """
    kind = int(kind)
    if kind == MOD_NONE:
        return None
    if kind == MOD_DEADZONE:
        return DeadZone(deadzone, smooth=smooth)
    if kind == MOD_SIGMA:
        return SigmaModification(sigma, gamma, nominal, n_params=n_params)
    if kind == MOD_EMOD:
        return EModification(sigma, gamma, nominal, n_params=n_params)
    if kind == MOD_PROJECTION:
        from onboard.control.projection import make_projection

        return make_projection(n_params, j_min, j_max, gamma=gamma, **projection_kw)
    raise ValueError(f"unknown modification {kind} (ARC_MOD is 0..4)")
