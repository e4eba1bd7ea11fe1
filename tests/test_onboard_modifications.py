"""Modifications of the adaptation law (thesis sec. 4.4.2, eq. 4.10-4.14) and the projection
operator (fig. 4.3, Lavretsky & Wise): what each one is for, on closed forms, property tests and
the rotational-plant harness of test_onboard_mrac.py (here in plain floats, for long runs)."""

import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.control.modifications import (DeadZone, EModification, SigmaModification, make_modification)
from onboard.control.mrac import RateMRAC
from onboard.control.projection import (BoxProjection, InertiaTensorProjection, make_projection, sym3_eigenvalues,
                                sym3_max_eigenpair)
from test_onboard_mrac import J_HUMMINGBIRD, RotationalPlant

# The products vehicle (sim/vehicles/hummingbird_products.toml), parameter order of eq. 5.3.
PRODUCTS = (5.6e-3, 5.6e-3, 8.9e-3, -1.0e-3, 1.0e-3, 0.8e-3)


# ----------------------------------------------------------------------------- harness
class FastPlant:
    """RotationalPlant for a diagonal inertia in plain floats (600 s runs at 1 kHz in seconds):
    Euler's equation, RK4, first-order torque lag, gyro noise and quantisation (as sim.sensors)."""

    def __init__(self, inertia, lag=0.0, noise=0.0, quantization=0.0, seed=1):
        self.J = [float(x) for x in inertia]
        self.w = [0.0, 0.0, 0.0]
        self.torque = [0.0, 0.0, 0.0]
        self.lag = lag
        self.noise = noise
        self.quantization = quantization
        self.rng = random.Random(seed)

    def _f(self, p, q, r, L, M, N):
        jx, jy, jz = self.J
        return ((L - (jz - jy) * q * r) / jx, (M - (jx - jz) * r * p) / jy, (N - (jy - jx) * p * q) / jz)

    def step(self, tau_cmd, dt):
        tq = self.torque
        if self.lag > 0:
            a = 1.0 - math.exp(-dt / self.lag)
            for i in range(3):
                tq[i] += (tau_cmd[i] - tq[i]) * a
        else:
            tq[0], tq[1], tq[2] = tau_cmd
        L, M, N = tq
        p, q, r = self.w
        f = self._f
        h = 0.5 * dt
        k1 = f(p, q, r, L, M, N)
        k2 = f(p + h * k1[0], q + h * k1[1], r + h * k1[2], L, M, N)
        k3 = f(p + h * k2[0], q + h * k2[1], r + h * k2[2], L, M, N)
        k4 = f(p + dt * k3[0], q + dt * k3[1], r + dt * k3[2], L, M, N)
        s = dt / 6.0
        self.w = [p + s * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
                  q + s * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
                  r + s * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])]

    def gyro(self):
        out = []
        for x in self.w:
            if self.noise:
                x += self.rng.gauss(0.0, self.noise)
            if self.quantization:
                x = math.floor(x / self.quantization + 0.5) * self.quantization
            out.append(x)
        return out


def yaw_square(t, amplitude=1.0, period=4.0):
    """The bursting manoeuvre of thesis fig. 5.9: only yaw, a square wave."""
    return (0.0, 0.0, amplitude if (t % period) < 0.5 * period else -amplitude)


def fly(ctrl, plant, rates, duration, dt=1e-3, on_step=None):
    """Close the loop; returns the largest ||e||; on_step(k, t) after every step."""
    worst = 0.0
    for k in range(int(round(duration / dt))):
        t = k * dt
        d = rates(t)
        p, q, r = plant.gyro()
        plant.step(ctrl.update(d[0], d[1], d[2], p, q, r, dt, True), dt)
        e = ctrl.error
        worst = max(worst, math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]))
        if on_step is not None:
            on_step(k, t)
    return worst


def test_fast_plant_matches_the_rotational_plant():
    a = FastPlant(J_HUMMINGBIRD, lag=0.05)
    b = RotationalPlant(J_HUMMINGBIRD, lag=0.05)
    for k in range(2000):
        tau = (1e-3 * math.sin(0.01 * k), 2e-3 * math.cos(0.013 * k), -1e-3)
        a.step(tau, 1e-3)
        b.step(tau, 1e-3)
    assert np.allclose(a.w, b.w, rtol=1e-12, atol=1e-15)


# ----------------------------------------------------------------------------- dead-zone
def test_dead_zone_does_not_adapt_inside_the_zone():
    dz = DeadZone(0.05)
    est = [1e-3, 2e-3, 3e-3]
    step = [1e-4, -1e-4, 5e-5]
    assert dz(est, step, 0.02, 0.02, 0.04, 1e-3) == est          # ||e|| = 0.049 < 0.05
    assert not dz.active
    assert dz(est, step, 0.03, 0.0, 0.04, 1e-3) == pytest.approx([1.1e-3, 1.9e-3, 3.05e-3], rel=1e-12)  # ||e|| = 0.05


def test_smooth_dead_zone_is_a_lipschitz_ramp_from_delta_to_two_delta():
    dz = DeadZone(0.1, smooth=True)
    est = [0.0, 0.0, 0.0]
    step = [1.0, 1.0, 1.0]
    assert dz(est, step, 0.09, 0.0, 0.0, 1e-3) == est
    assert dz(est, step, 0.15, 0.0, 0.0, 1e-3)[0] == pytest.approx(0.5)
    assert dz(est, step, 0.25, 0.0, 0.0, 1e-3)[0] == pytest.approx(1.0)
    # the scale is continuous with slope 1/Delta: no jump anywhere
    prev = None
    for k in range(3001):
        e = k * 1e-4
        s = dz(est, step, e, 0.0, 0.0, 1e-3)[0]
        if prev is not None:
            assert abs(s - prev) <= 1e-4 / 0.1 + 1e-12
        prev = s


@pytest.mark.slow
def test_dead_zone_keeps_unexcited_estimates_and_learns_the_excited_one_over_600s():
    # GIVEN the thesis's bursting setup (fig. 5.9/5.10): only yaw excited (square wave), K = 0.1,
    #       Gamma = 0.1, gyro quantisation 0.01 rad/s plus 0.005 rad/s noise, zero initial estimate
    def run(modification):
        ctrl = RateMRAC(k_gain=0.1, gamma=0.1, ref_tau=0.1, actuator_tau=0.0, inertia0=(0.0, 0.0, 0.0))
        ctrl.modification = modification
        plant = FastPlant(J_HUMMINGBIRD, noise=0.005, quantization=0.01, seed=1)
        fly(ctrl, plant, yaw_square, 600.0)
        return ctrl.estimate

    plain = run(None)
    with_dz = run(DeadZone(0.05))
    # THEN without modification Jxx and Jyy have learnt from noise (they drift), with the dead-zone
    #      they keep their initial values, and Jzz converges within 10 % (fig. 5.10)
    assert abs(plain[0]) > 1e-6 and abs(plain[1]) > 1e-6
    assert abs(with_dz[0]) < 1e-6 and abs(with_dz[1]) < 1e-6
    assert abs(plain[0]) > 20 * abs(with_dz[0])
    assert with_dz[2] == pytest.approx(J_HUMMINGBIRD[2], rel=0.10)


def test_dead_zone_stops_the_noise_driven_drift_of_unexcited_axes():
    # the short version of the test above (60 s): the drift of Jxx/Jyy is what the dead-zone removes
    def run(modification):
        ctrl = RateMRAC(k_gain=0.1, gamma=0.1, ref_tau=0.1, actuator_tau=0.0, inertia0=(0.0, 0.0, 0.0))
        ctrl.modification = modification
        fly(ctrl, FastPlant(J_HUMMINGBIRD, noise=0.02, quantization=0.01, seed=2), yaw_square, 60.0)
        return ctrl.estimate

    plain, dz = run(None), run(DeadZone(0.1))
    assert abs(plain[0]) > 10 * max(abs(dz[0]), 1e-9)
    assert dz[2] == pytest.approx(J_HUMMINGBIRD[2], rel=0.10)


# ----------------------------------------------------------------------------- sigma
def test_sigma_modification_pulls_towards_the_nominal_exactly_exponentially():
    nominal = [5e-3, 6e-3, 9e-3]
    sig = SigmaModification(sigma=2.0, gamma=[1.0, 0.5, 0.25], nominal=nominal)
    est = [1e-2, 0.0, 2e-2]
    dt = 1e-3
    for _ in range(1000):
        est = sig(est, [0.0, 0.0, 0.0], 0.0, 0.0, 0.0, dt)
    for j, j0, j_init, g in zip(est, nominal, [1e-2, 0.0, 2e-2], [1.0, 0.5, 0.25]):
        assert j == pytest.approx(j0 + (j_init - j0) * math.exp(-2.0 * g * 1.0), rel=1e-12)


def test_sigma_modification_bounds_a_persistent_disturbance_where_the_plain_law_drifts():
    # a constant bias in the gradient step (what noise-driven drift looks like): plain law ramps,
    # sigma settles at J0 + c / (1 - exp(-sigma Gamma dt)) (its fixed point), eq. 4.11 corrected
    sig = SigmaModification(sigma=1.0, gamma=1.0, nominal=None)
    c = 1e-6
    est = [0.0, 0.0, 0.0]
    plain = 0.0
    for _ in range(20000):
        est = sig(est, [c, c, c], 0.0, 0.0, 0.0, 1e-3)
        plain += c
    fixed_point = c / (1.0 - math.exp(-1e-3))
    assert est[0] == pytest.approx(fixed_point, rel=1e-6)
    assert plain > 15 * est[0]


def test_the_printed_sign_of_eq_4_11_diverges_and_the_corrected_one_converges():
    # J_hat' = +sigma Gamma J_hat (eq. 4.11 as printed, zero error): J_hat grows like exp(sigma Gamma t)
    j_printed = 1e-3
    for _ in range(1000):
        j_printed += 1.0 * 1.0 * j_printed * 1e-3
    assert j_printed > 2.7e-3
    corrected = SigmaModification(sigma=1.0, gamma=1.0)([1e-3] * 3, [0.0] * 3, 0.0, 0.0, 0.0, 1.0)
    assert corrected[0] == pytest.approx(1e-3 * math.exp(-1.0))


# ----------------------------------------------------------------------------- e-modification
def test_e_modification_leak_vanishes_with_the_tracking_error():
    emod = EModification(sigma=10.0, gamma=1.0, nominal=[1e-3, 1e-3, 1e-3])
    est = [5e-3, 5e-3, 5e-3]
    step = [1e-6, -1e-6, 2e-6]
    assert emod(est, step, 0.0, 0.0, 0.0, 1e-3) == [a + b for a, b in zip(est, step)]
    # with ||e|| = 0.5 the leak rate is sigma ||e|| Gamma = 5 /s
    out = emod(est, step, 0.3, 0.4, 0.0, 1e-3)
    for o, j, d in zip(out, est, step):
        assert o == pytest.approx(1e-3 + (j - 1e-3) * math.exp(-5.0 * 1e-3) + d, rel=1e-12)
    assert emod.leak_rate == pytest.approx(5.0)


def test_e_modification_keeps_a_converged_estimate_while_sigma_unlearns_it():
    # after calibration the vehicle tracks well (small e) and nothing is excited: the sigma leak
    # drags the estimate back to J0 = 0 ("unlearning", eq. 4.13), the e-modification barely moves it
    def run(mod):
        ctrl = RateMRAC(k_gain=1.0, gamma=1.0, ref_tau=0.1, actuator_tau=0.0, inertia0=J_HUMMINGBIRD)
        ctrl.modification = mod
        fly(ctrl, FastPlant(J_HUMMINGBIRD, noise=0.002, seed=3), lambda t: (0.0, 0.0, 0.0), 10.0)
        return ctrl.estimate

    sigma = run(SigmaModification(sigma=0.1, gamma=1.0))
    emod = run(EModification(sigma=0.1, gamma=1.0))
    assert sigma[2] < 0.5 * J_HUMMINGBIRD[2]
    assert emod[2] == pytest.approx(J_HUMMINGBIRD[2], rel=0.01)


# ----------------------------------------------------------------------------- projection, diagonal
J_MIN, J_MAX = 1e-4, 5e-2

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
inside = st.floats(min_value=J_MIN, max_value=J_MAX)


@settings(max_examples=300, deadline=None)
@given(est=st.lists(inside, min_size=3, max_size=3), step=st.lists(finite, min_size=3, max_size=3))
def test_box_projection_keeps_the_estimate_in_the_box_for_any_step(est, step):
    proj = BoxProjection([J_MIN] * 3, [J_MAX] * 3)
    out = proj(est, step)
    assert all(J_MIN <= v <= J_MAX for v in out)


@settings(max_examples=200, deadline=None)
@given(est=st.lists(finite, min_size=3, max_size=3), step=st.lists(finite, min_size=3, max_size=3))
def test_box_projection_brings_an_estimate_from_outside_into_the_box(est, step):
    out = BoxProjection([J_MIN] * 3, [J_MAX] * 3)(est, step)
    assert all(J_MIN <= v <= J_MAX for v in out)


def test_box_projection_leaves_the_law_alone_in_the_interior_and_scales_the_outward_step_in_the_layer():
    proj = BoxProjection([1e-3] * 3, [1e-1] * 3, epsilon=0.1)
    est = [5e-3, 5e-3, 5e-3]
    step = [1e-5, -1e-5, 2e-5]
    assert proj(est, step) == [a + b for a, b in zip(est, step)]
    # inside the lower boundary layer [1e-3, 1.1e-3]: f = (1.1e-3 - theta) / 1e-4
    theta = 1.05e-3
    out = proj([theta] * 3, [-1e-6, 1e-6, -1e-6])
    assert out[0] == pytest.approx(theta - 1e-6 * 0.5)   # outward: scaled by 1 - f = 0.5
    assert out[1] == pytest.approx(theta + 1e-6)         # inward: untouched


@settings(max_examples=200, deadline=None)
@given(est=st.lists(inside, min_size=3, max_size=3),
       step=st.lists(st.floats(min_value=-1e-3, max_value=1e-3), min_size=3, max_size=3),
       true=st.lists(st.floats(min_value=2e-4, max_value=4e-2), min_size=3, max_size=3))
def test_box_projection_never_increases_the_lyapunov_function(est, step, true):
    # for theta* inside Omega_0 the projected estimate is no farther from theta* (in the Gamma^-1
    # metric of V, eq. 5.30) than the plain Euler step: the discrete form of
    # (theta - theta*)^T Gamma^-1 (Proj(y) - y) <= 0
    proj = BoxProjection([J_MIN] * 3, [J_MAX] * 3, epsilon=0.1)
    if not all(a + d <= t <= b - h for t, a, b, d, h in zip(true, proj.lo, proj.hi, proj._d_lo, proj._d_hi)):
        return  # theta* must be in Omega_0
    gamma = [1.0, 2.0, 0.5]
    out = proj(est, step)
    v_proj = sum((o - t) ** 2 / g for o, t, g in zip(out, true, gamma))
    v_plain = sum((e + s - t) ** 2 / g for e, s, t, g in zip(est, step, true, gamma))
    assert v_proj <= v_plain * (1 + 1e-12) + 1e-30


# ----------------------------------------------------------------------------- projection, full tensor
def _tensor(theta):
    jxx, jyy, jzz, jyz, jxz, jxy = theta
    return np.array([[jxx, jxy, jxz], [jxy, jyy, jyz], [jxz, jyz, jzz]])


def _physical(theta, margin=0.0):
    lam = np.linalg.eigvalsh(_tensor(theta))
    return lam[0] > 0.0 and lam[2] <= (1.0 - margin) * 0.5 * lam.sum() * (1 + 1e-9)


def test_closed_form_eigenvalues_and_eigenvector_match_numpy():
    rng = np.random.default_rng(4)
    for _ in range(500):
        a = rng.normal(size=(3, 3))
        a = a + a.T
        got = sym3_eigenvalues(a[0, 0], a[1, 1], a[2, 2], a[1, 2], a[0, 2], a[0, 1])
        assert np.allclose(got, np.linalg.eigvalsh(a), atol=1e-12 * np.abs(a).max())
        lam, vx, vy, vz, ok = sym3_max_eigenpair(a[0, 0], a[1, 1], a[2, 2], a[1, 2], a[0, 2], a[0, 1])
        v = np.array([vx, vy, vz])
        assert ok and np.allclose(a @ v, lam * v, atol=1e-9 * np.abs(a).max())


def test_the_tensor_set_contains_the_products_vehicle_which_gershgorin_would_exclude():
    proj = InertiaTensorProjection(J_MIN, J_MAX)
    assert proj.contains(list(PRODUCTS))
    jxx, jyy, jzz, jyz, jxz, jxy = PRODUCTS
    # diagonal dominance of tr/2 I - J (a polyhedral inner approximation) fails on the z row:
    assert abs(jxz) + abs(jyz) > 0.5 * (jxx + jyy - jzz)
    # a tensor violating the triangle inequality (a "flat plate" with Jzz > Jxx + Jyy) is outside
    assert not proj.contains([3e-3, 3e-3, 7e-3, 0.0, 0.0, 0.0])
    # and so is an indefinite one with admissible diagonal
    assert not proj.contains([5e-3, 5e-3, 8e-3, 0.0, 0.0, 6e-3])


def _random_inside(draw_floats):
    # a random physical tensor: J = R diag(l) R^T with triangle-satisfying principal moments
    l1, l2, frac, a, b, c = draw_floats
    l3 = min(l1 + l2, max(l1, l2)) + frac * (l1 + l2 - max(l1, l2)) * 0.9
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rx = np.array([[1, 0, 0], [0, cc, -sc], [0, sc, cc]])
    rot = rz @ ry @ rx
    j = rot @ np.diag([l1, l2, l3]) @ rot.T
    return [j[0, 0], j[1, 1], j[2, 2], j[1, 2], j[0, 2], j[0, 1]]


tensor_draw = st.tuples(st.floats(2e-3, 2e-2), st.floats(2e-3, 2e-2), st.floats(0.0, 1.0),
                        st.floats(-3.2, 3.2), st.floats(-3.2, 3.2), st.floats(-3.2, 3.2))
step6 = st.lists(st.floats(min_value=-1.0, max_value=1.0, allow_nan=False), min_size=6, max_size=6)
scale6 = st.sampled_from([1e-7, 1e-5, 1e-3, 1e-1, 10.0])


@settings(max_examples=300, deadline=None)
@given(draw=tensor_draw, step=step6, scale=scale6)
def test_tensor_projection_keeps_a_physical_positive_definite_tensor_for_any_step(draw, step, scale):
    proj = InertiaTensorProjection(J_MIN, J_MAX)
    est = _random_inside(draw)
    if not proj.contains(est):
        est = proj(est, [0.0] * 6)
    out = proj(est, [s * scale for s in step])
    assert proj.contains(out)
    assert _physical(out, margin=proj.margin)
    assert all(J_MIN <= v <= J_MAX for v in out[:3])


@settings(max_examples=200, deadline=None)
@given(est=st.lists(st.floats(min_value=-1.0, max_value=1.0), min_size=6, max_size=6), step=step6)
def test_tensor_projection_brings_any_estimate_into_the_set(est, step):
    proj = InertiaTensorProjection(J_MIN, J_MAX)
    out = proj(est, step)
    assert proj.contains(out) and _physical(out, margin=proj.margin)


@settings(max_examples=200, deadline=None)
@given(draw=tensor_draw, step=st.lists(st.floats(min_value=-1e-4, max_value=1e-4), min_size=6, max_size=6))
def test_tensor_projection_never_increases_the_lyapunov_function_when_it_does_not_clip(draw, step):
    gamma = [1.0, 1.0, 2.0, 0.5, 0.5, 1.0]
    proj = InertiaTensorProjection(J_MIN, J_MAX, gamma=gamma)
    est = _random_inside(draw)
    if not proj.contains(est):
        return
    out = proj(est, step)
    if proj.clipped:
        return
    true = list(PRODUCTS)  # inside Omega_0 (rho = 0.93 < (1 - mu)(1 - eps) = 0.94)
    assert proj.rho(true) < (1 - proj.margin) * (1 - proj.epsilon)
    v_proj = sum((o - t) ** 2 / g for o, t, g in zip(out, true, gamma))
    v_plain = sum((e + s - t) ** 2 / g for e, s, t, g in zip(est, step, true, gamma))
    assert v_proj <= v_plain * (1 + 1e-12) + 1e-30


def test_tensor_projection_is_the_identity_deep_inside():
    proj = InertiaTensorProjection(J_MIN, J_MAX)
    est = [6e-3, 6e-3, 7e-3, 1e-4, -1e-4, 2e-4]
    step = [1e-6, -2e-6, 1e-6, 1e-7, 0.0, -1e-7]
    assert proj(est, step) == pytest.approx([a + b for a, b in zip(est, step)], rel=0, abs=1e-18)
    assert not proj.active


def test_six_parameter_law_with_projection_learns_the_products_and_stays_physical():
    ctrl = RateMRAC(k_gain=1.0, gamma=2.0, ref_tau=0.1, actuator_tau=0.0, n_params=6,
                    inertia0=(4e-3, 4e-3, 6e-3))
    proj = make_projection(6, J_MIN, J_MAX, gamma=ctrl.gamma)
    ctrl.modification = proj
    plant = RotationalPlant(_tensor(PRODUCTS))

    def rich(t):
        return [math.sin(2.1 * t) + 0.5 * math.sin(5.3 * t), math.sin(3.7 * t + 1.0), 0.8 * math.sin(1.3 * t + 2.0)]

    dt = 1e-3
    for k in range(int(40.0 / dt)):
        d = rich(k * dt)
        p, q, r = plant.gyro()
        plant.step(ctrl.update(d[0], d[1], d[2], p, q, r, dt, True), dt)
        if k % 100 == 0:
            assert _physical(ctrl.estimate)
    for est, true in zip(ctrl.estimate, PRODUCTS):
        assert abs(est - true) < 0.05 * PRODUCTS[2]


# ----------------------------------------------------------------------------- factory
def test_make_modification_follows_arc_mod():
    assert make_modification(0) is None
    assert isinstance(make_modification(1, deadzone=0.1), DeadZone)
    assert make_modification(1, deadzone=0.1, smooth=True).smooth
    assert isinstance(make_modification(2, sigma=0.5, gamma=1.0), SigmaModification)
    assert isinstance(make_modification(3, sigma=0.5, gamma=1.0, nominal=J_HUMMINGBIRD), EModification)
    assert isinstance(make_modification(4, j_min=1e-4, j_max=1.0), BoxProjection)
    assert isinstance(make_modification(4, j_min=1e-4, j_max=1.0, n_params=6, gamma=[1.0] * 6),
                      InertiaTensorProjection)
    with pytest.raises(ValueError):
        make_modification(5)
    with pytest.raises(ValueError):
        make_modification(4, j_min=[1e-3, 1e-3, 8e-3], j_max=[2e-3, 2e-3, 9e-3], n_params=6)  # empty set
