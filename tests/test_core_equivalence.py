"""The fast control cycle against its readable reference (tests/reference/core.py).

``OnboardCore.on_sensor`` (named phases, locals, the decimated monitors) and ``ReferenceCore`` (the
same cycle written straightforwardly, its monitors every sample) are flown against the simulated
vehicle side by side: every command, estimate and state must agree exactly (==) at every sample;
the excitation levels agree exactly at the samples where the decimated monitor evaluates; the
drift monitor sees the RMS of the error over each period.
"""
import math

import pytest

from onboard.core import MONITOR_PERIOD_S
from tests.inproc import Flight
from tests.reference.core import ReferenceCore


# ---------------------------------------------------------------- tests

def _state(core):
    return (tuple(core.controls), tuple(core.rotor_cmd), tuple(core.mrac.estimate), tuple(core.mrac.error),
            tuple(core.mrac.damping), tuple(core.mrac.bias),
            tuple(core.torque), core.thrust, tuple(core.rate_des), core.mass.mass, core.mass.rls.P,
            core.mass.learn_time, core.mass.drift, core.mass_learning, core.thrust_applied, core.saturated,
            tuple(core.motor_gain.model), tuple(core.motor_gain.gains), core.adapting, core.airborne,
            core.supervisor.mode, core.altitude_hold.integral, core.spool, core.liftoff_mass, core.yaw_sp)


def _pair(**kwargs):
    fast = Flight("hummingbird", **kwargs)
    ref = Flight("hummingbird", **kwargs)
    ref.core.__class__ = ReferenceCore
    return fast, ref


@pytest.mark.parametrize("params,test_stand,seconds", [
    ({}, False, 16.0),                    # take-off, calibration manoeuvre, hover: MRAC, mass RLS (general)
    ({"ARC_DAMP": 0}, False, 8.0),        # the thesis's rotational model (no damping and bias columns)
    ({"MASS_MODE": 1, "ARC_MOD": 1}, False, 10.0),   # hover form of the mass estimator, a modification
    ({"ARC_CTRL": 2}, False, 10.0),       # composite adaptation (the wrench of the measured speeds)
    ({"ARC_CTRL": 0}, False, 6.0),        # the P baseline
    ({"ARC_K": 1.0, "ARC_GAMMA": 1.0}, True, 8.0),  # the test stand (case3), manoeuvre running
])
def test_control_cycle_is_bit_identical_to_the_straightforward_code(params, test_stand, seconds):
    # ARC_NORM 0: the straightforward code is the thesis's plain gradient law (eq. 5.20)
    fast, ref = _pair(params={"ARC_NORM": 0.0, **params}, test_stand=test_stand)
    evaluations = 0
    for k in range(int(seconds / fast.dt)):
        evals_before = fast.core.excitation.time, fast.core.drift.time
        fast.step()
        ref.step()
        assert _state(fast.core) == _state(ref.core), k
        assert fast.vehicle.position == ref.vehicle.position, k
        if fast.core.drift.time != evals_before[1]:  # the decimated monitors evaluated at this sample
            evaluations += 1
            assert fast.core.excitation.excitation == ref.core.excitation.excitation, k
            assert fast.core.excitation.excited == ref.core.excitation.excited, k
            assert fast.core.excitation.time == ref.core.excitation.time, k
    if params.get("ARC_CTRL") != 0:
        # once per 4 ms of adapting samples (and the adapting time is most of the flight)
        assert 0.5 * seconds / MONITOR_PERIOD_S < evaluations <= seconds / MONITOR_PERIOD_S + 1
        assert fast.core.drift.time == pytest.approx(evaluations * MONITOR_PERIOD_S, rel=1e-9)
    assert fast.core.monitor_trips == 0


def test_the_drift_monitor_sees_the_rms_error_of_each_period():
    # GIVEN a hovering core whose drift monitor records what it is fed
    f = Flight("hummingbird")
    f.run(8.0)
    core = f.core
    seen = []
    update = core.drift.update

    def spy(estimate, ex, ey, ez, excited, converged, dt, held=None):
        seen.append((ex, ey, ez, dt))
        return update(estimate, ex, ey, ez, excited, converged, dt, held)
    core.drift.update = spy
    errors = []
    for _ in range(400):
        f.step()
        errors.append(tuple(core.mrac.error))
    # THEN one call per 4 samples, with dt = 4 ms and the per-axis RMS over those 4 samples
    assert len(seen) == 100
    offset = len(errors) - 4 * len(seen)
    for i, (ex, ey, ez, dt) in enumerate(seen):
        window = errors[offset + 4 * i: offset + 4 * i + 4]
        assert dt == pytest.approx(MONITOR_PERIOD_S, abs=1e-12)
        for axis, value in enumerate((ex, ey, ez)):
            assert value == pytest.approx(math.sqrt(sum(e[axis] ** 2 for e in window) / 4.0), rel=1e-12)


def test_a_burst_is_caught_within_a_monitor_period():
    # GIVEN a hovering core (ARC_MON = 2) and a gyro that suddenly reads 2 rad/s more on roll
    f = Flight("hummingbird")
    f.run(8.0)
    core = f.core
    assert core.monitor_trips == 0 and not core.drift.frozen
    sensors = f.vehicle.sensors

    def biased():
        s = sensors()
        return s._replace(gyro=(s.gyro[0] + 2.0, s.gyro[1], s.gyro[2]))
    f.vehicle.sensors = biased
    for k in range(1, 20):
        f.step()
        if core.monitor_trips:
            break
    # THEN the drift monitor trips within one 4 ms period, freezes adaptation and says so
    assert core.monitor_trips == 1 and k <= 4
    assert core.drift.frozen and core.drift.flags & 2
    f.step()
    assert not core.adapting
    assert any("bursting" in text for _, text in core.outbox)
