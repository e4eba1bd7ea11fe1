"""Scenario definitions and the figures computed from a run (pure: no processes, no sockets).

The thesis's simulation cases (sec. 5.3.1-5.3.3) are a vehicle whose rotational dynamics alone
integrate: a frictionless gimbal test stand.  ``hover`` is a whole flight: take off, calibrate,
hover.  The runner (``sim.scenario_run``) starts the simulator and the onboard process as two
processes over loopback MAVLink and listens to the onboard's GCS telemetry like a ground station.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    vehicle: str = "hummingbird"
    duration: float = 70.0          # simulated seconds
    test_stand: bool = False        # rotational dynamics only (thesis cases I-III)
    motor_dynamics: bool = True
    gyro_noise: float | None = None  # rad/s 1-sigma, None: the vehicle file's
    gyro_quantization: float | None = None
    rate_hz: float = 1000.0
    params: dict = field(default_factory=dict)
    thesis: str = ""                # what the thesis reports for the same case


# The thesis's gains for cases I-III: K = 1, Gamma = 1 (fig. 5.3, 5.6, 5.8).
_THESIS_GAINS = {"ARC_K": 1.0, "ARC_GAMMA": 1.0}

SCENARIOS = {
    "case1": Scenario(
        "case1", "thesis sec. 5.3.1: parametric uncertainty only (rotational dynamics, ideal rotors)",
        test_stand=True, motor_dynamics=False, gyro_noise=0.0,
        params={**_THESIS_GAINS, "ARC_MOT_TAU": 0.0},
        thesis="fig. 5.3: tracking error and estimate converge in about 5 s, no drift"),
    "case2": Scenario(
        "case2", "thesis sec. 5.3.2: plus actuator dynamics (PT1, T = 0.05 s, K = 0.9)",
        test_stand=True, motor_dynamics=True, gyro_noise=0.0, params=dict(_THESIS_GAINS),
        thesis="fig. 5.6: estimates converge to the true values, do not drift"),
    "case3": Scenario(
        "case3", "thesis sec. 5.3.3: plus gyro noise (0.02 rad/s 1-sigma per sample)",
        test_stand=True, motor_dynamics=True, gyro_noise=0.02, params=dict(_THESIS_GAINS),
        thesis="fig. 5.8: converge, then drift slightly once the axes are no longer excited"),
    "hover": Scenario(
        "hover", "take off to 1.5 m, calibrate each axis in turn, hover (whatever vehicle file is given)",
        duration=40.0,
        thesis="fig. 5.14: in flight the inertia converged after about 40 s"),
}


def error_pct(estimate, truth):
    """Relative error in percent per element; products of inertia relative to the largest diagonal."""
    scale_products = max(abs(x) for x in truth[:3])
    out = []
    for i, (e, t) in enumerate(zip(estimate, truth)):
        ref = abs(t) if i < 3 else scale_products
        out.append(100.0 * (e - t) / ref if ref > 0 else float("nan"))
    return out


def time_to_within(times, values, truth, pct, ref=None):
    """First time after which ``values`` stays within pct % of ``truth`` to the end; None if never."""
    ref = abs(truth) if ref is None else ref
    if not times or ref == 0:
        return None
    entered = None
    for t, v in zip(times, values):
        ok = math.isfinite(v) and abs(v - truth) <= pct / 100.0 * ref
        if ok and entered is None:
            entered = t
        elif not ok:
            entered = None
    return entered


def rms(values):
    values = [v for v in values if math.isfinite(v)]
    if not values:
        return float("nan")
    return math.sqrt(sum(v * v for v in values) / len(values))


def inertia_summary(truth, times, history, rate_errors, diverge_rate=2.0):
    """The inertia part of the scenario JSON.

    truth: 3 or 6 true values; history: list of estimate vectors at ``times``;
    rate_errors: list of (e_p, e_q, e_r) samples.
    """
    n = len(truth)
    final = list(history[-1][:n]) if history else [float("nan")] * n
    scale = max(abs(x) for x in truth[:3])
    t5 = [time_to_within(times, [h[i] for h in history], truth[i], 5.0, None if i < 3 else scale)
          for i in range(n)]
    track = [rms([e[i] for e in rate_errors]) for i in range(3)]
    worst = max((max(abs(x) for x in e) for e in rate_errors), default=float("nan"))
    diverged = (not all(math.isfinite(x) for x in final)) or not math.isfinite(worst) or worst > diverge_rate
    return {
        "inertia_true": list(truth),
        "inertia_estimate": final,
        "inertia_error_pct": error_pct(final, truth),
        "time_to_5pct_s": t5,
        "tracking_rms": track,
        "tracking_max": worst,
        "diverged": bool(diverged),
    }
