"""The normalised gradient law (onboard.control.mrac, docs/adaptation.md): its step against the
closed form, and gain updates in flight that change how fast ARC learns, never whether it flies."""
import dataclasses
import math
import random

import pytest

from onboard.control.mrac import K_REF, REGRESSOR_FLOOR, RateMRAC
from tests.inproc import Flight

TRUE = (5.6e-3, 5.6e-3, 8.9e-3)


def _closed_form_step(k, gamma, margin, dt, estimate, p, q, r):
    """One adaptation step of the normalised law written from docs/adaptation.md (no actuator lag,
    reference at rest: F is the gyroscopic part of eq. 5.19, tau_eff = dt)."""
    f = ((0.0, -r * q, q * r), (r * p, 0.0, -p * r), (-q * p, p * q, 0.0))
    e = (p, q, r)
    g = [gamma * k / K_REF] * 3
    kappa = margin * k / dt
    j_up = 2.0 * max(estimate)
    if j_up > 0.0:
        kappa = min(kappa, k * k / j_up)
    n2 = sum(g[c] * (sum(f[i][c] ** 2 for i in range(3)) + REGRESSOR_FLOOR ** 2) for c in range(3))
    scale = 1.0 / (1.0 + n2 / kappa)
    return [estimate[c] - scale * g[c] * sum(f[i][c] * e[i] for i in range(3)) * dt for c in range(3)], n2 * scale, kappa


@pytest.mark.parametrize("gamma", [0.1, 1.0, 30.0, 1000.0])
@pytest.mark.parametrize("estimate", [(0.0, 0.0, 0.0), (4e-3, 6e-3, 9e-3)])
def test_the_normalised_step_is_the_closed_form_and_bounded(gamma, estimate):
    # GIVEN the law with K = 2, no actuator lag, a known estimate and a rotating vehicle
    law = RateMRAC(k_gain=2.0, gamma=gamma, actuator_tau=0.0, inertia0=estimate, norm_margin=0.25)
    p, q, r = 1.5, -2.0, 0.7
    # WHEN it takes one step at rest reference
    law.update(0.0, 0.0, 0.0, p, q, r, 0.001)
    expected, rate, kappa = _closed_form_step(2.0, gamma, 0.25, 0.001, estimate, p, q, r)
    # THEN the estimate moved as the closed form says, and Gamma_eff |F|^2 stays below kappa
    assert law.estimate == pytest.approx(expected, rel=1e-12, abs=1e-18)
    assert rate < kappa
    assert law.rate_bound() == pytest.approx(kappa, rel=1e-12)


def test_margin_zero_is_the_plain_law_of_eq_5_20():
    law = RateMRAC(k_gain=1.0, gamma=5.0, actuator_tau=0.0, norm_margin=0.0)
    law.update(0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 0.001)
    # J_hat' = -Gamma F^T e: column 0 of F is (0, r p, -q p), e = (p, q, r)
    assert law.estimate[0] == pytest.approx(-5.0 * (3.0 * 1.0 * 2.0 - 2.0 * 1.0 * 3.0) * 0.001)
    assert law.estimate[1] == pytest.approx(-5.0 * (-3.0 * 2.0 * 1.0 + 1.0 * 2.0 * 3.0) * 0.001)
    assert law.rate_bound() == math.inf


def test_a_larger_gamma_never_exceeds_the_bound_on_a_lagged_vehicle():
    # GIVEN the in-flight actuator model (50 ms) and a strong regressor
    bounds = []
    for gamma in (1.0, 10.0, 1000.0):
        law = RateMRAC(k_gain=1.0, gamma=gamma, actuator_tau=0.05, norm_margin=0.25)
        for k in range(200):
            law.update(3.0 * math.sin(0.05 * k), 0.0, 0.0, 0.1, 0.0, 0.0, 0.001)
        g = law._gamma_law
        ff = law._f_filtered
        n2 = sum(g[c] * (ff[c] ** 2 + ff[3 + c] ** 2 + ff[6 + c] ** 2 + REGRESSOR_FLOOR ** 2) for c in range(3))
        bounds.append(n2 * law.norm_scale)
        # THEN Gamma_eff |F|^2 < c K / (tau_m + dt), whatever Gamma
        assert n2 * law.norm_scale < 0.25 * 1.0 / 0.051
    assert bounds[0] < bounds[1] < bounds[2]  # a larger Gamma still learns faster


# ---------------------------------------------------------------- gain updates in flight

# The values a user may send, per parameter: the table's range where a flight can learn at all
# (Gamma below 0.3 does not converge within the manoeuvre; ARC_CTRL 0 stops adaptation; K from a
# tenth to ten times a rate loop's usual gain, 0.3 to 3 N m/(rad/s) on this vehicle (the table's
# 100 is a limit, not a rate loop that flies 50 ms motors); ARC_MOT_TAU within 5 % of this
# vehicle's motors: 10 % off biases the estimate by about 2 %, docs/adaptation.md, ARC_REF_TAU a
# flyable reference).  ARC_DZ, ARC_SIGMA and ARC_GAMMA_RLS act only with their modification or
# the composite law: at the defaults the update must simply be harmless.
DRAWS = {
    "ARC_GAMMA": lambda rnd: 10 ** rnd.uniform(math.log10(0.3), 3.0),
    "ARC_K": lambda rnd: 10 ** rnd.uniform(math.log10(0.3), math.log10(3.0)),
    "ARC_MOD": lambda rnd: rnd.choice([0, 1, 2, 3, 4]),
    "ARC_DZ": lambda rnd: rnd.uniform(0.0, 10.0),
    "ARC_SIGMA": lambda rnd: rnd.uniform(0.0, 100.0),
    "ARC_CTRL": lambda rnd: rnd.choice([1, 2]),
    "ARC_REF_TAU": lambda rnd: rnd.uniform(0.05, 0.2),
    "ARC_MOT_TAU": lambda rnd: rnd.uniform(0.0475, 0.0525),
    "ARC_GAMMA_RLS": lambda rnd: rnd.uniform(0.0, 1000.0),
}
PHASES = ("before take-off", "roll", "pitch", "yaw", "hover")


def _draws(seed=16):
    """Every parameter at every moment (45 flights) and 5 more Gamma updates, values at random."""
    rnd = random.Random(seed)
    cases = [(name, phase) for name in sorted(DRAWS) for phase in PHASES]
    cases += [("ARC_GAMMA", rnd.choice(PHASES)) for _ in range(5)]
    return [(name, DRAWS[name](rnd), phase, rnd.random()) for name, phase in cases]


def _fly_with_update(seed, name, value, phase, u):
    f = Flight("hummingbird", seed=seed)
    core = f.core
    # the in-flight manoeuvre with 2 periods per axis, a take-off to 0.75 m: the test runs in time
    core.manoeuvre = dataclasses.replace(core.manoeuvre, cycles=2, gap=0.25, lead=0.25)
    core.takeoff_altitude = 0.75
    if phase == "before take-off":
        f.run(0.2)
    else:
        f.run(15.0, until=lambda fl: fl.core.supervisor.calibrating)
        if phase == "hover":
            at = core.manoeuvre.duration + 0.5 * u
        else:
            _axis, s, e = core.manoeuvre.windows()[PHASES.index(phase) - 1]
            at = s + (e - s) * u
        f.run(max(0.0, at - core.supervisor.calibration_time(core.t)))
    core.apply_param(name, value)
    f.run(15.0, until=lambda fl: fl.core.supervisor.calibrations_done and not fl.core.supervisor.calibrating)
    f.run(1.5)
    return core


# Five flights of ten, so that parallel test workers share the fifty.
@pytest.mark.parametrize("share", range(5))
def test_fifty_random_gain_updates_in_flight_stay_within_2_percent(share):
    draws = _draws()
    assert len(draws) == 50
    failures = []
    for k in range(share, len(draws), 5):
        name, value, phase, u = draws[k]
        core = _fly_with_update(k, name, value, phase, u)
        err = [100.0 * (e - t) / t for e, t in zip(core.mrac.estimate, TRUE)]
        if core.monitor_trips or not max(abs(x) for x in err) <= 2.0:
            failures.append((k, name, round(value, 4), phase, [round(x, 2) for x in err], core.monitor_trips))
    assert not failures, failures
