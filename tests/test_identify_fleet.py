"""arc-identify on drawn fleet vehicles (tools/identify_fleet.py): one flight each, a 250 Hz ULog and
a 50 Hz DataFlash log, identified with the vehicle file as --airframe and the true --mass, against
the draw's truth (inertia from the parts, the drawn motor T, the hover thrust that holds m g)."""

from __future__ import annotations

import pytest

from harness.fleet.draw import draw_vehicle, motor_gains
from tools.identify_fleet import compare, run_vehicle, truth_of

SEED = 1
ESC_INDEX, NO_ESC_INDEX = 0, 3      # vehicle 0 has ESC telemetry, the odd ones have none


def test_the_truths_follow_the_draw():
    with_esc, without = draw_vehicle(SEED, ESC_INDEX), draw_vehicle(SEED, NO_ESC_INDEX)
    assert with_esc.draw["esc"] and not without.draw["esc"]
    t = truth_of(without)
    d = without.draw
    # no ESC: the motors' gains are not divided out; the draw folds the common gain into kn (the
    # realised gains' mean square is 1), and each rotor of a quad_x holds a quarter of the weight,
    # so its hover command squared carries 1 / K_i^2: the hover collective (the commands' mean
    # square) is plain mean(1 / K_i^2), above plain (the rotors' shares differ by the centre of
    # mass's offset: 0.03 %)
    n = d["rotors"]
    plain = d["mass"] * 9.80665 / (n * d["kn"] * d["max_speed"] ** 2)
    gains = motor_gains(d["motor_gain"], d["motor_gain_spread"], d["spread_seed"], n)
    assert d["motor_gain_spread"] > 0.0 and max(gains) - min(gains) > 0.01
    assert sum(k * k for k in gains) / n == pytest.approx(1.0, rel=1e-12)
    assert t["hover_thrust"] == pytest.approx(plain * sum(1.0 / (k * k) for k in gains) / n, rel=1e-3)
    assert t["hover_thrust"] > plain * 1.002
    te = truth_of(with_esc)
    de = with_esc.draw
    assert te["hover_thrust"] == pytest.approx(de["mass"] * 9.80665 / (de["rotors"] * de["kn"] * de["max_speed"] ** 2))


def test_compare_fails_what_is_off_target():
    truth = {"mass": 1.0, "inertia": [0.01, 0.01, 0.02], "motor_tau": 0.05, "hover_thrust": 0.4,
             "effectiveness": [100.0, 100.0, 10.0], "esc": True}
    axis = {"r2_holdout": 0.95, "identified": True, "effectiveness": 100.0, "lag_identified": False, "lag_s": None}
    good = {"log": {"format": "ulog"}, "axes": {"roll": axis, "pitch": axis, "yaw": {**axis, "effectiveness": 10.4}},
            "inertia": {"value": [0.0101, 0.0099, 0.0203]}, "motor_time_constant": {"value": 0.06},
            "hover_thrust": {"value": 0.402, "identified": True}, "mass": {"value": 1.01}}
    assert compare(good, truth, 250.0)["passed"]
    for key, bad in (("inertia", {"value": [0.0106, 0.01, 0.02]}), ("motor_time_constant", {"value": 0.07}),
                     ("hover_thrust", {"value": 0.405, "identified": True}), ("mass", {"value": 1.03})):
        assert not compare({**good, key: bad}, truth, 250.0)["passed"], key
    # DataFlash reports ArduPilot's hover throttle: thrust = throttle^2
    assert compare({**good, "log": {"format": "dataflash"},
                    "hover_thrust": {"value": 0.402 ** 0.5, "identified": True}}, truth, 250.0)["checks"]["hover"]
    assert compare(good, truth, 50.0)["passed"]
    # at 50 Hz a lag is either not reported or within 30 % of the motor T: 50 ms for 50 passes, 70 fails
    seen = {**good, "axes": {**good["axes"], "roll": {**axis, "lag_identified": True, "lag_s": 0.05}}}
    assert compare(seen, truth, 50.0)["checks"]["lag"] and not compare(seen, truth, 50.0)["lag_not_identifiable"]
    wrong = {**good, "axes": {**good["axes"], "roll": {**axis, "lag_identified": True, "lag_s": 0.07}}}
    assert not compare(wrong, truth, 50.0)["checks"]["lag"]
    # and the motor time constant from the ESC speeds: 70 ms identified for 50 fails, not identified passes
    esc_wrong = {**good, "motor_time_constant": {"value": 0.07, "identified": True, "source": "ESC speeds"}}
    assert not compare(esc_wrong, truth, 50.0)["checks"]["lag"]
    esc_unsure = {**good, "motor_time_constant": {"value": 0.07, "identified": False, "source": "ESC speeds"}}
    assert compare(esc_unsure, truth, 50.0)["checks"]["lag"]
    assert not compare(good, {**truth, "effectiveness": [100.0, 100.0, 11.7]}, 50.0)["passed"]


@pytest.mark.slow
# vehicle 0 (a quad_plus with ESC telemetry) and vehicle 1 (a quad_x without, whose roll and pitch
# were the failure a held logged command, the equation error's lag and an unmodelled thrust torque
# made: held-out R^2 0.71, inertia -58 %); the others: docs/identify.md
@pytest.mark.parametrize("index", [ESC_INDEX, 1])
def test_a_drawn_vehicle_is_identified_from_a_250_hz_ulog_and_a_50_hz_dataflash_log(tmp_path, index):
    row = run_vehicle(SEED, index, tmp_path, logs=((250.0, ".ulg"), (50.0, ".bin")))
    ulg, bin50 = row["logs"]
    assert ulg["checks"] == {"inertia": True, "motor_tau": True, "hover": True, "mass": True, "r2": True}, ulg
    assert bin50["checks"] == {"effectiveness": True, "lag": True}, bin50
    # ESC telemetry gives the motor T from the rotor speeds; without it only the rates tell it
    assert ulg["motor_tau_source"] == ("ESC speeds" if row["truth"]["esc"] else "rates (motor lag plus loop delays)")


def test_the_drawn_file_lists_the_gains_its_spread_gives(tmp_path):
    # arc-identify reads each motor's gain from the vehicle file ([motors] gains): the drawn file
    # lists the same floats the spread would draw, so the simulator flies the same motors
    from harness.fleet.draw import draw_vehicle, motor_gains
    from sim.vehicle_file import load_vehicle
    drawn = draw_vehicle(1, 9)
    d = drawn.draw
    gains = motor_gains(d["motor_gain"], d["motor_gain_spread"], d["spread_seed"], d["rotors"])
    plain = tmp_path / "plain.toml"
    plain.write_text(drawn.text)
    a = load_vehicle(str(plain)).motors
    assert "gain_spread" not in drawn.text
    assert "gains = [" in drawn.text and a.gains == tuple(gains)
