"""Scenario definitions and the figures computed from a run (pure: no processes, no sockets).

The thesis's simulation cases (sec. 5.3.1-5.3.3) are a vehicle whose rotational dynamics alone
integrate: a frictionless gimbal test stand.  ``hover`` is a whole flight: take off, calibrate,
hover.  The runner (``harness.scenarios.run``) starts the simulator and the onboard process as two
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
    accel_noise: float | None = None  # m/s^2 1-sigma, None: the vehicle file's
    payload: tuple = ()             # ({"time", "action", "mass", ...}, ...) added to the vehicle file
    payload_fraction: float = 0.0   # pick up this fraction of the vehicle's mass at payload[0]["time"]
    rate_hz: float = 1000.0
    params: dict = field(default_factory=dict)
    thesis: str = ""                # what the thesis reports for the same case



def vehicle_options(scenario: Scenario) -> dict:
    """The simulator's options of a scenario, as ``sim.vehicle.Vehicle`` keywords (None: the vehicle
    file's value).  ``harness.scenarios.run.sim_command`` turns them into arc-sim's flags."""
    return {"rotational_only": scenario.test_stand, "motor_dynamics": scenario.motor_dynamics,
            "gyro_noise": scenario.gyro_noise, "gyro_quantization": scenario.gyro_quantization,
            "accel_noise": scenario.accel_noise}

# The thesis's law and gains for cases I-III: K = 1, Gamma = 1 (fig. 5.3, 5.6, 5.8), the plain
# gradient law eq. 5.20 (ARC_NORM = 0: these cases reproduce the thesis, not the normalised default;
# on the test stand there is no attitude loop and Gamma = 1 is well inside the limit).  The bursting
# and composite cases (K = 0.1) run the plain law too: the normalised law reads Gamma per unit of K
# (docs/adaptation.md), so K = Gamma = 0.1 would learn ten times slower.
# The thesis's actuator model is pinned too (T = 0.05 s, sec. 5.3.2), not learnt (ARC_MOT_TAU < 0),
# and its rotational model eq. 5.1 (ARC_DAMP = 0: no learnt damping or bias columns), and the law's
# own gradient as the estimator (ARC_EST = 0, not the least-squares rate model).
_THESIS_GAINS = {"ARC_K": 1.0, "ARC_GAMMA": 1.0, "ARC_NORM": 0.0, "ARC_MOT_TAU": 0.05, "ARC_DAMP": 0, "ARC_EST": 0}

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
    "mass-hover": Scenario(
        "mass-hover", "thesis sec. 6.3 case I: mass RLS, hover form, m = 0.298 kg from 1 kg, P0 = 1, R = 1e-3",
        duration=20.0, gyro_noise=0.005, accel_noise=0.03,
        params={"MASS_INIT": 1.0, "MASS_P0": 1.0, "MASS_R": 1e-3, "MASS_MODE": 1},
        thesis="fig. 6.2: converges instantly in simulation; fig. 6.4: 0.295 kg (0.294 weighed) in about 2 s in flight"),
    "mass-kn-wrong": Scenario(
        "mass-kn-wrong", "thesis sec. 6.3 case II: the mass estimator's kn wrong by six orders of magnitude",
        duration=20.0, gyro_noise=0.005, accel_noise=0.03,
        params={"MASS_INIT": 1.0, "MASS_P0": 1.0, "MASS_R": 1e-3, "MASS_MODE": 1, "MASS_KN": 8.3929e-12},
        thesis="fig. 6.2 (green): the estimate drifts away; here it is flagged and the feed-forward falls back"),
    "payload": Scenario(
        "payload", "hover, pick up 50 % of the vehicle's mass at 20 s, drop it at 40 s (thesis fig. 7.2/7.3)",
        duration=60.0, gyro_noise=0.005, accel_noise=0.03,
        payload=({"time": 20.0, "action": "pickup"}, {"time": 40.0, "action": "drop"}), payload_fraction=0.5,
        thesis="sec. 7.2.2 / fig. 7.3 (Mellinger et al.): RLS with a forgetting factor follows payload changes"),
    "bursting": Scenario(
        "bursting", "thesis sec. 5.3.4: gyro quantisation, only yaw excited (square pulses), K = 0.1, Gamma = 0.1, "
        "600 s; reference model 0.5 s (the tracking error of thesis fig. 5.10 stays within 0.4 rad/s)",
        test_stand=True, duration=600.0, gyro_noise=0.005, gyro_quantization=0.01,
        params={"ARC_K": 0.1, "ARC_GAMMA": 0.1, "ARC_REF_TAU": 0.5, "ARC_CAL_AXES": 4, "ARC_CAL_SHAPE": 1,
                "ARC_CAL_LOOP": 1, "ARC_MON": 1, "ARC_NORM": 0.0, "ARC_MOT_TAU": 0.05, "ARC_DAMP": 0,
                "ARC_EST": 0},
        thesis="fig. 5.9: the estimates drift, bursting after about 600 s; fig. 5.10: with the dead-zone Jzz converges"),
    "composite": Scenario(
        "composite", "thesis sec. 5.3.5: MRAC and composite adaptation on the same inputs and noise (two runs, same seed)",
        test_stand=True, duration=19.0, gyro_noise=0.005,
        params={"ARC_K": 0.1, "ARC_GAMMA": 0.1, "ARC_GAMMA_RLS": 200.0, "ARC_NORM": 0.0, "ARC_MOT_TAU": 0.05,
                "ARC_DAMP": 0, "ARC_EST": 0},
        thesis="fig. 5.12: composite adaptation's tracking error about half of MRAC's"),
    "products": Scenario(
        "products", "full inertia tensor: the six-parameter law (eq. 5.3/5.4) on a vehicle with products of inertia",
        vehicle="hummingbird_products", test_stand=True, duration=60.0, gyro_noise=0.0,
        params={"ARC_PARAMS": 6, "ARC_K": 1.0, "ARC_GAMMA": 0.2, "ARC_CAL_SHAPE": 2, "ARC_CAL_LOOP": 1},
        thesis="sec. 5.1, 7.1.1: the law can estimate the off-diagonal elements too (not shown in the thesis)"),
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


def mass_summary(mass_t, mass_rows, truth_rows, events, altitude_sp=1.5):
    """The mass part of the scenario JSON.

    mass_t, mass_rows: ARC_MASS telemetry (time, (mass, variance, flags)); truth_rows: the
    simulator's truth log (t, mass, pos...); events: payload event times (s).
    """
    if not mass_rows or not truth_rows:
        return {}
    flags = [row[2] for row in mass_rows]
    estimates = [row[0] for row in mass_rows]
    truth_final = truth_rows[-1]["mass"]
    # learning starts at the first sample that is learning or has left the initial value
    learning_start = next((t for t, f, m in zip(mass_t, flags, estimates)
                           if f & 1 or abs(m - estimates[0]) > 1e-6 * abs(estimates[0])), None)

    def truth_at(t):
        value = truth_rows[0]["mass"]
        for row in truth_rows:
            if row["t"] > t:
                break
            value = row["mass"]
        return value

    # time to 1 %: from the start of learning (lift-off) until the estimate stays within 1 % of the
    # truth of that phase (up to the first payload event, or the end)
    phase_end = events[0] if events else float("inf")
    phase = [(t, m) for t, m in zip(mass_t, estimates) if t < phase_end]
    first_truth = truth_at(learning_start or 0.0)
    t1 = time_to_within([t for t, _ in phase], [m for _, m in phase], first_truth, 1.0)
    out = {
        "mass_true": truth_final,
        "mass_estimate": estimates[-1],
        "mass_error_pct": 100.0 * (estimates[-1] - truth_final) / truth_final,
        "mass_learning_start_s": learning_start,
        "mass_time_to_1pct_s": None if t1 is None or learning_start is None else max(0.0, t1 - learning_start),
        "mass_flagged": any(f & 2 for f in flags),
        "mass_fallback_used": any(f & 4 for f in flags),
        "mass_finite": all(math.isfinite(m) for m in estimates),
    }
    if events:
        reconverge, alt_err = [], []
        bounds = list(events) + [float("inf")]
        for k, start in enumerate(events):
            window = [(t, m) for t, m in zip(mass_t, estimates) if start <= t < bounds[k + 1]]
            new_truth = truth_at(start + 0.01)
            tk = time_to_within([t for t, _ in window], [m for _, m in window], new_truth, 1.0)
            reconverge.append(None if tk is None else tk - start)
            alts = [-row["pos"][2] for row in truth_rows if start <= row["t"] < min(start + 5.0, bounds[k + 1])]
            alt_err.append(max((abs(a - altitude_sp) for a in alts), default=None))
        out["payload_reconverge_s"] = reconverge
        out["payload_altitude_error_m"] = alt_err
    return out
