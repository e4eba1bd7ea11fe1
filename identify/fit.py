"""A log's samples through the onboard's own estimators, with held-out checks and intervals.

Nothing here re-implements an estimator: the per-axis effectiveness, lag, damping and bias come
from ``onboard.estimation.actuator_lag_from_rates.ActuatorLagFromRates`` (its eq. 1-4), the hover
thrust and the mass from ``onboard.estimation.mass_estimator.MassEstimator`` (RLS, thesis eq. 6.7
in its specific-force form), the thrust constant from ``calibrate_kn`` (eq. 6.13); the motor
time constant from ``onboard.estimation.motor_lag.MotorLagEstimator`` is in identify.esc_lag. What
is added is what a log needs and an onboard does not:

* a uniform time base: the estimators run at a fixed step, so the samples are resampled at the
  log's median rate (the gyro linearly, the command held: the autopilot holds it over a step);
* the held-out check: the estimator fits one half of the airborne time (``learn`` only there)
  and its model predicts the filtered angular acceleration s F w of the other half from the
  command (eq. 2 solved for s F w), R^2 both ways. The halves interleave in blocks of
  ``BLOCK_S`` of airborne time (even blocks one half, odd the other): a calibration manoeuvre
  excites the axes one after another, and a first/second split would leave an axis unexcited in
  one half and call a well-identified axis a failure;
* 95 % intervals from the residual of eq. 2 at the identified T, with the estimator's own count
  of independent samples (lam / 4 per second, its N_eff).

Pure functions over arrays; no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from onboard.estimation.actuator_lag_from_rates import ActuatorLagFromRates, filter_coefficients
from onboard.estimation.mass_estimator import MassEstimator, MassMode, calibrate_kn
from identify.output_error import instrumental_curve, output_error_fit

__all__ = ["G_DEFAULT", "AxisFitResult", "HoverFit", "RatesFit", "Uniform", "filter_bandwidth_hz", "fit_hover_form",
           "hold_fraction",
           "split_halves", "fit_hover_thrust",
           "fit_mass", "fit_rates", "kn_from_hover", "resample"]

BLOCK_S = 2.0            # s of airborne time per held-out block
G_DEFAULT = 9.80665
DECIMATION = 3           # the rates estimator's bank runs at rate / 3 (one axis per sub-step)
Z95 = 1.96


@dataclass(frozen=True)
class Uniform:
    """Samples on a uniform grid of step dt_s (N rows)."""
    dt_s: float
    t_s: np.ndarray
    gyro: np.ndarray
    command: np.ndarray
    learn: np.ndarray            # bool (N,): airborne
    thrust: np.ndarray | None = None     # (N,) the collective command, or None
    rate_sp: np.ndarray | None = None    # (N, 3) the rate setpoint, rad/s, or None


def hold_fraction(log_rate_hz: float, loop_rate_hz: float | None) -> float:
    """alpha of ``resample``: the share of the next logged command in the command held over a log
    period. The autopilot changes its command every loop step and the log keeps one step in
    every r = loop rate / log rate: held over the period, that snapshot lags the commands the
    motors got by about half a period, and the lag fitted comes out short by as much (a drawn
    hexa's 84 ms motors at 50 Hz: 49 ms, the effectiveness 17 % low). The mean over the period
    of the commands interpolated linearly between snapshots is u_k + alpha (u_k+1 - u_k),
    alpha = (r - 1) / (2 r): 0 for a log of every step, 1/2 for a much faster loop (the default
    when the log does not say its loop rate)."""
    if not (log_rate_hz > 0.0):
        return 0.0
    if loop_rate_hz is None or not (loop_rate_hz > 0.0):
        return 0.5
    r = max(1.0, loop_rate_hz / log_rate_hz)
    return (r - 1.0) / (2.0 * r)


def resample(t_s: np.ndarray, gyro: np.ndarray, command: np.ndarray, airborne: np.ndarray,
             rate_hz: float, thrust: np.ndarray | None = None, hold: float = 0.0,
             rate_sp: np.ndarray | None = None) -> Uniform:
    """On a grid at ``rate_hz``: the gyro and the rate setpoint interpolated, the airborne flag held,
    the command and the thrust held with ``hold`` (``hold_fraction``) of the next sample:
    (1 - hold) u_k + hold u_k+1."""
    dt = 1.0 / rate_hz
    # a grid point a rounding error before its sample belongs to that sample, not to the one before:
    # without the tolerance a 50 Hz log held every command one period late (1999 of 2000 points)
    tol = 1e-3 * dt
    n = int(math.floor((t_s[-1] - t_s[0] + tol) / dt)) + 1
    t = t_s[0] + dt * np.arange(n)
    g = np.column_stack([np.interp(t, t_s, gyro[:, j]) for j in range(3)])
    idx = np.clip(np.searchsorted(t_s, t + tol, side="right") - 1, 0, len(t_s) - 1)
    nxt = np.minimum(idx + 1, len(t_s) - 1)

    def held(x: np.ndarray) -> np.ndarray:
        return x[idx] if hold == 0.0 else (1.0 - hold) * x[idx] + hold * x[nxt]

    th = None
    if thrust is not None and np.isfinite(thrust).any():
        th = np.nan_to_num(held(np.asarray(thrust, dtype=float)))
    sp = None
    if rate_sp is not None and np.isfinite(rate_sp).all(axis=1).sum() >= 2:
        ok = np.isfinite(rate_sp).all(axis=1)
        sp = np.column_stack([np.interp(t, t_s[ok], rate_sp[ok, j]) for j in range(3)])
    return Uniform(dt, t, g, held(command), airborne[idx].astype(bool), th, sp)


def filter_bandwidth_hz(rate_hz: float) -> float:
    """F's bandwidth: 10 Hz (the estimator's default), lower where the bank's rate needs it
    (the estimator requires bandwidth < rate / decimation / 4)."""
    return min(10.0, 0.8 * rate_hz / DECIMATION / 4.0)


@dataclass(frozen=True)
class AxisFitResult:
    """One axis of one estimator run (J in command units per rad/s^2)."""
    inertia: float
    damping: float
    bias: float
    time_constant_s: float
    lag_identified: bool
    lag_reason: str
    lag_rel_std: float
    best_fit_s: float


@dataclass(frozen=True)
class RatesFit:
    """The full fit, the two half fits, held-out R^2 and 95 % intervals per axis."""
    full: tuple[AxisFitResult, ...]
    halves: tuple[tuple[AxisFitResult, ...], tuple[AxisFitResult, ...]]
    r2_heldout: tuple[tuple[float, float], ...]     # per axis: (fit 1st -> predict 2nd, fit 2nd -> 1st),
    #                                                 over the samples where the axis moves (``_excited``)
    ci_inertia: tuple[tuple[float, float], ...]
    ci_damping: tuple[tuple[float, float], ...]     # of D (command units per rad/s)
    learn_s: float
    bandwidth_hz: float
    series: dict                                    # for plots: t, measured and predicted s F w per axis
    couplings: tuple = ()    # per axis: torque per unit (thrust, roll, pitch, yaw command) besides its own
    r2_heldout_all: tuple = ()   # per axis, as r2_heldout over every airborne sample, the hovers too
    excited_s: tuple = ()        # per axis, s of airborne time where the axis moves (``_excited``)


def _estimator(dt: float, bandwidth_hz: float) -> ActuatorLagFromRates:
    # no forgetting (a log is one batch), a learning time that two short halves can reach
    return ActuatorLagFromRates(dt=dt, decimation=DECIMATION, bandwidth=bandwidth_hz, forgetting_time=1e9,
                                min_time=2.0, gyroscopic=False)


WARMUP_S = 2.0           # s of samples fed before each airborne stretch (F's transient: ~0.2 s at 10 Hz)


def _near_learning(learn: np.ndarray, dt: float) -> np.ndarray:
    """The samples within WARMUP_S before a learning sample, and the learning samples: the
    estimator skips the rest (it learns nothing from them; the jump its filters see at a skipped
    stretch dies out within the warm-up)."""
    n = int(WARMUP_S / dt)
    idx = np.flatnonzero(learn)
    keep = np.zeros(len(learn), dtype=bool)
    if len(idx):
        marks = np.zeros(len(learn) + 1, dtype=np.int64)
        np.add.at(marks, np.maximum(idx - n, 0), 1)
        np.add.at(marks, idx + 1, -1)
        keep = np.cumsum(marks[:-1]) > 0
    return keep


def _run(u: Uniform, learn: np.ndarray, bandwidth_hz: float, curves=None) -> tuple[AxisFitResult, ...]:
    est = _estimator(u.dt_s, bandwidth_hz)
    update = est.update
    keep = _near_learning(learn, u.dt_s)
    for w, c, flag in zip(u.gyro[keep].tolist(), u.command[keep].tolist(), learn[keep].tolist()):
        update(w, c, flag)
    axes = output_error_fit(est, gyroscopic=False, curves=curves)
    return tuple(AxisFitResult(a.inertia, a.damping, a.bias, a.lag.best_fit if math.isfinite(a.lag.best_fit)
                               else a.lag.time_constant, a.lag.identified, a.lag.reason, a.lag.rel_std,
                               a.lag.best_fit) for a in axes)


def _filter2(x: np.ndarray, lam: float, dt: float, first_order_hold: bool) -> tuple[np.ndarray, np.ndarray]:
    """F = lam^2/(s+lam)^2 over a sequence, the estimator's discretisation: (F x, s F x)."""
    (p11, p12), (p21, p22) = filter_coefficients(lam, dt)[0]
    g01, g02 = filter_coefficients(lam, dt)[1]
    g11, g12 = filter_coefficients(lam, dt)[2] if first_order_hold else (0.0, 0.0)
    n = len(x)
    y1 = [0.0] * n
    y2 = [0.0] * n
    xs = x.tolist()
    a1, a2 = xs[0], 0.0
    y1[0] = a1
    for k in range(1, n):
        u0 = xs[k - 1]
        du = xs[k] - u0
        a1, a2 = (p11 * a1 + p12 * a2 + g01 * u0 + g11 * du, p21 * a1 + p22 * a2 + g02 * u0 + g12 * du)
        y1[k] = a1
        y2[k] = a2
    return np.array(y1), np.array(y2)


def _pt1(x: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """Unit PT1 with a first-order hold on a smooth input (the estimator's bank model)."""
    e = math.exp(-dt / tau)
    c = 1.0 - (tau / dt) * (1.0 - e)
    b0, b1 = 1.0 - e - c, c
    xs = x.tolist()
    out = [0.0] * len(xs)
    y = xs[0]
    out[0] = y
    for k in range(1, len(xs)):
        y = e * y + b0 * xs[k - 1] + b1 * xs[k]
        out[k] = y
    return np.array(out)


EXCITED_WINDOW_S = 0.5   # the running RMS of s F w that tells a manoeuvre from a hover
EXCITED_FACTOR = 3.0     # ... above this times its hover level (the 20th percentile over the airborne time)
MIN_EXCITED_S = 2.0      # with less moving time than this, R^2 over every airborne sample


def _excited(sfw: np.ndarray, learn: np.ndarray, dt: float) -> np.ndarray:
    """The airborne samples where the axis moves: its filtered angular acceleration's running RMS
    (EXCITED_WINDOW_S) at least EXCITED_FACTOR times its hover level.

    Why the held-out R^2 is taken there: in a hover the rate loop answers the gyro's noise, and a
    log kept at a fraction of the loop's rate holds that answer's snapshots, in which the noise of
    the unlogged loop steps is folded into the band the model predicts. The body answered the
    loop's steps, not the snapshots: there the prediction is noise against noise whatever the model
    (a drawn octocopter with 10 ms motors and 0.012 rad/s of gyro noise, 250 Hz log of a 1 kHz
    loop: R^2 0.45 over the whole flight, the manoeuvres themselves predicted to within a few %)."""
    if not learn.any():
        return np.zeros(len(sfw), dtype=bool)
    n = max(1, int(round(EXCITED_WINDOW_S / dt)))
    c = np.concatenate(([0.0], np.cumsum(np.where(learn, sfw * sfw, 0.0))))
    k = np.concatenate(([0], np.cumsum(learn.astype(np.int64))))
    lo = np.clip(np.arange(len(sfw)) - n // 2, 0, len(sfw))
    hi = np.clip(lo + n, 0, len(sfw))
    rms = np.sqrt((c[hi] - c[lo]) / np.maximum(k[hi] - k[lo], 1))
    floor = float(np.percentile(rms[learn], 20.0))
    return learn & (rms >= EXCITED_FACTOR * floor) if floor > 0.0 else learn.copy()


def _r2(measured: np.ndarray, predicted: np.ndarray) -> float:
    if len(measured) < 10:
        return math.nan
    ss = float(np.sum((measured - measured.mean()) ** 2))
    return 1.0 - float(np.sum((measured - predicted) ** 2)) / ss if ss > 0.0 else math.nan


LAG_HALVES_AGREE = 0.3   # the halves' lags within this fraction of their mean


def _mean_fit(h0: AxisFitResult, h1: AxisFitResult) -> AxisFitResult:
    """The reported fit: the mean of the two halves' fits. Each half is fitted for the held-out
    check anyway; a third pass over all samples would cost half as much again (13.6 s against
    9 s for ten airborne minutes at 250 Hz) and, the halves interleaving in 2 s blocks, has the
    same information. The lag is identified only when both halves identify it and agree within
    LAG_HALVES_AGREE of their mean: each half's curvature says how well its own samples fix T, not
    whether a misfit moved it (a drawn hexa's pitch at 50 Hz: 49 and 102 ms, each "identified")."""
    def mean(a: float, b: float) -> float:
        return 0.5 * (a + b)
    ok = h0.lag_identified and h1.lag_identified
    reason = "" if ok else (h0.lag_reason or h1.lag_reason)
    if not ok and h0.lag_identified != h1.lag_identified:
        reason = f"identified in one half of the airborne time only ({reason})"
    t0, t1 = h0.time_constant_s, h1.time_constant_s
    if ok and not abs(t0 - t1) <= LAG_HALVES_AGREE * mean(t0, t1):
        ok = False
        reason = (f"the two halves of the airborne time disagree ({1000 * t0:.0f} and {1000 * t1:.0f} ms): "
                  "the log does not fix the lag")
    return AxisFitResult(mean(h0.inertia, h1.inertia), mean(h0.damping, h1.damping), mean(h0.bias, h1.bias),
                         mean(h0.time_constant_s, h1.time_constant_s), ok, reason,
                         max(h0.lag_rel_std, h1.lag_rel_std) / math.sqrt(2.0), mean(h0.best_fit_s, h1.best_fit_s))


def split_halves(mask: np.ndarray, dt: float, block_s: float = BLOCK_S) -> tuple[np.ndarray, np.ndarray]:
    """The two held-out halves of the samples in ``mask``: alternate blocks of its time."""
    block = (np.cumsum(mask) * dt // block_s).astype(np.int64)
    first = mask & (block % 2 == 0)
    return first, mask & ~first


def _lstsq_scaled(phi: np.ndarray, y: np.ndarray) -> np.ndarray:
    scale = np.sqrt(np.sum(phi * phi, axis=0))
    scale[scale <= 0.0] = 1.0
    coef, *_ = np.linalg.lstsq(phi / scale, y, rcond=1e-9)
    return coef / scale


def _couplings(lagged: list[np.ndarray], fw: list[np.ndarray], sfw: list[np.ndarray], mask: np.ndarray,
               n_eff: float) -> np.ndarray:
    """(3, 4) C: per axis a, the part C[a] . x of its command that only cancels a torque -C[a] . x
    the body gets besides the command (J w' + D w + b = G_T (u_a - C[a] . x)), x = (thrust, roll,
    pitch, yaw command) centred, C[a, 1 + a] = 0; zero without samples.

    ``lagged[j]`` holds G_Tj F x at the bank's rate, one per candidate lag (``fw``, ``sfw`` and
    ``mask`` at that rate too). In two steps, the axis's own model first: eq. 2 with the thrust
    as one more regressor, at the lag whose output error (s F w regressed on the lagged command,
    the lagged thrust, F w and 1, as in identify.output_error) is the smallest; then what that
    model leaves of the lagged command, regressed on the other two axes' lagged commands. The
    other axes come second because they may move with the axis itself: excited together at the
    same frequencies (a multi-sine on every axis), a joint fit explains the own model's misfit by
    them and gives couplings of 0.6 where there are none; after the own model only what it cannot
    explain is left to them (a yaw manoeuvre's roll command on a quad with unequal motors). A
    coupling is kept only when it stands clear of its error (``_significant``, ``n_eff``
    independent samples, the estimator's count)."""
    c = np.zeros((3, 4))
    if mask.sum() < 50:
        return c
    for a in range(3):
        s, w = sfw[a][mask], fw[a][mask]
        ones = np.ones(len(s))
        best, fit = math.inf, None
        for lag in lagged:
            z = lag[mask]
            if not np.all(np.isfinite(z)):
                continue
            own, thr = z[:, 1 + a], z[:, 0]
            psi = np.column_stack([own, thr, w, ones])
            res = s - psi @ _lstsq_scaled(psi, s)
            err = float(res @ res)
            if err < best:
                best, fit = err, z
        if fit is None:
            continue
        own, thr = fit[:, 1 + a], fit[:, 0]
        phi = np.column_stack([s, w, ones, thr])
        coef = _lstsq_scaled(phi, own)
        if not np.all(np.isfinite(coef)):
            continue
        rest = own - phi @ coef
        others = [i for i in (1, 2, 3) if i != 1 + a]
        psi = np.column_stack([fit[:, i] for i in others] + [ones])
        cross = _lstsq_scaled(psi, rest)
        if _significant(phi, rest, 3, coef[3], n_eff):
            c[a, 0] = coef[3]
        if np.all(np.isfinite(cross)):
            for j, i in enumerate(others):
                if _significant(psi, rest - psi @ cross, j, cross[j], n_eff):
                    c[a, i] = cross[j]
    return c


COUPLING_T_MIN = 4.0     # a coupling is kept when it is this many standard errors from zero


def _significant(phi: np.ndarray, residual: np.ndarray, column: int, value: float, n_eff: float) -> bool:
    """|value| at least COUPLING_T_MIN standard errors of least squares on ``phi`` (the residual's
    variance, the samples counted as ``n_eff`` independent ones). On drawn quads without ESC
    telemetry the yaw command's share of the roll and pitch commands stands 30 to 57 errors from
    zero; on a flight with no coupling at all (each axis a multi-sine of the same frequencies) the
    fitted ones stood 0.1 to 2.2 from it and, kept, put the yaw effectiveness 3 % off."""
    n = len(residual)
    if n <= phi.shape[1] or not math.isfinite(value):
        return False
    cov = np.linalg.pinv(phi.T @ phi)          # a column of zeros (an axis never commanded) has no error
    s2 = float(residual @ residual) / (n - phi.shape[1]) * (n / max(n_eff, 1.0))
    se = math.sqrt(max(cov[column, column] * s2, 0.0))
    return se > 0.0 and abs(value) >= COUPLING_T_MIN * se


INSTRUMENT_LAGS_S = (0.02, 0.05, 0.1, 0.2)   # the setpoint's lagged copies among the instruments
MIN_INSTRUMENT_R2 = 0.3    # the instruments explain at least this of s F w, or the lag is chosen without them


def _instruments(u: Uniform, lam: float, fx: np.ndarray | None, step: int) -> list[np.ndarray] | None:
    """Per axis, the instruments of identify.output_error.instrumental_curve at the bank's rate:
    the axis's setpoint filtered (F r, s F r) and lagged (INSTRUMENT_LAGS_S), the other axes'
    F r and the thrust. None without a rate setpoint."""
    if u.rate_sp is None or not np.all(np.isfinite(u.rate_sp)):
        return None
    dt = u.dt_s
    fr = [_filter2(u.rate_sp[:, a], lam, dt, True) for a in range(3)]
    out = []
    for a in range(3):
        f1, f2 = fr[a][0][::step], fr[a][1][::step]
        cols = [f2, f1]
        for tau in INSTRUMENT_LAGS_S:
            cols += [_pt1(f2, tau, dt * step), _pt1(f1, tau, dt * step)]
        cols += [fr[b][0][::step] for b in range(3) if b != a]
        if fx is not None:
            cols.append(fx[::step, 0])
        out.append(np.column_stack(cols))
    return out


def fit_rates(u: Uniform) -> RatesFit:
    """Run the rates estimator on all airborne samples, on each half, and check each half on the other.

    The torque the body gets is taken as each axis's command plus a linear function of the other
    axes' commands and of the collective thrust (``_couplings``): a centre of mass off the rotors'
    centre makes a torque in proportion to the thrust, and rotors that give more thrust than
    others for the same command (no ESC telemetry to divide it out) make a roll and pitch torque
    of a yaw command and of the thrust. The rate loop cancels them, so its command holds them.
    A constant bias is that torque at one thrust and one yaw command only: on drawn quads it left
    a take-off (40 % above the hover thrust) and every yaw manoeuvre's roll and pitch unexplained
    (held-out R^2 0.55 to 0.77). The couplings are fitted on each half's samples and the estimator
    then fits the command so corrected; the effectiveness is that of the axis's own command."""
    bw = filter_bandwidth_hz(1.0 / u.dt_s)
    lam = 2.0 * math.pi * bw
    dt = u.dt_s
    airborne_time = np.cumsum(u.learn) * dt
    total = float(airborne_time[-1]) if len(airborne_time) else 0.0
    first, second = split_halves(u.learn, dt)
    # the regressors of eq. 2, once per axis (the estimator's filters over the whole record)
    fws = [_filter2(u.gyro[:, a], lam, dt, True) for a in range(3)]
    fw_l, sfw_l = [f[0] for f in fws], [f[1] for f in fws]
    ftau_l = [_filter2(u.command[:, a], lam, dt, False)[0] for a in range(3)]
    c_halves = (np.zeros((3, 4)), np.zeros((3, 4)))
    x = fx = None
    if u.learn.sum() > 0:
        thr = u.thrust if u.thrust is not None else np.zeros(len(u.t_s))
        x = np.column_stack([thr, u.command])
        x = x - x[u.learn].mean(axis=0)
        fx = np.column_stack([_filter2(x[:, 0], lam, dt, False)[0]] + [ftau_l[a] - (ftau_l[a][u.learn].mean())
                                                                       for a in range(3)])
        # centring after the filter equals filtering the centred command (F keeps a constant)
    step = DECIMATION
    grid = _estimator(dt, bw).candidates
    lagged = None
    if fx is not None:
        fxd = fx[::step]
        lagged = [np.column_stack([_pt1(fxd[:, i], t, dt * step) for i in range(4)]) for t in grid]
        fwd, sfwd = [w[::step] for w in fw_l], [w[::step] for w in sfw_l]
        c_halves = tuple(_couplings(lagged, fwd, sfwd, half[::step], max(1.0, half.sum() * dt * lam / 4.0))
                         for half in (first, second))
    instruments = _instruments(u, lam, fx, step) if lagged is not None else None
    curves = [None, None]
    if instruments is not None:
        for h, (half, c) in enumerate(zip((first, second), c_halves)):
            m = half[::step]
            if m.sum() < 50:
                continue
            per_axis = []
            for a in range(3):
                targets = np.column_stack([lag[:, 1 + a] - lag @ c[a] for lag in lagged])[m]
                w_j, mix, strength = instrumental_curve(sfwd[a][m], fwd[a][m], targets, instruments[a][m])
                per_axis.append((w_j, mix) if strength >= MIN_INSTRUMENT_R2 and np.all(np.isfinite(w_j)) else None)
            curves[h] = per_axis
    commands = [u.command if x is None else u.command - x @ c.T for c in c_halves]
    halves = (_run(replace(u, command=commands[0]), first, bw, curves[0]),
              _run(replace(u, command=commands[1]), second, bw, curves[1]))
    full = tuple(_mean_fit(h0, h1) for h0, h1 in zip(*halves))
    c_full = 0.5 * (c_halves[0] + c_halves[1])
    r2s, r2_all, excited_s, ci_j, ci_d = [], [], [], [], []
    series = {"t": u.t_s, "measured": [], "predicted": [], "mask_first": first, "mask_second": second}
    n_eff = max(1.0, total * lam / 4.0)
    for a in range(3):
        fw, sfw = fw_l[a], sfw_l[a]

        def corrected(c: np.ndarray) -> np.ndarray:
            return ftau_l[a] if fx is None else ftau_l[a] - fx @ c[a]

        def predict(fit: AxisFitResult, c: np.ndarray) -> np.ndarray:
            if not (math.isfinite(fit.inertia) and fit.inertia != 0.0 and math.isfinite(fit.time_constant_s)):
                return np.full(len(sfw), np.nan)
            y = _pt1(corrected(c), fit.time_constant_s, dt)
            return (y - fit.damping * fw - fit.bias) / fit.inertia

        p_second = predict(halves[0][a], c_halves[0])      # fitted on the first half
        p_first = predict(halves[1][a], c_halves[1])
        moving = _excited(sfw, u.learn, dt)
        r2_all.append((_r2(sfw[second], p_second[second]), _r2(sfw[first], p_first[first])))
        excited_s.append(float(moving.sum() * dt))
        if moving.sum() * dt >= MIN_EXCITED_S:
            r2s.append((_r2(sfw[second & moving], p_second[second & moving]),
                        _r2(sfw[first & moving], p_first[first & moving])))
        else:
            r2s.append(r2_all[-1])
        pred = np.where(second, p_second, p_first)
        series["measured"].append(sfw)
        series["predicted"].append(pred)
        # 95 % intervals of J and D from the full fit's residual of eq. 2 (y = J sFw + D Fw + b)
        f = full[a]
        m = u.learn
        if m.sum() > 10 and math.isfinite(f.inertia) and math.isfinite(f.time_constant_s):
            y = _pt1(corrected(c_full), f.time_constant_s, dt)[m]
            phi = np.column_stack([sfw[m], fw[m], np.ones(int(m.sum()))])
            res = y - phi @ np.array([f.inertia, f.damping, f.bias])
            s2 = float(res @ res) / max(1, len(res) - 3)
            try:
                cov = np.linalg.inv(phi.T @ phi) * s2 * (len(res) / n_eff)
                sj, sd = math.sqrt(max(cov[0, 0], 0.0)), math.sqrt(max(cov[1, 1], 0.0))
            except np.linalg.LinAlgError:
                sj = sd = math.inf
        else:
            sj = sd = math.inf
        ci_j.append((f.inertia - Z95 * sj, f.inertia + Z95 * sj))
        ci_d.append((f.damping - Z95 * sd, f.damping + Z95 * sd))
    return RatesFit(full, halves, tuple(r2s), tuple(ci_j), tuple(ci_d), total, bw, series,
                    tuple(tuple(float(v) for v in row) for row in c_full), tuple(r2_all), tuple(excited_s))


@dataclass(frozen=True)
class HoverFit:
    """Hover thrust (normalised) or mass (kg) from the mass RLS, full and per half."""
    value: float
    ci: tuple[float, float]
    halves: tuple[float, float]
    samples: int
    series_t: np.ndarray
    series_value: np.ndarray


def _specific_force_rls(thrust: np.ndarray, accel: np.ndarray, mask: np.ndarray, dt: float):
    """MassEstimator in its specific-force form (y = -f_z = theta T): theta and its running value."""
    est = MassEstimator(kn=1.0, mode=MassMode.SPECIFIC_FORCE, initial_mass=1.0, P0=1e6, R=1.0,
                        dt=dt * _hover_stride(dt), mass_min=0.0, mass_max=math.inf)
    trace = np.full(len(thrust), np.nan)
    ok = mask & np.isfinite(thrust) & np.isfinite(accel).all(axis=1) & (thrust > 0.0)
    idx = np.flatnonzero(ok)[::_hover_stride(dt)]
    th = thrust[idx].tolist()
    acc = accel[idx].tolist()
    upd = est.update_thrust
    vals = []
    for T, f in zip(th, acc):
        upd(T, None, f, True)
        vals.append(est.theta)
    trace[idx] = vals
    return est.theta, len(idx), trace, idx


HOVER_RATE_HZ = 50.0     # the thrust/accelerometer RLS sees at most this rate: vertical dynamics are slow


def _hover_stride(dt: float) -> int:
    """Every k-th sample for the hover and mass RLS (a 250 Hz log: every 5th)."""
    return max(1, int(round(1.0 / (dt * HOVER_RATE_HZ)))) if dt > 0 else 1


def _hover_like(thrust, accel, airborne, g=9.80665):
    """Airborne samples away from the manoeuvres' extremes: |f_z| within 3 m/s^2 of g."""
    fz = -accel[:, 2]
    return airborne & np.isfinite(fz) & (np.abs(fz - g) < 3.0)


def fit_hover_thrust(t_s, thrust, accel, airborne, dt, g=9.80665) -> HoverFit | None:
    """u_hover = g / theta, theta = -f_z / u from the RLS (a thrust linear in the command, as PX4's
    hover-thrust estimator assumes); halves of the airborne time for the interval."""
    mask = _hover_like(thrust, accel, airborne, g)
    if mask.sum() < 20:
        return None
    theta, n, trace, idx = _specific_force_rls(thrust, accel, mask, dt)
    h = []
    for half in split_halves(mask, dt):
        th, nh, _, _ = _specific_force_rls(thrust, accel, half, dt)
        h.append(g / th if nh > 10 and th > 0 else math.nan)
    value = g / theta if theta > 0 else math.nan
    # residual spread of u against g-scaled specific force, with the rates estimator's count of
    # independent samples replaced by one per 0.1 s (vertical dynamics are slow)
    fz = -accel[mask, 2]
    u = thrust[mask]
    res = u - value * fz / g
    n_eff = max(1.0, mask.sum() * dt / 0.1)     # one independent sample per 0.1 s
    stat = Z95 * float(np.std(res)) / math.sqrt(n_eff)
    half_spread = abs(h[0] - h[1]) / 2.0 if all(map(math.isfinite, h)) else math.inf
    w = max(stat, half_spread)
    return HoverFit(value, (value - w, value + w), (h[0], h[1]), n, t_s, g / trace)


def fit_hover_form(t_s, thrust, tilt_cos, airborne, dt, g=9.80665) -> HoverFit | None:
    """Without an accelerometer: MassEstimator's hover form (y = g = theta cos(phi) cos(theta) T,
    the mean vertical acceleration of a hover being zero); theta = 1 / (hover thrust / g)."""
    mask = airborne & np.isfinite(thrust) & np.isfinite(tilt_cos) & (thrust > 0.0)
    if mask.sum() < 20:
        return None

    def run(m):
        est = MassEstimator(kn=1.0, mode=MassMode.HOVER, initial_mass=1.0, P0=1e6, R=1.0, dt=dt * _hover_stride(dt),
                            mass_min=0.0, mass_max=math.inf)
        idx = np.flatnonzero(m)[::_hover_stride(dt)]
        trace = np.full(len(thrust), np.nan)
        vals = []
        for T, c in zip(thrust[idx].tolist(), tilt_cos[idx].tolist()):
            # the estimator takes an attitude quaternion: a roll-only one with the same tilt cosine
            half = 0.5 * math.acos(max(-1.0, min(1.0, c)))
            est.update_thrust(T, (math.cos(half), math.sin(half), 0.0, 0.0), None, True)
            vals.append(est.theta)
        trace[idx] = vals
        return est.theta, len(idx), trace

    theta, n, trace = run(mask)
    h = []
    for half in split_halves(mask, dt):
        th, nh, _ = run(half)
        h.append(g / th if nh > 10 and th > 0 else math.nan)
    value = g / theta if theta > 0 else math.nan
    w = abs(h[0] - h[1]) / 2.0 if all(map(math.isfinite, h)) else math.inf
    return HoverFit(value, (value - w, value + w), (h[0], h[1]), n, t_s, g / trace)


def fit_mass(t_s, rotor_thrust_n: np.ndarray, accel, airborne, dt, g=9.80665) -> HoverFit | None:
    """Mass from the collective rotor thrust [N] and the specific force (MassEstimator, theta = 1/m)."""
    mask = _hover_like(rotor_thrust_n, accel, airborne, g) & np.isfinite(rotor_thrust_n)
    if mask.sum() < 20:
        return None
    theta, n, trace, _ = _specific_force_rls(rotor_thrust_n, accel, mask, dt)
    h = []
    for half in split_halves(mask, dt):
        th, nh, _, _ = _specific_force_rls(rotor_thrust_n, accel, half, dt)
        h.append(1.0 / th if nh > 10 and th > 0 else math.nan)
    value = 1.0 / theta if theta > 0 else math.nan
    w = abs(h[0] - h[1]) / 2.0 if all(map(math.isfinite, h)) else math.inf
    return HoverFit(value, (value - w, value + w), (h[0], h[1]), n, t_s, 1.0 / trace)


def kn_from_hover(sum_n2: np.ndarray, accel: np.ndarray, airborne: np.ndarray, mass: float,
                  g: float = 9.80665) -> float:
    """The effective thrust constant of the logged speeds with a known mass (eq. 6.13 averaged
    over the airborne samples, the specific force standing in for g + z_ddot)."""
    fz = -accel[:, 2]
    m = _hover_like(np.ones(len(fz)), accel, airborne, g) & np.isfinite(sum_n2) & (sum_n2 > 0)
    if m.sum() < 20:
        raise ValueError("too few airborne samples to calibrate kn")
    # calibrate_kn's average m g / mean(S) with each sample's S scaled to the hover (S g / f_z)
    samples = [(s * g / f, 1.0) for s, f in zip(sum_n2[m].tolist(), fz[m].tolist())]
    return calibrate_kn(samples, mass, g)
