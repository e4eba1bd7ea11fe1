"""arc-identify on real PX4 logs, on broken and foreign logs, and its segmenting and verdict rules."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from identify.cli import main
from identify.fit import split_halves
from identify.segments import refine_airborne
from protocol.dialect import mavlink
from protocol.tlog import TlogWriter

LOGS = Path(__file__).resolve().parent / "data" / "px4_logs"  # the two real PX4 logs, shipped with the tests
EVENTS = LOGS / "sample_px4_events.ulg"
CARRIED = LOGS / "sample.ulg"
ROOT = Path(__file__).resolve().parents[1]


def run_json(args, capsys):
    code = main([*map(str, args), "--json"])
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else None), out.err


@pytest.fixture(scope="module")
def events_result():
    from identify.logs import read_log
    from identify.pipeline import identify_samples
    return identify_samples(read_log(EVENTS)).result


def test_px4_sitl_hover_thrust_agrees_with_px4s_own_estimate(events_result):
    r = events_result
    assert r["autopilot_estimate"]["hover_thrust"] == pytest.approx(0.490, abs=0.001)
    h = r["hover_thrust"]
    assert h["identified"] and abs(h["value"] - 0.490) <= 0.01
    assert h["ci"][0] <= h["value"] <= h["ci"][1]
    # the spool-up and touch-down are cut off: airborne less than the land detector's 11.4 s
    assert 6.0 < r["airborne_s"] < 10.0


def test_px4_sitl_effectiveness_and_lag_not_identifiable_with_reasons(events_result):
    r = events_result
    for name in ("roll", "pitch", "yaw"):
        a = r["axes"][name]
        # a hover: the rate loop answering noise; either the fit's sign or its held-out check says so
        assert a["identified"] is False
        assert "held-out fit fails" in a["reason"] or "not excited" in a["reason"], a["reason"]
        assert a["r2_holdout"] is None or a["r2_holdout"] < 0.6
        assert a["lag_identified"] is False and a["lag_reason"] and a["lag_s"] is None
    assert r["inertia"] is None and r["mass"] is None
    assert any("SDLOG_PROFILE" in s for s in r["next_time"])


def test_a_log_carried_by_hand_and_never_armed_identifies_nothing(capsys):
    code, r, err = run_json([CARRIED], capsys)
    assert code == 0 and err == ""
    assert r["airborne_s"] == 0 and r["segments"] == []
    assert all(not a["identified"] and a["reason"] == "not airborne" for a in r["axes"].values())
    assert r["hover_thrust"]["identified"] is False and r["hover_thrust"]["value"] is None


def test_out_writes_summary_and_plots(tmp_path, capsys):
    code = main([str(EVENTS), "--out", str(tmp_path)])
    assert code == 0
    summary = (tmp_path / "summary.md").read_text()
    assert "hover thrust 0.489" in summary or "hover thrust 0.49" in summary
    for png in ("angular_acceleration_heldout.png", "hover_thrust.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _tlog(path, mav_type, with_rate_loop=True):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with TlogWriter(path) as w:
        for k in range(200):
            t_us = 1_700_000_000_000_000 + k * 20_000
            if k % 50 == 0:
                w.write(mav.heartbeat_encode(mav_type, 3, 0, 0, 4).pack(mav), t_us)
            if with_rate_loop:
                w.write(mav.arc_rate_loop_encode(k * 20, [0.0] * 3, [0.0] * 3, [0.01, 0.0, 0.0], [0.0] * 3, 2.9)
                        .pack(mav), t_us)


@pytest.mark.parametrize("case, code, words", [
    ("missing", 2, "no such file"),
    ("empty", 2, "empty"),
    ("text", 2, "unknown log format"),
    ("truncated-header", 2, "truncated"),
    ("no-topics", 3, "no rate-controller command"),
    ("fixed-wing", 4, "fixed-wing"),
])
def test_failure_modes_give_one_line_and_a_documented_code(tmp_path, capsys, case, code, words):
    path = tmp_path / "log.tlog"
    if case == "empty":
        path.write_bytes(b"")
    elif case == "text":
        path = tmp_path / "notes.txt"
        path.write_text("not a log\n")
    elif case == "truncated-header":
        path = tmp_path / "cut.ulg"
        path.write_bytes(EVENTS.read_bytes()[:2000])
    elif case == "no-topics":
        _tlog(path, mavlink.MAV_TYPE_QUADROTOR, with_rate_loop=False)
    elif case == "fixed-wing":
        _tlog(path, mavlink.MAV_TYPE_FIXED_WING)
    got, _, err = run_json([path], capsys)
    assert got == code
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("arc-identify: ") and words in lines[0], err
    assert "Traceback" not in err


def test_a_ulog_cut_in_its_data_is_read_up_to_the_cut(tmp_path, capsys):
    path = tmp_path / "cut.ulg"
    path.write_bytes(EVENTS.read_bytes()[:1_200_000])
    code, r, err = run_json([path], capsys)
    assert code == 0 and "Traceback" not in err
    # pyulog stops at the cut record; what came before is identified as usual
    assert 5.0 < r["log"]["duration_s"] < 31.0


def test_bad_options_are_refused_with_code_2(tmp_path, capsys):
    assert main([str(EVENTS), "--mass", "-1"]) == 2
    assert main([str(EVENTS), "--airframe", str(tmp_path / "none.toml")]) == 2
    assert "none.toml" in capsys.readouterr().err


def test_the_console_script_module_runs_as_a_process():
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *sys.path])}
    p = subprocess.run([sys.executable, "-m", "identify.cli", str(CARRIED), "--json"], capture_output=True,
                       text=True, env=env, timeout=60)
    assert p.returncode == 0 and json.loads(p.stdout)["airborne_s"] == 0


def test_a_lockstep_tlogs_heartbeats_are_placed_on_the_boot_clock_in_file_order(tmp_path):
    # a simulator in lockstep runs three times faster than the wall clock, and it took a while to
    # start: the record timestamps say nothing of when a heartbeat was sent in vehicle time
    from identify.logs.tlog import read_tlog
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    path = tmp_path / "lockstep.tlog"
    with TlogWriter(path) as w:
        w.write(mav.heartbeat_encode(2, 12, 0, 0, mavlink.MAV_STATE_STANDBY).pack(mav), 1_700_000_000_000_000)
        for k in range(1000):                 # 20 s of ARC_RATE_LOOP at 50 Hz
            boot_ms = k * 20
            t_us = 1_700_000_007_000_000 + boot_ms * 1000 // 3
            if k % 50 == 0 and k:             # 1 Hz; flying from 5 s to 15 s
                state = mavlink.MAV_STATE_ACTIVE if 5000 <= boot_ms < 15000 else mavlink.MAV_STATE_STANDBY
                w.write(mav.heartbeat_encode(2, 12, 0, 0, state).pack(mav), t_us)
            w.write(mav.arc_rate_loop_encode(boot_ms, [0.0] * 3, [0.0] * 3, [0.01, 0.0, 0.0], [0.0] * 3, 2.9)
                    .pack(mav), t_us)
    s = read_tlog(path)
    on = s.t_s[s.airborne]
    # each heartbeat holds from the rate-loop sample before it (20 ms earlier) to the next heartbeat
    assert on[0] == pytest.approx(4.98) and on[-1] == pytest.approx(14.96)
    assert s.airborne.sum() == 500


def test_ground_contact_at_the_segment_ends_is_trimmed():
    # 2 s on the ground spooling up (f_z = g whatever the thrust), 6 s in the air, 2 s landing
    t = np.arange(0.0, 10.0, 0.01)
    hover = 0.5
    thrust = np.where(t < 2.0, 0.1 + 0.2 * t, np.where(t > 8.0, hover - 0.2 * (t - 8.0), hover + 0.02 * np.sin(t)))
    fz = np.where((t < 2.0) | (t > 8.0), 9.80665, 9.80665 * thrust / hover)
    accel = np.column_stack([np.zeros_like(t), np.zeros_like(t), -fz])
    a = refine_airborne(t, thrust, accel, np.ones_like(t, dtype=bool), edge_s=0.0)
    on = t[a]
    # f_z = g while the thrust could not hold the vehicle is the ground's: below 85 % of hover
    # surely (1.625 s, 8.375 s), and up to the hover where the specific force exceeds the
    # thrust's by more than 0.03 g (1.925 s, 8.075 s; the 0.1 s mean of f_z blurs it by 0.05 s)
    assert 1.88 <= on[0] <= 1.97 and 8.03 <= on[-1] <= 8.12
    # without the trim the ground samples are kept
    assert a.sum() < len(t) - 100


def test_held_out_halves_interleave_and_cover_the_airborne_time():
    mask = np.zeros(1000, dtype=bool)
    mask[100:900] = True
    first, second = split_halves(mask, 0.01, block_s=1.0)
    assert not (first & second).any() and ((first | second) == mask).all()
    assert first.sum() == 400 and second.sum() == 400
    # blocks alternate: the first half has samples early and late
    idx = np.flatnonzero(first)
    assert idx[0] == 100 and idx[-1] > 700
