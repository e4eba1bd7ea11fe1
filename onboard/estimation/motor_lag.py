"""Each motor's time constant T_i (and gain K_i) from commanded and ESC-measured speeds (thesis
sec. 3.4, fig. 3.3-3.4: n_i(s) = K_i / (1 + T_i s) n_cmd,i(s), T = 0.05 s, K = 0.9 measured).

Why a bank of candidates and not a recursive ARX fit.  The commands are known at every control
step (1 kHz or 250 Hz) but the speeds arrive at 10-250 Hz, late by a few ms, quantised and noisy.
An ARX fit n(k+1) = a n(k) + b n_cmd(k) needs the measured speed at the control rate (equation
error with a noisy n(k) on the right biases a, hence T, towards 0); an output-error fit at the
ESC rate is nonlinear in T.  The output-error problem in one scalar T is solved here by brute
force on a grid, which also shows how well the data determines T (the curve's curvature) and
never diverges (Ljung, System Identification, 2nd ed., sec. 7.3 and 10.1: output-error
prediction-error methods; a grid search over the nonlinear parameter with the linear one, K,
profiled out by least squares is the "separable least squares" of Golub and Pereyra, 1973).

Model.  Per motor i and candidate T_j the unit-gain PT1 is driven by the commands with the exact
zero-order-hold discretisation (as ``onboard.control.motor_gain``):

    m_ij(k+1) = m_ij(k) + alpha_j (n_cmd,i(k) - m_ij(k)),   alpha_j = 1 - exp(-dt / T_j)    (1)

Dead time.  The ESC sample n_meas,i = K_i m_i(t - d) + noise may describe the speed d seconds
ago (ESC processing, telemetry transport).  For each candidate delay d_l (whole control steps)
the delayed model is recovered from the current one by running (1) backwards over the last
commands, m(k-1) = (m(k) - alpha c(k-1)) / (1 - alpha), so the bank itself is advanced only once
per control step.  With ``delays=(0,)`` (default, cheapest) a dead time is absorbed into T:
e^(-d s) / (1 + T s) ~ 1 / (1 + (T + d) s) to first order, so T_hat ~ T + d (measured in the
tests: +2.6 ms for a 3 ms delay at T = 30 ms).  Note that the ESC cannot tell a transport delay
(not seen by the vehicle) from an actuation delay (seen by the rate loop); see docs/motor_lag.md.

Fit (separable least squares with exponential forgetting, time constant ``forgetting_time``).
At each ESC sample, for every cell (j, l), with weights w_k that grow as exp(t_k / tau_f)
(rescaled before they overflow; the sums are then exponentially forgotten in time):

    S_nn,i  += w n^2,   S_nm,ijl += w n m,   S_mm,ijl += w m^2,   S_w += w              (2)
    K_ijl = S_nm / S_mm,   V_ijl = S_nn - S_nm^2 / S_mm   (the residual with K profiled out)

A sample teaches a motor only while its measured speed is above ``min_fraction`` of max_speed.

Estimate (``estimate``, at a low rate: O(motors x candidates x delays)).  The delay: the cell
minimising the pooled curve sum_i V_i / s_i^2 (s_i^2 = min V_i / N_eff, the noise variance;
N_eff = S_w / w the forgotten sample count).  Per motor, at that delay, the minimum over j of
V_ij refined by a parabola through its neighbours in z = sqrt(T) (measured on the 10-candidate
grid, ratio 1.6: the vertex is within 1 % of T in sqrt(T), 5 % low in ln T, 5 % high in T: the
curve is most nearly parabolic in sqrt(T)); its curvature gives the standard deviation of z
(Gauss-Newton: var(z) = 2 s^2 / V''(z)), and rel_std(T) = 2 std(z) / z.  ``identified`` needs: enough samples, a curve that rises by more than 9 s^2 somewhere (3 sigma;
else it is flat: no information), the minimum inside the grid (else T is outside the
candidates: reported at the edge, never as identified), and rel_std <= ``max_rel_std``.
When not identified the reported T is the last identified value (initially ``prior``), so an
uninformative stretch (hover, a 10 Hz ESC that cannot see a 5 ms lag) leaves it where it was
instead of letting it drift.  The vehicle-level T is the same minimisation on the pooled curve
(all motors share one T; its variance is taken len(motors) times the pooled one, as if the
motors' errors were fully correlated: at a low ESC rate the common small-sample bias is what
dominates, and it does not average out over motors).  Its value, once every motor with samples
is identified, is the plain mean of the motors' own T: the pooled minimum weighs each motor by
the inverse of its noise variance, which the law's single T (standing for every motor alike)
has no reason to do.  ``max_rel_std`` = 0.05: at 20 Hz and
T = 5 ms the curvature says 10 % while the errors reach 30 %, so the local variance is trusted
only well inside the tolerance.

Cost (plain floats): ``predict`` G multiply-adds per motor per control step (+ one history slot
when delays are used), ``update`` G x (2 + 3 x delay cells) per motor per ESC sample; see
docs/motor_lag.md for timings.  A rejected sample (no finite speed, non-finite dt) leaves the
state untouched; a non-finite command invalidates the delay history for that motor.

Call order per control step: ``update(n_meas)`` when an ESC sample arrived at this step, then
``predict(n_cmd, dt)`` with the commands sent for the next dt; ``estimate()`` at a few Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

__all__ = ["MotorLagEstimator", "LagEstimate", "MotorLagResult", "log_grid"]

_isfinite = math.isfinite
_RESCALE = 1e150
_FLAT = 9.0    # a curve whose rise stays below 9 noise variances (3 sigma) carries no information


def log_grid(t_min: float, t_max: float, n: int) -> tuple[float, ...]:
    """n time constants spaced evenly in ln T from t_min to t_max [s]."""
    if not (0.0 < t_min < t_max and n >= 3):
        raise ValueError(f"need 0 < t_min < t_max and n >= 3, got {t_min!r}, {t_max!r}, {n!r}")
    r = math.log(t_max / t_min) / (n - 1)
    return tuple(t_min * math.exp(r * j) for j in range(n))


@dataclass(frozen=True)
class LagEstimate:
    """One time constant: value [s], relative standard deviation, whether identified, and why not."""
    time_constant: float
    rel_std: float
    identified: bool
    reason: str
    best_fit: float = math.nan   # the refined minimum of the curve this time, even if not trusted


@dataclass(frozen=True)
class MotorLagResult:
    motors: tuple[LagEstimate, ...]
    gains: tuple[float, ...]
    vehicle: LagEstimate
    delay: float                 # dead time [s] of the best cell (0 without a delay grid)
    samples: float               # effective (forgotten) number of ESC samples


def parabola_min(u0: float, u1: float, u2: float, v0: float, v1: float, v2: float):
    """Vertex (u, v, v'') of the parabola through three points with u0 < u1 < u2 (any spacing)."""
    d1 = (v1 - v0) / (u1 - u0)
    d2 = (v2 - v1) / (u2 - u1)
    curv = 2.0 * (d2 - d1) / (u2 - u0)          # v''
    if not curv > 0.0:
        return u1, v1, curv
    # v(u) = v1 + slope (u - u1) + curv/2 (u - u1)^2, slope at u1 from the divided differences
    slope = d1 + 0.5 * curv * (u1 - u0)
    du = -slope / curv
    lo, hi = u0 - u1, u2 - u1
    du = lo if du < lo else hi if du > hi else du
    return u1 + du, v1 + slope * du + 0.5 * curv * du * du, curv


def curve_minimum(us: Sequence[float], vs: Sequence[float]):
    """(index, u_hat, v_hat, v'') of a sampled curve's minimum, parabolic refinement inside."""
    j = min(range(len(vs)), key=vs.__getitem__)
    if j == 0 or j == len(vs) - 1:
        return j, us[j], vs[j], math.nan
    u, v, c = parabola_min(us[j - 1], us[j], us[j + 1], vs[j - 1], vs[j], vs[j + 1])
    return j, u, v, c


class MotorLagEstimator:
    """Time constants T_i, gains K_i (and a dead time) from commands and ESC speeds (see module docstring)."""

    def __init__(
        self,
        n_motors: int,
        max_speed: float,
        candidates: Sequence[float] | None = None,
        delays: Sequence[float] = (0.0,),
        forgetting_time: float = 30.0,
        min_fraction: float = 0.1,
        prior: float = 0.05,
        max_rel_std: float = 0.05,
        min_samples: float = 100.0,
    ):
        if int(n_motors) != n_motors or n_motors < 1:
            raise ValueError(f"n_motors must be a positive integer, got {n_motors!r}")
        if not (_isfinite(max_speed) and max_speed > 0.0):
            raise ValueError(f"max_speed must be finite and > 0, got {max_speed!r}")
        if not (_isfinite(forgetting_time) and forgetting_time > 0.0):
            raise ValueError(f"forgetting_time must be finite and > 0, got {forgetting_time!r}")
        cand = tuple(float(t) for t in (candidates if candidates is not None else log_grid(0.003, 0.2, 10)))
        if len(cand) < 3 or any(not (_isfinite(t) and t > 0.0) for t in cand) or list(cand) != sorted(set(cand)):
            raise ValueError(f"candidates must be >= 3 increasing positive time constants, got {candidates!r}")
        dl = tuple(float(d) for d in delays)
        if not dl or any(not (_isfinite(d) and d >= 0.0) for d in dl) or list(dl) != sorted(set(dl)):
            raise ValueError(f"delays must be increasing, >= 0, got {delays!r}")
        if not (_isfinite(prior) and prior > 0.0):
            raise ValueError(f"prior must be finite and > 0, got {prior!r}")
        self.n_motors = int(n_motors)
        self.max_speed = float(max_speed)
        self.candidates = cand
        self.delays = dl
        self.forgetting_time = float(forgetting_time)
        self.min_speed_learn = float(min_fraction) * self.max_speed
        self.prior = float(prior)
        self.max_rel_std = float(max_rel_std)
        self.min_samples = float(min_samples)
        self._u = tuple(math.sqrt(t) for t in cand)   # the interpolation variable z = sqrt(T)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget all data; time constants back to the prior."""
        n, g, nd = self.n_motors, len(self.candidates), len(self.delays)
        self.bank = [[0.0] * g for _ in range(n)]
        self._s_nn = [0.0] * n
        self._s_w = [0.0] * n
        self._s_nm = [[[0.0] * g for _ in range(nd)] for _ in range(n)]   # [motor][delay][candidate]
        self._s_mm = [[[0.0] * g for _ in range(nd)] for _ in range(n)]
        self._w = 1.0
        self._elapsed = 0.0
        self._dt = -1.0
        self._alpha = [0.0] * g
        self._inv = [1.0] * g
        self._back = [0.0] * g
        self._steps = ()              # delays in control steps (set from dt)
        self._hist = [[0.0] * 1 for _ in range(n)]
        self._hist_len = None         # valid commands in the history per motor (set from dt)
        self._coef = {}               # dt -> (alpha, 1 / (1 - alpha), alpha / (1 - alpha)) per candidate
        self._pos = 0
        self.held = [self.prior] * n
        self.held_vehicle = self.prior

    def restore(self, time_constants: Sequence[float], vehicle: float | None = None) -> None:
        """Start from saved time constants (the values reported while not identified)."""
        for i, t in enumerate(list(time_constants)[: self.n_motors]):
            if _isfinite(t) and t > 0.0:
                self.held[i] = float(t)
        if vehicle is not None and _isfinite(vehicle) and vehicle > 0.0:
            self.held_vehicle = float(vehicle)

    def _set_dt(self, dt: float) -> None:
        self._dt = dt
        coef = self._coef.get(dt)
        if coef is None:   # a new step length: exp() per candidate once, then from the cache
            alpha = [1.0 - math.exp(-dt / t) for t in self.candidates]
            coef = (alpha, [1.0 / (1.0 - a) for a in alpha], [a / (1.0 - a) for a in alpha])
            if len(self._coef) < 64:
                self._coef[dt] = coef
        self._alpha, self._inv, self._back = coef
        steps = tuple(int(round(d / dt)) for d in self.delays)
        if steps == self._steps and self._hist_len is not None:
            return          # same delay cells (e.g. no delay grid): the history stays valid
        self._steps = steps
        depth = max(1, self._steps[-1])
        self._hist = [[0.0] * depth for _ in range(self.n_motors)]
        self._hist_len = [0] * self.n_motors
        self._pos = 0

    # ------------------------------------------------------------ per sample
    def predict(self, n_cmd: Sequence[float], dt: float) -> None:
        """Advance every candidate model by ``dt`` [s] under the commands ``n_cmd`` [rad/s]."""
        if not (_isfinite(dt) and dt > 0.0):
            return
        if dt != self._dt:
            self._set_dt(dt)
        alpha = self._alpha
        use_hist = self._steps[-1] > 0
        bank = self.bank
        if not use_hist:   # the common case: one comprehension per motor (eq. 1)
            for i in range(self.n_motors):
                c = n_cmd[i]
                if c != c or c - c != 0.0:   # not finite: models held
                    continue
                bank[i] = [m + a * (c - m) for m, a in zip(bank[i], alpha)]
            self._elapsed += dt
            return
        depth = len(self._hist[0])
        pos = self._pos - 1
        if pos < 0:
            pos = depth - 1
        self._pos = pos
        for i in range(self.n_motors):
            c = n_cmd[i]
            if c != c or c - c != 0.0:   # not finite: models held, delay history broken
                self._hist_len[i] = 0
                continue
            bank[i] = [m + a * (c - m) for m, a in zip(bank[i], alpha)]
            self._hist[i][pos] = c
            if self._hist_len[i] < depth:
                self._hist_len[i] += 1
        self._elapsed += dt

    def update(self, n_meas: Sequence[float]) -> bool:
        """Learn from the ESC speeds that arrived now [rad/s] (NaN entries skipped); False if none used."""
        elapsed = self._elapsed
        if not (_isfinite(elapsed) and self._dt > 0.0):
            return False
        thr = self.min_speed_learn
        steps = self._steps
        nd = len(steps)
        need = steps[-1]
        use = [i for i in range(self.n_motors)
               if _isfinite(n_meas[i]) and n_meas[i] > thr and self._hist_len[i] >= need]
        if not use:
            return False
        w = self._w * math.exp(elapsed / self.forgetting_time)
        if w > _RESCALE:
            self._rescale(w)
            w = 1.0
        self._w = w
        self._elapsed = 0.0
        if need == 0:      # no delay grid: two comprehensions per motor
            s_nm, s_mm, bank = self._s_nm, self._s_mm, self.bank
            for i in use:
                n = n_meas[i]
                wn = w * n
                self._s_nn[i] += wn * n
                self._s_w[i] += w
                m_i = bank[i]
                s_nm[i][0] = [s + wn * m for s, m in zip(s_nm[i][0], m_i)]
                s_mm[i][0] = [s + w * m * m for s, m in zip(s_mm[i][0], m_i)]
            return True
        inv, back = self._inv, self._back
        depth = len(self._hist[0])
        pos = self._pos
        for i in use:
            n = n_meas[i]
            wn = w * n
            self._s_nn[i] += wn * n
            self._s_w[i] += w
            hist = self._hist[i]
            snm_i, smm_i = self._s_nm[i], self._s_mm[i]
            for j, m in enumerate(self.bank[i]):
                iv, bk = inv[j], back[j]
                k = 0
                p = pos
                for l in range(nd):
                    s = steps[l]
                    while k < s:               # one step back: m(k-1) = (m(k) - a c(k-1)) / (1 - a)
                        m = m * iv - bk * hist[p]
                        p += 1
                        if p == depth:
                            p = 0
                        k += 1
                    snm_i[l][j] += wn * m
                    smm_i[l][j] += w * m * m
        return True

    def _rescale(self, w: float) -> None:
        f = 1.0 / w
        for i in range(self.n_motors):
            self._s_nn[i] *= f
            self._s_w[i] *= f
            self._s_nm[i] = [[x * f for x in row] for row in self._s_nm[i]]
            self._s_mm[i] = [[x * f for x in row] for row in self._s_mm[i]]

    # --------------------------------------------------------------- results
    def _curves(self, i: int):
        """Residual V[j][l] and gain K[j][l] of motor i."""
        snn = self._s_nn[i]
        v, k = [], []
        s_nm, s_mm = self._s_nm[i], self._s_mm[i]
        for j in range(len(self.candidates)):
            snm = [row[j] for row in s_nm]
            smm = [row[j] for row in s_mm]
            v.append([snn - a * a / b if b > 0.0 else snn for a, b in zip(snm, smm)])
            k.append([a / b if b > 0.0 else 1.0 for a, b in zip(snm, smm)])
        return v, k

    def _judge(self, vs, noise_var, n_eff, held):
        us = self._u
        j, u, vmin, curv = curve_minimum(us, vs)
        t_fit = u * u
        if n_eff < self.min_samples:
            return LagEstimate(held, math.inf, False, f"too few ESC samples ({n_eff:.0f})", t_fit)
        if not (max(vs) - vmin) > _FLAT * noise_var:    # the whole curve within the noise: no information
            return LagEstimate(held, math.inf, False, "data does not determine T (flat prediction-error curve): "
                                                      "too little excitation or too low an ESC rate", t_fit)
        if j == 0:
            return LagEstimate(held, math.inf, False, f"T at or below the smallest candidate {self.candidates[0]:.4g} s", t_fit)
        if j == len(us) - 1:
            return LagEstimate(held, math.inf, False, f"T at or above the largest candidate {self.candidates[-1]:.4g} s", t_fit)
        rel = 2.0 * math.sqrt(2.0 * noise_var / curv) / u if curv > 0.0 else math.inf   # dT/T = 2 dz/z
        if not rel <= self.max_rel_std:
            return LagEstimate(held, rel, False, f"data does not determine T (rel. std {rel:.2f}): "
                                                 "too little excitation or too low an ESC rate", t_fit)
        return LagEstimate(t_fit, rel, True, "", t_fit)

    def estimate(self) -> MotorLagResult:
        """Per-motor and vehicle time constants, gains and dead time (allocates; call at a few Hz)."""
        w = self._w
        nd = len(self.delays)
        g = len(self.candidates)
        curves, gains_all, n_effs, sig2 = [], [], [], []
        for i in range(self.n_motors):
            v, k = self._curves(i)
            n_eff = self._s_w[i] / w
            vmin = min(min(row) for row in v)
            curves.append(v)
            gains_all.append(k)
            n_effs.append(n_eff)
            sig2.append(vmin / n_eff if n_eff > 0.0 and vmin > 0.0 else math.nan)
        live = [i for i in range(self.n_motors) if n_effs[i] >= self.min_samples and sig2[i] > 0.0]
        pooled = [[sum(curves[i][j][l] / sig2[i] for i in live) for l in range(nd)] for j in range(g)]
        # the delay: the best cell of the pooled curve
        lbest = 0
        if live and nd > 1:
            lbest = min(range(nd), key=lambda l: min(pooled[j][l] for j in range(g)))
        delay = self.delays[lbest]
        if live and nd >= 3 and 0 < lbest < nd - 1:
            col = [min(pooled[j][l] for j in range(g)) for l in range(nd)]
            delay, _, _ = parabola_min(self.delays[lbest - 1], self.delays[lbest], self.delays[lbest + 1],
                                       col[lbest - 1], col[lbest], col[lbest + 1])
        motors, gains = [], []
        for i in range(self.n_motors):
            vs = [curves[i][j][lbest] for j in range(g)]
            noise = sig2[i] if sig2[i] == sig2[i] else 0.0
            est = self._judge(vs, noise, n_effs[i], self.held[i])
            if est.identified:
                self.held[i] = est.time_constant
            motors.append(est)
            jb = min(range(g), key=vs.__getitem__)
            gains.append(gains_all[i][jb][lbest] if n_effs[i] > 0.0 else 1.0)
        if live:
            vs = [pooled[j][lbest] for j in range(g)]
            # motors' errors are treated as fully correlated (a bias common to all, e.g. a small-sample
            # bias at a low ESC rate, does not average out): the pooled variance times len(live)
            veh = self._judge(vs, float(len(live)), sum(n_effs[i] for i in live), self.held_vehicle)
        else:
            veh = LagEstimate(self.held_vehicle, math.inf, False,
                              f"too few ESC samples ({max(n_effs):.0f})", math.nan)
        if veh.identified and all(motors[i].identified for i in live):
            # every motor identified: the law's one T stands for all of them alike, so the plain
            # mean of theirs (the pooled curve's minimum weighs each motor by its noise: on a drawn
            # octocopter with a 10 % spread of T it sat 2.6 % below the mean of the motors' own)
            veh = replace(veh, time_constant=sum(motors[i].time_constant for i in live) / len(live))
        if veh.identified:
            self.held_vehicle = veh.time_constant
        return MotorLagResult(tuple(motors), tuple(gains), veh, delay, max(n_effs))
