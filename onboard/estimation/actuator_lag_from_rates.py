"""The actuator time constant from the body-rate response, without ESC telemetry (thesis sec. 3.4
actuator model, sec. 5.3.2 pseudo-hedging), with the inertia, a rotor damping and a torque bias.

Plant, per body axis (diagonal inertia, eq. 5.1 with a damping and a bias added):

    J w_dot + c g + D w + b = G_T(s) tau_cmd,   G_T(s) = 1 / (1 + T s)                       (1)

g = the gyroscopic product of the other two rates (q r, r p, p q for x, y, z; c = Jz - Jy,
Jx - Jz, Jy - Jx), D the rotor/aerodynamic damping (the rotor drag makes torque fall with rate).

Filtered regression (no differentiated gyro).  Both sides pass through the same stable filter
F(s) = lam^2 / (s + lam)^2 (Slotine and Li, Applied Nonlinear Control, sec. 8.8 "filtered
regressor"; Ljung, sec. 7.4).  F w and s F w are the two states of F driven by the gyro, so

    J (s F w) + c F[g] + D (F w) + b = G_T (F tau_cmd)                                       (2)

is linear in theta = (J, D, c, b) for a given T.  F[g] is taken as the product of the filtered
rates (a second-order error, the term is small).  For a bank of candidate T_j the target
y_j = G_Tj F tau_cmd is one PT1 per candidate on the filtered torque (F and G commute); the
regressor phi = (s F w, F w, F[g], 1) does not depend on T, so all candidates share one
information matrix R = sum w phi phi^T and differ only in r_j = sum w phi y_j and sum w y_j^2.
Each candidate's least-squares fit theta_j = R^-1 r_j leaves the residual

    V_j = sum w y_j^2 - r_j^T theta_j                                                       (3)

and T is where V is smallest.  Refinement between candidates: a parabola through V_j fits badly
here (the curve is steep below the true T and flat above it: with the 1.6-ratio grid the vertex
was 30 % high at T = 0.1 s); instead the model between candidates k, k+1 is the mixture
y(f) = (1 - f) y_k + f y_k+1, whose residual, with theta profiled out, is exactly quadratic in f:

    V(f) = (1-f)^2 V_k + f^2 V_k+1 + 2 f (1-f) X_k,   X_k = sum w y_k y_k+1 - r_k^T theta_k+1   (4)

(one more sum per candidate pair), minimised in closed form; the mixture's mean delay is
(1-f) T_k + f T_k+1 (impulse-response first moments add), which is the T reported, and
theta(f) = (1-f) theta_k + f theta_k+1 the parameters.  The
candidates have the same number of parameters, so the in-sample residual compares them fairly:
no held-back samples are needed.  The target holds no sensor noise (the command is known); the
gyro noise enters the regressor through s F, and the least-squares attenuation it causes in J
is (noise power of s F w) / (power of w_dot in the pass band): < 1 % for lam = 2 pi 10 rad/s,
0.02 rad/s of gyro noise and the calibration doublets (measured in the tests).

Discretisation.  The gyro w(k) is a sample of a continuous signal: F is driven with a first-order
hold (exact for a w linear between samples; a zero-order hold would delay it by dt / 2 and bias
T by that much).  tau_cmd(k) is held over [t_k, t_k+1) by the motors: F is driven with a zero-
order hold, exact.  Both F advance once per block of ``decimation`` samples (default 4: 250 Hz)
by the same recursion grouped over the block (``_block_coefficients``: exact, a dot product per
state instead of a step per sample); a sample in between only buffers its six numbers.  The
candidate PT1 run at rate / decimation on the smooth F tau_cmd with a first-order hold, one axis
per sample after a block (round robin), so no sample costs more than one block or one axis.

What T means here.  T is the lag between the torque command and the body's response: motor
lag, plus any delay in the loop (gyro filtering, the control step's computation), absorbed to
first order as T + d.  That is the lag the pseudo-hedging model must account for.  J is the
inertia the commanded torque sees: with motors reaching K n_cmd the torque is K^2 times the
command, and J comes out J / K^2 (what the rate controller needs; ``motor_gain`` removes K).

Identification.  var(f) = 2 s^2 / V''(f), std(T) = (T_k+1 - T_k) std(f); s^2 = V_min / N_raw, and the N_raw samples at the
bank's rate are correlated by F: the variance is multiplied by N_raw / N_eff, N_eff = lam / 4
independent samples per second of learning (twice F's one-sided noise bandwidth lam / 8).
``identified`` needs ``min_time`` seconds of learning, the minimum inside the grid, J > 0 and
rel_std <= ``max_rel_std`` or its standard deviation at most ``max_abs_std`` seconds (fast motors: 5 ms
known to 0.7 ms is a 14 % spread, but the law's actuator model needs no better, and the 50 ms prior
kept instead left J 19 % low); otherwise the last identified T (initially ``prior``) is reported.
Learning (accumulating and forgetting) happens only while ``learn`` is True (the calibration
manoeuvre, or an excitation monitor's verdict): a hover does not forget the manoeuvre.

The square-law correction (``corrected=True``).  Rotor thrust goes as the speed squared and the
motors lag in speed, so a motor lag is not a lag of the torque: around hover the two agree to
first order, but where the commands swing wide (a high rate gain answering gyro noise, a motor
touching its limit) the rotors deliver other torque than G_T tau_cmd, and J comes out off
(Hummingbird, K = 3, 1.5 % of steps at a motor limit: -4 % on every axis).  The caller can pass,
per sample, what its motor model predicts beyond the linear lag: delta = tau_model - G_T0 tau_cmd,
tau_model the wrench of the modelled rotor speeds (lag and square law included) at the motor
model's T0.  Every candidate's target becomes y_j = G_Tj F tau_cmd + F delta.  delta is second
order in the swing, so a T0 a few per cent off changes it little, and the sums stay valid when
the model's T changes (the fit at the new T needs no new data).  delta of a sample is held over
the step after it, as the command is.

Gyro noise (``instrumented=True``).  The gyro's noise n is in the regressor (s F n), so least
squares attenuates J by about (power of s F n) / (power of s F w) (errors in variables), and in
closed loop the command carries -K n too, which correlates the target with the same noise: a yaw
axis, whose doublets accelerate least, read 2.0-2.6 % low on drawn vehicles with 0.016-0.020 rad/s
of gyro noise, and within 0.12 % with the noise set to zero.  With ``instrumented`` the caller
passes, per sample, a rate free of the gyro noise and correlated with the body's (the reference
model's w_m, what the vehicle is asked to follow); it passes through the same F, and the fit is
the instrumental-variable one (Soderstrom and Stoica, System Identification, ch. 8; Ljung sec. 7.6):
z = (s F w_m, F w_m, F[g_m], 1), theta_j = (sum w z phi^T)^-1 sum w z y_j.  The noise is
uncorrelated with z, so it drops out of both sums.  T is still chosen on the least-squares curve
of eqs. 3 and 4 (the least-squares sums are kept beside): the residual of an instrumental fit is
not its criterion, and choosing T by it moved the learnt T of drawn vehicles without ESC telemetry
by 10-70 % (seed 2's vehicle 3, 18 ms motors: 22 -> 25 ms, pitch -0.7 -> -7.3 %).  The parameters
at a T are the instrumental ones; their spread uses their own residual, V_j = sum w (y_j - phi^T
theta_j)^2 = s_j - 2 theta_j^T r_j + theta_j^T R theta_j, with eq. 4's cross term X_k = x_k -
theta_k^T r_k+1 - theta_k+1^T r_k + theta_k^T R theta_k+1, and J's variance s^2 (A^-1 Q A^-T)_00,
A = sum w z phi^T, Q = sum w z z^T.  Where the instrument does not follow the body (below) the fit
is least squares.

Per-sample code is plain floats; ``estimate`` (a few Hz) solves a 4x4 system per axis.
A rejected sample (non-finite rate or torque) leaves the state untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from operator import mul as _mul
from typing import Sequence

from onboard.estimation.motor_lag import _FLAT, LagEstimate, log_grid

__all__ = ["ActuatorLagFromRates", "AxisFit", "RatesLagResult", "filter_coefficients"]

_isfinite = math.isfinite
_RESCALE = 1e150
MIN_INSTRUMENT_R2 = 0.5   # squared correlation of s F w_m with s F w for the instrumented fit


def filter_coefficients(lam: float, h: float):
    """Exact discretisation of F = lam^2/(s+lam)^2 (states x1 = F u, x2 = x1') over a step h:
    (Phi, Gamma0, Gamma1), x(h) = Phi x(0) + Gamma0 u0 + Gamma1 (u1 - u0); Gamma1 = 0 for a ZOH."""
    e = math.exp(-lam * h)
    phi = ((e * (1.0 + lam * h), e * h), (-lam * lam * h * e, e * (1.0 - lam * h)))
    g0 = (1.0 - e * (1.0 + lam * h), lam * lam * h * e)
    i1 = (1.0 - e * (1.0 + lam * h)) / (lam * lam)
    i2 = (2.0 - e * (lam * lam * h * h + 2.0 * lam * h + 2.0)) / lam ** 3
    # Gamma1 = (1/h) int_0^h e^(A s) B (h - s) ds = Gamma0 - (1/h) int_0^h s e^(A s) B ds
    g1 = (g0[0] - lam * lam * i2 / h, g0[1] - lam * lam * (i1 - lam * i2) / h)
    return phi, g0, g1


def _lu(m):
    """LU factors with partial pivoting of a small square matrix (list of rows; copied), or None
    when it is singular."""
    n = len(m)
    a = [list(row) for row in m]
    perm = list(range(n))
    for k in range(n):
        p = max(range(k, n), key=lambda i: abs(a[i][k]))
        if not abs(a[p][k]) > 0.0:
            return None
        if p != k:
            a[k], a[p] = a[p], a[k]
            perm[k], perm[p] = perm[p], perm[k]
        for i in range(k + 1, n):
            f = a[i][k] / a[k][k]
            a[i][k] = f
            for j in range(k + 1, n):
                a[i][j] -= f * a[k][j]
    return a, perm


def _lu_solve(lu, b) -> list[float]:
    """x with M x = b from ``_lu(M)``."""
    a, perm = lu
    n = len(a)
    y = [float(b[perm[i]]) for i in range(n)]
    for i in range(n):
        y[i] -= sum(a[i][j] * y[j] for j in range(i))
    for i in reversed(range(n)):
        y[i] = (y[i] - sum(a[i][j] * y[j] for j in range(i + 1, n))) / a[i][i]
    return y


@dataclass(frozen=True)
class AxisFit:
    """One axis: inertia J, damping D, gyroscopic coefficient c, bias b, and its time constant."""
    inertia: float
    damping: float
    gyro: float
    bias: float
    lag: LagEstimate


@dataclass(frozen=True)
class RatesLagResult:
    axes: tuple[AxisFit, AxisFit, AxisFit]
    vehicle: LagEstimate
    learning_time: float          # seconds of learning, forgotten


class ActuatorLagFromRates:
    """Actuator time constant, inertia, damping and bias per axis from rates and torque commands."""

    def __init__(
        self,
        dt: float = 0.001,
        candidates: Sequence[float] | None = None,
        decimation: int = 4,
        bandwidth: float = 10.0,
        forgetting_time: float = 60.0,
        prior: float = 0.05,
        max_rel_std: float = 0.1,
        max_abs_std: float = 0.002,
        min_time: float = 5.0,
        gyroscopic: bool = True,
        ridge: float = 1e-9,
        corrected: bool = False,
        instrumented: bool = False,
    ):
        if not (_isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        if int(decimation) != decimation or not 3 <= decimation:
            raise ValueError(f"decimation must be an integer >= 3 (one axis per sub-step), got {decimation!r}")
        if not (_isfinite(bandwidth) and 0.0 < bandwidth < 0.25 / (dt * decimation)):
            raise ValueError(f"bandwidth must be in (0, rate / decimation / 4) Hz, got {bandwidth!r}")
        cand = tuple(float(t) for t in (candidates if candidates is not None else log_grid(0.003, 0.2, 10)))
        if len(cand) < 3 or any(not (_isfinite(t) and t > 0.0) for t in cand) or list(cand) != sorted(set(cand)):
            raise ValueError(f"candidates must be >= 3 increasing positive time constants, got {candidates!r}")
        if not (_isfinite(prior) and prior > 0.0):
            raise ValueError(f"prior must be finite and > 0, got {prior!r}")
        self.dt = float(dt)
        self.decimation = int(decimation)
        self.candidates = cand
        self.lam = 2.0 * math.pi * float(bandwidth)
        self.forgetting_time = float(forgetting_time)
        self.prior = float(prior)
        self.max_rel_std = float(max_rel_std)
        self.max_abs_std = float(max_abs_std)
        self.min_time = float(min_time)
        self.gyroscopic = bool(gyroscopic)
        self.ridge = float(ridge)
        self.corrected = bool(corrected)
        self.instrumented = bool(instrumented)
        # numbers buffered per sample: rates, torque, [correction], [instrument]
        self._c_off = 6 if self.corrected else None
        self._z_off = (9 if self.corrected else 6) if self.instrumented else None
        self._stride = 6 + 3 * self.corrected + 3 * self.instrumented
        phi, g0, g1 = filter_coefficients(self.lam, self.dt)
        (self._p11, self._p12), (self._p21, self._p22) = phi
        self._g01, self._g02 = g0
        self._g11, self._g12 = g1
        self._block_coefficients(phi, g0, g1)
        h = self.dt * self.decimation
        self._bank_e = []
        self._bank_b0 = []
        self._bank_b1 = []
        for t in cand:                       # PT1, first-order hold: y+ = e y + b0 u0 + b1 u1
            e = math.exp(-h / t)
            c = 1.0 - (t / h) * (1.0 - e)
            self._bank_e.append(e)
            self._bank_b0.append(1.0 - e - c)
            self._bank_b1.append(c)
        self._beta_step = math.exp(h / self.forgetting_time)   # weight growth per bank update
        self.reset()

    def _block_coefficients(self, phi, g0, g1) -> None:
        """F over a whole block of ``decimation`` samples, exactly: x(k+N) = Phi^N x(k) + sum_m H_m u_m.

        Gyro (first-order hold): x(k+1) = Phi x + (G0 - G1) w_k + G1 w_k+1, so w_k+m (m = 0..N)
        weighs Phi^(N-1-m) (G0 - G1) (m < N) + Phi^(N-m) G1 (m > 0).  Torque (zero-order hold):
        tau_k+m (m = 0..N-1) weighs Phi^(N-1-m) G0.  The same recursion as sample by sample,
        grouped: the filter is as exact as before at a tenth of the Python operations."""
        n = self.decimation
        powers = [((1.0, 0.0), (0.0, 1.0))]                # Phi^0 .. Phi^N
        for _ in range(n):
            (a11, a12), (a21, a22) = powers[-1]
            (p11, p12), (p21, p22) = phi
            powers.append(((a11 * p11 + a12 * p21, a11 * p12 + a12 * p22),
                           (a21 * p11 + a22 * p21, a21 * p12 + a22 * p22)))

        def apply(m, v):
            return (m[0][0] * v[0] + m[0][1] * v[1], m[1][0] * v[0] + m[1][1] * v[1])

        d = (g0[0] - g1[0], g0[1] - g1[1])
        hw1, hw2 = [], []
        for m in range(n + 1):
            c = [0.0, 0.0]
            if m < n:
                x = apply(powers[n - 1 - m], d)
                c[0] += x[0]
                c[1] += x[1]
            if m > 0:
                x = apply(powers[n - m], g1)
                c[0] += x[0]
                c[1] += x[1]
            hw1.append(c[0])
            hw2.append(c[1])
        ht = [apply(powers[n - 1 - m], g0) for m in range(n)]
        self._hw1, self._hw2 = hw1, hw2
        self._ht1, self._ht2 = [x[0] for x in ht], [x[1] for x in ht]
        (self._q11, self._q12), (self._q21, self._q22) = powers[n]

    def reset(self) -> None:
        """Forget everything; time constants back to the prior."""
        g = len(self.candidates)
        self._started = False
        self._w_prev = [0.0, 0.0, 0.0]         # last gyro sample (the FOH's u0)
        self._t_prev = [0.0, 0.0, 0.0]         # last torque command (held over the step)
        self._x1 = [0.0, 0.0, 0.0]             # F w
        self._x2 = [0.0, 0.0, 0.0]             # s F w
        self._u1 = [0.0, 0.0, 0.0]             # F tau
        self._u2 = [0.0, 0.0, 0.0]
        self._bank_u = [0.0, 0.0, 0.0]         # F tau at the previous bank update (per axis)
        self._bank = [[0.0] * g for _ in range(3)]
        self._R = [[0.0] * 10 for _ in range(3)]          # upper triangle of sum w phi phi^T
        self._r = [[[0.0] * g for _ in range(4)] for _ in range(3)]   # [axis][component][candidate]
        self._s = [[0.0] * g for _ in range(3)]
        self._x = [[0.0] * (g - 1) for _ in range(3)]     # sum w y_j y_j+1
        self._w = [1.0, 1.0, 1.0]
        self._sw = [0.0, 0.0, 0.0]
        self._sub = 0                          # samples buffered in the current block
        self._buf = []                         # p, q, r, tx, ty, tz of each buffered sample
        self._pending = 3                      # next axis whose bank step is due (3: none)
        self._block_learn = False
        self.held = [self.prior] * 3
        self.held_vehicle = self.prior
        self._c_prev = [0.0, 0.0, 0.0]         # last square-law correction delta
        self._c1 = [0.0, 0.0, 0.0]             # F delta
        self._c2 = [0.0, 0.0, 0.0]
        self._z_prev = [0.0, 0.0, 0.0]         # last instrument sample (the FOH's u0)
        self._z1 = [0.0, 0.0, 0.0]             # F w_m
        self._z2 = [0.0, 0.0, 0.0]             # s F w_m
        self._A = [[0.0] * 12 for _ in range(3)]          # sum w z phi^T, rows 0-2 (row 3: R's)
        self._Q = [[0.0] * 10 for _ in range(3)]          # upper triangle of sum w z z^T
        self._q = [[[0.0] * g for _ in range(3)] for _ in range(3)]   # sum w z_i y_j (z_3 = 1: r's row 3)

    def restore(self, time_constants: Sequence[float], vehicle: float | None = None) -> None:
        """Start from saved time constants (reported until the data identifies new ones)."""
        for a, t in enumerate(list(time_constants)[:3]):
            if _isfinite(t) and t > 0.0:
                self.held[a] = float(t)
        if vehicle is not None and _isfinite(vehicle) and vehicle > 0.0:
            self.held_vehicle = float(vehicle)

    # ------------------------------------------------------------ per sample
    def update(self, rates: Sequence[float], torque: Sequence[float], learn: bool = True,
               correction: Sequence[float] | None = None, instrument: Sequence[float] | None = None) -> bool:
        """One control step: the gyro rates now [rad/s] and the torque command sent for the next dt
        [N m]; with ``corrected``, also the square-law correction delta [N m]; with ``instrumented``,
        the noise-free rate the vehicle is asked to follow [rad/s] (module docstring)."""
        p, q, r = rates[0], rates[1], rates[2]
        tx, ty, tz = torque[0], torque[1], torque[2]
        if (p - p) + (q - q) + (r - r) + (tx - tx) + (ty - ty) + (tz - tz) != 0.0:
            return False    # x - x is NaN for a NaN or an infinity: one test for all six
        if self.corrected:
            if correction is None:
                raise ValueError("this estimator is corrected for the square law: pass the correction")
            mx, my, mz = correction[0], correction[1], correction[2]
            if (mx - mx) + (my - my) + (mz - mz) != 0.0:
                return False
        if self.instrumented:
            if instrument is None:
                raise ValueError("this estimator is instrumented: pass the instrument")
            zx, zy, zz = instrument[0], instrument[1], instrument[2]
            if (zx - zx) + (zy - zy) + (zz - zz) != 0.0:
                return False
        if not self._started:                  # start at rest on the first sample: no transient
            self._started = True
            self._x1 = [p, q, r]
            self._u1 = [tx, ty, tz]
            if self.corrected:
                self._c1 = [mx, my, mz]
                self._c_prev = [mx, my, mz]
            self._bank_u = [tx, ty, tz]
            self._bank = [[tx] * len(self.candidates), [ty] * len(self.candidates), [tz] * len(self.candidates)]
            self._w_prev = [p, q, r]
            self._t_prev = [tx, ty, tz]
            if self.instrumented:
                self._z1 = [zx, zy, zz]
                self._z_prev = [zx, zy, zz]
            return True
        a = self._pending
        if a < 3:                              # one axis's bank per sample after a block (round robin)
            self._pending = a + 1
            self._bank_step(a, self._block_learn)
        buf = self._buf
        buf += (p, q, r, tx, ty, tz)
        if self.corrected:
            buf += (mx, my, mz)
        if self.instrumented:
            buf += (zx, zy, zz)
        self._sub += 1
        if self._sub == self.decimation:
            self._filter_block(buf)
            self._sub = 0
            self._buf = []
            self._block_learn = learn
            self._pending = 0
        return True

    def _filter_block(self, buf) -> None:
        """Both F over the block's samples (eq. 2), exactly (``_block_coefficients``)."""
        hw1, hw2, ht1, ht2 = self._hw1, self._hw2, self._ht1, self._ht2
        q11, q12, q21, q22 = self._q11, self._q12, self._q21, self._q22
        x1, x2, u1, u2 = self._x1, self._x2, self._u1, self._u2
        wp, tp = self._w_prev, self._t_prev
        st = self._stride
        for a in range(3):
            ws = [wp[a]] + buf[a::st]
            ts = buf[3 + a::st]
            wp[a] = ws[-1]
            tp_next = ts[-1]
            ts = [tp[a]] + ts[:-1]
            tp[a] = tp_next
            a1, a2 = x1[a], x2[a]
            x1[a] = q11 * a1 + q12 * a2 + sum(map(_mul, hw1, ws))
            x2[a] = q21 * a1 + q22 * a2 + sum(map(_mul, hw2, ws))
            b1, b2 = u1[a], u2[a]
            u1[a] = q11 * b1 + q12 * b2 + sum(map(_mul, ht1, ts))
            u2[a] = q21 * b1 + q22 * b2 + sum(map(_mul, ht2, ts))
            if self._c_off is not None:        # the correction, held as the command is
                ms = buf[self._c_off + a::st]
                mp = self._c_prev
                ms, mp[a] = [mp[a]] + ms[:-1], ms[-1]
                c1, c2 = self._c1, self._c2
                b1, b2 = c1[a], c2[a]
                c1[a] = q11 * b1 + q12 * b2 + sum(map(_mul, ht1, ms))
                c2[a] = q21 * b1 + q22 * b2 + sum(map(_mul, ht2, ms))
            if self._z_off is not None:        # the instrument, a sampled rate as the gyro is
                zp = self._z_prev
                zs = [zp[a]] + buf[self._z_off + a::st]
                zp[a] = zs[-1]
                z1, z2 = self._z1, self._z2
                b1, b2 = z1[a], z2[a]
                z1[a] = q11 * b1 + q12 * b2 + sum(map(_mul, hw1, zs))
                z2[a] = q21 * b1 + q22 * b2 + sum(map(_mul, hw2, zs))

    def _bank_step(self, a: int, learn: bool) -> None:
        """Axis a's candidate PT1 (first-order hold on F tau) and, when learning, the sums of eq. 3."""
        x1 = self._x1
        u = self._u1[a]
        u0 = self._bank_u[a]
        self._bank_u[a] = u
        self._bank[a] = bank = [e * y + b0 * u0 + b1 * u for y, e, b0, b1 in
                                zip(self._bank[a], self._bank_e, self._bank_b0, self._bank_b1)]
        if not learn:
            return
        if self.corrected:
            d = self._c1[a]
            bank = [y + d for y in bank]       # the targets: G_Tj F tau + F delta
        w = self._w[a] * self._beta_step
        if w > _RESCALE:
            self._rescale(a, w)
            w = 1.0
        self._w[a] = w
        self._sw[a] += w
        f0 = self._x2[a]
        f1 = x1[a]
        if self.gyroscopic:
            f2 = x1[1] * x1[2] if a == 0 else (x1[2] * x1[0] if a == 1 else x1[0] * x1[1])
        else:
            f2 = 0.0
        R = self._R[a]
        wf0, wf1, wf2 = w * f0, w * f1, w * f2
        R[0] += wf0 * f0
        R[1] += wf0 * f1
        R[2] += wf0 * f2
        R[3] += wf0
        R[4] += wf1 * f1
        R[5] += wf1 * f2
        R[6] += wf1
        R[7] += wf2 * f2
        R[8] += wf2
        R[9] += w
        r0, r1, r2, r3 = self._r[a]
        self._r[a] = [[x + wf0 * y for x, y in zip(r0, bank)], [x + wf1 * y for x, y in zip(r1, bank)],
                      [x + wf2 * y for x, y in zip(r2, bank)], [x + w * y for x, y in zip(r3, bank)]]
        self._s[a] = [x + w * y * y for x, y in zip(self._s[a], bank)]
        self._x[a] = [x + w * y0 * y1 for x, y0, y1 in zip(self._x[a], bank, bank[1:])]
        if self.instrumented:
            z1 = self._z1
            z0 = self._z2[a]
            zb = z1[a]
            if self.gyroscopic:
                zg = z1[1] * z1[2] if a == 0 else (z1[2] * z1[0] if a == 1 else z1[0] * z1[1])
            else:
                zg = 0.0
            wz0, wz1, wz2 = w * z0, w * zb, w * zg
            A = self._A[a]
            A[0] += wz0 * f0
            A[1] += wz0 * f1
            A[2] += wz0 * f2
            A[3] += wz0
            A[4] += wz1 * f0
            A[5] += wz1 * f1
            A[6] += wz1 * f2
            A[7] += wz1
            A[8] += wz2 * f0
            A[9] += wz2 * f1
            A[10] += wz2 * f2
            A[11] += wz2
            Q = self._Q[a]
            Q[0] += wz0 * z0
            Q[1] += wz0 * zb
            Q[2] += wz0 * zg
            Q[3] += wz0
            Q[4] += wz1 * zb
            Q[5] += wz1 * zg
            Q[6] += wz1
            Q[7] += wz2 * zg
            Q[8] += wz2
            Q[9] += w
            q0, q1, q2 = self._q[a][0], self._q[a][1], self._q[a][2]
            self._q[a] = [[x + wz0 * y for x, y in zip(q0, bank)], [x + wz1 * y for x, y in zip(q1, bank)],
                          [x + wz2 * y for x, y in zip(q2, bank)]]

    def _rescale(self, a: int, w: float) -> None:
        f = 1.0 / w
        self._sw[a] *= f
        R = self._R[a]
        for i in range(10):
            R[i] *= f
        self._r[a] = [[x * f for x in row] for row in self._r[a]]
        self._s[a] = [x * f for x in self._s[a]]
        self._x[a] = [x * f for x in self._x[a]]
        if self.instrumented:
            A, Q = self._A[a], self._Q[a]
            for i in range(12):
                A[i] *= f
            for i in range(10):
                Q[i] *= f
            self._q[a] = [[x * f for x in row] for row in self._q[a]]

    # --------------------------------------------------------------- results
    def _cholesky(self, R):
        """Lower Cholesky factor of the ridge-regularised 4x4 information matrix (upper triangle
        R), or None when it is not positive definite."""
        M = [[R[0], R[1], R[2], R[3]],
             [R[1], R[4], R[5], R[6]],
             [R[2], R[5], R[7], R[8]],
             [R[3], R[6], R[8], R[9]]]
        scale = max(M[i][i] for i in range(4))
        if not scale > 0.0:
            return None
        for i in range(4):
            M[i][i] += self.ridge * scale + 1e-300
        L = [[0.0] * 4 for _ in range(4)]
        for i in range(4):
            for k in range(i + 1):
                s = M[i][k] - sum(L[i][m] * L[k][m] for m in range(k))
                if i == k:
                    if not s > 0.0:
                        return None
                    L[i][i] = math.sqrt(s)
                else:
                    L[i][k] = s / L[k][k]
        return L

    @staticmethod
    def _solve_with(L, rj) -> list[float]:
        """theta = R^-1 r through the Cholesky factor L (forward, then back substitution)."""
        zv = [0.0] * 4
        for i in range(4):
            zv[i] = (rj[i] - sum(L[i][m] * zv[m] for m in range(i))) / L[i][i]
        th = [0.0] * 4
        for i in reversed(range(4)):
            th[i] = (zv[i] - sum(L[m][i] * th[m] for m in range(i + 1, 4))) / L[i][i]
        return th

    @staticmethod
    def _rinv00_of(L) -> float:
        """(R^-1)_00, J's share of the parameter covariance: |L^-1 e_0|^2."""
        zv = [0.0] * 4
        for i in range(4):
            zv[i] = ((1.0 if i == 0 else 0.0) - sum(L[i][m] * zv[m] for m in range(i))) / L[i][i]
        return sum(z * z for z in zv)

    def axis_solution(self, a: int):
        """(seconds of learning, ``_solve_axis(a)`` or None): None while the axis has 10 samples
        or fewer, or its information matrix is not positive definite."""
        n_raw = self._sw[a] / self._w[a]
        return n_raw * (self.dt * self.decimation), (self._solve_axis(a) if n_raw > 10 else None)

    def _solve_axis(self, a: int):
        """theta_j and V_j for every candidate (4x4 Cholesky of the ridge-regularised R)."""
        L = self._cholesky(self._R[a])
        if L is None:
            return None
        thetas, vs = [], []
        r_by_candidate = list(zip(*self._r[a]))
        for rj, sj in zip(r_by_candidate, self._s[a]):
            th = self._solve_with(L, rj)
            thetas.append(th)
            vs.append(sj - sum(x * y for x, y in zip(rj, th)))
        # V between candidates k and k+1 (eq. 4): the cross term s_k,k+1 - r_k^T theta_k+1
        cross = [sx - sum(x * y for x, y in zip(r_by_candidate[k], thetas[k + 1]))
                 for k, sx in enumerate(self._x[a])]
        self._rinv00 = self._rinv00_of(L)
        self._fit_residual = (vs, cross)
        if self.instrumented:
            iv = self._solve_instrumented(a, r_by_candidate)
            if iv is not None:       # T is still chosen on the least-squares curve (module docstring)
                self._fit_residual = (iv[1], iv[2])
                return iv[0], vs, cross
        return thetas, vs, cross

    def _solve_instrumented(self, a: int, r_by_candidate):
        """theta_j, V_j and the cross terms of the instrumental-variable fit (module docstring), or
        None when the instrument does not follow the body's acceleration (then the least-squares
        fit stands): the squared correlation of s F w_m with s F w below MIN_INSTRUMENT_R2, as
        when the law that computes w_m is not running, or A singular."""
        R = self._R[a]
        Q = self._Q[a]
        A = self._A[a]
        if not (R[0] > 0.0 and Q[0] > 0.0 and A[0] * A[0] >= MIN_INSTRUMENT_R2 * Q[0] * R[0]):
            return None
        Rm = ((R[0], R[1], R[2], R[3]), (R[1], R[4], R[5], R[6]), (R[2], R[5], R[7], R[8]), (R[3], R[6], R[8], R[9]))
        Am = [list(A[0:4]), list(A[4:8]), list(A[8:12]), [R[3], R[6], R[8], R[9]]]   # z_3 = 1: sum w phi
        scale = max(abs(Am[i][i]) for i in range(4))
        for i in range(4):      # the least-squares fit's ridge (a regressor the flight never moved)
            Am[i][i] += self.ridge * scale + 1e-300
        lu = _lu(Am)
        if lu is None:
            return None
        q = self._q[a]
        qs = list(zip(q[0], q[1], q[2], self._r[a][3]))
        thetas, vs = [], []
        for rj, qj, sj in zip(r_by_candidate, qs, self._s[a]):
            th = _lu_solve(lu, qj)
            rth = [sum(m * t for m, t in zip(row, th)) for row in Rm]
            thetas.append(th)
            vs.append(sj - 2.0 * sum(x * y for x, y in zip(rj, th)) + sum(x * y for x, y in zip(th, rth)))
        cross = []
        for k, sx in enumerate(self._x[a]):
            t0, t1 = thetas[k], thetas[k + 1]
            rt1 = [sum(m * t for m, t in zip(row, t1)) for row in Rm]
            cross.append(sx - sum(x * y for x, y in zip(t0, r_by_candidate[k + 1]))
                         - sum(x * y for x, y in zip(t1, r_by_candidate[k])) + sum(x * y for x, y in zip(t0, rt1)))
        # J's variance factor (A^-1 Q A^-T)_00 = g^T Q g, A^T g = e_0
        g = _lu_solve(_lu([[Am[j][i] for j in range(4)] for i in range(4)]), (1.0, 0.0, 0.0, 0.0))
        Qm = ((Q[0], Q[1], Q[2], Q[3]), (Q[1], Q[4], Q[5], Q[6]), (Q[2], Q[5], Q[7], Q[8]), (Q[3], Q[6], Q[8], Q[9]))
        self._rinv00 = sum(g[i] * Qm[i][j] * g[j] for i in range(4) for j in range(4))
        return thetas, vs, cross

    def _refine(self, vs, cross):
        """(j, T, V, dT/df, V''(f), f, k): the best mixture (eq. 4) beside the best candidate j."""
        j = min(range(len(vs)), key=vs.__getitem__)
        best = (j, self.candidates[j], vs[j], 0.0, 0.0, 0.0, j)
        for k in (j - 1, j):
            if k < 0 or k + 1 >= len(vs):
                continue
            a, c, x = vs[k], vs[k + 1], cross[k]
            curv = 2.0 * (a + c - 2.0 * x)
            if not curv > 0.0:
                continue
            f = (a - x) / (a + c - 2.0 * x)
            f = 0.0 if f < 0.0 else 1.0 if f > 1.0 else f
            v = (1.0 - f) ** 2 * a + f * f * c + 2.0 * f * (1.0 - f) * x
            if v <= best[2]:
                t0, t1 = self.candidates[k], self.candidates[k + 1]
                best = (j, (1.0 - f) * t0 + f * t1, v, t1 - t0, curv, f, k)
        return best

    def _judge(self, vs, ref, var_scale, seconds, held, positive):
        j, t_fit, vmin, slope, curv, _, _ = ref
        if seconds < self.min_time:
            return LagEstimate(held, math.inf, False, f"too little learning ({seconds:.1f} s of {self.min_time:.1f} s)", t_fit)
        if not positive:
            return LagEstimate(held, math.inf, False, "fit gives no positive inertia: no excitation on this axis", t_fit)
        if not (max(vs) - vmin) > _FLAT * var_scale:
            return LagEstimate(held, math.inf, False, "data does not determine T (flat prediction-error curve)", t_fit)
        if j == 0:
            return LagEstimate(held, math.inf, False, f"T at or below the smallest candidate {self.candidates[0]:.4g} s", t_fit)
        if j == len(self.candidates) - 1:
            return LagEstimate(held, math.inf, False, f"T at or above the largest candidate {self.candidates[-1]:.4g} s", t_fit)
        rel = slope * math.sqrt(2.0 * var_scale / curv) / t_fit if curv > 0.0 else math.inf
        if not (rel <= self.max_rel_std or rel * t_fit <= self.max_abs_std):
            return LagEstimate(held, rel, False, f"data does not determine T (rel. std {rel:.2f}): too little excitation", t_fit)
        return LagEstimate(t_fit, rel, True, "", t_fit)

    def fit_at(self, time_constant: float) -> list:
        """Per axis, the model with the lag fixed at ``time_constant`` (s; the mixture of the two
        candidates around it, eq. 4, clamped to the grid): ``(AxisFit, rel_std_J, seconds)``, or
        None for an axis without data.  rel_std_J: J's standard deviation over J, from
        V / N_eff (R^-1)_00 (the residual variance with the correlated samples counted as N_eff,
        as in ``estimate``).  For the rate law, whose actuator model has this T (allocates; call
        at a few Hz)."""
        cand = self.candidates
        t = min(max(float(time_constant), cand[0]), cand[-1]) if _isfinite(time_constant) else self.prior
        k = 0
        while k + 2 < len(cand) and cand[k + 1] <= t:
            k += 1
        f = (t - cand[k]) / (cand[k + 1] - cand[k])
        f = 0.0 if f < 0.0 else 1.0 if f > 1.0 else f
        out = []
        for a in range(3):
            seconds, sol = self.axis_solution(a)
            if sol is None:
                out.append(None)
                continue
            thetas = sol[0]
            vs, cross = self._fit_residual        # the residual of the fit the thetas are
            th = [(1.0 - f) * x0 + f * x1 for x0, x1 in zip(thetas[k], thetas[k + 1])]
            v = (1.0 - f) ** 2 * vs[k] + f * f * vs[k + 1] + 2.0 * f * (1.0 - f) * cross[k]
            n_eff = max(1.0, seconds * self.lam / 4.0)
            var_j = max(v, 0.0) / n_eff * self._rinv00
            rel = math.sqrt(var_j) / abs(th[0]) if th[0] != 0.0 else math.inf
            lag = LagEstimate(t, math.nan, False, "fixed", t)
            out.append((AxisFit(th[0], th[1], th[2], th[3], lag), rel, seconds))
        return out

    def estimate(self) -> RatesLagResult:
        """Per-axis J, D, c, b and T; the vehicle's T from all axes (allocates; call at a few Hz)."""
        axes = []
        pooled_v = pooled_x = None
        nax = 0
        seconds_all = 0.0
        for a in range(3):
            seconds, sol = self.axis_solution(a)
            seconds_all = max(seconds_all, seconds)
            if sol is None:
                lag = LagEstimate(self.held[a], math.inf, False, "no data on this axis", math.nan)
                axes.append(AxisFit(math.nan, math.nan, math.nan, math.nan, lag))
                continue
            thetas, vs, cross = sol
            n_eff = max(1.0, seconds * self.lam / 4.0)
            var_scale = max(min(vs), 0.0) / n_eff       # s^2 N_raw / N_eff
            ref = self._refine(vs, cross)
            f, k = ref[5], ref[6]
            th = [(1.0 - f) * x0 + f * x1 for x0, x1 in zip(thetas[k], thetas[min(k + 1, len(vs) - 1)])]
            lag = self._judge(vs, ref, var_scale, seconds, self.held[a], th[0] > 0.0)
            if lag.identified:
                self.held[a] = lag.time_constant
                if var_scale > 0.0:
                    pv = [v / var_scale for v in vs]
                    px = [x / var_scale for x in cross]
                    pooled_v = pv if pooled_v is None else [p + q for p, q in zip(pooled_v, pv)]
                    pooled_x = px if pooled_x is None else [p + q for p, q in zip(pooled_x, px)]
                    nax += 1
            axes.append(AxisFit(th[0], th[1], th[2], th[3], lag))
        if pooled_v is None:
            veh = LagEstimate(self.held_vehicle, math.inf, False, "no axis identified", math.nan)
        else:
            # axes' errors treated as fully correlated (as motor_lag does for motors)
            veh = self._judge(pooled_v, self._refine(pooled_v, pooled_x), float(nax), seconds_all, self.held_vehicle, True)
        if veh.identified:
            self.held_vehicle = veh.time_constant
        return RatesLagResult((axes[0], axes[1], axes[2]), veh, seconds_all)
