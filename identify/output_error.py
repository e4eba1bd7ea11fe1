"""The lag of a logged command chosen by the output error: the same angular acceleration predicted
by every candidate, instead of each candidate's own filtered command.

``ActuatorLagFromRates`` (onboard/estimation/actuator_lag_from_rates.py) picks the time constant
T where its equation error

    V_j = sum (y_j - phi theta_j)^2,      y_j = G_Tj F tau,  phi = (s F w, F w, 1)        (eq. 3)

is smallest. The target y_j changes with T: a longer lag smooths it, so any part of the command
the body never answered shrinks with T and V_j falls with it. Onboard the command is the one the
motors got, sample for sample, and that part is small. A log holds a snapshot of the command
every log period while the autopilot changed it at its loop rate (1 kHz here): what the rate
loop answered to the gyro's noise above the log's Nyquist rate folds into the logged command as
broadband noise the rotors filtered away. Measured on a drawn 1 kg quad (250 Hz log of a
1 kHz loop, motor T 50 ms): V_j is smallest at the grid's 0.2 s edge, J comes out 59 % low and
the held-out R^2 0.71; the snapshot noise is 60 % of the raw command's variance.

The criterion here compares what the candidates predict about one fixed quantity, the measured
filtered acceleration s F w, regressed on (y_j, F w, 1):

    W_j = min_beta sum (s F w - beta_0 y_j - beta_1 F w - beta_2)^2                          (5)

Noise in the command is then an error in a regressor, which attenuates beta_0 alike for all
candidates and cannot favour the smooth ones. Between candidates k and k+1 the mixture
y(f) = (1 - f) y_k + f y_k+1 of eq. 4 keeps every sum of eq. 5 quadratic (sum y^2) or linear
(sum y phi) in f, from the estimator's own sums (sum y_k y_k+1 included), so W(f) is exact for
any f and minimised on a fine grid of f. On the same quad W picks 49 ms, J within 2 % and
R^2 0.94.

The parameters reported stay the estimator's equation-error fit at that T (its theta_j, mixed
with the same f): a command noise in the target of eq. 3 does not bias them, while in eq. 5 it
attenuates 1 / J (+3.6 % on J on that quad, against -1.9 % from eq. 3). The identification
test is the estimator's own (``_judge``: learning time, J > 0, flat curve, grid edges, rel. std
from the curvature), applied to W instead of V.

This reads the estimator's accumulated sums (``_R``, ``_r``, ``_s``, ``_x``, ``_sw``, ``_w``): it is
a thin adapter over that class and changes with it. No I/O, no clock.
"""

from __future__ import annotations

import math

import numpy as np

from onboard.estimation.actuator_lag_from_rates import ActuatorLagFromRates, AxisFit
from onboard.estimation.motor_lag import LagEstimate

__all__ = ["instrumental_curve", "output_error_curve", "output_error_fit"]

STEPS = 64               # grid of the mixture fraction f between two candidates


def _normal(a: ActuatorLagFromRates, axis: int, gyroscopic: bool):
    """The sums of eq. 5 that do not depend on the candidate: sum phi'phi' and sum phi' s F w with
    phi' = (F w, [F g], 1), and sum (s F w)^2."""
    R = a._R[axis]
    # R's upper triangle: 0 f0f0, 1 f0f1, 2 f0f2, 3 f0, 4 f1f1, 5 f1f2, 6 f1, 7 f2f2, 8 f2, 9 w
    if gyroscopic:
        m = np.array([[R[4], R[5], R[6]], [R[5], R[7], R[8]], [R[6], R[8], R[9]]])
        rhs = np.array([R[1], R[2], R[3]])
        comps = (1, 2, 3)
    else:
        m = np.array([[R[4], R[6]], [R[6], R[9]]])
        rhs = np.array([R[1], R[3]])
        comps = (1, 3)
    return m, rhs, R[0], comps


def _curve(s_yy: np.ndarray, r_y: np.ndarray, r_y0: np.ndarray, m: np.ndarray, rhs: np.ndarray,
           total: float) -> np.ndarray:
    """W for a batch of targets: s_yy (K,) sum y^2, r_y (K, p) sum y phi', r_y0 (K,) sum y s F w."""
    k, p = r_y.shape
    a = np.empty((k, p + 1, p + 1))
    a[:, 0, 0] = s_yy
    a[:, 0, 1:] = r_y
    a[:, 1:, 0] = r_y
    a[:, 1:, 1:] = m
    b = np.empty((k, p + 1))
    b[:, 0] = r_y0
    b[:, 1:] = rhs
    scale = np.maximum(np.abs(np.diagonal(a, axis1=1, axis2=2)).max(axis=1), 1e-300)
    a = a + (1e-12 * scale)[:, None, None] * np.eye(p + 1)
    try:
        beta = np.linalg.solve(a, b[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        return np.full(k, np.inf)
    return total - np.einsum("ij,ij->i", beta, b)


def output_error_curve(a: ActuatorLagFromRates, axis: int, gyroscopic: bool = False):
    """(W_j per candidate, (f grid, W(f) per interval k)) of eq. 5 from the estimator's sums."""
    m, rhs, total, comps = _normal(a, axis, gyroscopic)
    r = np.array(a._r[axis])                 # (4, G): sum phi_i y_j
    s = np.array(a._s[axis])                 # (G,)
    x = np.array(a._x[axis])                 # (G - 1,)
    r_y = r[list(comps)].T                   # (G, p)
    w_j = _curve(s, r_y, r[0], m, rhs, total)
    f = np.linspace(0.0, 1.0, STEPS + 1)
    g = len(s)
    # mixtures of k, k+1: sum y(f)^2 and sum y(f) phi for every k and f
    f0, f1 = (1.0 - f)[None, :], f[None, :]
    s_mix = f0 ** 2 * s[:-1, None] + f1 ** 2 * s[1:, None] + 2.0 * f0 * f1 * x[:, None]     # (G-1, F)
    ry_mix = f0[:, :, None] * r_y[:-1, None, :] + f1[:, :, None] * r_y[1:, None, :]          # (G-1, F, p)
    r0_mix = f0 * r[0][:-1, None] + f1 * r[0][1:, None]
    w_mix = _curve(s_mix.ravel(), ry_mix.reshape(-1, r_y.shape[1]), r0_mix.ravel(), m, rhs, total)
    return w_j, (f, w_mix.reshape(g - 1, len(f)))


def _best(w_j: np.ndarray, f: np.ndarray, w_mix: np.ndarray, candidates):
    """(j, T, W_min, dT/df, W''(f), f, k): the estimator's ``_refine`` tuple for eq. 5."""
    j = int(np.argmin(w_j))
    best = (j, candidates[j], float(w_j[j]), 0.0, 0.0, 0.0, j)
    h = f[1] - f[0]
    for k in (j - 1, j):
        if k < 0 or k + 1 >= len(w_j):
            continue
        row = w_mix[k]
        i = int(np.argmin(row))
        if not row[i] <= best[2]:
            continue
        # W'' in f from the neighbours (across into the next interval at an end)
        left = row[i - 1] if i > 0 else (w_mix[k - 1][-2] if k > 0 else math.nan)
        right = row[i + 1] if i < len(row) - 1 else (w_mix[k + 1][1] if k + 2 < len(w_j) else math.nan)
        curv = (left - 2.0 * row[i] + right) / (h * h) if math.isfinite(left) and math.isfinite(right) else 0.0
        t0, t1 = candidates[k], candidates[k + 1]
        fi = float(f[i])
        best = (j, (1.0 - fi) * t0 + fi * t1, float(row[i]), t1 - t0, float(curv), fi, k)
    return best


def _regress_batch(qs: np.ndarray, qy: np.ndarray, qw: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Residual sums of qs regressed on (y_b, qw, q1) for each column y_b of qy (K, B), all given as
    coordinates in one orthonormal basis (sums of products are dot products of coordinates)."""
    b = qy.shape[1]
    a = np.empty((b, 3, 3))
    a[:, 0, 0] = np.einsum("kb,kb->b", qy, qy)
    a[:, 0, 1] = a[:, 1, 0] = qw @ qy
    a[:, 0, 2] = a[:, 2, 0] = q1 @ qy
    a[:, 1, 1] = qw @ qw
    a[:, 1, 2] = a[:, 2, 1] = qw @ q1
    a[:, 2, 2] = q1 @ q1
    rhs = np.empty((b, 3))
    rhs[:, 0] = qs @ qy
    rhs[:, 1] = qs @ qw
    rhs[:, 2] = qs @ q1
    scale = np.maximum(np.abs(np.diagonal(a, axis1=1, axis2=2)).max(axis=1), 1e-300)
    a = a + (1e-12 * scale)[:, None, None] * np.eye(3)
    beta = np.linalg.solve(a, rhs[:, :, None])[:, :, 0]
    return float(qs @ qs) - np.einsum("bi,bi->b", beta, rhs)


def instrumental_curve(sfw: np.ndarray, fw: np.ndarray, targets: np.ndarray, instruments: np.ndarray,
                       steps: int = STEPS):
    """Eq. 5 with every signal projected on the instruments (two-stage least squares): the same
    output error, with what the instruments do not explain taken out of both sides.

    sfw, fw (M,): s F w and F w; targets (M, G): y_j per candidate; instruments (M, K): signals
    that move with the manoeuvre and not with the sensor noise (the rate setpoint, filtered and
    lagged; a constant is added). Why: the rate loop answers the gyro sample it is given, so the
    noise of a logged command moves with the noise of the logged gyro; in eq. 5 that feedback
    reads as a command the body answered at once, and the lag comes out short (a drawn hexa's
    84 ms motors at 50 Hz: 40 ms). Projected, the noise is gone from both sides.

    Returns (W_j (G,), (f grid, W(f) per interval), the instruments' R^2 on s F w)."""
    m = len(sfw)
    z = np.column_stack([instruments, np.ones(m)])
    norms = np.sqrt(np.sum(z * z, axis=0))
    norms[norms <= 0.0] = 1.0
    q, _r = np.linalg.qr(z / norms)
    qs, qw, q1 = q.T @ sfw, q.T @ fw, q.T @ np.ones(m)
    qy = q.T @ targets
    centred = float(np.sum((sfw - sfw.mean()) ** 2))
    explained = float(qs @ qs) - float(qs @ q1) ** 2 / max(float(q1 @ q1), 1e-300)
    strength = explained / centred if centred > 0.0 else 0.0
    w_j = _regress_batch(qs, qy, qw, q1)
    f = np.linspace(0.0, 1.0, steps + 1)
    g = qy.shape[1]
    mix = (qy[:, :-1, None] * (1.0 - f)[None, None, :] + qy[:, 1:, None] * f[None, None, :])   # (K, G-1, F)
    w_mix = _regress_batch(qs, mix.reshape(qy.shape[0], -1), qw, q1).reshape(g - 1, len(f))
    return w_j, (f, w_mix), strength


def output_error_fit(a: ActuatorLagFromRates, gyroscopic: bool = False,
                     curves=None) -> tuple[AxisFit, AxisFit, AxisFit]:
    """Per axis J, D, c, b and T as ``a.estimate()`` gives them, T chosen by eq. 5 (module docstring);
    ``curves[axis]`` (W_j, (f, W(f))), where given, replaces eq. 5 from the estimator's sums (the
    instrumented curve of ``instrumental_curve``)."""
    cand = a.candidates
    out = []
    for axis in range(3):
        seconds, sol = a.axis_solution(axis)
        if sol is None:
            out.append(AxisFit(math.nan, math.nan, math.nan, math.nan,
                               LagEstimate(a.held[axis], math.inf, False, "no data on this axis", math.nan)))
            continue
        thetas, _vs, _cross = sol
        curve = curves[axis] if curves is not None else None
        w_j, (f, w_mix) = curve if curve is not None else output_error_curve(a, axis, gyroscopic)
        ref = _best(w_j, f, w_mix, cand)
        fr, k = ref[5], ref[6]
        th = [(1.0 - fr) * x0 + fr * x1 for x0, x1 in zip(thetas[k], thetas[min(k + 1, len(cand) - 1)])]
        n_eff = max(1.0, seconds * a.lam / 4.0)
        var_scale = max(float(np.min(w_j)), 0.0) / n_eff
        lag = a._judge(w_j.tolist(), ref, var_scale, seconds, a.held[axis], th[0] > 0.0)
        out.append(AxisFit(th[0], th[1], th[2], th[3], lag))
    return out[0], out[1], out[2]
