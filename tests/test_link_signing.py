"""Signing on the GCS link, end to end: the onboard process with a key, ground stations with the key,
without it and with another one, a replay from a sniffed frame, and SETUP_SIGNING (secure links only)."""
import socket

import pytest

from harness.rigs import OnboardRig, PtyRadio
from protocol.commands import CommandTimeout, send_command
from protocol.dialect import mavlink
from protocol.links import open_link
from protocol.param_client import ParamClient, ParamError
from protocol.params import float32
from protocol.signing import attach, key_from_passphrase

PASSPHRASE = "correct horse battery staple"
KEY = key_from_passphrase(PASSPHRASE)
VEHICLE = (1, 1)


@pytest.fixture(scope="module")
def signed_rig(tmp_path_factory):
    rig = OnboardRig(tmp_path_factory.mktemp("signed"), "--signing-passphrase", PASSPHRASE, gcs="udpin", key=KEY)
    yield rig
    rig.close()


def other_gcs(rig, key, compid):
    link = open_link(f"udpout:127.0.0.1:{rig.gcs_port}", 255, compid, signing_key=key)
    link.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return link


def rejected(rig) -> int:
    return rig.wait_type("ARC_MONITOR", 10).signing_rejected


def test_a_good_key_works_both_ways(signed_rig):
    rig = signed_rig
    client = ParamClient(rig.gcs.mav.send, *VEHICLE)
    assert client.set(rig.gcs, "ARC_GAMMA", 2.5) == float32(2.5)
    ack = send_command(rig.gcs, VEHICLE, mavlink.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, 0, 0, 0, 1.5])
    assert ack.result == mavlink.MAV_RESULT_DENIED  # heard and answered (disarmed), signed both ways
    hb = rig.wait_type("HEARTBEAT", 5)
    assert hb.get_msgbuf()[2] & 0x01  # the vehicle signs what it sends ...
    assert rig.gcs.signing_guard.good >= 3 and rig.gcs.signing_guard.rejected == 0  # ... and it verifies


@pytest.mark.parametrize("key, compid", [(None, 191), (key_from_passphrase("another passphrase"), 192)],
                         ids=["unsigned", "wrong-key"])
def test_unsigned_or_wrongly_keyed_changes_do_nothing_and_are_counted(signed_rig, key, compid):
    rig = signed_rig
    client = ParamClient(rig.gcs.mav.send, *VEHICLE)
    before_value = client.get(rig.gcs, "ARC_GAMMA")
    before = rejected(rig)
    intruder = other_gcs(rig, key, compid)
    try:
        intruder_client = ParamClient(intruder.mav.send, *VEHICLE)
        with pytest.raises(ParamError, match="no answer"):
            intruder_client.set(intruder, "ARC_GAMMA", 42.0, timeout=0.3, tries=2)
        with pytest.raises(CommandTimeout):
            send_command(intruder, VEHICLE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1], timeout=0.3, retries=1)
        intruder.mav.set_attitude_target_send(0, 1, 1, 0, [1, 0, 0, 0], 1.0, 0, 0, 0.9)
        if key is None:  # reading is not a change: it may come unsigned (and the answer is readable)
            assert intruder_client.get(intruder, "ARC_GAMMA") == before_value
        else:  # answered, but signed with the vehicle's key, which the intruder's link refuses
            with pytest.raises(ParamError, match="no answer"):
                intruder_client.get(intruder, "ARC_GAMMA", timeout=0.3, tries=1)
            assert intruder.signing_guard.bad_signature > 0
    finally:
        intruder.close()
    # THEN nothing changed, the vehicle is still disarmed, and the onboard counted the drops
    assert client.get(rig.gcs, "ARC_GAMMA") == before_value
    hb = rig.wait_type("HEARTBEAT", 5)
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert rig.wait(lambda m: m.get_type() == "ARC_MONITOR" and m.signing_rejected >= before + 5, 5) is not None


def test_a_replayed_frame_is_rejected(signed_rig):
    rig = signed_rig
    client = ParamClient(rig.gcs.mav.send, *VEHICLE)
    sniffed = []
    rig.gcs.mav.set_send_callback(lambda msg: sniffed.append(bytes(msg.get_msgbuf())))
    try:
        assert client.set(rig.gcs, "ARC_K", 2.0) == 2.0
        recorded = [f for f in sniffed if f[7] == mavlink.MAVLINK_MSG_ID_PARAM_SET]
        assert client.set(rig.gcs, "ARC_K", 1.0) == 1.0
    finally:
        rig.gcs.mav.set_send_callback(None)
    before = rejected(rig)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
        attacker.sendto(recorded[0], ("127.0.0.1", rig.gcs_port))
    assert rig.wait(lambda m: m.get_type() == "ARC_MONITOR" and m.signing_rejected > before, 5) is not None
    assert client.get(rig.gcs, "ARC_K") == 1.0


def test_setup_signing_is_refused_on_udp(signed_rig):
    rig = signed_rig
    new_key = key_from_passphrase("hijacked")
    rig.gcs.mav.setup_signing_send(1, 1, list(new_key), 10**12)  # signed with the right key, still refused
    assert rig.wait_text("SETUP_SIGNING refused", 5)
    # the key in force is still the old one
    assert ParamClient(rig.gcs.mav.send, *VEHICLE).set(rig.gcs, "ARC_GAMMA", 1.5) == 1.5


def test_setup_signing_on_a_serial_link_provisions_a_key_that_persists(tmp_path):
    radio = PtyRadio(tmp_path, 57600)
    state_dir = tmp_path / "state"
    try:
        with OnboardRig(tmp_path / "a", gcs=radio, state_dir=state_dir) as rig:  # no key yet
            client = ParamClient(rig.gcs.mav.send, *VEHICLE)
            assert client.set(rig.gcs, "ARC_GAMMA", 1.25) == 1.25  # unsigned works while there is no key
            rig.gcs.mav.setup_signing_send(1, 1, list(KEY), 0)
            assert rig.wait_text("signing key set", 10)
            # from now on unsigned changes are ignored ...
            with pytest.raises(ParamError, match="no answer"):
                client.set(rig.gcs, "ARC_GAMMA", 3.0, timeout=0.5, tries=2)
            # ... and signed ones work
            attach(rig.gcs, KEY)
            assert client.set(rig.gcs, "ARC_GAMMA", 2.0) == 2.0
        assert (state_dir / "signing.key").read_bytes() == KEY
        # WHEN the onboard restarts without a key on its command line, THEN it signs with the stored one
        with OnboardRig(tmp_path / "b", gcs=radio, state_dir=state_dir) as rig:
            client = ParamClient(rig.gcs.mav.send, *VEHICLE)
            with pytest.raises(ParamError, match="no answer"):
                client.set(rig.gcs, "ARC_GAMMA", 3.0, timeout=0.5, tries=2)
            attach(rig.gcs, KEY)
            assert client.get(rig.gcs, "ARC_GAMMA") == 2.0
            assert client.set(rig.gcs, "ARC_GAMMA", 1.0) == 1.0
    finally:
        radio.close()
