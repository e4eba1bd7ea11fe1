"""Simulated flights written as PX4 ULog, ArduPilot DataFlash and tlog, read back with the readers
the tools use (pyulog, pymavlink's DFReader, mavutil): message counts at the chosen rate, field
values against the recording, timestamps and parameters."""
import collections
import math

import numpy as np
import pytest
from pymavlink import DFReader, mavutil
from pyulog import ULog

from harness.logwrite import record_flight, write_log
from harness.scenarios import cli as scenario_cli
from protocol.dialect import use_in_mavutil

SECONDS = 3.0


@pytest.fixture(scope="module")
def quad():
    return record_flight("hover", duration=SECONDS, log_rate_hz=250.0)


@pytest.fixture(scope="module")
def hexa():
    return record_flight("hover", vehicle="hexa", duration=3.0, log_rate_hz=250.0)  # airborne from 2.0 s


def test_the_recording_is_the_flight_at_the_log_rate(quad):
    t = quad.data["t_us"]
    assert len(t) == int(SECONDS * 250) and set(np.diff(t)) == {4000}
    # the vehicle took off: armed, off the ground, thrust commanded near its hover value
    assert quad.data["armed"][-1] and not quad.data["landed"][-1] and -quad.data["position"][-1, 2] > 0.05
    hover = quad.truth["mass"] * 9.80665 / (4 * quad.rotor_thrust_max)
    assert np.median(quad.thrust_normalised[-100:]) == pytest.approx(hover, rel=0.1)
    # the measured gyro is the true rate plus the sensor's noise (hummingbird.toml: 0.005 rad/s)
    noise = np.std(quad.data["gyro"] - quad.data["gyro_true"], axis=0)
    assert np.all((0.002 < noise) & (noise < 0.01))


def test_a_lower_log_rate_records_the_same_flight_at_every_fifth_sample(quad):
    slow = record_flight("hover", duration=SECONDS, log_rate_hz=50.0)
    assert len(slow.data["t_us"]) == int(SECONDS * 50)
    for key in ("t_us", "gyro", "torque", "motors", "rotor_speed"):
        np.testing.assert_array_equal(slow.data[key], quad.data[key][::5])
    with pytest.raises(ValueError, match="divide"):
        record_flight("hover", duration=0.1, log_rate_hz=300.0)


def test_ulog_round_trip_through_pyulog(quad, tmp_path):
    path = tmp_path / "flight.ulg"
    write_log(quad, path)
    log = ULog(str(path))
    n = len(quad.data["t_us"])
    counts = {d.name: len(d.data["timestamp"]) for d in log.data_list}
    for topic in ("sensor_combined", "vehicle_angular_velocity", "vehicle_torque_setpoint", "vehicle_thrust_setpoint",
                  "actuator_motors", "esc_status", "vehicle_attitude", "vehicle_local_position"):
        assert counts[topic] == n, topic
    assert 1 <= counts["vehicle_land_detected"] <= SECONDS + 3  # on a change and once a second
    sc = log.get_dataset("sensor_combined").data
    np.testing.assert_array_equal(sc["timestamp"], quad.data["t_us"])
    np.testing.assert_allclose(sc["gyro_rad[1]"], quad.data["gyro"][:, 1], rtol=1e-6, atol=1e-9)
    torque = log.get_dataset("vehicle_torque_setpoint").data
    for i in range(3):
        np.testing.assert_allclose(torque[f"xyz[{i}]"], quad.data["torque"][:, i] / quad.authority[i], rtol=1e-6,
                                   atol=1e-9)
    thrust = log.get_dataset("vehicle_thrust_setpoint").data["xyz[2]"]
    np.testing.assert_allclose(-thrust, quad.thrust_normalised, rtol=1e-6, atol=1e-9)
    motors = log.get_dataset("actuator_motors").data
    np.testing.assert_allclose(motors["control[3]"], quad.data["motors"][:, 3], rtol=1e-6)
    assert np.all(np.isnan(motors["control[4]"]))  # unused outputs
    esc = log.get_dataset("esc_status").data
    assert np.all(esc["esc_count"] == 4)
    np.testing.assert_array_equal(esc["esc[2].esc_rpm"], np.rint(quad.data["rotor_speed"][:, 2] * 60 / (2 * math.pi)))
    p = log.initial_parameters
    assert p["CA_ROTOR_COUNT"] == 4 and p["MAV_TYPE"] == 2
    for i, (x, y, _z, spin) in enumerate(quad.rotors):
        assert p[f"CA_ROTOR{i}_PX"] == pytest.approx(x) and p[f"CA_ROTOR{i}_PY"] == pytest.approx(y)
        assert p[f"CA_ROTOR{i}_CT"] == pytest.approx(quad.kn * quad.max_speed ** 2, rel=1e-6)
        assert p[f"CA_ROTOR{i}_KM"] == pytest.approx(quad.km * spin, rel=1e-6)
    assert p["MPC_THR_HOVER"] == pytest.approx(quad.hover_thrust_estimate, rel=1e-6)
    # pyulog writes it back unchanged
    again = tmp_path / "again.ulg"
    log.write_ulog(str(again))
    back = ULog(str(again)).get_dataset("vehicle_torque_setpoint").data
    np.testing.assert_array_equal(back["xyz[0]"], torque["xyz[0]"])


def test_dataflash_round_trip_through_dfreader(hexa, tmp_path):
    path = tmp_path / "flight.bin"
    write_log(hexa, path)
    reader = DFReader.DFReader_binary(str(path))
    rows = collections.defaultdict(list)
    while (msg := reader.recv_msg()) is not None:
        rows[msg.get_type()].append(msg)
    n = len(hexa.data["t_us"])
    for kind in ("IMU", "RATE", "RCOU", "CTUN", "ATT"):
        assert len(rows[kind]) == n, kind
    assert len(rows["ESC"]) == 6 * n and {m.Instance for m in rows["ESC"]} == set(range(6))
    assert [m.TimeUS for m in rows["IMU"]] == list(hexa.data["t_us"])
    k = n // 2
    assert rows["IMU"][k].GyrZ == pytest.approx(hexa.data["gyro"][k, 2], rel=1e-6, abs=1e-9)
    assert rows["RATE"][k].R == pytest.approx(math.degrees(hexa.data["gyro"][k, 0]), rel=1e-5, abs=1e-6)
    assert rows["RATE"][k].POut == pytest.approx(hexa.data["torque"][k, 1] / hexa.authority[1], rel=1e-5, abs=1e-9)
    assert rows["RCOU"][k].C5 == round(1000 + 1000 * hexa.data["motors"][k, 4])
    assert rows["ESC"][6 * k + 3].RPM == pytest.approx(hexa.data["rotor_speed"][k, 3] * 60 / (2 * math.pi), rel=1e-6)
    assert rows["CTUN"][k].ThO == pytest.approx(math.sqrt(hexa.thrust_normalised[k]), rel=1e-5)
    params = {m.Name: m.Value for m in rows["PARM"]}
    assert params["FRAME_CLASS"] == 2 and params["FRAME_TYPE"] == 1
    assert params["MOT_THST_HOVER"] == pytest.approx(math.sqrt(hexa.hover_thrust_estimate), rel=1e-6)
    assert reader.mav_type == mavutil.mavlink.MAV_TYPE_QUADROTOR or "ArduCopter" in rows["MSG"][0].Message


def test_tlog_round_trip_through_mavutil(hexa, tmp_path):
    path = tmp_path / "flight.tlog"
    write_log(hexa, path)
    use_in_mavutil()
    conn = mavutil.mavlink_connection(str(path), dialect="arc_mavlink")
    rows = collections.defaultdict(list)
    while (msg := conn.recv_match()) is not None:
        rows[msg.get_type()].append(msg)
    n = len(hexa.data["t_us"])
    for kind in ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "ACTUATOR_CONTROL_TARGET", "SERVO_OUTPUT_RAW"):
        assert len(rows[kind]) == n, kind
    assert len(rows["ESC_STATUS"]) == 2 * n and {m.index for m in rows["ESC_STATUS"]} == {0, 4}
    assert len(rows["LOCAL_POSITION_NED"]) == pytest.approx(50 * 3.0, abs=2)
    assert rows["HEARTBEAT"][0].type == mavutil.mavlink.MAV_TYPE_HEXAROTOR
    assert len(rows["HEARTBEAT"]) == pytest.approx(3.0, abs=1)
    stamps = np.array([m._timestamp for m in rows["HIGHRES_IMU"]])
    np.testing.assert_allclose(np.diff(stamps), 0.004, atol=1e-6)
    k = n // 2
    assert rows["HIGHRES_IMU"][k].xgyro == pytest.approx(hexa.data["gyro"][k, 0], rel=1e-6, abs=1e-9)
    controls = rows["ACTUATOR_CONTROL_TARGET"][k].controls
    assert controls[2] == pytest.approx(hexa.data["torque"][k, 2] / hexa.authority[2], rel=1e-5, abs=1e-9)
    assert controls[3] == pytest.approx(hexa.thrust_normalised[k], rel=1e-5)
    params = {m.param_id: m.param_value for m in rows["PARAM_VALUE"]}
    assert params["CA_ROTOR_COUNT"] == 6 and params["CA_ROTOR2_PX"] == pytest.approx(hexa.rotors[2][0], rel=1e-6)
    landed = {m.landed_state for m in rows["EXTENDED_SYS_STATE"]}
    assert mavutil.mavlink.MAV_LANDED_STATE_IN_AIR in landed


def test_arc_scenario_record_log_writes_the_file_and_refuses_bad_requests(tmp_path, capsys):
    path = tmp_path / "short.tlog"
    assert scenario_cli.main(["hover", "--duration", "0.5", "--record-log", str(path), "--log-rate", "50"]) == 0
    assert path.stat().st_size > 0 and "50 Hz" in capsys.readouterr().out
    assert scenario_cli.main(["hover", "--record-log", str(tmp_path / "x.csv")]) == 2
    assert ".ulg" in capsys.readouterr().err
    assert scenario_cli.main(["hover", "--record-log", str(tmp_path / "x.ulg"), "--log-rate", "300"]) == 2
    assert "divide" in capsys.readouterr().err


@pytest.mark.slow
def test_the_normalised_torque_command_gives_back_authority_over_inertia():
    # GIVEN a 40 s hover with the calibration manoeuvre, recorded at 250 Hz
    flight = record_flight("hover", duration=40.0, log_rate_hz=250.0)
    h = 0.004
    u, w = flight.torque_normalised, flight.data["gyro_true"]
    air = ~flight.data["landed"]
    # WHEN the angular acceleration is fitted to the command through the motors' lag (T = 0.05 s)
    alpha = 1.0 - math.exp(-h / flight.truth["motor_time_constant"])
    lagged = np.zeros_like(u)
    for k in range(1, len(u)):
        lagged[k] = lagged[k - 1] + alpha * (u[k - 1] - lagged[k - 1])
    accel = np.gradient(w, h, axis=0)
    for axis in range(3):
        b = np.dot(lagged[air, axis], accel[air, axis]) / np.dot(lagged[air, axis], lagged[air, axis])
        # THEN the effectiveness is the torque authority over the inertia (measured: within 2 %)
        assert b == pytest.approx(flight.authority[axis] / flight.truth["inertia"][axis], rel=0.03)
