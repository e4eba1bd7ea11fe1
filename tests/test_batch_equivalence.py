"""The vectorised batch (sim.batch_plant + onboard.control.batch_controller) is the scalar path, vehicle by vehicle.

The scalar path is the simulator's Vehicle and the onboard's OnboardCore coupled in one process as
over the vehicle link (tests/inproc.py's coupling: ESC_STATUS in whole RPM at 250 Hz before the
HIL_SENSOR of the same sample, the controls of the cycle applied for the next step).  A batch of one
must follow it within 1e-9 for 10 s, and a batch of several different vehicles
must follow each vehicle's own scalar run.
"""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from onboard.airframe import load_airframe
from onboard.control.batch_controller import BatchTestStandController
from onboard.core import OnboardCore
from onboard.control.modifications import make_modification
from protocol.params import PARAMS, coerce
from sim.batch_plant import BatchPlant
from sim.cli import resolve_vehicle
from sim.vehicle import Vehicle

PATH = str(resolve_vehicle("hummingbird"))
TOL = 1e-9


def params(**overrides):
    values = {p.name: coerce(p, p.default) for p in PARAMS}
    # ARC_MON 1: the drift monitor warns only (the batch does not vectorise its freeze, ARC_MON 2)
    # ARC_NORM 0: the thesis's plain gradient law (the batch does not vectorise the normalisation)
    # ARC_DAMP 0: the thesis's rotational model (the batch does not vectorise the damping and bias columns)
    # ARC_EST 0: the law's own gradient (the batch does not vectorise the least-squares rate model)
    values.update({"ARC_K": 1.0, "ARC_GAMMA": 1.0, "ARC_MON": 1, "ARC_NORM": 0.0, "ARC_DAMP": 0, "ARC_EST": 0})
    values.update(overrides)
    return values


class Scalar:
    """One vehicle through the scalar code."""

    def __init__(self, p, *, inertia=None, motor_dynamics=True, modification=None):
        kw = {}
        self.vehicle = Vehicle(PATH, seed=0, rotational_only=True, gyro_noise=0.0, motor_dynamics=motor_dynamics, **kw)
        if inertia is not None:
            from sim.rigid_body import inertia_tensor
            self.vehicle.body.set_mass_properties(self.vehicle.body.mass, inertia_tensor(inertia[:3], inertia[3:] or (0.0, 0.0, 0.0)))
        self.core = OnboardCore(load_airframe(PATH), dict(p), None, test_stand=True, auto=True)
        if modification is not None:
            self.core.mrac.modification = modification
        self.k = 0

    def step(self):
        v, core = self.vehicle, self.core
        if self.k % 4 == 0:
            rpm = [int(round(n * 60 / (2 * math.pi))) for n in v.rotor_speeds]
            core.on_esc(SimpleNamespace(index=0, time_usec=v.time_us, rpm=rpm))
        s = v.sensors()
        core.on_sensor((v.time_us, *s.accel, *s.gyro, *s.mag, s.abs_pressure, 0.0, s.pressure_alt, s.temperature, 0x1FFF, 0))
        v.step(core.controls, 0.001)
        self.k += 1


class Batch:
    def __init__(self, p, n, **plant_kw):
        self.plant = BatchPlant(PATH, n, gyro_noise=0.0, **plant_kw)
        self.ctrl = BatchTestStandController(load_airframe(PATH), p, n, smooth_deadzone=False)
        self.k = 0

    def step(self):
        plant, ctrl = self.plant, self.ctrl
        if self.k % 4 == 0:
            ctrl.on_esc(plant.esc_rpm(), plant.time_us)
        ctrl.on_sensor(plant.time_us, plant.gyro())
        plant.step(ctrl.controls)
        self.k += 1


def compare(scalars, batch, steps):
    worst = 0.0
    for k in range(steps):
        for s in scalars:
            s.step()
        batch.step()
        if k % 10 == 0 or k == steps - 1:
            for i, s in enumerate(scalars):
                rates = np.array(s.vehicle.rates)
                est = np.array(s.core.mrac.estimate)
                ctl = np.array(s.core.controls[:4])
                worst = max(worst, np.max(np.abs(rates - batch.plant.w[:, i])),
                            np.max(np.abs(est - batch.ctrl.estimate[:, i])),
                            np.max(np.abs(ctl - batch.ctrl.controls[:, i])))
                assert worst < TOL, (k, i, rates, batch.plant.w[:, i], est, batch.ctrl.estimate[:, i])
    return worst


@pytest.mark.parametrize("case", ["case2", "case1"])
def test_a_batch_of_one_follows_the_scalar_run_for_10_s(case):
    # GIVEN the thesis's case II (PT1 motors) or case I (ideal rotors, ARC_MOT_TAU = 0), noise-free
    p = params() if case == "case2" else params(ARC_MOT_TAU=0.0)
    scalar = Scalar(p, motor_dynamics=(case == "case2"))
    batch = Batch(p, 1, motor_dynamics=(case == "case2"))
    # WHEN both fly the calibration manoeuvre for 10 s
    compare([scalar], batch, 10_000)
    # THEN (checked every 10 ms) rates, estimates and controls agree within 1e-9, and it learnt something
    assert scalar.core.mrac.estimate[0] > 0.9 * 5.6e-3
    assert batch.ctrl.supervisor.calibrating == scalar.core.supervisor.calibrating


def test_a_batch_of_different_vehicles_follows_each_scalar_run():
    # GIVEN three vehicles with different inertia and gains, in one batch
    gammas = [0.5, 1.0, 3.0]
    ks = [0.5, 1.0, 2.0]
    inertias = [(5.6e-3, 5.6e-3, 8.9e-3), (4.0e-3, 7.0e-3, 9.5e-3), (8.0e-3, 6.0e-3, 1.2e-2)]
    scalars = [Scalar(params(ARC_K=k, ARC_GAMMA=g), inertia=j) for k, g, j in zip(ks, gammas, inertias)]
    batch = Batch(params(ARC_K=np.array(ks), ARC_GAMMA=np.array(gammas)), 3, inertia=np.array(inertias))
    # THEN each column of the batch is its own scalar run
    compare(scalars, batch, 4000)
    assert len({round(x, 6) for x in batch.ctrl.estimate[0]}) == 3


@pytest.mark.parametrize("mod,extra", [(1, {"ARC_DZ": 0.001}), (2, {"ARC_SIGMA": 0.01}), (3, {"ARC_SIGMA": 0.5})])
def test_modifications_follow_the_scalar_ones(mod, extra):
    # GIVEN the dead-zone, sigma and e-modification of onboard.control.modifications on the scalar MRAC
    p = params(ARC_MOD=mod, ARC_GAMMA=2.0, **extra)
    # (the core builds the same modification from ARC_MOD; set it explicitly so the test does not depend on that)
    scalar = Scalar(p, modification=make_modification(mod, deadzone=p["ARC_DZ"], sigma=p["ARC_SIGMA"],
                                                      gamma=[p["ARC_GAMMA"]] * 3, n_params=3))
    batch = Batch(p, 1)
    compare([scalar], batch, 4000)
    assert batch.ctrl.estimate[0, 0] > 0.0


def test_noisy_batches_are_deterministic_for_a_seed_and_differ_across_seeds():
    def run(seed):
        plant = BatchPlant(PATH, 4, gyro_noise=0.02, seed=seed)
        ctrl = BatchTestStandController(load_airframe(PATH), params(), 4)  # noqa: F841
        for k in range(1500):
            if k % 4 == 0:
                ctrl.on_esc(plant.esc_rpm(), plant.time_us)
            ctrl.on_sensor(plant.time_us, plant.gyro())
            plant.step(ctrl.controls)
        return plant.w.copy(), ctrl.estimate.copy()

    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_products_of_inertia_take_the_full_tensor_path():
    # GIVEN vehicles whose tensors have products of inertia (the plant's general J w, J^-1 u path)
    inertias = [(5.6e-3, 5.6e-3, 8.9e-3, 2e-4, -1e-4, 3e-4), (6.0e-3, 5.0e-3, 9.0e-3, 0.0, 0.0, -2e-4)]
    scalars = [Scalar(params(), inertia=j) for j in inertias]
    batch = Batch(params(), 2, inertia=np.array(inertias))
    assert not batch.plant._diagonal
    compare(scalars, batch, 3000)
