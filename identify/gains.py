"""Rate-loop gains from an identified model, each with a closed-loop check on that model.

Plant per body axis (identify.model, with a normalised torque command u as the autopilot logs it):

    w / u = b e^(-d s) / ((T s + 1)(s + a))        b effectiveness (rad/s^2 per unit), T motor lag (s),
                                                    d delay (s), a = D / J damping (1/s)

Three designs, all pure functions:

* PX4 (``design_px4``): PX4's rate controller (src/lib/rate_control/rate_control.cpp) forms, per
  axis, u = P e + I int(e) - D dw/dt + FF w_sp with e = w_sp - w, the D term on the measurement
  (its derivative low-passed at IMU_DGYRO_CUTOFF), and MC_*RATE_K multiplying P, I and D (the
  "ideal" form: P = K P', ...). Input rad/s, output normalised torque -1..1.  The gains come from
  PX4's autotune design, general minimum variance pole placement (T. Yamamoto, K. Fujii,
  M. Kaneda, "Design and implementation of a self-tuning PID controller", 1998) as
  src/lib/pid_design/pid_design.hpp's computePidGmvc implements it, on the second-order ARX
  model the autotune fits, A(q^-1) w = q^-1 B(q^-1) u with A = 1 + a1 q^-1 + a2 q^-2 and
  B = b0 + b1 q^-1 + b2 q^-2 (src/lib/system_identification, ArxRls<2, 2, 1>).  We do not fit
  that ARX model: we discretise ours to it exactly (zero-order hold, the delay up to one model
  step exactly; a longer delay's whole steps are left to the check).  As the autotune does:
  damping index 0, detuning 0.7, P = kc, I = kc ki, D = kc kd, K = 1.  The rise time argument
  sigma of computePidGmvc is not the closed loop's 10-90 % rise time, so sigma is searched until
  the closed loop on our model rises in the target time (MC_AT_RISE_TIME, 0.14 s by default;
  yaw at least 0.2 s, as the autotune).
* ArduPilot (``design_ardupilot``): AC_PID (libraries/AC_PID/AC_PID.cpp) as the attitude
  controller's rate loop runs it: target and error in rad/s, output normalised -1..1,
  u = P e + I int(e) + D de/dt + FF w_target, the target low-passed at FLTT, the error at FLTE
  and its derivative at FLTD (first-order filters), at the main loop rate (400 Hz by default).
  So ATC_RAT_*_P is (unit output)/(rad/s), I (unit output)/(rad/s)/s, D (unit output)/(rad/s^2),
  FF (unit output)/(rad/s).  The same minimum-variance design, with the D term on the error as
  AC_PID has it, FLTE off (the designed loop has no error filter), FLTT and FLTD at 20 Hz.
* ARC (``design_arc``): the MRAC law tau = -K e + F J_hat (thesis eq. 5.21) with the estimate
  converged; its error loop is a P loop with gain K / tau_auth in normalised units (tau_auth =
  b J, the torque of one unit of command, identify.authority).  ARC_K is the one gain for all
  three axes: the largest for which every axis keeps the target phase margin; ARC_REF_TAU is
  searched for the target rise time; ARC_MOT_TAU is the identified lag (plus the delay, the lag
  the law's actuator model stands for); ARC_GAMMA keeps Gamma per unit of K at 1
  (docs/adaptation.md); ARC_J*_INIT start the estimate at the identified inertia.

The check (``closed_loop_check``): the loop is simulated at the controller's rate on the exact
zero-order-hold discretisation of the plant (delay included), so the step response is exact at
the samples: rise time (10-90 %) and overshoot of a unit rate step; the phase and gain margins
from the same discrete loop broken at the plant input, L(z) = C(z) G(z) on z = e^(j w h).
Targets: rise time within 20 % of the target, overshoot at most 15 %, phase margin at least 45 deg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from identify.model import AXES, AxisModel

__all__ = ["Plant", "Pid", "Check", "compute_pid_gmvc", "format_param_file", "write_param_file", "discretise", "closed_loop_check", "design_px4",
           "design_ardupilot", "design_arc", "RISE_TOLERANCE", "MAX_OVERSHOOT", "MIN_PHASE_MARGIN_DEG"]

RISE_TOLERANCE = 0.20          # rise time within 20 % of the target
MAX_OVERSHOOT = 0.15           # at most 15 %
MIN_PHASE_MARGIN_DEG = 45.0
PX4_RISE_TIME_S = 0.14         # MC_AT_RISE_TIME's default
PX4_YAW_RISE_MIN_S = 0.2       # the autotune's floor for yaw
PX4_MODEL_DT_S = 0.01          # autotune model step: 1 / (2 IMU_GYRO_CUTOFF), IMU_GYRO_CUTOFF 40 Hz, at most 10 ms
PX4_DGYRO_CUTOFF_HZ = 30.0     # IMU_DGYRO_CUTOFF's default: the D term's low-pass
AP_FLTT_HZ = 20.0
AP_FLTD_HZ = 20.0
PX4_AXIS = {"roll": "MC_ROLLRATE_", "pitch": "MC_PITCHRATE_", "yaw": "MC_YAWRATE_"}
AP_AXIS = {"roll": "ATC_RAT_RLL_", "pitch": "ATC_RAT_PIT_", "yaw": "ATC_RAT_YAW_"}
ARC_INIT = {"roll": "ARC_JXX_INIT", "pitch": "ARC_JYY_INIT", "yaw": "ARC_JZZ_INIT"}


@dataclass(frozen=True)
class Plant:
    """w / u = b e^(-d s) / ((T s + 1)(s + a)); T = 0 drops the lag."""
    b: float
    T: float = 0.0
    d: float = 0.0
    a: float = 0.0

    @classmethod
    def from_axis(cls, model: AxisModel) -> "Plant":
        ok = model.identified
        lag = model.time_constant_s if ok.get("lag", model.time_constant_s is not None) else None
        if lag is None:
            lag = model.lag_assumed_s        # not identified: the lag the log could not have told apart
        damping = model.damping_per_s if ok.get("damping", model.damping_per_s is not None) else None
        return cls(b=float(model.effectiveness), T=float(lag or 0.0), d=float(model.delay_s or 0.0),
                   a=max(float(damping or 0.0), 0.0))


@dataclass(frozen=True)
class Check:
    """A closed-loop check on the identified model; ``passed`` against the targets."""
    rise_time_s: float | None
    target_rise_time_s: float
    overshoot: float                # fraction of the step (0.1 = 10 %)
    phase_margin_deg: float | None  # None: the loop gain never crosses 1
    gain_margin_db: float | None    # None: the phase never crosses -180 deg above the crossover
    crossover_rad_s: float | None
    stable: bool
    assumptions: tuple[str, ...] = ()

    @property
    def rise_ok(self) -> bool:
        return (self.rise_time_s is not None
                and abs(self.rise_time_s - self.target_rise_time_s) <= RISE_TOLERANCE * self.target_rise_time_s)

    @property
    def passed(self) -> bool:
        return (self.stable and self.rise_ok and self.overshoot <= MAX_OVERSHOOT
                and self.phase_margin_deg is not None and self.phase_margin_deg >= MIN_PHASE_MARGIN_DEG)

    def as_dict(self) -> dict:
        def num(x):
            return None if x is None else float(x)
        return {"rise_time_s": num(self.rise_time_s), "target_rise_time_s": float(self.target_rise_time_s),
                "overshoot_pct": 100.0 * float(self.overshoot), "phase_margin_deg": num(self.phase_margin_deg),
                "gain_margin_db": num(self.gain_margin_db), "crossover_rad_s": num(self.crossover_rad_s),
                "stable": bool(self.stable), "passed": bool(self.passed), "assumptions": list(self.assumptions)}


# ====================================================================== computePidGmvc
def compute_pid_gmvc(num, den, dt: float, sigma: float = 0.1, delta: float = 1.0, lbda: float = 0.5):
    """(kc, ki, kd) of the standard-form PID u = kc (e + ki int(e) + kd de/dt) by general minimum
    variance control, as PX4's pid_design::computePidGmvc: num = (b0, b1, b2), den = (1, a1, a2)
    of A(q^-1) y = q^-1 B(q^-1) u, dt the model step, sigma the design rise time (s), delta the
    damping index (0 critical, 1 Butterworth), lbda the detuning.  The closed loop is placed on
    P(q^-1) = 1 + p1 q^-1 + p2 q^-2, the discretised second order with rho = dt / sigma and
    mu = 0.25 (1 - delta) + 0.51 delta; ki is divided by 5 as PX4 does (not in the paper).
    (0, 0, 0) when the design is singular."""
    sigma = min(max(sigma, 0.01), 1.0)
    delta = min(max(delta, 0.0), 1.0)
    lbda = min(max(lbda, 0.0), 10.0)
    a1, a2 = den[1], den[2]
    b0, b1, b2 = num
    rho = dt / sigma
    mu = 0.25 * (1.0 - delta) + 0.51 * delta
    p1 = -2.0 * math.exp(-rho / (2.0 * mu)) * math.cos(math.sqrt(max(4.0 * mu - 1.0, 0.0)) * rho / (2.0 * mu))
    p2 = math.exp(-rho / mu)
    e1 = -a1 + p1 + 1.0
    f0 = -a1 * e1 + a1 - a2 + e1 + p2
    f1 = a1 * e1 - a2 * e1 + a2
    f2 = a2 * e1
    nu = lbda + (e1 + 1.0) * (b0 + b1 + b2)
    if abs(nu) < 1e-7 or abs(f1 + 2.0 * f2) < 1e-12:
        return 0.0, 0.0, 0.0
    kc = -(f1 + 2.0 * f2) / nu
    ki = -(f0 + f1 + f2) / (dt * (f1 + 2.0 * f2)) / 5.0
    kd = -dt * f2 / (f1 + 2.0 * f2)
    return kc, ki, kd


# ====================================================================== discretisation
def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (the matrices here are 2x2..3x3)."""
    norm = float(np.max(np.sum(np.abs(m), axis=1))) if m.size else 0.0
    squarings = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    scaled = m / (2.0 ** squarings)
    result = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for k in range(1, 20):
        term = term @ scaled / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def _state_space(plant: Plant):
    """(A, B) with x = (w, acceleration command) and y = w: accel' = (b u - accel) / T, w' = -a w + accel."""
    if plant.T > 0.0:
        a_mat = np.array([[-plant.a, 1.0], [0.0, -1.0 / plant.T]])
        b_vec = np.array([0.0, plant.b / plant.T])
    else:
        a_mat = np.array([[-plant.a]])
        b_vec = np.array([plant.b])
    return a_mat, b_vec


def _zoh(a_mat: np.ndarray, b_vec: np.ndarray, h: float):
    """(Phi(h), Gamma(h)) = (e^(A h), int_0^h e^(A s) ds B)."""
    n = a_mat.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = a_mat * h
    aug[:n, n] = b_vec * h
    e = _expm(aug)
    return e[:n, :n], e[:n, n]


def discretise(plant: Plant, dt: float):
    """The plant at step dt as (num, den, whole_steps): A(q^-1) y = q^-(1 + whole_steps) B(q^-1) u,
    num = (b0, b1, b2), den = (1, a1, a2) (PX4's ArxRls<2, 2, 1> form), exact with a zero-order
    hold.  The delay d = whole_steps dt + f, 0 <= f < dt: during the first f of each step the
    previous input still acts, so x[k+1] = Phi x[k] + Gamma(dt - f) u[k] + Phi(dt - f) Gamma(f) u[k-1]."""
    whole = int(math.floor(plant.d / dt + 1e-9))
    frac = plant.d - whole * dt
    a_mat, b_vec = _state_space(plant)
    phi, _ = _zoh(a_mat, b_vec, dt)
    phi_rest, gamma_now = _zoh(a_mat, b_vec, dt - frac)
    _, gamma_frac = _zoh(a_mat, b_vec, frac) if frac > 0.0 else (None, np.zeros_like(b_vec))
    gamma_prev = phi_rest @ gamma_frac
    if phi.shape[0] == 2:
        den = (1.0, -float(np.trace(phi)), float(np.linalg.det(phi)))

        def poly(gamma):  # C adj(zI - Phi) Gamma = gamma0 z + (Phi01 gamma1 - Phi11 gamma0)
            return float(gamma[0]), float(phi[0, 1] * gamma[1] - phi[1, 1] * gamma[0])
    else:
        den = (1.0, -float(phi[0, 0]), 0.0)

        def poly(gamma):
            return float(gamma[0]), 0.0
    c1_now, c0_now = poly(gamma_now)
    c1_prev, c0_prev = poly(gamma_prev)
    num = (c1_now, c0_now + c1_prev, c0_prev)
    return num, den, whole


# ====================================================================== the loop, simulated and in frequency
@dataclass(frozen=True)
class Pid:
    """One discrete PID as an autopilot runs it each step h (see the module docstring)."""
    p: float
    i: float
    d: float
    ff: float = 0.0
    d_on_error: bool = False        # ArduPilot: de/dt; PX4: -dw/dt
    d_cutoff_hz: float = 0.0        # low-pass on the derivative, 0 = none
    target_cutoff_hz: float = 0.0   # ArduPilot FLTT


def _alpha(cutoff_hz: float, h: float) -> float:
    """First-order low-pass coefficient, as AP's LowPassFilter / PX4's AlphaFilter (1 when off)."""
    if cutoff_hz <= 0.0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return h / (h + rc)


def _pid_frequency(pid: Pid, z: np.ndarray, h: float) -> np.ndarray:
    """C(z) of the feedback path (u = -C y for r = 0), as the step simulation runs it."""
    zi = 1.0 / z
    filt = _alpha(pid.d_cutoff_hz, h) / (1.0 - (1.0 - _alpha(pid.d_cutoff_hz, h)) * zi)
    return pid.p + pid.i * h * zi / (1.0 - zi) + pid.d * filt * (1.0 - zi) / h


def _plant_frequency(num, den, whole: int, z: np.ndarray) -> np.ndarray:
    zi = 1.0 / z
    return zi ** (1 + whole) * (num[0] + num[1] * zi + num[2] * zi ** 2) / (den[0] + den[1] * zi + den[2] * zi ** 2)


def _margins(loop: np.ndarray, w: np.ndarray):
    """(phase margin deg, gain margin dB, crossover rad/s) of L on the grid w (increasing)."""
    mag = np.abs(loop)
    phase = np.degrees(np.unwrap(np.angle(loop)))
    # the unwrapped phase starts within (-360, 0]: a loop with integrators starts at -90 or -180
    phase -= 360.0 * math.ceil(phase[0] / 360.0)
    above = mag >= 1.0
    cross = np.nonzero(above[:-1] & ~above[1:])[0]
    if cross.size == 0:
        return None, None, None
    k = int(cross[-1])  # the last downward crossing: the bandwidth of the loop
    f = (0.0 - math.log(mag[k])) / (math.log(mag[k + 1]) - math.log(mag[k]))
    wc = float(w[k] + f * (w[k + 1] - w[k]))
    pm = float(180.0 + phase[k] + f * (phase[k + 1] - phase[k]))
    gm = None
    below = phase[k + 1:] <= -180.0
    if below.any():
        j = k + 1 + int(np.argmax(below))
        gm = float(-20.0 * math.log10(max(mag[j], 1e-300)))
    return pm, gm, wc


def _simulate_pid(pid: Pid, num, den, whole: int, h: float, seconds: float) -> np.ndarray:
    """Unit rate step response y[k] of the sampled loop (exact at the samples)."""
    n = int(round(seconds / h))
    y = np.zeros(n)
    u_hist = [0.0] * (4 + whole)   # u[k-1], u[k-2], ... newest first
    a1, a2 = den[1], den[2]
    b0, b1, b2 = num
    integ = 0.0
    dfilt = 0.0
    rfilt = 0.0
    e_prev = 0.0
    y_prev = 0.0
    alpha_d = _alpha(pid.d_cutoff_hz, h)
    alpha_t = _alpha(pid.target_cutoff_hz, h)
    y1 = y2 = 0.0
    for k in range(n):
        # plant: y[k] from past inputs (one step of hold, plus the whole steps of delay)
        yk = -a1 * y1 - a2 * y2 + b0 * u_hist[whole] + b1 * u_hist[whole + 1] + b2 * u_hist[whole + 2]
        y[k] = yk
        y2, y1 = y1, yk
        # controller on this sample
        rfilt += alpha_t * (1.0 - rfilt)
        r = rfilt
        e = r - yk
        if pid.d_on_error:
            deriv = (e - e_prev) / h if k > 0 else 0.0
            dfilt += alpha_d * (deriv - dfilt)
            u = pid.p * e + integ + pid.d * dfilt + pid.ff * r
        else:
            deriv = (yk - y_prev) / h if k > 0 else 0.0
            dfilt += alpha_d * (deriv - dfilt)
            u = pid.p * e + integ - pid.d * dfilt + pid.ff * r
        integ += pid.i * e * h
        e_prev, y_prev = e, yk
        u_hist.insert(0, u)
        u_hist.pop()
    return y


def _closed_loop_stable(c_num, c_den, num, den, whole: int) -> bool:
    """All roots of D_c D_g + q^-(1 + whole) N_c N_g inside the unit circle (polynomials in q^-1)."""
    char = np.convolve(c_den, den)
    loop = np.convolve(np.concatenate([np.zeros(1 + whole), c_num]), num)
    size = max(len(char), len(loop))
    poly = np.pad(char, (0, size - len(char))) + np.pad(loop, (0, size - len(loop)))
    poly = np.trim_zeros(poly, "b")
    roots = np.roots(poly)  # coefficients of z^N ... z^0 once multiplied by z^N
    return bool(roots.size == 0 or np.max(np.abs(roots)) < 1.0 - 1e-9)


def _pid_polynomials(pid, h: float):
    """C(q^-1) = N_c / D_c of the feedback path of ``Pid``: P + I h q^-1 / (1 - q^-1) + D F (1 - q^-1) / h,
    F = alpha / (1 - (1 - alpha) q^-1) the derivative's low-pass (no integrator factor when I = 0,
    so that no pole at z = 1 is cancelled in the characteristic polynomial)."""
    al = _alpha(pid.d_cutoff_hz, h)
    diff = np.array([1.0, -1.0])
    filt = np.array([1.0, -(1.0 - al)])
    if pid.i == 0.0:
        return pid.p * filt + pid.d * al / h * diff, filt
    c_den = np.convolve(diff, filt)
    c_num = (pid.p * c_den + np.convolve([0.0, pid.i * h], filt)
             + pid.d * al / h * np.convolve(diff, diff))
    return c_num, c_den


def _step_figures(y: np.ndarray, h: float):
    """(rise time 10-90 % of the final value 1, overshoot fraction, settled) of a unit step."""
    if not np.all(np.isfinite(y)) or np.max(np.abs(y)) > 1e3:
        return None, float("inf"), False
    tail = y[int(0.8 * len(y)):]
    stable = bool(np.max(np.abs(tail - 1.0)) < 0.05)

    def first_at(level):
        idx = np.nonzero(y >= level)[0]
        if idx.size == 0:
            return None
        k = int(idx[0])
        if k == 0:
            return 0.0
        return (k - 1 + (level - y[k - 1]) / (y[k] - y[k - 1])) * h  # linear between the samples

    t10, t90 = first_at(0.1), first_at(0.9)
    rise = None if t10 is None or t90 is None else t90 - t10
    return rise, max(0.0, float(np.max(y)) - 1.0), stable


def _frequency_grid(h: float) -> np.ndarray:
    return np.logspace(-2.0, math.log10(0.999 * math.pi / h), 3000)


def closed_loop_check(plant: Plant, pid: Pid, loop_rate_hz: float, target_rise_time_s: float,
                      seconds: float = 2.0, assumptions=()) -> Check:
    """Step figures and margins of ``pid`` around ``plant`` sampled at ``loop_rate_hz``."""
    h = 1.0 / loop_rate_hz
    num, den, whole = discretise(plant, h)
    y = _simulate_pid(pid, num, den, whole, h, max(seconds, 10.0 * target_rise_time_s))
    rise, overshoot, _settled = _step_figures(y, h)
    stable = _closed_loop_stable(*_pid_polynomials(pid, h), num, den, whole)
    w = _frequency_grid(h)
    z = np.exp(1j * w * h)
    pm, gm, wc = _margins(_pid_frequency(pid, z, h) * _plant_frequency(num, den, whole, z), w)
    return Check(rise, target_rise_time_s, overshoot, pm, gm, wc, stable, tuple(assumptions))


def _assumptions(model: AxisModel) -> tuple[str, ...]:
    out = []
    if not model.identified.get("lag", model.time_constant_s is not None) or model.time_constant_s is None:
        assumed = (f"{1000 * model.lag_assumed_s:.0f} ms (the fit or the shortest lag the log could tell, the "
                   "longer)" if model.lag_assumed_s else "none")
        out.append(f"lag not identified ({model.reasons.get('lag', 'no value')}): the check assumes {assumed}")
    if model.delay_s is None:
        out.append("the loop's delays are inside the lag (a first-order lag stands for both): no separate delay")
    if not model.identified.get("damping", model.damping_per_s is not None) or model.damping_per_s is None:
        out.append("damping not identified: the check assumes none")
    return tuple(out)


def _no_suggestion(model: AxisModel) -> str | None:
    if model.effectiveness is None or not model.identified.get("effectiveness", False):
        return "effectiveness not identified: " + (model.reasons.get("effectiveness") or "no value")
    if not math.isfinite(model.effectiveness) or model.effectiveness <= 0.0:
        return f"effectiveness {model.effectiveness!r} rad/s^2 per unit is not positive"
    return None


def _search(fn, lo: float, hi: float, target: float, increasing: bool = True, iterations: int = 24):
    """x in [lo, hi] (log-spaced bisection) with fn(x) = target; fn monotonic; None if out of reach."""
    f_lo, f_hi = fn(lo), fn(hi)
    if f_lo is None or f_hi is None:
        return None
    if increasing and not f_lo <= target <= f_hi or not increasing and not f_hi <= target <= f_lo:
        return None
    for _ in range(iterations):
        mid = math.sqrt(lo * hi)
        f_mid = fn(mid)
        if f_mid is None:
            return None
        if (f_mid < target) == increasing:
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


# ====================================================================== PX4 and ArduPilot
def _gmvc_pid(plant: Plant, sigma: float, model_dt: float, d_on_error: bool, d_cutoff: float,
              target_cutoff: float, feed_forward: bool, i_scale: float = 1.0) -> Pid:
    num, den, _whole = discretise(plant, model_dt)  # the ARX form has one step of delay
    kc, ki, kd = compute_pid_gmvc(num, den, model_dt, sigma, 0.0, 0.7)
    if -0.001 < kd < 0.0:
        kd = 0.0  # as the autotune: no D just below zero
    # the input that holds a rate against the damping; never negative (MC_*RATE_FF and ATC_RAT_*_FF
    # have a minimum of 0, and a damping below zero is no plant: Plant.from_axis leaves it out)
    ff = max(plant.a, 0.0) / plant.b if feed_forward else 0.0
    return Pid(kc, kc * ki * i_scale, kc * kd, ff, d_on_error, d_cutoff, target_cutoff)


# The minimum-variance law is an I-PD law (P and D on the measurement); PX4's and ArduPilot's rate
# loops put P on the error, which adds the PI zero's overshoot when the integral is fast against the
# crossover (a slow axis: yaw).  Then the integral gain is halved, and sigma searched again.
I_SCALES = (1.0, 0.5, 0.25, 0.125)


def _design_gmvc(plant: Plant, target: float, loop_rate_hz: float, model_dt: float, **structure):
    """The GMVC design whose closed loop rises in ``target`` (sigma searched) and passes its
    check, with the integral reduced (I_SCALES) until it does; (pid, sigma, i_scale)."""
    h = 1.0 / loop_rate_hz
    num, den, whole = discretise(plant, h)
    best = None
    for i_scale in I_SCALES:
        def rise(sigma):
            pid = _gmvc_pid(plant, sigma, model_dt, **structure, i_scale=i_scale)
            if not _closed_loop_stable(*_pid_polynomials(pid, h), num, den, whole):
                return 0.0  # too aggressive: a longer sigma
            y = _simulate_pid(pid, num, den, whole, h, max(2.0, 10.0 * target))
            rise_s = _step_figures(y, h)[0]
            return float("inf") if rise_s is None else rise_s  # too slow to reach 90 % in the window

        sigma = _search(rise, 0.01, 1.0, target, increasing=True)
        if sigma is None:  # out of reach at the design's limits: the nearest one, its check says so
            sigma = 0.01 if rise(0.01) > target else 1.0
        pid = _gmvc_pid(plant, sigma, model_dt, **structure, i_scale=i_scale)
        best = (pid, sigma, i_scale)
        if closed_loop_check(plant, pid, loop_rate_hz, target).passed:
            break
    return best


def design_px4(axes, rise_time_s: float = PX4_RISE_TIME_S, loop_rate_hz: float = 400.0,
               model_dt_s: float = PX4_MODEL_DT_S, d_cutoff_hz: float = PX4_DGYRO_CUTOFF_HZ):
    """PX4 rate gains (MC_ROLLRATE_P/I/D/K/FF, MC_PITCHRATE_*, MC_YAWRATE_*) and a check per axis.

    axes: AxisModel per axis (a sequence or a dict by axis name).  Returns (params, checks):
    checks[axis] is a dict (Check.as_dict plus the design's sigma) or {"suggestion": None,
    "reason": ...} for an axis whose effectiveness is not identified."""
    params, checks = {}, {}
    for model in _by_axis(axes):
        reason = _no_suggestion(model)
        if reason:
            checks[model.axis] = {"suggestion": None, "reason": reason}
            continue
        plant = Plant.from_axis(model)
        target = max(PX4_YAW_RISE_MIN_S, rise_time_s) if model.axis == "yaw" else rise_time_s
        structure = dict(d_on_error=False, d_cutoff=d_cutoff_hz, target_cutoff=0.0, feed_forward=True)
        pid, sigma, i_scale = _design_gmvc(plant, target, loop_rate_hz, model_dt_s, **structure)
        check = closed_loop_check(plant, pid, loop_rate_hz, target, assumptions=_assumptions(model))
        prefix = PX4_AXIS[model.axis]
        params.update({prefix + "P": pid.p, prefix + "I": pid.i, prefix + "D": pid.d, prefix + "K": 1.0,
                       prefix + "FF": pid.ff})
        checks[model.axis] = {**check.as_dict(), "gmvc_sigma_s": sigma, "integral_scale": i_scale,
                              "loop_rate_hz": loop_rate_hz}
    return params, checks


def design_ardupilot(axes, loop_rate_hz: float = 400.0, rise_time_s: float = PX4_RISE_TIME_S,
                     yaw_rise_time_s: float = PX4_YAW_RISE_MIN_S, model_dt_s: float = PX4_MODEL_DT_S):
    """ArduPilot rate gains (ATC_RAT_RLL_/PIT_/YAW_ P, I, D, FF, FLTT, FLTD, FLTE) and a check per
    axis, as ``design_px4`` returns them; units in the module docstring."""
    params, checks = {}, {}
    for model in _by_axis(axes):
        reason = _no_suggestion(model)
        if reason:
            checks[model.axis] = {"suggestion": None, "reason": reason}
            continue
        plant = Plant.from_axis(model)
        target = yaw_rise_time_s if model.axis == "yaw" else rise_time_s
        structure = dict(d_on_error=True, d_cutoff=AP_FLTD_HZ, target_cutoff=AP_FLTT_HZ, feed_forward=True)
        pid, sigma, i_scale = _design_gmvc(plant, target, loop_rate_hz, model_dt_s, **structure)
        check = closed_loop_check(plant, pid, loop_rate_hz, target, assumptions=_assumptions(model))
        prefix = AP_AXIS[model.axis]
        params.update({prefix + "P": pid.p, prefix + "I": pid.i, prefix + "D": pid.d, prefix + "FF": pid.ff,
                       prefix + "FLTT": AP_FLTT_HZ, prefix + "FLTD": AP_FLTD_HZ, prefix + "FLTE": 0.0})
        checks[model.axis] = {**check.as_dict(), "gmvc_sigma_s": sigma, "integral_scale": i_scale,
                              "loop_rate_hz": loop_rate_hz}
    return params, checks


# ====================================================================== ARC
def _simulate_arc(plant: Plant, p_gain: float, ref_tau: float, mot_tau: float, h: float, seconds: float):
    """Unit step of the MRAC loop with the estimates converged: u = P (w_m - w) + (dw_ref/dt +
    a w_ref) / b, the reference model 1 / (ref_tau s + 1) giving w_ref, w_m = w_ref through the
    actuator model 1 / (mot_tau s + 1) (pseudo-hedge, thesis sec. 5.3.2), the feed-forwards
    J dw_ref/dt (F J_hat, eq. 5.21) and D w_ref (ARC_DAMP = 1, docs/adaptation.md sec. 6) in torque
    divided by tau_auth = b J (D / tau_auth = a / b); both filters integrated exactly. Without
    D w_ref the P term alone would hold the damping, P b / (P b + a) of the step: 7 % short on an
    identified Hummingbird, and the rise never reached."""
    num, den, whole = discretise(plant, h)
    n = int(round(seconds / h))
    y = np.zeros(n)
    u_hist = [0.0] * (4 + whole)
    a1, a2 = den[1], den[2]
    b0, b1, b2 = num
    k_ref = 1.0 - math.exp(-h / ref_tau)
    k_mot = 1.0 - math.exp(-h / mot_tau) if mot_tau > 0.0 else 1.0
    w_ref = w_m = 0.0
    y1 = y2 = 0.0
    for k in range(n):
        yk = -a1 * y1 - a2 * y2 + b0 * u_hist[whole] + b1 * u_hist[whole + 1] + b2 * u_hist[whole + 2]
        y[k] = yk
        y2, y1 = y1, yk
        dw_ref = (1.0 - w_ref) / ref_tau
        w_ref += k_ref * (1.0 - w_ref)
        w_m += k_mot * (w_ref - w_m)
        u = p_gain * (w_m - yk) + (dw_ref + plant.a * w_ref) / plant.b
        u_hist.insert(0, u)
        u_hist.pop()
    return y


def _arc_margins(plant: Plant, p_gain: float, h: float):
    num, den, whole = discretise(plant, h)
    w = _frequency_grid(h)
    z = np.exp(1j * w * h)
    return _margins(p_gain * _plant_frequency(num, den, whole, z), w)


def _arc_phase_margin(plant: Plant, p_gain: float, h: float) -> float:
    """The P loop's phase margin, deg: 180 when its gain stays below 1 (no crossover), -180 when
    it never falls below 1 up to the Nyquist rate (a gain far past any margin). Both read as
    "no crossover" from the margins alone, and the search for ARC_K then stopped at its lower end
    (ARC_K = 1e-4 on a model whose loop gain at 1e3 was 2e5)."""
    pm, _gm, _wc = _arc_margins(plant, p_gain, h)
    if pm is not None:
        return pm
    num, den, whole = discretise(plant, h)
    w_top = _frequency_grid(h)[-1:]
    gain_top = abs(p_gain * _plant_frequency(num, den, whole, np.exp(1j * w_top * h))[0])
    return -180.0 if gain_top >= 1.0 else 180.0


def design_arc(axes, rise_time_s: float = PX4_RISE_TIME_S, loop_rate_hz: float = 1000.0,
               design_phase_margin_deg: float = 60.0):
    """ARC's own suggestion (ARC_K, ARC_GAMMA, ARC_MOT_TAU, ARC_REF_TAU, ARC_J*_INIT) and a check
    per axis; needs the absolute inertia (ARC_K is in N m / (rad/s)).  Returns (params, checks)."""
    models = _by_axis(axes)
    h = 1.0 / loop_rate_hz
    checks, usable = {}, []
    for model in models:
        reason = _no_suggestion(model)
        if reason is None and (model.inertia_kg_m2 is None or not model.identified.get("inertia", True)):
            reason = "inertia not identified (needs the rotor geometry and the mass): ARC_K is in N m / (rad/s)"
        if reason:
            checks[model.axis] = {"suggestion": None, "reason": reason}
        else:
            usable.append(model)
    if not usable:
        return {}, checks
    k_axis = {}
    for model in usable:
        plant = Plant.from_axis(model)
        tau_auth = plant.b * model.inertia_kg_m2

        def pm_of(p):
            return _arc_phase_margin(plant, p, h)
        p = _search(pm_of, 1e-4, 1e3, design_phase_margin_deg, increasing=False)
        k_axis[model.axis] = (p if p is not None else 1e-4) * tau_auth
    k_gain = min(k_axis.values())
    lags = [Plant.from_axis(m).T + (m.delay_s or 0.0) for m in usable]
    mot_tau = max(lags)
    # the law's actuator model: the identified lag; where the log identifies none, -1 (learnt in
    # flight) is suggested and the check runs with the lag the design assumed
    identified_lag = all(m.identified.get("lag", m.time_constant_s is not None) and m.time_constant_s
                         for m in usable)
    roll_pitch = [m for m in usable if m.axis != "yaw"] or usable

    def rise_of(ref_tau):
        worst = None
        for m in roll_pitch:
            plant = Plant.from_axis(m)
            y = _simulate_arc(plant, k_gain / (plant.b * m.inertia_kg_m2), ref_tau, mot_tau, h,
                              max(2.0, 10.0 * ref_tau))
            rise, _o, stable = _step_figures(y, h)
            if not stable or rise is None:
                return None
            worst = rise if worst is None else max(worst, rise)
        return worst
    ref_tau = _search(rise_of, 0.005, 5.0, rise_time_s, increasing=True) or 0.1
    params = {"ARC_K": k_gain, "ARC_GAMMA": k_gain, "ARC_MOT_TAU": mot_tau if identified_lag else -1.0,
              "ARC_REF_TAU": ref_tau, "ARC_DAMP": 1}
    for model in usable:
        plant = Plant.from_axis(model)
        p_gain = k_gain / (plant.b * model.inertia_kg_m2)
        y = _simulate_arc(plant, p_gain, ref_tau, mot_tau, h, max(2.0, 10.0 * ref_tau))
        rise, overshoot, _settled = _step_figures(y, h)
        num, den, whole = discretise(plant, h)
        stable = _closed_loop_stable(np.array([p_gain]), np.array([1.0]), num, den, whole)
        pm, gm, wc = _arc_margins(plant, p_gain, h)
        check = Check(rise, rise_time_s, overshoot, pm, gm, wc, stable, _assumptions(model))
        checks[model.axis] = {**check.as_dict(), "loop_rate_hz": loop_rate_hz}
        params[ARC_INIT[model.axis]] = float(model.inertia_kg_m2)
    return params, checks


def _by_axis(axes) -> list[AxisModel]:
    models = list(axes.values()) if isinstance(axes, dict) else list(axes)
    return sorted(models, key=lambda m: AXES.index(m.axis))


# ====================================================================== parameter files
MAV_PARAM_TYPE = {"INT32": 6, "REAL32": 9}


def format_param_file(params: dict, system_id: int = 1, component_id: int = 1, qgc: bool = True,
                      header: str = "Rate-loop gains designed from an identified model") -> str:
    """The text of a parameter file: QGroundControl's (one ``SYSID<TAB>COMPID<TAB>NAME<TAB>VALUE<TAB>TYPE``
    line per parameter, TYPE the MAV_PARAM_TYPE: 9 REAL32, 6 INT32 for ARC's integer parameters)
    or, with ``qgc`` False, MAVProxy's / ArduPilot's ``NAME VALUE``."""
    from protocol.params import PARAMS

    types = {p.name: p.type for p in PARAMS}
    lines = [f"# {header}"]
    for name, value in params.items():
        if not isinstance(name, str) or not name or len(name) > 16 or any(c.isspace() for c in name):
            raise ValueError(f"{name!r}: not a MAVLink parameter name (1..16 characters, no spaces)")
        if not math.isfinite(float(value)):
            raise ValueError(f"{name}: {value!r} is not a finite number")
    if qgc:
        lines += ["#", "# Vehicle-Id Component-Id Name Value Type"]
        for name in sorted(params):
            kind = types.get(name, "REAL32")
            value = float(params[name])
            text = str(int(round(value))) if kind == "INT32" else f"{value:.9g}"
            lines.append(f"{system_id}\t{component_id}\t{name}\t{text}\t{MAV_PARAM_TYPE[kind]}")
    else:
        lines += [f"{name:<16} {float(params[name]):.9g}" for name in sorted(params)]
    return "\n".join(lines) + "\n"


def write_param_file(params: dict, path, system_id: int = 1, component_id: int = 1) -> None:
    """Write ``params`` for QGroundControl (``.params``, the default) or MAVProxy (``.parm``/``.param``)."""
    qgc = not str(path).lower().endswith((".parm", ".param"))
    text = format_param_file(params, system_id, component_id, qgc=qgc)
    with open(path, "w", encoding="ascii") as f:
        f.write(text)
