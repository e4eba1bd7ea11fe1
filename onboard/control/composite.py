"""Composite adaptation: tracking error plus prediction error (thesis sec. 4.2.3, 5.3.5, eq. 5.73,
fig. 5.11; Slotine & Li's composite adaptive control), ARC_CTRL = 2.

Prediction error from the torque.  The thesis's RLS (table 5.1) regresses the angular
acceleration on hover-linearised rotor-speed terms of the plus quadrotor (kn, l, km).  For any
airframe, the body torque tau follows from the measured rotor speeds through the allocation's
forward map (``Allocator.wrench``: tau = B kn n^2, eq. 3.19/3.22), and Euler's equation (eq. 5.1)
is linear in the inertia parameters (eq. 5.7-5.13):

    tau = J w_dot + w x J w = (T(w_dot) + w^x T(w)) J_bar = Y(w, w_dot) J_bar,

with T of eq. 5.24 (diagonal, 3 parameters) or 5.4 (full tensor, 6).  Each of the three rows of
Y is one scalar measurement y_i = tau_i = Y_i theta for the RLS of ``onboard.estimation.rls`` (eq. 4.4-4.9),
processed one after the other (equivalent to a vector update with diagonal R).  w_dot comes from
the Kalman filter of ``onboard.estimation.angular_accel``; with its fixed-lag smoother (lag N steps) the
regression is made at step k - N with the smoothed w and w_dot and the torque measured at k - N,
so the filter's phase lag does not bias the fit.  No actuator model is involved: tau is what the
rotors deliver, which is why composite adaptation is not biased by the motor lag.

Errors in variables.  w_dot_hat is a derivative of the noisy gyro: its error enters the
regressor, and ordinary least squares then shrinks the estimate towards zero by
var(error) / (var(error) + var(w_dot)).  Measured on the harness (Hummingbird, 0.02 rad/s gyro
noise, test-stand manoeuvre): plain RLS gave Jxx 14 % low with the causal filter at q_accel = 30,
4 % low with the smoother, 50 % low at q_accel = 300.  The default estimator is therefore
recursive instrumental variables (Soederstroem & Stoica, "System Identification", ch. 8): the
instrument is the same regressor built from noise-free signals the vehicle is asked to follow,
the reference model's rate and acceleration passed through the actuator model (w_m = G w_ref,
a_m = G w_ref_dot): correlated with the true regressor, uncorrelated with the gyro noise, so

    theta = (sum z_k Y_k^T)^-1 sum z_k tau_k

is consistent (the same harness: within 0.1 % for any q_accel).  Recursively, per scalar row
(phi = Y_i, z = Z_i, y = tau_i):  u = P z,  s = lambda R + phi^T u,  theta += u (y - phi^T theta) / s,
P = (P - u phi^T P / s) / lambda (``onboard.estimation.recursive_iv``).  ``estimator="rls"`` uses ordinary RLS (``onboard.estimation.rls``) instead.

Damping and bias (``RateMRAC`` with ``damping``: tau = Y J_bar + D w + b).  The prediction-error
side regresses tau_i - D_hat_i w_i - b_hat_i on Y_i, D_hat and b_hat the tracking-error law's
current estimates: the inertia estimate is then not biased by the rotors' damping once D_hat has
converged, at six products a regression.  D and b themselves are learnt by the tracking-error law
only (no pull): the joint nine-parameter estimator would cost three times the per-step time of
the three-parameter one.

Composite law.  The thesis prints (eq. 5.73)

    J_hat' = Gamma_RLS (J_hat - theta) - Gamma F^T e,

which makes J_hat - theta grow like exp(Gamma_RLS t) for any fixed theta: it repels the estimate
from the RLS estimate.  The sign that makes it converge is

    J_hat' = -Gamma_RLS (J_hat - theta) - Gamma F^T e.

With V = 1/2 (e^T J e + J~^T Gamma^-1 J~) (eq. 5.30), Gamma_RLS = Gamma G (G >= 0 diagonal) and
theta = J + theta~: V' = -e^T K e - J~^T G J~ + J~^T G theta~, negative outside a ball of radius
|theta~|: the tracking error and J~ converge to a neighbourhood that shrinks with the RLS error,
and at an exact theta J~ converges exponentially even without persistent excitation of the
tracking error (the RLS carries the information).  Discrete time: the tracking-error step is
the law's Euler step; the pull towards theta is integrated exactly,
theta + (J_hat - theta) exp(-Gamma_RLS dt).

Interface: as ``RateMRAC`` (update, estimate, error, model_rate, torque, ref_rate, reference,
set_estimate, set_gains, reset_tracking), plus ``observe_torque(L, M, N)``, called with the torque
measured at the same sample as the gyro passed to the next ``update``.  A modification
(``onboard.control.modifications`` / ``onboard.control.projection``) still applies: a projection sees the whole
step (both terms) so the estimate stays in its set; any other modification acts on the
tracking-error term only (a dead-zone gates e, not the prediction error).
"""

from __future__ import annotations

import math
from collections import deque

from onboard.estimation.angular_accel import AngularAccelerationKF
from onboard.control.mrac import RateMRAC
from onboard.estimation.recursive_iv import RecursiveIV, torque_regressor
from onboard.estimation.rls import RecursiveLeastSquares

__all__ = ["CompositeMRAC"]

_exp = math.exp
_isfinite = math.isfinite


class CompositeMRAC:
    """MRAC (``RateMRAC``) whose adaptation is pulled towards an online estimate of the inertia.

    controller: the RateMRAC to wrap (its ``modification`` hook is taken over; pass the user's
    modification as ``modification``).  gamma_rls: Gamma_RLS per parameter or scalar (1/s).
    rls_p0, rls_r, forgetting: prior covariance (kg^2 m^4), torque noise variance (N^2 m^2),
    lambda.  kf: the angular-acceleration filter (default: fixed-lag smoother of 20 steps).
    estimator: "iv" (instrumental variables, default) or "rls" (ordinary RLS, biased by the noise
    of w_dot_hat, see the module docstring).  rls_every: regress every k-th step (cost).
    confidence, settle_band, settle_time: the pull towards theta_c acts only once the estimator's
    variance of parameter c has fallen to 0 < P_cc <= confidence * P0 and theta_c has stayed within
    settle_band (relative; products relative to the largest principal moment) for settle_time s:
    while the first samples arrive the IV estimate can swing wildly (the cross-information sum
    z^T phi may pass through zero), most of all with six parameters.  settle_time None: 0 for the
    diagonal law (the variance gate suffices, and the first 0.1 s of a new axis are where composite
    adaptation gains most: with a 20 ms settle gate the tracking gain of the harness test fell from
    0.48 to 0.91 of MRAC's), 0.05 s for the full tensor (without it the six-parameter IV estimate's
    first swings drove the estimate to NaN on the products vehicle).  relative (None: off): the pull also
    needs the estimator's standard deviation sqrt(P_cc) within this fraction of |theta_c| (products:
    of the largest principal moment): switched on in a hover, the estimator's variance reaches the
    absolute gate on data that carry little information (sqrt(P_cc) about 5 % of Jzz) and the pull
    dragged a learnt estimate 7 % away.
    """

    def __init__(self, controller: RateMRAC, gamma_rls=5.0, rls_p0: float = 1e-4, rls_r: float = 1e-6,
                 forgetting: float = 1.0, kf: AngularAccelerationKF | None = None, modification=None,
                 estimator: str = "iv", rls_every: int = 1, confidence: float = 1e-2,
                 settle_band: float = 0.05, settle_time: float | None = None, relative: float | None = None) -> None:
        self.mrac = controller
        n = controller.n_params
        self.n_params = n
        g = [float(x) for x in gamma_rls] if hasattr(gamma_rls, "__len__") else [float(gamma_rls)] * n
        if len(g) == 3 and n == 6:
            g = g + g
        if len(g) != n or not all(_isfinite(x) and x >= 0.0 for x in g):
            raise ValueError(f"gamma_rls needs {n} finite entries >= 0, got {gamma_rls!r}")
        self.gamma_rls = g
        self.kf = kf if kf is not None else AngularAccelerationKF(r_meas=4e-4, q_accel=300.0, lag=20)
        if estimator == "iv":
            self.rls = RecursiveIV(n, list(controller.estimate), rls_p0, rls_r, forgetting)
        elif estimator == "rls":
            self.rls = RecursiveLeastSquares(n, list(controller.estimate), rls_p0, rls_r, forgetting)
        else:
            raise ValueError(f"estimator must be 'iv' or 'rls', got {estimator!r}")
        self.estimator = estimator
        self.set_modification(modification)
        controller.modification = self._modify
        if int(rls_every) < 1:
            raise ValueError("rls_every must be >= 1")
        self.rls_every = int(rls_every)
        if not (_isfinite(confidence) and confidence > 0.0):
            raise ValueError(f"confidence must be > 0, got {confidence}")
        self.confidence = float(confidence)
        self._p_gate = self.confidence * float(rls_p0)
        self.pulling = [False] * n      # per parameter: the composite term is active
        if relative is not None and not (_isfinite(relative) and relative > 0.0):
            raise ValueError(f"relative must be > 0, got {relative}")
        self.relative2 = math.inf if relative is None else float(relative) ** 2
        self.settle_band = float(settle_band)
        self.settle_time = (0.0 if n == 3 else 0.05) if settle_time is None else float(settle_time)
        self._anchor = list(controller.estimate)
        self._settled_for = [0.0] * n
        self._count = 0
        self._torque = (0.0, 0.0, 0.0)
        self._have_torque = False
        self._hist = deque(maxlen=self.kf.lag + 1)   # (tau, instrument rates, instrument accels)
        self._wm = [0.0, 0.0, 0.0]                   # instrument: G w_ref
        self._am = [0.0, 0.0, 0.0]                   # instrument: G w_ref_dot
        self._decay_dt = -1.0
        self._decay = [1.0] * n
        self.rls_updates = 0

    # ------------------------------------------------------------ RateMRAC-compatible surface
    @property
    def estimate(self):
        return self.mrac.estimate

    @property
    def error(self):
        return self.mrac.error

    @property
    def model_rate(self):
        return self.mrac.model_rate

    @property
    def ref_rate(self):
        return self.mrac.ref_rate

    @property
    def torque(self):
        return self.mrac.torque

    @property
    def reference(self):
        return self.mrac.reference

    @property
    def gamma(self):
        return self.mrac.gamma

    @property
    def k_gain(self):
        return self.mrac.k_gain

    @property
    def theta(self):
        """The online (IV or RLS) estimate of the inertia parameters."""
        return self.rls.theta

    def set_gains(self, k_gain, gamma) -> None:
        self.mrac.set_gains(k_gain, gamma)

    def set_gamma_rls(self, gamma_rls) -> None:
        n = self.n_params
        g = [float(x) for x in gamma_rls] if hasattr(gamma_rls, "__len__") else [float(gamma_rls)] * n
        if len(g) == 3 and n == 6:
            g = g + g
        if len(g) != n or not all(_isfinite(x) and x >= 0.0 for x in g):
            raise ValueError(f"gamma_rls needs {n} finite entries >= 0, got {gamma_rls!r}")
        self.gamma_rls = g
        self._decay_dt = -1.0

    def set_estimate(self, values) -> None:
        """Set the MRAC estimate and restart the online estimator from it (same prior covariance)."""
        self.mrac.set_estimate(values)
        self.rls.reset(list(self.mrac.estimate))
        self._anchor = list(self.mrac.estimate)
        self._settled_for = [0.0] * self.n_params

    def set_modification(self, modification) -> None:
        self.user_modification = modification
        self._is_projection = modification is not None and hasattr(modification, "contains")

    def reset_tracking(self) -> None:
        self.mrac.reset_tracking()
        self.kf.reset()
        self._hist.clear()
        self._have_torque = False
        self._wm = [0.0, 0.0, 0.0]
        self._am = [0.0, 0.0, 0.0]

    def lyapunov(self, inertia_true) -> float:
        return self.mrac.lyapunov(inertia_true)

    # ------------------------------------------------------------ per step
    def observe_torque(self, L: float, M: float, N: float) -> None:
        """Torque delivered at this sample (Nm), e.g. ``Allocator.wrench(rotor_speeds)[:3]``.

        Call it before ``update`` on the steps that have a fresh rotor-speed measurement (others
        simply do not regress)."""
        self._torque = (L, M, N)
        self._have_torque = True

    def update(self, des_x, des_y, des_z, p, q, r, dt, adapt=True):
        """The MRAC step (its adaptation pulled towards theta), then the gyro filter and one
        regression step (if a torque was observed for this sample)."""
        mrac = self.mrac
        out = mrac.update(des_x, des_y, des_z, p, q, r, dt, adapt)
        self.kf.update(p, q, r, dt)
        # instrument: reference rate and acceleration through the actuator model
        ref = mrac.reference
        beta = mrac._act_alpha
        wm, am, wr = self._wm, self._am, mrac.ref_rate
        wm[0] += (wr[0] - wm[0]) * beta
        wm[1] += (wr[1] - wm[1]) * beta
        wm[2] += (wr[2] - wm[2]) * beta
        am[0] += (ref.accel_x - am[0]) * beta
        am[1] += (ref.accel_y - am[1]) * beta
        am[2] += (ref.accel_z - am[2]) * beta
        # one history entry per step (torque None when none was observed), so that entry 0 is
        # exactly ``lag`` steps old, the instant of the smoothed w and w_dot
        self._hist.append((self._torque if self._have_torque else None, (wm[0], wm[1], wm[2]),
                           (am[0], am[1], am[2])))
        self._have_torque = False
        if adapt:
            self._regress()
        return out

    def _regress(self) -> None:
        kf = self.kf
        if kf.lag > 0:
            if not kf.smoothed_valid or len(self._hist) <= kf.lag:
                return
            wx, wy, wz = kf.smoothed_rate
            ax, ay, az = kf.smoothed_accel
            tau, zw, za = self._hist[0]
        else:
            wx, wy, wz = kf.rate
            ax, ay, az = kf.accel
            tau, zw, za = self._hist[-1]
        if tau is None:
            return
        self._count += 1
        if self._count % self.rls_every:
            return
        mrac = self.mrac
        if mrac._damp:
            # the damping and bias columns: regress the torque less D_hat w + b_hat (module docstring)
            d, b = mrac.damping, mrac.bias
            tau = (tau[0] - d[0] * wx - b[0], tau[1] - d[1] * wy - b[1], tau[2] - d[2] * wz - b[2])
        n = self.n_params
        est = self.rls
        if n == 3 and self.estimator == "iv":
            # torque_regressor of the rates and of the instrument, written out, and the three rows
            # in one call (the same operations as the loop below)
            zx, zy, zz = zw
            bx, by, bz = za
            self.rls_updates += est.update_rows3(
                ((ax, -wz * wy, wy * wz), (wz * wx, ay, -wx * wz), (-wy * wx, wx * wy, az)),
                ((bx, -zz * zy, zy * zz), (zz * zx, by, -zx * zz), (-zy * zx, zx * zy, bz)), tau)
            return
        rows = torque_regressor(wx, wy, wz, ax, ay, az, n)
        if self.estimator == "iv":
            zrows = torque_regressor(zw[0], zw[1], zw[2], za[0], za[1], za[2], n)
            for row, zr, y in zip(rows, zrows, tau):
                if est.update(row, zr, y):
                    self.rls_updates += 1
        else:
            for row, y in zip(rows, tau):
                if est.update(row, y):
                    self.rls_updates += 1

    def _modify(self, estimate, step, ex, ey, ez, dt):
        if dt != self._decay_dt:
            self._decay_dt = dt
            self._decay = [_exp(-g * dt) for g in self.gamma_rls]
        theta = self.rls._theta  # read-only use of the current estimate
        P = self.rls._P
        gate = self._p_gate
        pulling = self.pulling
        decay = self._decay
        anchor = self._anchor
        settled = self._settled_for
        band = self.settle_band
        settle_time = self.settle_time
        diag = max(abs(anchor[0]), abs(anchor[1]), abs(anchor[2]), 1e-12)
        rel2 = self.relative2
        theta_diag = max(abs(theta[0]), abs(theta[1]), abs(theta[2]))
        for c in range(self.n_params):
            th = theta[c]
            scale = abs(anchor[c]) if c < 3 else diag
            if abs(th - anchor[c]) > band * scale or not _isfinite(th):
                anchor[c] = th
                settled[c] = 0.0
            else:
                settled[c] += dt
            pc = P[c][c]
            size = abs(th) if c < 3 else theta_diag
            pulling[c] = 0.0 < pc <= gate and pc <= rel2 * size * size and settled[c] >= settle_time
        if not all(pulling):
            decay = [a if on else 1.0 for a, on in zip(decay, pulling)]
        if self._is_projection:
            # whole step through the projection: tracking term + exact pull towards theta
            total = [d + (th + (j - th) * a) - j for j, d, th, a in zip(estimate, step, theta, decay)]
            return self.user_modification(estimate, total, ex, ey, ez, dt)
        mod = self.user_modification
        if mod is None and self.n_params == 3:  # the comprehensions below, written out
            j0, j1, j2 = estimate
            t0, t1, t2 = theta
            a0, a1, a2 = decay
            return [(j0 + step[0]) + (t0 + (j0 - t0) * a0) - j0, (j1 + step[1]) + (t1 + (j1 - t1) * a1) - j1,
                    (j2 + step[2]) + (t2 + (j2 - t2) * a2) - j2]
        moved = mod(estimate, step, ex, ey, ez, dt) if mod is not None else [j + d for j, d in zip(estimate, step)]
        return [v + (th + (j - th) * a) - j for v, j, th, a in zip(moved, estimate, theta, decay)]
