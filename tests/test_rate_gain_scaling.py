"""The automatic rate gain (ARC_K < 0, docs/adaptation.md sec. 7): K per axis from the airframe's
torque authority, so one set of defaults gives vehicles of 0.2 to 5 kg a like rate loop K/J."""
import pytest

from harness.fleet.draw import draw_vehicle
from onboard.airframe import load_airframe
from onboard.control.allocation import Allocator
from onboard.control.mrac import RateMRAC
from onboard.control.rate_controller import rate_gain, torque_authority


def _fleet(tmp_path, count=12):
    out = []
    for i in range(count):
        v = draw_vehicle(1, i)
        path = tmp_path / f"v{i}.toml"
        path.write_text(v.text)
        out.append((Allocator(load_airframe(path)), v.inertia, v.draw["mass"]))
    return out


def test_auto_k_gives_heavy_and_light_vehicles_a_like_bandwidth(tmp_path):
    # GIVEN fleet vehicles from about 0.24 to 4.1 kg (inertia spread over two orders of magnitude)
    fleet = _fleet(tmp_path)
    masses = [m for _, _, m in fleet]
    assert max(masses) / min(masses) > 10.0
    # WHEN K comes from the torque authority, and when it is the fixed K = 1
    auto = [[k / j for k, j in zip(rate_gain(-1.0, 0.7, torque_authority(a)), inertia)] for a, inertia, _ in fleet]
    fixed = [[k / j for k, j in zip(rate_gain(1.0, 0.7, torque_authority(a)), inertia)] for a, inertia, _ in fleet]
    # THEN K/J (the rate loop's bandwidth, rad/s) spreads by less than 8x on roll and pitch with
    # the automatic K, by more than 50x with the fixed one
    for axis in (0, 1):
        spread_auto = max(r[axis] for r in auto) / min(r[axis] for r in auto)
        spread_fixed = max(r[axis] for r in fixed) / min(r[axis] for r in fixed)
        assert spread_auto < 8.0, (axis, spread_auto)
        assert spread_fixed > 50.0, (axis, spread_fixed)


def test_an_explicit_k_overrides_the_automatic_one(tmp_path):
    allocator, _, _ = _fleet(tmp_path, 1)[0]
    assert rate_gain(2.5, 0.7, torque_authority(allocator)) == [2.5, 2.5, 2.5]
    lx, my, nz = torque_authority(allocator)
    auto = rate_gain(-1.0, 0.7, (lx, my, nz))
    assert auto[:2] == pytest.approx([0.7 * lx, 0.7 * my])
    # yaw (reaction torque only, the smallest authority): between its own and roll's
    assert nz < lx
    assert 0.7 * nz < auto[2] < 0.7 * lx


def test_a_weak_yaw_gain_does_not_throttle_roll_learning():
    # GIVEN two normalised laws alike but for K_z (1 and 0.2), roll excited alone
    steps = []
    for kz in (1.0, 0.2):
        law = RateMRAC(k_gain=(1.0, 1.0, kz), gamma=1.0, actuator_tau=0.05, norm_margin=0.25)
        for k in range(300):
            law.update(0.8 if k < 150 else -0.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.001)
        steps.append(law.estimate[0])
    # THEN Jxx moved as far with the weak yaw gain (m^2 weighs each column by K_min / K_c)
    assert steps[0] != 0.0
    assert steps[1] == pytest.approx(steps[0], rel=0.02)
