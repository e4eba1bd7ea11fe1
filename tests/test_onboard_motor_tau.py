"""The motor time constant learnt in flight and handed to the rate law (ARC_MOT_TAU < 0)."""

import json
import math

import pytest

from tests.inproc import Flight
from tests.lag_plants import Pt1MotorsWithEsc, motor_commands
from onboard.core import OnboardCore
from onboard.airframe import load_airframe
from onboard.estimation.actuator_lag_from_rates import ActuatorLagFromRates, filter_coefficients
from onboard.estimation.motor_tau import MOTOR_TAU_PRIOR, SOURCE_ESC, SOURCE_RATES, MotorTauLearner
from onboard.node.persistence import check_state, learned_state
from onboard.node.telemetry import messages
from groundstation.model import Fleet
from groundstation.views import overview, summary
from protocol.dialect import mavlink
from protocol.params import PARAMS, by_name
from sim.cli import resolve_vehicle

HEXA = "hexa_untuned"          # motors T = 0.03 s; the law's prior is 0.05 s
T_TRUE = 0.03


def fly_until(f, seconds, watch=None):
    for _ in range(int(round(seconds / f.dt))):
        f.step()
        if watch is not None:
            watch(f.core)


# ------------------------------------------------------------------ the learner alone

def test_esc_blocks_identify_a_known_pt1_and_nan_samples_do_not_poison_it():
    # GIVEN PT1 motors (T = 30 ms, gains 0.8-1.1) with ESC at 250 Hz, fed through the learner's
    # per-ESC-sample block path, with a NaN speed and a NaN command every 50th step
    gains = [0.9, 0.8, 1.1, 1.0]
    plant = Pt1MotorsWithEsc(gains, [T_TRUE] * 4, 0.001, 4, seed=3)
    learner = MotorTauLearner(4, 900.0)
    t = 0.0
    for k, cmd in enumerate(motor_commands(15.0, 0.001, seed=2)):   # motors and models from rest
        n = plant.esc()
        if n is not None and k % 50 == 0:
            n = [math.nan] + n[1:]
        sent = list(cmd)
        if k % 50 == 1:
            sent[2] = math.nan
        learner.esc_step(t, sent, n)
        plant.step(cmd)
        t += 0.001
    learner.evaluate(t, with_esc=True)
    # THEN identified within 5 % (measured: 0.1 %, as fed sample by sample), from the ESC
    assert learner.identified, learner.reason
    assert learner.source == SOURCE_ESC
    assert abs(learner.estimate / T_TRUE - 1.0) < 0.05
    # AND no NaN reached the sums or the bank
    esc = learner.esc
    assert all(math.isfinite(x) for row in esc.bank for x in row)
    assert all(math.isfinite(x) for m in esc._s_nm for row in m for x in row)
    assert learner.rates.update((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), True) is False
    assert learner.rates.update((0.0, 0.0, 0.0), (0.0, -math.inf, 0.0), True) is False
    assert learner.rates._sub == 0 and not learner.rates._started


def test_the_block_filter_is_the_sample_by_sample_recursion():
    # GIVEN the rates estimator (filters every 10th sample) and the same F run sample by sample
    est = ActuatorLagFromRates(dt=0.001, decimation=10)
    phi, g0, g1 = filter_coefficients(est.lam, 0.001)
    x = [0.0, 0.0]
    u = [0.0, 0.0]
    w_prev = t_prev = None
    for k in range(203):
        w = math.sin(0.05 * k) + 0.1 * math.cos(1.3 * k)
        tau = 0.01 * math.cos(0.07 * k) + (0.002 if k % 7 == 0 else 0.0)
        est.update((w, 0.0, 0.0), (tau, 0.0, 0.0), learn=False)
        if w_prev is None:
            x, u = [w, 0.0], [tau, 0.0]
        else:
            x = [phi[0][0] * x[0] + phi[0][1] * x[1] + g0[0] * w_prev + g1[0] * (w - w_prev),
                 phi[1][0] * x[0] + phi[1][1] * x[1] + g0[1] * w_prev + g1[1] * (w - w_prev)]
            u = [phi[0][0] * u[0] + phi[0][1] * u[1] + g0[0] * t_prev,
                 phi[1][0] * u[0] + phi[1][1] * u[1] + g0[1] * t_prev]
        w_prev, t_prev = w, tau
        if k % 10 == 0 and k:     # a block ended at this sample: the states agree to rounding
            assert est._x1[0] == pytest.approx(x[0], rel=1e-9, abs=1e-12)
            assert est._x2[0] == pytest.approx(x[1], rel=1e-9, abs=1e-12)
            assert est._u1[0] == pytest.approx(u[0], rel=1e-9, abs=1e-12)
            assert est._u2[0] == pytest.approx(u[1], rel=1e-9, abs=1e-12)


# ------------------------------------------------------------------ wired into the core

def test_with_esc_the_core_identifies_the_motors_and_the_law_uses_it():
    # GIVEN the hexa with T = 30 ms, ARC_MOT_TAU at its default (learn), ESC at 250 Hz
    assert by_name("ARC_MOT_TAU").default < 0.0
    f = Flight(HEXA)
    assert f.core.mrac.actuator_tau == MOTOR_TAU_PRIOR
    # WHEN it takes off and hovers for 6 s (before the calibration manoeuvre)
    fly_until(f, 6.0)
    core, learner = f.core, f.core.motor_tau_learner
    # THEN T is identified from the ESC within 20 % and the law's actuator model uses it
    assert learner.identified and learner.source == SOURCE_ESC, learner.reason
    assert abs(learner.estimate / T_TRUE - 1.0) < 0.2
    assert core.mrac.actuator_tau == core.motor_tau
    assert core.motor_tau == pytest.approx(learner.estimate, rel=0.05)   # the switching hysteresis
    assert core.motor_tau_source == SOURCE_ESC
    assert any("motor T" in text for _, text in core.outbox)
    # AND ARC_ACTUATOR says so, and the ground station shows it
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    (msg,) = messages(core, "ARC_ACTUATOR", mav)
    frame = msg.pack(mav)
    fleet = Fleet()
    fleet.handle(mavlink.MAVLink(None).parse_buffer(heartbeat_frame(mav))[0], 0.0)
    fleet.handle(mavlink.MAVLink(None).parse_buffer(frame)[0], 0.0)
    v = fleet.first()
    data = summary(v, fleet.link, 0.0)
    assert data["motor_tau"] == pytest.approx(core.motor_tau, rel=1e-6)
    assert (data["motor_tau_source"], data["motor_tau_identified"]) == ("ESC", True)
    line = next(ln for ln in overview(v, fleet.link, 0.0).estimates if ln.label == "motor")
    assert line.value == f"T {1000 * core.motor_tau:.0f} ms" and line.note == "ESC, identified"


def heartbeat_frame(mav):
    return mav.heartbeat_encode(mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
                                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3, mavlink.MAV_STATE_ACTIVE).pack(mav)


def _fly_the_calibration_without_esc(saved=None, params=None):
    """The hexa without ESC telemetry through its calibration manoeuvre and 1 s of hover; returns
    the flight and what was seen while calibrating: the law's T changes as (t, T, manoeuvre start)."""
    f = Flight(HEXA, esc=False, saved=saved, params=params)
    seen = {"identified_while_calibrating": 0, "changes": []}
    prior = f.core.mrac.actuator_tau

    def watch(core):
        if core.supervisor.calibrating:
            if core.motor_tau_learner.identified:
                seen["identified_while_calibrating"] += 1
            last = seen["changes"][-1][1] if seen["changes"] else prior
            if core.mrac.actuator_tau != last:
                seen["changes"].append((core.t, core.mrac.actuator_tau, core.supervisor.calibration_start))
    fly_until(f, 1.0, watch)
    assert f.run(80.0, until=lambda fl: (watch(fl.core) or fl.core.supervisor.calibrations_done) and
                 not fl.core.supervisor.calibrating)
    fly_until(f, 1.0, watch)
    return f, seen


def test_without_esc_a_large_change_inside_the_manoeuvre_is_taken_and_the_manoeuvre_restarts():
    # GIVEN the hexa without ESC telemetry: the rates identify T = 30 ms during the manoeuvre,
    # 40 % from the law's prior of 50 ms
    f, seen = _fly_the_calibration_without_esc()
    core, learner = f.core, f.core.motor_tau_learner
    # THEN T came from the rates, within 30 %, identified during the manoeuvre
    assert learner.identified and learner.source == SOURCE_RATES, learner.reason
    assert abs(learner.estimate / T_TRUE - 1.0) < 0.3
    assert seen["identified_while_calibrating"] > 0
    # AND the law took it inside the manoeuvre, which started again at that moment and ran whole
    assert core.calibration_restarts == 1 and len(seen["changes"]) >= 1
    t_switch, tau, started = seen["changes"][0]
    assert abs(tau / T_TRUE - 1.0) < 0.3 and started == pytest.approx(t_switch, abs=2e-3)
    assert core.supervisor.calibrations_done == 1
    assert core.t - t_switch > core.manoeuvre.duration
    assert core.mrac.actuator_tau != MOTOR_TAU_PRIOR and core.motor_tau_source == SOURCE_RATES


def test_without_esc_a_small_change_waits_for_the_end_of_the_manoeuvre():
    # GIVEN the same hexa whose saved T (36 ms, 20 % off) is the prior: inside the restart
    # threshold, and the law's own gradient (ARC_EST = 0: what it learnt depends on the law's T)
    f, seen = _fly_the_calibration_without_esc(saved={"motor_tau": 0.036}, params={"ARC_EST": 0})
    core, learner = f.core, f.core.motor_tau_learner
    assert learner.identified and abs(learner.estimate / T_TRUE - 1.0) < 0.3
    # THEN the law's T never changed inside the manoeuvre and it was not restarted
    assert seen["changes"] == [] and core.calibration_restarts == 0
    # AND after it the law uses the learnt T
    assert core.mrac.actuator_tau == pytest.approx(learner.estimate, rel=0.05)
    assert core.motor_tau_source == SOURCE_RATES


def test_with_the_rate_model_a_small_change_is_taken_inside_the_manoeuvre_without_restart():
    # GIVEN the same hexa and saved T with the rate model (ARC_EST = 1, the default): its
    # least-squares data do not depend on the law's T
    f, seen = _fly_the_calibration_without_esc(saved={"motor_tau": 0.036})
    core, learner = f.core, f.core.motor_tau_learner
    assert learner.identified and abs(learner.estimate / T_TRUE - 1.0) < 0.3
    # THEN the law took the learnt T inside the manoeuvre, which did not start again
    assert seen["changes"] and core.calibration_restarts == 0
    t_switch, tau, started = seen["changes"][0]
    assert started < t_switch - 1.0 and abs(tau / T_TRUE - 1.0) < 0.3
    # AND the model, refitting at the new T, holds every axis at the end, J within 2 %
    assert core.mrac.held == (True, True, True)
    truth = f.vehicle.config.inertia
    assert all(abs(core.mrac.estimate[i] / truth[i] - 1.0) < 0.02 for i in range(3)), core.mrac.estimate


def test_an_explicit_arc_mot_tau_overrides_the_learnt_one():
    # GIVEN ARC_MOT_TAU = 0.05 set explicitly on the hexa whose motors have 30 ms
    f = Flight(HEXA, params={"ARC_MOT_TAU": 0.05})
    fly_until(f, 6.0)
    core, learner = f.core, f.core.motor_tau_learner
    # THEN it learns T (reported) but the law keeps the parameter's
    assert learner.identified and abs(learner.estimate / T_TRUE - 1.0) < 0.2
    assert core.mrac.actuator_tau == 0.05 and core.motor_tau_source == 0
    # AND another explicit value applies at once; back to automatic, the learnt one applies
    core.apply_param("ARC_MOT_TAU", 0.04)
    assert core.mrac.actuator_tau == 0.04
    assert core.motor_tau_source == 0
    core.apply_param("ARC_MOT_TAU", -1.0)
    assert core.mrac.actuator_tau == learner.estimate and core.motor_tau_source == SOURCE_ESC


def test_the_learnt_time_constant_survives_the_state_file():
    # GIVEN a core that learnt T from the ESC
    f = Flight(HEXA)
    fly_until(f, 4.0)
    learnt = f.core.motor_tau_learner.estimate
    assert math.isfinite(learnt)
    # WHEN its state goes through JSON and the load-time checks into a new core
    state = json.loads(json.dumps({"params": {}, **learned_state(f.core)}))
    assert state["motor_tau"] == learnt
    clean, problems = check_state(state, PARAMS, 6)
    assert not problems
    airframe = load_airframe(resolve_vehicle(HEXA))
    params = {p.name: p.default for p in PARAMS}
    core = OnboardCore(airframe, dict(params), clean)
    # THEN the law starts from it (the prior of the next flight); an explicit value still wins
    assert core.mrac.actuator_tau == learnt == core.motor_tau_learner.best
    assert OnboardCore(airframe, {**params, "ARC_MOT_TAU": 0.05}, clean).mrac.actuator_tau == 0.05
    # AND a value that is no time constant is dropped with a reason, never applied
    for bad in (math.nan, -0.01, 0.0, 5.0, "30 ms"):
        clean, problems = check_state({**state, "motor_tau": bad}, PARAMS, 6)
        assert "motor_tau" not in clean and any("motor_tau" in p for p in problems)
