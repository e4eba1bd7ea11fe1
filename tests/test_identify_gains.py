"""Rate gains from an identified model (identify.gains): closed forms, PX4's minimum-variance design
worked by hand, the checks that catch a bad design, the shipped vehicles' suggestions, parameter
files, and `arc-gcs param load` pushing a suggestion into a running onboard process."""
import math

import pytest

from groundstation import cli
from groundstation.params import read_param_file
from harness.rigs import free_port, start_onboard, stop
from identify.authority import torque_authority
from identify.gains import (MIN_PHASE_MARGIN_DEG, Pid, Plant, closed_loop_check, compute_pid_gmvc, design_arc,
                            design_ardupilot, design_px4, discretise, format_param_file, write_param_file)
from identify.model import AxisModel
from sim.vehicle_file import load_vehicle, shipped_vehicle

ALL_IDENTIFIED = {"effectiveness": True, "lag": True, "damping": True, "bias": True, "inertia": True}


def shipped_models(name):
    """The vehicle file's truth as an identified model: b = torque authority / J per unit command."""
    config = load_vehicle(shipped_vehicle(name))
    af = config.airframe
    authority = torque_authority([r.position for r in af.rotors], af.kn * af.max_speed ** 2, af.km)
    return [AxisModel(axis, tau / j, config.motors.time_constant, 0.0, 0.0, 0.0, j, dict(ALL_IDENTIFIED), {}, 0.99)
            for axis, j, tau in zip(("roll", "pitch", "yaw"), config.inertia, authority)]


def test_torque_authority_of_the_hummingbird_plus_is_one_arm_at_full_thrust():
    # GIVEN rotors at +-l on both axes, T_max = kn n_max^2
    t_max = 8.3929e-6 * 1000.0 ** 2
    roll, pitch, yaw = torque_authority([(0.17, 0, 0), (0, 0.17, 0), (-0.17, 0, 0), (0, -0.17, 0)], t_max, 0.016)
    # THEN one side full and the other off: l T_max about roll and pitch, two rotors' km T_max about yaw
    assert roll == pytest.approx(0.17 * t_max) and pitch == pytest.approx(0.17 * t_max)
    assert yaw == pytest.approx(2 * 0.016 * t_max)


def test_discretisation_of_a_first_order_plant_with_a_fractional_delay_is_the_closed_form():
    # GIVEN w/u = b e^(-f s) / (s + a), f less than one step
    b, a, h, f = 200.0, 4.0, 0.01, 0.004
    num, den, whole = discretise(Plant(b=b, a=a, d=f), h)
    # THEN the zero-order hold: the first h - f of the step is u[k], the first f is still u[k-1]
    e_rest, e_f = math.exp(-a * (h - f)), math.exp(-a * f)
    assert whole == 0
    assert den[1] == pytest.approx(-math.exp(-a * h)) and den[2] == pytest.approx(0.0, abs=1e-12)
    assert num[0] == pytest.approx(b * (1 - e_rest) / a, rel=1e-9)
    assert num[1] == pytest.approx(b * e_rest * (1 - e_f) / a, rel=1e-9)
    # a delay of 2.5 steps: two whole steps and the half step in the coefficients
    num, den, whole = discretise(Plant(b=b, a=a, d=2.5 * h), h)
    assert whole == 2 and num[1] == pytest.approx(b * math.exp(-a * h / 2) * (1 - math.exp(-a * h / 2)) / a)


def test_pi_on_a_first_order_plant_has_the_hand_computed_crossover_margins_and_rise_time():
    # GIVEN b/(s + a) e^(-d s) and a PI whose zero cancels the pole (I/P = a): L = P b e^(-d s) / s
    b, a, d, kp = 100.0, 5.0, 0.01, 0.2
    rate = 4000.0
    h = 1.0 / rate
    check = closed_loop_check(Plant(b=b, a=a, d=d), Pid(kp, kp * a, 0.0), rate, 0.11)
    wc = kp * b                                   # |L| = 1 at w = P b = 20 rad/s
    lag = d + h / 2                               # the sample-and-hold adds half a step
    assert check.crossover_rad_s == pytest.approx(wc, rel=0.01)
    assert check.phase_margin_deg == pytest.approx(90.0 - math.degrees(wc * lag), abs=0.5)
    w180 = math.pi / 2 / lag                      # phase -180 deg where w lag = 90 deg
    assert check.gain_margin_db == pytest.approx(20 * math.log10(w180 / wc), abs=0.3)
    # without the delay the closed loop is 1 / (s / wc + 1): rise time ln(9) / wc, no overshoot
    check = closed_loop_check(Plant(b=b, a=a), Pid(kp, kp * a, 0.0), rate, 0.11)
    assert check.rise_time_s == pytest.approx(math.log(9.0) / wc, rel=0.02)
    assert check.overshoot < 0.005 and check.stable


def test_compute_pid_gmvc_matches_the_formula_worked_by_hand():
    # GIVEN num (0.1, 0.05, 0), den (1, -1.5, 0.5), dt 0.01 s, sigma 0.05 s, delta 0, lambda 0.5
    # By hand: rho = 0.2, mu = 0.25, so sqrt(4 mu - 1) = 0: p1 = -2 e^-0.4 = -1.340640, p2 = e^-0.8 = 0.449329
    #   e1 = 1.5 + p1 + 1 = 1.159360;  f0 = 1.5 e1 - 1.5 - 0.5 + e1 + p2 = 1.347729
    #   f1 = -1.5 e1 - 0.5 e1 + 0.5 = -1.818720;  f2 = 0.5 e1 = 0.579680
    #   nu = 0.5 + (e1 + 1) 0.15 = 0.823904;  kc = -(f1 + 2 f2) / nu = 0.659360 / 0.823904 = 0.800287
    #   ki = -(f0 + f1 + f2) / (dt (f1 + 2 f2)) / 5 = 0.108689 / 0.0065936 / 5 = 3.29680
    #   kd = -dt f2 / (f1 + 2 f2) = 0.0057968 / 0.659360 = 0.0087916
    kc, ki, kd = compute_pid_gmvc((0.1, 0.05, 0.0), (1.0, -1.5, 0.5), 0.01, 0.05, 0.0, 0.5)
    assert kc == pytest.approx(0.800287, rel=1e-5)
    assert ki == pytest.approx(3.29680, rel=1e-5)
    assert kd == pytest.approx(0.0087916, rel=1e-4)
    # a zero numerator with lambda 0 is singular: no gains rather than infinities
    assert compute_pid_gmvc((0.0, 0.0, 0.0), (1.0, -1.5, 0.5), 0.01, 0.05, 0.0, 0.0) == (0.0, 0.0, 0.0)


def test_the_check_fails_a_gain_doubled_past_the_phase_margin():
    # GIVEN a P loop on b e^(-d s) / s placed at 60 deg of phase margin: w_c d = 30 deg
    b, d, rate = 100.0, 0.02, 4000.0
    lag = d + 0.5 / rate
    kp = math.radians(30.0) / lag / b
    good = closed_loop_check(Plant(b=b, d=d), Pid(kp, 0.0, 0.0), rate, 0.1)
    assert good.phase_margin_deg == pytest.approx(60.0, abs=0.5)
    assert good.phase_margin_deg >= MIN_PHASE_MARGIN_DEG
    # WHEN the gain doubles, THEN w_c doubles and 90 - 60 = 30 deg is left: the check fails on it
    bad = closed_loop_check(Plant(b=b, d=d), Pid(2 * kp, 0.0, 0.0), rate, 0.1)
    assert bad.phase_margin_deg == pytest.approx(30.0, abs=1.0)
    assert not bad.passed and bad.stable
    # and past the gain margin the loop is unstable
    unstable = closed_loop_check(Plant(b=b, d=d), Pid(kp * 10 ** (good.gain_margin_db / 20) * 1.2, 0.0, 0.0), rate, 0.1)
    assert not unstable.stable and not unstable.passed


@pytest.mark.parametrize("vehicle", ["hummingbird", "hexa"])
def test_suggestions_for_the_shipped_vehicles_meet_every_target(vehicle):
    models = shipped_models(vehicle)
    px4, px4_checks = design_px4(models)
    ap, ap_checks = design_ardupilot(models)
    arc, arc_checks = design_arc(models)
    for prefix in ("MC_ROLLRATE_", "MC_PITCHRATE_", "MC_YAWRATE_"):
        assert {prefix + k for k in ("P", "I", "D", "K", "FF")} <= set(px4)
        assert px4[prefix + "P"] > 0 and px4[prefix + "I"] > 0 and px4[prefix + "K"] == 1.0
    for prefix in ("ATC_RAT_RLL_", "ATC_RAT_PIT_", "ATC_RAT_YAW_"):
        assert {prefix + k for k in ("P", "I", "D", "FF")} <= set(ap)
    assert {"ARC_K", "ARC_GAMMA", "ARC_MOT_TAU", "ARC_REF_TAU"} <= set(arc)
    assert arc["ARC_MOT_TAU"] == pytest.approx(0.05)
    assert [arc["ARC_JXX_INIT"], arc["ARC_JYY_INIT"], arc["ARC_JZZ_INIT"]] == [m.inertia_kg_m2 for m in models]
    for checks in (px4_checks, ap_checks, arc_checks):
        for axis, check in checks.items():
            assert check["passed"], (vehicle, axis, check)
            assert abs(check["rise_time_s"] - check["target_rise_time_s"]) <= 0.2 * check["target_rise_time_s"]
            assert check["overshoot_pct"] <= 15.0 and check["phase_margin_deg"] >= 45.0
            assert check["gain_margin_db"] > 6.0
    # the slower yaw target of PX4's autotune: at least 0.2 s
    assert px4_checks["yaw"]["target_rise_time_s"] == 0.2


def test_the_design_follows_the_model_a_heavier_vehicle_gets_proportionally_larger_gains():
    # GIVEN the same vehicle with twice the inertia (half the effectiveness)
    models = shipped_models("hummingbird")
    heavy = [AxisModel(m.axis, m.effectiveness / 2, m.time_constant_s, 0.0, 0.0, 0.0, 2 * m.inertia_kg_m2,
                       dict(ALL_IDENTIFIED), {}, 0.99) for m in models]
    light_gains, _ = design_px4(models)
    heavy_gains, heavy_checks = design_px4(heavy)
    # THEN PX4's gains grow (not exactly twice: computePidGmvc's detuning lambda is absolute, it
    # adds to (e1 + 1) sum(b)) and the checks still pass
    assert 1.5 < heavy_gains["MC_ROLLRATE_P"] / light_gains["MC_ROLLRATE_P"] < 2.5
    assert all(c["passed"] for c in heavy_checks.values())
    # and ARC's K, in N m/(rad/s), doubles exactly: the same loop on twice the inertia
    light_arc, _ = design_arc(models)
    heavy_arc, _ = design_arc(heavy)
    assert heavy_arc["ARC_K"] == pytest.approx(2 * light_arc["ARC_K"], rel=1e-3)
    assert heavy_arc["ARC_REF_TAU"] == pytest.approx(light_arc["ARC_REF_TAU"], rel=1e-3)


def test_an_axis_whose_effectiveness_is_not_identified_gets_no_suggestion_but_a_reason():
    models = shipped_models("hummingbird")
    yaw = models[2]
    unknown = AxisModel("yaw", None, None, None, None, None, None, {"effectiveness": False},
                        {"effectiveness": "no yaw excitation in the log"}, None)
    for design in (design_px4, design_ardupilot, design_arc):
        params, checks = design(models[:2] + [unknown])
        assert not any(k.startswith(("MC_YAWRATE_", "ATC_RAT_YAW_", "ARC_JZZ")) for k in params)
        assert checks["yaw"]["suggestion"] is None and "no yaw excitation" in checks["yaw"]["reason"]
        assert checks["roll"]["passed"]
    # ARC's gain is in N m/(rad/s): without the inertia there is no ARC suggestion for that axis
    no_inertia = AxisModel("yaw", yaw.effectiveness, yaw.time_constant_s, 0.0, 0.0, 0.0, None,
                           {**ALL_IDENTIFIED, "inertia": False}, {"inertia": "no airframe"}, 0.99)
    _params, checks = design_arc(models[:2] + [no_inertia])
    assert checks["yaw"]["suggestion"] is None and "inertia" in checks["yaw"]["reason"]
    # a lag the log cannot tell (50 Hz): gains still, and the check says what it assumed
    roll = models[0]
    no_lag = AxisModel("roll", roll.effectiveness, None, None, None, None, roll.inertia_kg_m2,
                       {**ALL_IDENTIFIED, "lag": False}, {"lag": "not identifiable at 50 Hz"}, 0.95)
    _params, checks = design_px4([no_lag])
    assert any("not identifiable at 50 Hz" in a for a in checks["roll"]["assumptions"])


def test_param_files_round_trip_in_both_formats(tmp_path):
    params, _ = design_px4(shipped_models("hummingbird"))
    params = {**params, "ARC_CTRL": 2}
    qgc = tmp_path / "gains.params"
    write_param_file(params, qgc, system_id=3, component_id=1)
    rows = [line.split("\t") for line in qgc.read_text().splitlines() if not line.startswith("#")]
    assert all(len(r) == 5 and r[0] == "3" and r[1] == "1" for r in rows)
    types = {r[2]: r[4] for r in rows}
    assert types["MC_ROLLRATE_P"] == "9" and types["ARC_CTRL"] == "6"  # MAV_PARAM_TYPE REAL32, INT32
    mavproxy = tmp_path / "gains.parm"
    write_param_file(params, mavproxy)
    for path in (qgc, mavproxy):
        back = read_param_file(path)
        assert set(back) == set(params)
        for name, value in params.items():
            assert back[name] == pytest.approx(value, rel=1e-8, abs=1e-12)
    with pytest.raises(ValueError, match="finite"):
        format_param_file({"MC_ROLLRATE_P": float("nan")})
    with pytest.raises(ValueError, match="16 characters"):
        format_param_file({"A_NAME_LONGER_THAN_16": 1.0})
    bad = tmp_path / "bad.params"
    bad.write_text("1\t1\tMC_ROLLRATE_P\tlots\t9\n")
    with pytest.raises(ValueError, match="bad.params:1"):
        read_param_file(bad)


def test_gcs_param_load_yes_applies_an_arc_suggestion_to_a_running_onboard(tmp_path, capsys):
    # GIVEN ARC's suggestion for the Hummingbird as a QGroundControl file, and a running onboard
    params, _ = design_arc(shipped_models("hummingbird"))
    path = tmp_path / "arc.params"
    write_param_file(params, path)
    port = free_port(kind=__import__("socket").SOCK_DGRAM)
    onboard = start_onboard(f"tcp:127.0.0.1:{free_port()}", f"udpout:127.0.0.1:{port}",
                            "--state-dir", str(tmp_path / "state"), workdir=tmp_path)
    try:
        conn = [f"udpin:127.0.0.1:{port}", "--no-tlog", "--timeout", "20"]
        # WHEN loaded with --yes, THEN the differences are shown and sent
        code = cli.main(conn + ["param", "load", str(path), "--yes"])
        out, err = capsys.readouterr()
        assert code == 0, err
        from protocol.params import PARAMS, float32
        differ = [n for n, v in params.items() if float32(v) != float32(next(p.default for p in PARAMS if p.name == n))]
        assert "ARC_K" in out and f"{len(differ)} changed" in out and len(differ) >= 5
        # AND read back from the vehicle, every value is the suggestion's (float32)
        assert cli.main(conn + ["param", "list", "--filter", "ARC_"]) == 0
        listed = dict(line.split()[:2] for line in capsys.readouterr()[0].splitlines())
        for name, value in params.items():
            assert float(listed[name]) == pytest.approx(value, rel=1e-6), name
        # loading it again changes nothing and asks nothing
        assert cli.main(conn + ["param", "load", str(path)]) == 0
        assert "0 changed" in capsys.readouterr()[0]
    finally:
        stop(onboard)
