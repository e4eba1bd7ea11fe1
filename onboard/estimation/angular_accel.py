"""Angular acceleration from the gyro: Kalman filter on [w, w_dot] per axis (thesis sec. 5.3.5,
eq. 5.56-5.72), causal, with an optional fixed-lag smoother.

Model (eq. 5.56-5.64): per body axis the state x = [w, w_dot] obeys the constant-acceleration model

    x_dot = A x + L v,  A = [[0, 1], [0, 0]],  L = I,  v ~ white, intensity Qc = diag(q_rate, q_accel),
    z = H x + n,        H = [1, 0],            n ~ (0, R)                          (eq. 5.67-5.69)

(the thesis stacks the three axes into one 6-state filter with block-diagonal A; the axes are
independent, so three 2-state filters are the same filter).  "Simply taking the derivative would
amplify the noise": the filter's w_dot is the derivative smoothed as much as the model's q_accel
allows.

Discretisation.  The thesis integrates the covariance with Euler (eq. 5.63, 5.66:
P_p = P + (A P + P A^T + L Qc L^T) dt).  Here the prediction is exact for the step dt:

    F = exp(A dt) = [[1, dt], [0, 1]],
    Q = int_0^dt e^{A s} Qc e^{A^T s} ds = [[q_rate dt + q_accel dt^3/3, q_accel dt^2/2],
                                             [q_accel dt^2/2,            q_accel dt     ]],
    x_p = F x,  P_p = F P F^T + Q,

which agrees with eq. 5.66 to first order in dt and stays positive definite for any dt.  Update
(eq. 5.70-5.71): K = P_p H^T (H P_p H^T + R)^-1, x_m = x_p + K (z - H x_p), P_m = (I - K H) P_p.
The three axes share F, Q, R and P0, hence one covariance (and gain) sequence serves all three:
the per-step cost is one 2x2 covariance update plus three 2-vector updates.

Fixed-lag smoother.  Eq. 5.72 (x_N = x_N + x_m - x_p) is the thesis's forward-backward pass over
a whole record.  In flight only a fixed lag N is affordable: after each step the Rauch-Tung-
Striebel recursion is run back over the last N steps,

    x_s(k) = x_m(k),   x_s(j) = x_m(j) + C_j (x_s(j+1) - x_p(j+1)),   C_j = P_m(j) F^T P_p(j+1)^-1,

which gives exactly the fixed-interval smoothed estimate of step k - N given z(0..k) (the test
checks it against filterpy's rts_smoother on the same data).  Cost O(N) per step; the composite
law (``onboard.control.composite``) uses it to get w_dot at k - N without the filter's phase lag and
regresses on the torque and rate of the same instant.

Pure: no clock, plain floats per step (numpy nowhere).
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["AngularAccelerationKF", "discrete_model"]

_isfinite = math.isfinite


def discrete_model(dt: float, q_rate: float, q_accel: float):
    """(F, Q) of the exact discretisation, as nested tuples (for tests and reference filters)."""
    F = ((1.0, dt), (0.0, 1.0))
    Q = ((q_rate * dt + q_accel * dt ** 3 / 3.0, q_accel * dt * dt / 2.0),
         (q_accel * dt * dt / 2.0, q_accel * dt))
    return F, Q


class AngularAccelerationKF:
    """Three constant-acceleration Kalman filters (x, y, z) sharing one covariance.

    r_meas: gyro noise variance R per sample ((rad/s)^2); q_accel: spectral density of the white
    jerk driving w_dot (rad^2/s^5; larger follows faster accelerations, passes more noise); q_rate:
    spectral density of white noise on w (rad^2/s^3, usually 0); p0_rate, p0_accel: initial
    variances; lag: fixed-lag smoother length in steps (0: none).  The three axes share R, Q, P0.
    """

    def __init__(self, r_meas: float, q_accel: float, q_rate: float = 0.0, p0_rate: float = 1.0,
                 p0_accel: float = 100.0, lag: int = 0) -> None:
        for name, v in (("r_meas", r_meas), ("p0_rate", p0_rate), ("p0_accel", p0_accel)):
            if not (_isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        for name, v in (("q_accel", q_accel), ("q_rate", q_rate)):
            if not (_isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        if int(lag) != lag or lag < 0:
            raise ValueError(f"lag must be a non-negative integer, got {lag}")
        self.r_meas = float(r_meas)
        self.q_accel = float(q_accel)
        self.q_rate = float(q_rate)
        self.p0_rate = float(p0_rate)
        self.p0_accel = float(p0_accel)
        self.lag = int(lag)
        self._dt = -1.0
        self.reset()

    def reset(self, rate=(0.0, 0.0, 0.0), accel=(0.0, 0.0, 0.0)) -> None:
        self.rate = [float(v) for v in rate]
        self.accel = [float(v) for v in accel]
        self.P = [self.p0_rate, 0.0, self.p0_accel]  # P00, P01, P11
        self.innovation = [0.0, 0.0, 0.0]
        self.gain = (0.0, 0.0)
        self.n_updates = 0
        n = self.lag + 1
        self._hist = deque(maxlen=n)   # per step: (x_p 6-tuple, x_m 6-tuple, C_(step-1) 4-tuple or None)
        self._prev_Pm = None
        self.smoothed_rate = [math.nan] * 3
        self.smoothed_accel = [math.nan] * 3
        self.smoothed_valid = False

    def _model(self, dt):
        self._dt = dt
        qa, qr = self.q_accel, self.q_rate
        self._q00 = qr * dt + qa * dt * dt * dt / 3.0
        self._q01 = qa * dt * dt / 2.0
        self._q11 = qa * dt

    def update(self, p: float, q: float, r: float, dt: float) -> bool:
        """Predict by dt and correct with the gyro sample (p, q, r); False (state unchanged) for NaN."""
        if not (_isfinite(p) and _isfinite(q) and _isfinite(r) and dt > 0.0):
            return False
        if dt != self._dt:
            self._model(dt)
        P00, P01, P11 = self.P
        # predict: P_p = F P F^T + Q
        a00 = P00 + 2.0 * dt * P01 + dt * dt * P11 + self._q00
        a01 = P01 + dt * P11 + self._q01
        a11 = P11 + self._q11
        s = a00 + self.r_meas
        k0 = a00 / s
        k1 = a01 / s
        rate = self.rate
        acc = self.accel
        lagging = self.lag > 0
        if lagging:
            xp = (rate[0] + dt * acc[0], acc[0], rate[1] + dt * acc[1], acc[1], rate[2] + dt * acc[2], acc[2])
        inn = self.innovation
        for i, z in ((0, p), (1, q), (2, r)):
            wp = rate[i] + dt * acc[i]
            nu = z - wp
            inn[i] = nu
            rate[i] = wp + k0 * nu
            acc[i] = acc[i] + k1 * nu
        # P_m = (I - K H) P_p
        m00 = (1.0 - k0) * a00
        m01 = (1.0 - k0) * a01
        m11 = a11 - k1 * a01
        self.P = [m00, m01, m11]
        self.gain = (k0, k1)
        self.n_updates += 1
        if lagging:
            self._smooth_step(xp, (a00, a01, a11), dt)
            self._prev_Pm = (m00, m01, m11)
        return True

    # ------------------------------------------------------------------ fixed-lag smoother
    def _smooth_step(self, xp, Pp, dt):
        C = None
        prev = self._prev_Pm
        if prev is not None:
            # C_(k-1) = P_m(k-1) F^T P_p(k)^-1
            m00, m01, m11 = prev
            b00 = m00 + dt * m01      # (P_m F^T): [[m00 + dt m01, m01], [m01 + dt m11, m11]]
            b01 = m01
            b10 = m01 + dt * m11
            b11 = m11
            a00, a01, a11 = Pp
            det = a00 * a11 - a01 * a01
            i00, i01, i11 = a11 / det, -a01 / det, a00 / det
            C = (b00 * i00 + b01 * i01, b00 * i01 + b01 * i11, b10 * i00 + b11 * i01, b10 * i01 + b11 * i11)
        rate, acc = self.rate, self.accel
        xm = (rate[0], acc[0], rate[1], acc[1], rate[2], acc[2])
        hist = self._hist
        hist.append((xp, xm, C))
        if len(hist) <= self.lag:
            self.smoothed_valid = False
            return
        # backward pass over the window: entries 0..lag, newest last
        s = list(xm)
        for j in range(self.lag - 1, -1, -1):
            xp_next = hist[j + 1][0]
            Cj = hist[j + 1][2]  # C stored with step j+1 is C_j
            xmj = hist[j][1]
            c00, c01, c10, c11 = Cj
            for a in (0, 2, 4):
                d0 = s[a] - xp_next[a]
                d1 = s[a + 1] - xp_next[a + 1]
                s[a] = xmj[a] + c00 * d0 + c01 * d1
                s[a + 1] = xmj[a + 1] + c10 * d0 + c11 * d1
        sr, sa = self.smoothed_rate, self.smoothed_accel
        sr[0], sa[0], sr[1], sa[1], sr[2], sa[2] = s
        self.smoothed_valid = True
