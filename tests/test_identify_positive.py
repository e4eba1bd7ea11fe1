"""Positive cases with a known truth: a flight of known effectiveness, lag, damping and hover
thrust (tests/identify_flight.py), recorded as a tlog and as a DataFlash log at 250 and 50 Hz."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import identify_flight as flight  # tests/identify_flight.py (pytest puts tests/ on sys.path)
from identify.authority import torque_authority
from identify.cli import main

ROOT = Path(__file__).resolve().parents[1]
SECONDS = 20.0


def identify(path, capsys):
    assert main([str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("fmt", ["tlog", "bin"])
def test_250_hz_log_gives_effectiveness_lag_damping_and_hover(tmp_path, capsys, fmt):
    path = tmp_path / f"flight.{fmt}"
    (flight.write_tlog if fmt == "tlog" else flight.write_dataflash)(path, 250.0, SECONDS)
    r = identify(path, capsys)
    assert r["log"]["format"] == ("tlog" if fmt == "tlog" else "dataflash")
    assert r["log"]["autopilot"] == ("px4" if fmt == "tlog" else "ardupilot")
    for name, b, d in zip(("roll", "pitch", "yaw"), flight.EFFECTIVENESS, flight.DAMPING):
        a = r["axes"][name]
        assert a["identified"], a["reason"]
        assert a["effectiveness"] == pytest.approx(b, rel=0.03)
        lo, hi = a["effectiveness_ci"]
        assert lo < a["effectiveness"] < hi and (hi - lo) < 0.1 * b
        assert a["r2_holdout"] >= 0.9
        # the lag itself, not shortened by the held snapshot (half a 4 ms period: 27.6 ms) or pulled
        # long by the snapshot noise in the equation error
        assert a["lag_identified"] and a["lag_s"] == pytest.approx(flight.TIME_CONSTANT, rel=0.07)
        assert a["damping"] == pytest.approx(d, rel=0.2)
    assert r["hover_thrust"]["identified"]
    assert r["hover_thrust"]["value"] == pytest.approx(flight.HOVER, rel=0.01)
    assert r["motor_time_constant"]["value"] == pytest.approx(flight.TIME_CONSTANT, rel=0.3)


@pytest.mark.parametrize("fmt", ["tlog", "bin"])
def test_50_hz_log_gives_the_effectiveness_and_says_the_lag_needs_a_faster_log(tmp_path, capsys, fmt):
    path = tmp_path / f"flight50.{fmt}"
    (flight.write_tlog if fmt == "tlog" else flight.write_dataflash)(path, 50.0, SECONDS)
    r = identify(path, capsys)
    assert r["log"]["rate_hz"] == pytest.approx(50.0, rel=0.01)
    for name, b in zip(("roll", "pitch", "yaw"), flight.EFFECTIVENESS):
        a = r["axes"][name]
        assert a["identified"] and a["effectiveness"] == pytest.approx(b, rel=0.10)
        assert not a["lag_identified"] and a["lag_s"] is None and "too low for the lag" in a["lag_reason"]
    assert any("log faster" in s for s in r["next_time"])


def test_a_dataflash_log_without_events_is_segmented_from_thrust_and_acceleration(tmp_path, capsys):
    path = tmp_path / "noev.bin"
    flight.write_dataflash(path, 250.0, SECONDS, events=False)
    r = identify(path, capsys)
    assert r["log"]["airborne_from"] == "derived"
    assert r["airborne_s"] == pytest.approx(SECONDS - 0.6, abs=0.2)    # the 0.3 s edges are trimmed
    assert r["axes"]["roll"]["identified"]


def test_a_dataflash_log_cut_mid_record_is_read_up_to_the_cut(tmp_path, capsys):
    path = tmp_path / "cut.bin"
    flight.write_dataflash(path, 250.0, SECONDS)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2 + 7])
    r = identify(path, capsys)
    assert r["log"]["duration_s"] == pytest.approx(SECONDS / 2, rel=0.05)


def test_with_the_airframe_and_the_mass_the_inertia_in_kg_m2(tmp_path, capsys):
    from onboard.airframe import load_airframe

    vehicle = ROOT / "sim" / "vehicles" / "hummingbird.toml"
    path = tmp_path / "motors.tlog"
    flight.write_tlog(path, 250.0, SECONDS, airframe=load_airframe(vehicle))
    out = tmp_path / "out"
    assert main([str(path), "--airframe", str(vehicle), "--mass", str(flight.MASS), "--motor-gain", "1", "--json",
                 "--out", str(out)]) == 0
    r = json.loads(capsys.readouterr().out)
    # --out plots the inertia fit (torque of the motor outputs) beside the rates fit
    for png in ("angular_acceleration_heldout.png", "inertia_heldout.png", "hover_thrust.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for got, want, ci in zip(r["inertia"]["value"], flight.INERTIA, r["inertia"]["ci"]):
        assert got == pytest.approx(want, rel=0.05) and ci[0] < got < ci[1]
    # kn calibrated from the mass; the mass back from the airframe's kn and the commanded speeds
    assert r["kn"] == pytest.approx(8.3929e-6, rel=0.02)
    assert r["mass"]["value"] == pytest.approx(flight.MASS, rel=0.02)


def test_a_tlog_with_only_motor_outputs_and_esc_speeds(tmp_path, capsys):
    # an autopilot's tlog: HIGHRES_IMU, SERVO_OUTPUT_RAW, ESC_STATUS, no torque command
    from onboard.airframe import load_airframe

    vehicle = ROOT / "sim" / "vehicles" / "hummingbird.toml"
    path = tmp_path / "outputs.tlog"
    flight.write_tlog(path, 250.0, SECONDS, airframe=load_airframe(vehicle), torque_command=False, esc=True)
    assert main([str(path), "--json"]) == 3
    assert "give --airframe FILE" in capsys.readouterr().err
    assert main([str(path), "--airframe", str(vehicle), "--mass", str(flight.MASS), "--motor-gain", "1", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    # the command rebuilt from the outputs and normalised as PX4's torque setpoint is (one unit the
    # torque authority): the effectiveness is authority / J, as from a log with the setpoint
    airframe = load_airframe(vehicle)
    authority = torque_authority([r_[:2] for r_ in airframe.rotors], airframe.kn * airframe.max_speed ** 2, airframe.km)
    for name, j, tau in zip(("roll", "pitch", "yaw"), flight.INERTIA, authority):
        assert r["axes"][name]["identified"]
        assert r["axes"][name]["effectiveness"] == pytest.approx(tau / j, rel=0.03)
    # so PX4's gains are per unit command: the same P as designed from the true normalised model
    # (a command in N m gave a P authority times too small, here 1 / 0.29 for roll)
    from identify.gains import design_px4
    from identify.model import AxisModel
    ok = {"effectiveness": True, "lag": True, "damping": True, "bias": True, "inertia": True}
    truth = [AxisModel(a, tau / j, flight.TIME_CONSTANT, None, d, 0.0, j, dict(ok), {}, 0.99)
             for a, j, tau, d in zip(("roll", "pitch", "yaw"), flight.INERTIA, authority, flight.DAMPING)]
    want, _ = design_px4(truth)
    got = r["suggestions"]["px4"]["params"]
    assert got["MC_ROLLRATE_P"] == pytest.approx(want["MC_ROLLRATE_P"], rel=0.1)
    assert r["mass"]["source"] == "ESC speeds" and r["mass"]["value"] == pytest.approx(flight.MASS, rel=0.02)
    mt = r["motor_time_constant"]
    assert mt["source"] == "ESC speeds" and mt["identified"]
    assert mt["value"] == pytest.approx(flight.TIME_CONSTANT, rel=0.3)
