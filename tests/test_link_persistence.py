"""Persistence: atomic saves, a restart resumes parameters and learned estimates, another airframe's
state is not applied (and the node says so), damaged values are dropped; and a process killed with
SIGKILL at 100 random moments while it flies and saves always leaves a valid state file."""
import dataclasses
import json
import multiprocessing
import os
import random
import signal
import time

import pytest

from onboard.airframe import load_airframe
from harness.rigs import HUMMINGBIRD, OnboardRig, free_port, run_cli, start_sim, stop
from onboard.node.process import NodeConfig, OnboardNode
from onboard.node.persistence import STATE_FILE, TEMP_PREFIX, StateStore, airframe_fingerprint, check_state
from protocol.dialect import mavlink
from protocol.params import PARAMS, validate

AIRFRAME = load_airframe(HUMMINGBIRD)


def node(state_dir, airframe=AIRFRAME, **kw):
    return OnboardNode(airframe, NodeConfig(gcs=None, state_dir=str(state_dir), **kw), log=lambda text: None)


def param_set(n, name, value):
    msg = mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
    msg._header = mavlink.MAVLink_header(23, srcSystem=255, srcComponent=190)
    return n.param_server.handle(msg)


def learn(n):
    """Put learned values into a node's core as a flight would."""
    core = n.core
    core.mrac.set_estimate([0.0061, 0.0059, 0.0093])
    core.mass.reset(initial_mass=0.31, P0=1e-3)
    core.mass_learned = True
    core.motor_gain.gains[:] = [0.91, 0.89, 0.9, 0.92]


def test_a_restart_resumes_parameters_and_learned_estimates(tmp_path):
    # GIVEN a node that learnt its vehicle and had a gain changed, then shut down
    first = node(tmp_path)
    learn(first)
    param_set(first, "ARC_GAMMA", 2.5)
    first.close()
    # WHEN it starts again
    second = node(tmp_path)
    try:
        core = second.core
        # THEN it flies on from where it stopped
        assert second.param_server.values["ARC_GAMMA"] == pytest.approx(2.5)
        assert list(core.mrac.estimate) == pytest.approx([0.0061, 0.0059, 0.0093])
        assert core.mass.mass == pytest.approx(0.31) and core.mass_learned
        assert core.mass.variance == pytest.approx(first.core.mass.variance, rel=1e-6)
        assert core.motor_gain.gains == pytest.approx([0.91, 0.89, 0.9, 0.92])
        # the restored motor gains survive the estimator's next update (not only the attribute)
        core.motor_gain.update([0.0] * 4)
        assert core.motor_gain.gains == pytest.approx([0.91, 0.89, 0.9, 0.92])
        assert any("resumed inertia" in text for _, text in second.notices)
    finally:
        second.close()


def test_another_airframes_state_is_not_applied_and_the_node_says_so(tmp_path):
    first = node(tmp_path)
    learn(first)
    param_set(first, "ARC_GAMMA", 7.0)
    first.close()
    hexa_named = dataclasses.replace(AIRFRAME, name="some-hexa")
    other = node(tmp_path, airframe=hexa_named)
    try:
        assert other.param_server.values["ARC_GAMMA"] == 1.0  # defaults, not the other vehicle's
        assert list(other.core.mrac.estimate) == [0.0, 0.0, 0.0]
        assert other.core.motor_gain.gains == [1.0] * 4
        warnings = [text for severity, text in other.notices if severity == mavlink.MAV_SEVERITY_WARNING]
        assert any("'hummingbird-plus'" in t and "not applied" in t for t in warnings)
    finally:
        other.close()
    # the hummingbird's state was kept aside, not overwritten: back on the hummingbird, it resumes
    again = node(tmp_path)
    try:
        assert again.param_server.values["ARC_GAMMA"] == 7.0
        assert list(again.core.mrac.estimate) == pytest.approx([0.0061, 0.0059, 0.0093])
    finally:
        again.close()
    # same name, other rotor constant: refused too (the fingerprint differs)
    same_name = dataclasses.replace(AIRFRAME, kn=AIRFRAME.kn * 1.2)
    store = StateStore(tmp_path, same_name.name, fingerprint=airframe_fingerprint(same_name))
    assert store.load() is None and "geometry or rotor constants differ" in store.refused_reason


def test_damaged_values_in_a_state_file_are_dropped_and_reported_the_rest_applied(tmp_path):
    store = StateStore(tmp_path, AIRFRAME.name, fingerprint=airframe_fingerprint(AIRFRAME))
    store.save({"params": {"ARC_GAMMA": 3.0, "ARC_K": -2.0, "ARC_CTRL": 1.5, "NOT_A_PARAM": 1.0},
                "inertia": [0.006, float("nan"), 0.009], "mass": -0.3, "mass_variance": 1e-6,
                "motor_gains": [0.9, 0.9, 7.0, 0.9]})
    saved = json.loads((tmp_path / STATE_FILE).read_text())
    assert saved["inertia"][1] is None  # NaN never reaches the file
    n = node(tmp_path)
    try:
        assert n.param_server.values["ARC_GAMMA"] == 3.0                 # the good value is applied
        assert n.param_server.values["ARC_K"] == -1.0 and n.param_server.values["ARC_CTRL"] == 1
        assert list(n.core.mrac.estimate) == [0.0, 0.0, 0.0] and not n.core.mass_learned
        assert n.core.motor_gain.gains == [1.0] * 4
        problems = " | ".join(text for _, text in n.notices)
        for fragment in ("ARC_K", "ARC_CTRL", "NOT_A_PARAM", "inertia", "mass", "motor gains"):
            assert fragment in problems
    finally:
        n.close()


def test_unreadable_state_file_starts_fresh_and_stale_temporaries_are_removed(tmp_path):
    (tmp_path / STATE_FILE).write_text('{"version": 1, "airframe": "hummingbird-pl')  # torn by a bad disk
    (tmp_path / (TEMP_PREFIX + "abc")).write_text("half a save")
    store = StateStore(tmp_path, AIRFRAME.name)
    assert store.stale_removed == 1 and not list(tmp_path.glob(TEMP_PREFIX + "*"))
    assert store.load() is None and "unreadable" in store.refused_reason


def valid_state(path) -> dict:
    """The state file parsed and checked; raises AssertionError when it is not a valid state."""
    data = json.loads(path.read_text())
    assert data["version"] == 1 and data["airframe"] == AIRFRAME.name
    assert data["airframe_fingerprint"] == airframe_fingerprint(AIRFRAME)
    clean, problems = check_state(data, PARAMS, 4)
    assert problems == [], problems
    assert set(data["params"]) == {p.name for p in PARAMS}
    assert all(validate(k, v)[0] for k, v in data["params"].items())
    assert len(data["inertia"]) == 3 and len(data["motor_gains"]) == 4
    return data


@pytest.mark.slow
def test_sigkill_at_100_random_moments_always_leaves_a_valid_state_file(tmp_path):
    # GIVEN the simulator in lockstep and an onboard process that flies and saves every 20 ms of vehicle time
    state_dir = tmp_path / "state"
    port = free_port()
    sim = start_sim(port, workdir=tmp_path)
    argv = ["--vehicle-link", f"tcp:127.0.0.1:{port}", "--gcs", "none", "--airframe", str(HUMMINGBIRD),
            "--state-dir", str(state_dir), "--auto", "--save-period", "0.02"]
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["onboard.node.cli", "onboard.node.process", "onboard.core"])
    rng = random.Random(6)
    path = state_dir / STATE_FILE
    interrupted_saves = 0
    states = []
    try:
        for kill in range(100):
            proc = ctx.Process(target=run_cli, args=(argv,))
            proc.start()
            if kill == 0:  # the first one gets to fly and save before the killing starts
                deadline = time.monotonic() + 60
                while not path.exists():
                    assert time.monotonic() < deadline and proc.is_alive(), "no state file written"
                    time.sleep(0.05)
            time.sleep(rng.uniform(0.03, 0.4))
            # WHEN it is killed at a random moment
            os.kill(proc.pid, signal.SIGKILL)
            proc.join(10)
            assert proc.exitcode == -signal.SIGKILL
            interrupted_saves += bool(list(state_dir.glob(TEMP_PREFIX + "*")))
            # THEN the state file is complete and valid, every time
            states.append(valid_state(path))
        # and the next start resumes from it: the inertia it had learnt so far
        with OnboardRig(tmp_path / "resume", "--auto", vehicle="lockstep", state_dir=state_dir) as rig:
            first = rig.wait_type("ARC_INERTIA", 30)
            assert list(first.inertia) == pytest.approx(states[-1]["inertia"], rel=1e-4, abs=1e-7)
    finally:
        stop(sim)
    assert len(states) == 100
    print(f"kills that interrupted a save (temporary file left): {interrupted_saves}/100")
    assert interrupted_saves >= 1  # the killing really hit saves in progress


def test_the_gcs_is_told_in_statustext_that_another_airframes_state_was_not_applied(tmp_path):
    hexa = dataclasses.replace(AIRFRAME, name="some-hexa")
    StateStore(tmp_path / "state", hexa.name, fingerprint=airframe_fingerprint(hexa)).save({"params": {}})
    with OnboardRig(tmp_path, vehicle=None) as rig:
        chunks = {}

        def complete(msg):
            if msg.get_type() != "STATUSTEXT":
                return False
            chunks.setdefault(msg.id, []).append(msg.text)
            return "not applied" in "".join(chunks[msg.id])

        msg = next((m for m in rig.statustext_msgs if complete(m)), None) or rig.wait(complete, 15)
        # (sent when the GCS's first heartbeat arrives)
        text = "".join(chunks[msg.id])
        assert msg.id != 0 and len(chunks[msg.id]) > 1  # longer than 50 characters: chunked as MAVLink 2 says
        assert "'some-hexa'" in text and "'hummingbird-plus'" in text and msg.severity == mavlink.MAV_SEVERITY_WARNING


def test_signing_timestamps_keep_growing_across_a_restart_even_with_the_clock_at_1970(tmp_path, monkeypatch):
    from protocol.signing import key_from_passphrase

    key = key_from_passphrase("k")
    first = node(tmp_path, signing_key=key)
    first.config.gcs = "udpin:127.0.0.1:0"
    first.open_gcs()
    first.gcs.conn.mav.signing.timestamp = 5 * 10**12  # a clock that had been set right
    first.close()
    monkeypatch.setattr("time.time", lambda: 0.0)  # no real-time clock on the next boot
    second = node(tmp_path, signing_key=key)
    second.config.gcs = "udpin:127.0.0.1:0"
    try:
        second.open_gcs()
        assert second.gcs.conn.mav.signing.timestamp > 5 * 10**12
    finally:
        second.close()
