"""The torque-bound flag (ARC_MONITOR_FLAG_TORQUE_BOUND) means something: it is not raised on the
ground nor in the steady hover of a calibrated vehicle, and the box it assumes is the learnt one."""

import math

from onboard.estimation.torque_bound import TorqueBound
from onboard.node.telemetry import LEARNT_BAND, learnt_box, learnt_moments, messages
from protocol.dialect import mavlink
from tests.inproc import Flight

TORQUE_BOUND = mavlink.ARC_MONITOR_FLAG_TORQUE_BOUND


def _monitor(core):
    mav = mavlink.MAVLink(None)
    (msg,) = messages(core, "ARC_MONITOR", mav)
    return msg


def test_a_learnt_box_narrows_the_bound_and_still_contains_the_truth_it_was_built_around():
    bound = TorqueBound(1.0, [1.0, 1.0, 1.0], [1e-4] * 3, [0.1] * 3)
    estimate = [7.0e-3, 7.1e-3, 1.2e-2]
    prior, _, _ = bound.bound(0.01, estimate, 1.0, 10.0)
    box = learnt_box([True, True, True], estimate, bound)
    tight, _, _ = bound.bound(0.01, estimate, 1.0, 10.0, box)
    assert tight < 0.05 * prior
    assert all(lo < j < hi for lo, j, hi in zip(box[0], estimate, box[1]))
    assert box[1][0] / estimate[0] == 1.0 + LEARNT_BAND
    # an axis that has not converged keeps the prior: the bound can only grow with it
    partial = learnt_box([True, False, True], estimate, bound)
    assert partial[0][1] == bound.lo[1] and partial[1][1] == bound.hi[1]
    assert bound.bound(0.01, estimate, 1.0, 10.0, partial)[0] > tight
    assert learnt_box([False, False, False], estimate, bound) is None


def test_no_torque_bound_flag_on_the_ground_nor_in_the_calibrated_hover():
    f = Flight("hummingbird", seed=3)
    core = f.core
    f.run(0.3)
    first = _monitor(core)
    assert not core.airborne and not first.flags & TORQUE_BOUND
    core.manoeuvre = core.manoeuvre.__class__(**{**core.manoeuvre.__dict__, "cycles": 2, "gap": 0.25,
                                                 "lead": 0.25})
    f.run(30.0, until=lambda fl: fl.core.supervisor.calibrations_done and not fl.core.supervisor.calibrating)
    assert core.supervisor.calibrations_done
    raised = []
    for _ in range(20):  # 4 s of hover, sampled at 5 Hz as telemetry would
        f.run(0.2)
        msg = _monitor(core)
        assert math.isfinite(msg.torque_bound) and msg.torque_available > 0.0
        raised.append((bool(msg.flags & TORQUE_BOUND), tuple(core.excitation.converged[:3]), round(msg.torque_bound, 4)))
    assert all(core.excitation.converged[:3])
    assert not any(r[0] for r in raised), str(raised)
    assert max(r[2] for r in raised if all(r[1])) < core.torque_bound.check(
        0.0, list(core.mrac.estimate), 0.0, 0.0, core.thrust).available
    # the flag itself still works: with the prior box the same hover is flagged
    prior = core.torque_bound.check(0.01, list(core.mrac.estimate), 0.0, 0.0, core.thrust)
    assert prior.bound > prior.available
    # an axis the rate model holds is learnt, whatever the excitation monitor's hold says (it
    # restarts when the fit moves the value); one neither holds nor counts as converged is not
    assert all(core.mrac.held)
    learnt = _monitor(core).torque_bound
    core.excitation.converged[2] = False
    assert _monitor(core).torque_bound == learnt
    core.mrac.set_held((True, True, False))
    assert _monitor(core).torque_bound > 1.5 * learnt   # yaw's prior box


def test_during_the_manoeuvre_the_bound_takes_the_reference_of_the_axes_still_to_come():
    from onboard.node.telemetry import torque_bound_check
    f = Flight("hummingbird", seed=3)
    core = f.core
    f.run(30.0, until=lambda fl: fl.core.supervisor.calibrating)
    man = core.manoeuvre
    yaw_start = next(s for a, s, _e in man.windows() if a == 2)
    f.run(yaw_start + 0.3 - core.supervisor.calibration_time(core.t))
    assert core.supervisor.calibrating and man.setpoint(core.supervisor.calibration_time(core.t))[2] != 0.0
    bound, _ = torque_bound_check(core)
    est = [max(x, 1e-9) for x in core.mrac.estimate]
    box = learnt_box(learnt_moments(core), est, core.torque_bound)
    m1 = core.drift.fast_rms
    eta1 = max(max(abs(x) for x in core.rate_des), man.amplitude[2])

    def with_eta2(eta2):
        return core.torque_bound.check(m1, est, eta1, eta2, core.thrust, box).bound
    # THEN in the yaw window the bound is the yaw doublet's (amplitude 2 pi A / P of yaw alone),
    # below the one that would still count the roll doublet's four times larger acceleration
    yaw_only = with_eta2(2.0 * math.pi * man.amplitude[2] / man.period[2])
    assert bound == yaw_only
    assert bound < with_eta2(max(2.0 * math.pi * a / p for a, p in zip(man.amplitude, man.period)))
