"""The rotational model's damping D and bias b (onboard/control/mrac.py, docs/adaptation.md sec. 6):
the law on a known plant J w' + w x J w + D w + b = tau learns J, D and b, without the columns J
is biased; the projection keeps D >= 0 and |b| bounded; ARC_DAMP live; the state file keeps D and
b; ARC_ACTUATOR carries them to the ground station; the sim's hover damping in closed form."""
import json
import math
import random
from types import SimpleNamespace

import pytest

from onboard.airframe import load_airframe
from onboard.control.mrac import RateMRAC
from onboard.core import OnboardCore, damping_bounds
from onboard.node.persistence import apply_learned, check_state, learned_state
from onboard.node.telemetry import messages
from protocol.dialect import mavlink
from protocol.params import PARAMS, coerce
from sim.aero import Aero, default_coefficients, hover_damping
from sim.cli import resolve_vehicle
from sim.vehicle_file import load_vehicle

J_TRUE = (0.010, 0.012, 0.020)     # kg m^2
D_TRUE = (0.020, 0.025, 0.010)     # Nm s/rad
B_TRUE = (0.004, -0.003, 0.002)    # Nm
DT = 0.001


def fly_plant(law, seconds, j=J_TRUE, d=D_TRUE, b=B_TRUE, noise=0.0, seed=1):
    """The law against the plant J w' + w x J w + D w + b = tau (diagonal J, exact torque), excited
    by two sines per axis on the desired rate; returns the lowest D and the largest |b| estimate seen."""
    rnd = random.Random(seed)
    p = q = r = 0.0
    lowest, largest = math.inf, 0.0
    for k in range(int(seconds / DT)):
        t = k * DT
        des = (0.8 * math.sin(2.1 * t) + 0.4 * math.sin(7.3 * t), 0.7 * math.sin(2.9 * t + 1.0) + 0.4 * math.sin(5.1 * t),
               0.6 * math.sin(1.7 * t + 2.0) + 0.3 * math.sin(6.2 * t))
        g = [x + rnd.gauss(0.0, noise) for x in (p, q, r)] if noise else (p, q, r)
        tx, ty, tz = law.update(*des, *g, DT)
        # Euler's equation with damping and bias, semi-implicit Euler
        p += DT * (tx - (q * r * (j[2] - j[1])) - d[0] * p - b[0]) / j[0]
        q += DT * (ty - (r * p * (j[0] - j[2])) - d[1] * q - b[1]) / j[1]
        r += DT * (tz - (p * q * (j[1] - j[0])) - d[2] * r - b[2]) / j[2]
        lowest = min(lowest, *law.damping)
        largest = max(largest, *(abs(x) for x in law.bias))
    return lowest, largest


def errors_pct(est, truth):
    return [100.0 * (e - t) / t for e, t in zip(est, truth)]


def test_the_columns_learn_inertia_damping_and_bias_of_a_known_plant():
    # GIVEN the diagonal law with the damping and bias columns, no actuator lag, the plain gradient
    law = RateMRAC(k_gain=0.3, gamma=(1.0, 1.0, 1.0), ref_tau=0.1, actuator_tau=0.0, damping=True)
    # WHEN it flies the plant for 60 s
    fly_plant(law, 40.0)
    # THEN J, D and b are the plant's within a few per cent
    assert max(abs(e) for e in errors_pct(law.estimate, J_TRUE)) < 2.0, law.estimate
    assert max(abs(e) for e in errors_pct(law.damping, D_TRUE)) < 5.0, law.damping
    assert max(abs(e) for e in errors_pct(law.bias, B_TRUE)) < 5.0, law.bias


def test_without_the_columns_the_inertia_is_biased():
    # GIVEN the same plant and excitation, the thesis's model (no damping, no bias)
    law = RateMRAC(k_gain=0.3, gamma=(1.0, 1.0, 1.0), ref_tau=0.1, actuator_tau=0.0, damping=False)
    fly_plant(law, 40.0)
    # THEN the unmodelled damping and bias end up in J: at least one axis more than 10 % off
    assert max(abs(e) for e in errors_pct(law.estimate, J_TRUE)) > 10.0, law.estimate
    assert law.damping == [0.0] * 3 and law.bias == [0.0] * 3


def test_the_columns_learn_through_the_actuator_model_and_the_normalised_law():
    # GIVEN the motors' lag on the plant's torque and the same lag in the law's actuator model,
    # and the normalised law (the onboard default)
    tau_m = 0.03
    law = RateMRAC(k_gain=0.3, gamma=(3.0, 3.0, 3.0), ref_tau=0.1, actuator_tau=tau_m, damping=True,
                   norm_margin=0.25)
    lagged = [0.0, 0.0, 0.0]
    alpha = 1.0 - math.exp(-DT / tau_m)
    update = law.update

    def lagged_update(*args):
        out = update(*args)
        for i in range(3):
            lagged[i] += (out[i] - lagged[i]) * alpha
        return tuple(lagged)

    law_view = SimpleNamespace(update=lagged_update, damping=law.damping, bias=law.bias)
    fly_plant(law_view, 40.0)
    # THEN J and D are the plant's: the law's D_hat w_ref, not D_hat w (which the lag turns into
    # inertia D tau_m: +6 % here)
    assert max(abs(e) for e in errors_pct(law.estimate, J_TRUE)) < 2.0, law.estimate
    assert max(abs(e) for e in errors_pct(law.damping, D_TRUE)) < 10.0, law.damping


def test_projection_keeps_damping_non_negative_and_the_bias_bounded_under_noise():
    # GIVEN a plant without damping, a noisy gyro and a high gain: the unconstrained D would go negative
    law = RateMRAC(k_gain=0.3, gamma=(20.0, 20.0, 20.0), ref_tau=0.1, actuator_tau=0.0, damping=True)
    law.set_damping_bounds((0.05, 0.05, 0.05), 0.001)
    lowest, largest = fly_plant(law, 20.0, d=(0.0, 0.0, 0.0), b=(0.004, -0.003, 0.0), noise=0.05)
    # THEN D never left [0, D_max] and sat on the lower bound (the clamp acted); |b| reached b_max, never more
    assert lowest == 0.0
    assert all(0.0 <= x <= 0.05 for x in law.damping)
    assert largest == pytest.approx(0.001, rel=1e-12)


def _core(**params):
    path = resolve_vehicle("hummingbird")
    p = {d.name: coerce(d, d.default) for d in PARAMS}
    p.update(params)
    return OnboardCore(load_airframe(path), p, None)


def test_arc_damp_is_applied_live_and_off_means_zero_columns():
    core = _core()
    assert core.params["ARC_DAMP"] == 1 and core.mrac.damp_enabled
    d_max, b_max = damping_bounds(core.allocator)
    assert core.mrac.damping_max == d_max and all(0.0 < x < math.inf for x in d_max + b_max)
    core.mrac.set_damping_estimate((1e-3, 2e-3, 3e-4), (1e-4, -2e-4, 0.0))
    core.apply_param("ARC_DAMP", 0)
    assert not core.mrac.damp_enabled and core.mrac.damping == [0.0] * 3 and core.mrac.bias == [0.0] * 3
    out = core.mrac.update(0.1, 0.0, 0.0, 0.05, 0.0, 0.0, DT)
    assert core.mrac.damping == [0.0] * 3 and out == tuple(core.mrac.torque)


def test_a_state_file_round_trip_keeps_damping_and_bias():
    # GIVEN a core that learnt inertia, damping and bias
    first = _core()
    first.mrac.set_estimate([0.0061, 0.0059, 0.0093])
    first.mrac.set_damping_estimate((1.5e-3, 1.7e-3, 4e-4), (2e-4, -1e-4, 3e-5))
    # WHEN its learnt state goes through the file's JSON and the checks, and a new core starts from it
    data = json.loads(json.dumps(learned_state(first)))
    clean, problems = check_state(data, PARAMS, first.n_rotors)
    assert problems == []
    second = OnboardCore(first.airframe, dict(first.params), clean)
    done = apply_learned(second, clean)
    # THEN it resumes the same D and b
    assert "damping and bias" in done
    assert second.mrac.damping == first.mrac.damping and second.mrac.bias == first.mrac.bias
    # and a damaged saved damping (negative) is dropped, said, and not applied
    bad, problems = check_state({**data, "damping": [-1e-3, 0.0, 0.0]}, PARAMS, first.n_rotors)
    assert "damping" not in bad and any("damping" in text for text in problems)


def test_arc_actuator_carries_damping_and_bias_to_the_ground_station():
    from groundstation.vehicle import VehicleState
    from groundstation.views import summary, overview
    from groundstation.model import LinkStats

    core = _core()
    core.mrac.set_damping_estimate((1.5e-3, 1.7e-3, 4e-4), (2e-4, -1e-4, 3e-5))
    mav = mavlink.MAVLink(None, 1, 1)
    (msg,) = messages(core, "ARC_ACTUATOR", mav, 1.0)
    decoded = mav.decode(bytearray(msg.pack(mav)))
    assert list(decoded.damping) == pytest.approx([1.5e-3, 1.7e-3, 4e-4], rel=1e-6)
    assert list(decoded.bias) == pytest.approx([2e-4, -1e-4, 3e-5], rel=1e-6)
    assert decoded.motor_tau == pytest.approx(core.mrac.actuator_tau)  # the law's T: the prior while learning
    assert math.isnan(decoded.motor_tau_estimate) and decoded.motor_tau_identified == 0
    v = VehicleState(1)
    v.handle(decoded, 1.0)
    out = summary(v, LinkStats(), 1.0)
    assert out["damping_estimate"] == pytest.approx([1.5e-3, 1.7e-3, 4e-4], rel=1e-6)
    assert out["bias_estimate"] == pytest.approx([2e-4, -1e-4, 3e-5], rel=1e-6)
    labels = [line.label for line in overview(v, LinkStats(), 1.0).estimates]
    assert "D" in labels and "b" in labels


def test_hover_damping_is_the_linearisation_of_the_aero_loads():
    # GIVEN the quad-aero vehicle's rotors and coefficients, at hover speed, no airspeed
    config = load_vehicle(resolve_vehicle("sim/vehicles/quad_aero.toml"))
    a, af = config.aero, config.airframe
    d = hover_damping(af.rotors, inflow_thrust=a.inflow_thrust, rotor_drag=a.rotor_drag, flapping=a.flapping,
                      rotor_radius=a.rotor_radius, kn=af.kn, mass=config.mass)
    aero = Aero(af.rotors, rotor_drag=a.rotor_drag, inflow_thrust=a.inflow_thrust, flapping=a.flapping,
                rotor_radius=a.rotor_radius, kn=af.kn)
    n_h = math.sqrt(config.mass * 9.80665 / (len(af.rotors) * af.kn))
    speeds = [n_h] * len(af.rotors)
    # THEN minus the torque per unit rate of the loads, axis by axis, is D (finite difference)
    for axis in range(3):
        w = [0.0, 0.0, 0.0]
        w[axis] = 0.01
        body = SimpleNamespace(qw=1.0, qx=0.0, qy=0.0, qz=0.0, vx=0.0, vy=0.0, vz=0.0, wx=w[0], wy=w[1], wz=w[2])
        torque = aero.loads(body, speeds, speeds)[3:]
        assert -torque[axis] / 0.01 == pytest.approx(d[axis], rel=1e-9)
    # and the file's comment's figures: roll 3.8e-3, yaw 1.0e-3 N m s
    assert d[0] == pytest.approx(3.8e-3, rel=0.03) and d[2] == pytest.approx(1.0e-3, rel=0.05)
    # a hub above the CoM adds rotor drag to roll: c_d n_h sum r_z^2
    lifted = hover_damping(af.rotors, inflow_thrust=a.inflow_thrust, rotor_drag=a.rotor_drag, flapping=0.0,
                           rotor_radius=a.rotor_radius, kn=af.kn, mass=config.mass, com=(0.0, 0.0, 0.05))
    assert lifted[0] - d[0] == pytest.approx(a.rotor_drag * n_h * len(af.rotors) * 0.05 ** 2, rel=1e-9)
    assert default_coefficients(a.rotor_radius, af.kn, af.max_speed)["inflow_thrust"] == pytest.approx(a.inflow_thrust)


@pytest.mark.slow
@pytest.mark.parametrize("vehicle", ["sim/vehicles/quad_aero.toml", "sim/vehicles/hexa_untuned.toml"])
def test_hover_learns_the_inertia_within_2_pct_with_damping_and_bias(vehicle):
    # GIVEN the in-process flight (take-off, calibration manoeuvre, hover) with the default law,
    # the actuator model at the vehicle's motor time constant
    from tests.inproc import Flight

    config = load_vehicle(resolve_vehicle(vehicle))
    tau = config.motors.time_constant
    flight = Flight(vehicle, params={"ARC_MOT_TAU": tau})
    flight.run(32.0)
    # THEN every axis is within 2 %, and with the vehicle's aero the damping is learnt
    errs = errors_pct(flight.core.mrac.estimate, config.inertia)
    assert max(abs(e) for e in errs) < 2.0, errs
    assert flight.core.monitor_trips == 0
    if config.aero_on:
        a, af = config.aero, config.airframe
        truth = hover_damping(af.rotors, inflow_thrust=a.inflow_thrust, rotor_drag=a.rotor_drag, flapping=a.flapping,
                              rotor_radius=a.rotor_radius, kn=af.kn, mass=config.mass)
        for est, true in zip(flight.core.mrac.damping, truth):
            assert 0.3 * true < est < 1.5 * true, (flight.core.mrac.damping, truth)
