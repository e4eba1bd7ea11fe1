"""The fleet's figures from its vehicles (pure), the late-warning window, the truth the fleet
compares with, and the fleet report's files from a fleet object."""
import json
import math

import pytest

from harness.fleet.draw import draw_vehicle
from harness.fleet.run import truth_figures
from harness.fleet.summary import fleet_summary, monitor_warnings, relative_error_pct, vehicle_entry
from sim.vehicle_file import load_vehicle_text


def _entry(index, errors, *, esc=True, mass=0.1, diverged=False, warnings=(), tau=None, damping=None):
    draw = {"index": index, "name": f"v{index}", "esc": esc, "motor_gain": 0.9 + 0.01 * index, "layout": "quad_x", "mass": 1.0, "motor_tau": 0.02,
            "esc_rate_hz": 100.0 if esc else 0.0, "gyro_noise": 0.01, "rotor_radius": 0.1,
            "com_offset_pct_of_arm": 1.0}
    result = {"inertia_true": [1.0, 1.0, 2.0], "inertia_estimate": [1 + e / 100 for e in errors],
              "inertia_error_pct": list(errors), "mass_error_pct": mass, "tracking_rms": [0.01] * 3,
              "diverged": diverged}
    if tau is not None:
        result["motor_tau_estimate"] = tau
    if damping is not None:
        result["damping_estimate"] = damping
    return vehicle_entry(draw, result, damping_true=[0.01, 0.01, 0.0], motor_tau_true=0.02, warnings=warnings)


def test_summary_counts_the_worst_axis_and_treats_diverged_as_outside():
    vehicles = [_entry(0, [0.5, -1.9, 0.1]), _entry(1, [0.2, 3.0, -0.1]), _entry(2, [-7.0, 1.0, 1.0]),
                _entry(3, [0.1, 0.1, 0.1], diverged=True), _entry(4, [12.0, 0.0, 0.0], mass=-1.5)]
    s = fleet_summary(vehicles)
    assert s["count"] == 5
    assert s["within_2pct"] == pytest.approx(1 / 5)
    assert s["within_5pct"] == pytest.approx(2 / 5)
    assert s["within_10pct"] == pytest.approx(3 / 5)
    assert s["worst_inertia_error_pct"] == pytest.approx(12.0)
    assert s["worst_mass_error_pct"] == pytest.approx(1.5)
    assert s["diverged"] == 1
    t = s["targets"]
    assert not t["all_within_5pct"] and not t["most_within_2pct"] and not t["none_diverged"]
    assert not t["mass_within_1pct"]
    assert t["motor_tau_within_20pct_with_esc"] is None     # no estimate: nothing to check
    assert t["no_late_warnings"]


def test_targets_met_by_a_good_fleet_and_missed_by_one_bad_figure():
    good = [_entry(i, [0.5, -0.5, 1.0], esc=i % 2 == 0, tau=0.021, damping=[0.0105, 0.0095, 0.3])
            for i in range(10)]
    t = fleet_summary(good)["targets"]
    assert all(t.values()), t                               # the z damping (truth 0) is not checked
    bad_tau = good[:-1] + [_entry(9, [0.5, -0.5, 1.0], esc=False, tau=0.0265)]   # +32.5 % without ESC
    assert fleet_summary(bad_tau)["targets"]["motor_tau_within_30pct_without_esc"] is False
    late = good[:-1] + [_entry(9, [0.5, 0.5, 0.5], esc=False, warnings=["DRIFT from 35.00 s"])]
    assert fleet_summary(late)["targets"]["no_late_warnings"] is False
    assert fleet_summary(late)["warning_counts"] == {"DRIFT": 1} and fleet_summary(good)["warning_counts"] == {}
    one_at_3 = good[:-1] + [_entry(9, [3.0, 0.0, 0.0], esc=False)]
    s = fleet_summary(one_at_3)
    assert s["targets"]["all_within_5pct"] and s["targets"]["most_within_2pct"] and s["within_2pct"] == 0.9


def test_monitor_warnings_only_in_the_window():
    times = [0.0, 10.0, 29.9, 30.0, 31.0, 39.0]
    flags = [1, 32, 2, 0, 32 | 8, 32]
    assert monitor_warnings(times, flags, 40.0) == ["MASS_IMPLAUSIBLE from 31.00 s", "SATURATED from 31.00 s"]
    assert monitor_warnings(times, [0] * 6, 40.0) == []


def test_a_flight_without_estimates_gives_strict_json():
    entry = vehicle_entry({"index": 0, "name": "v0", "esc": False}, {
        "inertia_true": [1.0, 1.0, 2.0], "inertia_estimate": [float("nan")] * 3,
        "inertia_error_pct": [float("nan")] * 3, "tracking_rms": [float("nan")] * 3, "diverged": True},
        damping_true=None, motor_tau_true=0.02, warnings=[])
    json.dumps(entry, allow_nan=False)
    assert entry["inertia_error_pct"] == [None] * 3 and entry["worst_inertia_error_pct"] is None
    assert fleet_summary([entry])["within_10pct"] == 0.0


def test_relative_errors():
    assert relative_error_pct([1.1, 0.0, 2.0], [1.0, 0.0, 2.5]) == pytest.approx([10.0, None, -20.0])
    assert relative_error_pct(None, 1.0) is None and relative_error_pct(float("nan"), 1.0) is None


def test_damping_truth_is_the_rotors_hover_damping():
    # D_x = sum c_a n_i y_i^2 + c_d n_i z_i^2 at the hover speeds (sim/aero.py): for a symmetric
    # quad_x with its CoM on the rotor plane's centre every rotor runs at sqrt(m g / (4 kn))
    v = draw_vehicle(0, 1)
    text = v.text.replace("com = [", "com = [0.0, 0.0, 0.0] # [")
    config = load_vehicle_text(text)
    assert config.airframe.geometry is not None or len(config.airframe.rotors) in (4, 6, 8)
    damping, tau = truth_figures(config)
    n = [math.sqrt(config.mass * 9.80665 / (len(config.airframe.rotors) * config.airframe.kn))] * len(config.airframe.rotors)
    c_a, c_d = config.aero.inflow_thrust, config.aero.rotor_drag
    dz = sum(c_d * ni * (r.position[0] ** 2 + r.position[1] ** 2) for ni, r in zip(n, config.airframe.rotors))
    if v.draw["layout"] != "quad_long":
        dx = sum(c_a * ni * r.position[1] ** 2 for ni, r in zip(n, config.airframe.rotors))
        assert damping[0] == pytest.approx(dx, rel=1e-9)
        assert damping[2] == pytest.approx(dz, rel=1e-9)
    assert tau == pytest.approx(sum(config.motors.time_constants) / len(config.motors.time_constants))
    assert min(config.motors.time_constants) < tau < max(config.motors.time_constants)


def test_fleet_report_writes_a_figure_per_quantity_and_a_row_per_vehicle(tmp_path):
    from harness.report.fleet import check_fleet, write_fleet_report

    vehicles = [_entry(i, [0.3 * i, -0.5, 1.0], esc=i % 2 == 0) for i in range(6)]
    vehicles[2] = _entry(2, [1.0, 1.0, 1.0], diverged=True)
    fleet = {"vehicles": vehicles, "summary": fleet_summary(vehicles)}
    check_fleet(fleet)
    written = write_fleet_report(fleet, tmp_path)
    pngs = sorted(p.name for p in written if p.suffix == ".png")
    assert pngs == sorted(f"fleet_{q}.png" for q in ("mass", "motor_tau", "gyro_noise", "rotor_radius",
                                                     "com_offset", "motor_gain", "layout", "esc",
                                                     "mass_error_gain"))
    assert all((tmp_path / p).stat().st_size > 2000 for p in pngs)
    md = (tmp_path / "fleet.md").read_text()
    assert sum(1 for line in md.splitlines() if line.startswith("| ") and "quad_x" in line) == 6
    assert "| diverged | 1 |" in md
    assert json.loads((tmp_path / "fleet.json").read_text())["summary"]["count"] == 6
    with pytest.raises(ValueError, match="not a fleet object"):
        check_fleet({"vehicles": 3})


def test_arc_report_fleet_reads_a_fleet_file_and_refuses_other_files(tmp_path, capsys):
    from harness.report.cli import main

    vehicles = [_entry(i, [0.5, 1.5, -0.2]) for i in range(3)]
    good = tmp_path / "fleet.json"
    good.write_text(json.dumps({"vehicles": vehicles, "summary": fleet_summary(vehicles)}))
    assert main(["fleet", "--from", str(good), "--out", str(tmp_path / "report")]) == 0
    assert (tmp_path / "report" / "fleet_mass.png").is_file()
    bad = tmp_path / "bad.json"
    bad.write_text('{"vehicles": [{"draw": {}}], "summary": {}}')
    assert main(["fleet", "--from", str(bad), "--out", str(tmp_path / "r2")]) == 2
    assert "vehicles[0]: missing" in capsys.readouterr().err
    bad.write_text("not json")
    assert main(["fleet", "--from", str(bad), "--out", str(tmp_path / "r3")]) == 2
    assert main(["fleet", "--out", str(tmp_path / "r4")]) == 2     # neither --from nor --count


def test_a_journal_gives_the_vehicles_flown_so_far_and_names_a_bad_line():
    from harness.fleet.run import read_journal

    vehicles = [_entry(i, [0.5 * i, 0.0, 0.0]) for i in (2, 0, 1)]
    fleet = read_journal("\n".join(json.dumps(v) for v in vehicles) + "\n\n")
    assert [v["index"] for v in fleet["vehicles"]] == [0, 1, 2]
    assert fleet["summary"]["count"] == 3 and fleet["summary"]["within_2pct"] == 1.0
    with pytest.raises(ValueError, match="line 2: not JSON"):
        read_journal(json.dumps(vehicles[0]) + "\n{truncated")
    with pytest.raises(ValueError, match="line 1: not a vehicle object"):
        read_journal("[1, 2]\n")


def test_mass_without_esc_is_reported_not_identifiable_and_kept_out_of_its_target():
    vehicles = [_entry(0, [0.1, 0.1, 0.1], esc=True, mass=0.4),
                _entry(1, [0.1, 0.1, 0.1], esc=False, mass=23.0)]   # m / gain^2 with a gain of 0.9
    assert vehicles[0]["mass_identifiable"] and not vehicles[1]["mass_identifiable"]
    assert "motor gain" in vehicles[1]["mass_reason"] and vehicles[0]["mass_reason"] == ""
    s = fleet_summary(vehicles)
    assert s["mass_not_identifiable"] == 1
    assert s["worst_mass_error_pct"] == pytest.approx(23.0)
    assert s["worst_mass_error_pct_where_identifiable"] == pytest.approx(0.4)
    assert not s["targets"]["mass_within_1pct"] and s["targets"]["mass_within_1pct_where_identifiable"]
    vehicles.append(_entry(2, [0.1, 0.1, 0.1], esc=True, mass=-1.2))
    assert not fleet_summary(vehicles)["targets"]["mass_within_1pct_where_identifiable"]


def test_without_esc_the_commanded_inertia_is_what_the_torque_command_for_one_axis_alone_asks():
    # GIVEN the Hummingbird with unequal gains, no ESC telemetry, and a product of inertia
    import numpy as np
    from harness.fleet.run import commanded_inertia
    from onboard.airframe import load_airframe
    from onboard.control.allocation import Allocator
    from sim.motors import Motors
    path = "sim/vehicles/hummingbird.toml"
    text = open(path).read().replace("gain = 0.9", "gain = 1.0\ngains = [0.9, 1.1, 0.95, 1.05]")
    text = text.replace("inertia = [5.6e-3, 5.6e-3, 8.9e-3]",
                        "inertia = [5.6e-3, 5.6e-3, 8.9e-3]\nproducts = [0.0, 8e-4, 0.0]")
    config = load_vehicle_text(text, source="unequal")
    tensor = np.array(config.inertia_tensor())
    # the real chain: the onboard's allocator commands the speeds, the simulator's motors (their
    # gains) deliver the torque; around hover that is S tau_cmd + a constant (finite differences)
    allocator = Allocator(load_airframe(path))
    af, mo = config.airframe, config.motors
    motors = Motors(af.rotors, kn=af.kn, km=af.km, time_constant=mo.time_constant, gain=mo.gain,
                    min_speed=af.min_speed, max_speed=af.max_speed, gains=mo.gains)
    hover = config.mass * 9.80665

    def delivered(tau):
        motors.step(allocator.allocate(*tau, hover), 100.0)      # a command held long: K_i n_i
        motors.update_loads_now()
        return np.array([motors.L, motors.M, motors.N])

    h = 1e-3
    base = delivered((0.0, 0.0, 0.0))
    s_fd = np.column_stack([(delivered(h * np.eye(3)[j]) - base) / h for j in range(3)])
    assert abs(s_fd[0, 2]) > 0.05          # a yaw command makes roll torque: S is not diagonal
    # THEN per axis, the inertia the commanded torque sees is the command's component on that axis
    # when the body accelerates about it alone (the other loops holding their rates): S tau = J e_i
    seen = [float(np.linalg.solve(s_fd, tensor[:, i])[i]) for i in range(3)]
    got = commanded_inertia(config, esc=False)
    assert got == pytest.approx(seen, rel=1e-4)
    # and on roll it is not J_ii / S_ii (the product and the yaw command's leak)
    assert abs(got[0] / (tensor[0, 0] / s_fd[0, 0]) - 1.0) > 0.01
    # with ESC the onboard divides the gains out: J's diagonal
    assert commanded_inertia(config, esc=True) == pytest.approx([5.6e-3, 5.6e-3, 8.9e-3], rel=1e-12)
    # AND the entry compares the estimate with it beside the physical J
    draw = {"index": 0, "name": "v0", "esc": False}
    result = {"inertia_true": [5.6e-3, 5.6e-3, 8.9e-3], "inertia_estimate": [got[0], 1.1 * got[1], got[2]],
              "inertia_error_pct": [0.0, 0.0, 0.0], "diverged": False}
    entry = vehicle_entry(draw, result, damping_true=None, motor_tau_true=None, warnings=(),
                          commanded_inertia=got)
    assert entry["inertia_commanded_error_pct"][0] == pytest.approx(0.0, abs=1e-9)
    assert entry["inertia_commanded_error_pct"][1] == pytest.approx(10.0, rel=1e-9)
    assert fleet_summary([entry])["within_2pct_commanded"] == 0.0     # pitch is 10 % off
