"""Which axes the least-squares rate model hands to the law, and the law holding them."""

import math

from onboard.estimation.actuator_lag_from_rates import AxisFit
from onboard.estimation.motor_lag import LagEstimate
from onboard.estimation.rate_model import MAX_REL_STD, MIN_LEARNING_S, trusted_axes


def _item(j, d=0.002, b=0.001, rel=0.005, seconds=10.0):
    return AxisFit(j, d, 0.0, b, LagEstimate(0.03, math.nan, False, "fixed", 0.03)), rel, seconds


def test_only_axes_with_enough_learning_a_tight_spread_and_a_plausible_j_are_trusted():
    fits = [_item(0.01), _item(0.01, rel=2 * MAX_REL_STD), _item(0.02, seconds=0.5 * MIN_LEARNING_S)]
    assert [a for a, *_ in trusted_axes(fits, 1e-5, 1.0)] == [0]
    # outside ARC_J_MIN..ARC_J_MAX, not positive, not finite, no data: none
    bad = [_item(2.0), _item(-0.01), None]
    assert trusted_axes(bad, 1e-5, 1.0) == []
    assert trusted_axes([_item(math.nan), _item(0.01, d=math.inf), _item(0.01, b=math.nan)], 1e-5, 1.0) == []
    assert trusted_axes(None, 1e-5, 1.0) == []


def test_a_negative_damping_is_clamped_at_zero_and_the_values_pass_through():
    (axis, j, d, b), = trusted_axes([None, _item(0.012, d=-0.001, b=-0.003)], 1e-5, 1.0)
    assert (axis, j, d, b) == (1, 0.012, 0.0, -0.003)


def test_a_hovering_core_hands_its_trusted_axes_to_the_law():
    from tests.inproc import Flight
    f = Flight("hummingbird")
    core = f.core
    assert core.rate_model_on and core.mrac.held == (False, False, False)
    f.run(14.0)  # take-off, roll and pitch doublets
    held = core.mrac.held
    assert held[0] and held[1], (held, core.motor_tau_learner.rates.fit_at(core.motor_tau))
    # the held axes' values are the model's at the law's T
    fits = core.motor_tau_learner.rates.fit_at(core.motor_tau)
    for axis in (0, 1):
        assert abs(core.mrac.estimate[axis] / fits[axis][0].inertia - 1.0) < 0.01
    # ARC_EST = 0 hands every axis back to the gradient, from the values the model left
    before = list(core.mrac.estimate)
    core.apply_param("ARC_EST", 0)
    assert not core.rate_model_on and core.mrac.held == (False, False, False)
    assert core.mrac.estimate == before
    # a reset forgets the model's data: nothing held until it learns again
    core.apply_param("ARC_EST", 1)
    core.reset_estimates(1)
    assert core.mrac.held == (False, False, False)
    assert all(item is None for item in core.motor_tau_learner.rates.fit_at(core.motor_tau))


def test_a_freeze_is_released_once_the_rate_model_holds_every_axis():
    # GIVEN a calibrated hover whose every axis the rate model holds, and a drift trip (as one in
    # the take-off or before the yaw window would leave it: frozen, nothing converging)
    from onboard.estimation.drift_monitor import FLAG_ADAPTATION_FROZEN, FLAG_BURSTING, FLAG_DRIFT
    from tests.inproc import Flight
    f = Flight("hummingbird")
    core = f.core
    f.run(40.0, until=lambda fl: all(fl.core.mrac.held) and not fl.core.supervisor.calibrating
          and fl.core.supervisor.calibrations_done)
    assert all(core.mrac.held)
    core.drift.auto_release = False     # (its own release waits for new excitation: not this test's)

    def trip(flag=FLAG_DRIFT):
        core.drift.frozen, core.drift.flags = True, flag | FLAG_ADAPTATION_FROZEN
        core.outbox.clear()
    # WHEN one axis is the gradient's (and the model does not evaluate meanwhile, which would hold
    # yaw again): the freeze stays, it still protects that axis
    learner = core.motor_tau_learner
    due, learner.next_rates_evaluation = learner.next_rates_evaluation, float("inf")
    core.mrac.set_held((True, True, False))
    trip()
    f.run(0.5)
    assert core.drift.frozen and core.excitation.suspended and core.mrac.held == (True, True, False)
    # a bursting trip is not released (it would trip again at once: a release and a trip a period)
    core.mrac.set_held((True, True, True))
    trip(FLAG_BURSTING)
    f.run(0.5)
    assert core.drift.frozen and not any("every axis set by the rate model" in text for _, text in core.outbox)
    # WHEN every axis is the model's: the freeze has nothing left to stop, it is released and said
    learner.next_rates_evaluation = due
    core.mrac.set_held((True, True, True))
    trip()
    f.run(0.5)
    assert not core.drift.frozen and core.drift.flags == 0 and not core.excitation.suspended
    assert any("every axis set by the rate model" in text for _, text in core.outbox)
