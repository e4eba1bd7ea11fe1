"""Battery: open-circuit voltage over charge, sag with current, charge integration."""
import math

import pytest

from sim.battery import Battery, cell_voltage


def test_full_and_empty_cell_voltages_and_monotone_curve():
    assert cell_voltage(1.0) == pytest.approx(4.2)
    assert cell_voltage(0.0) == pytest.approx(3.3)
    vs = [cell_voltage(i / 100) for i in range(101)]
    assert all(a < b for a, b in zip(vs, vs[1:]))


def test_terminal_voltage_sags_by_i_r_and_delivers_the_power():
    b = Battery(cells=3, internal_resistance=0.05, power_coefficient=15.0, idle_power=1.0)
    thrusts = [0.8] * 4
    b.step(thrusts, 0.001)
    p = 15.0 * 4 * 0.8 ** 1.5 + 1.0
    assert b.power == pytest.approx(p)
    assert b.voltage == pytest.approx(b.open_circuit_voltage() - b.current * 0.05, rel=1e-6)
    assert b.voltage * b.current == pytest.approx(p, rel=1e-9)
    assert b.voltage < 12.6


def test_charge_decreases_by_the_integrated_current():
    b = Battery(capacity_mah=1000.0, internal_resistance=0.0, power_coefficient=0.0, idle_power=126.0)
    # 126 W at 12.6 V = 10 A; 36 s at 10 A is 100 mAh = 10 % (voltage changes little over 10 %)
    for _ in range(3600):
        b.step([], 0.01)
    assert b.consumed_mah() == pytest.approx(100.0, rel=0.02)
    assert b.remaining == pytest.approx(0.9, abs=0.002)


def test_current_saturates_beyond_the_maximum_power_point():
    b = Battery(cells=1, internal_resistance=1.0, power_coefficient=0.0, idle_power=100.0)
    b.step([], 0.001)
    assert math.isfinite(b.current) and b.current == pytest.approx(4.2 / 2.0)
