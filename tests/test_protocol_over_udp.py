"""Parameter and command protocols end to end over real UDP sockets on 127.0.0.1.

The vehicle side runs a ParamServer and a CommandServer behind a udpin link in a
thread; the GCS side uses ParamClient / send_command over udpout. Between them a
small relay really forwards the datagrams and drops the ones a test names.
"""
import math
import select
import socket
import threading

import pytest

from protocol import hil_codec
from protocol.commands import CommandServer, CommandTimeout, send_command
from protocol.dialect import mavlink
from protocol.links import open_link
from protocol.param_client import ParamClient, ParamError
from protocol.param_server import ParamServer
from protocol.params import PARAMS, ParamDef, ParamErrorCode, float32

VEHICLE = (1, 1)
CALIBRATE = mavlink.MAV_CMD_PREFLIGHT_CALIBRATION
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


class Relay:
    """Forwards UDP between one client and a server; ``drop(frame)`` decides which server->client datagrams vanish."""

    def __init__(self, server_port, drop=lambda frame: False):
        self.server = ("127.0.0.1", server_port)
        self.drop = drop
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.client = None
        self.dropped = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _frames(self, data):
        reader = hil_codec.FrameReader()
        reader.feed(data)
        return list(reader.frames())

    def _run(self):
        while not self._stop.is_set():
            ready, _, _ = select.select([self.front, self.back], [], [], 0.02)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self.front:
                    self.client = addr
                    self.back.sendto(data, self.server)
                elif self.client is not None:
                    frames = self._frames(data)
                    if any(self.drop(f) for f in frames):
                        self.dropped += frames
                    else:
                        self.front.sendto(data, self.client)

    def close(self):
        self._stop.set()
        self._thread.join()
        self.front.close()
        self.back.close()


class Vehicle:
    """The onboard side: servers behind a udpin link, pumped by a thread."""

    def __init__(self, params: ParamServer, commands: CommandServer, stream_batch=5):
        self.params, self.commands = params, commands
        self.link = open_link("udpin:127.0.0.1:0", *VEHICLE)
        self.port = self.link.port.getsockname()[1]
        self.stream_batch = stream_batch
        self.jobs = []  # callables run once per loop, returning messages to send (long-running commands)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            msg = self.link.recv_match(blocking=True, timeout=0.01)
            out = []
            if msg is not None:
                out += self.params.handle(msg) + self.commands.handle(msg)
            out += self.params.poll(self.stream_batch)
            for job in list(self.jobs):
                out += job()
            for m in out:
                self.link.mav.send(m)

    def close(self):
        self._stop.set()
        self._thread.join()
        self.link.close()


@pytest.fixture
def gcs_over(request):
    """Factory: (vehicle, drop rule) -> GCS link through a relay; everything closed afterwards."""
    opened = []

    def make(vehicle, drop=lambda frame: False):
        relay = Relay(vehicle.port, drop)
        gcs = open_link(f"udpout:127.0.0.1:{relay.port}", 255, 190)
        opened.extend([gcs, relay, vehicle])
        return gcs, relay

    yield make
    for thing in opened:
        thing.close()


def param_value_index(frame):
    if frame.msgid != mavlink.MAVLINK_MSG_ID_PARAM_VALUE:
        return None
    return hil_codec.parse_slow(frame.msgid, frame.payload).param_index


class DropParamValues:
    """Drop the first ``n`` copies of PARAM_VALUE for each chosen index."""

    def __init__(self, times_by_index):
        self.left = dict(times_by_index)

    def __call__(self, frame):
        index = param_value_index(frame)
        if self.left.get(index, 0) > 0:
            self.left[index] -= 1
            return True
        return False


def test_full_fetch_completes_through_gap_fill_when_param_values_are_lost(gcs_over):
    # GIVEN a link that loses the first, two middle and the last PARAM_VALUE, one of them twice
    last = len(PARAMS) - 1
    server = ParamServer(system_id=1, component_id=1)
    gcs, relay = gcs_over(Vehicle(server, CommandServer()), DropParamValues({0: 1, 5: 1, 6: 2, last: 1}))
    client = ParamClient(gcs.mav.send, *VEHICLE)
    # WHEN the GCS fetches everything
    values = client.fetch_all(gcs, timeout=30, retry_interval=0.2)
    # THEN it has every value the vehicle holds, after really losing five datagrams
    assert values == server.values
    assert sorted(param_value_index(f) for f in relay.dropped) == [0, 5, 6, 6, last]
    assert isinstance(values["ARC_CTRL"], int) and values["MASS_LAMBDA"] == float32(0.998)


def test_fetch_gives_up_after_three_tries_of_a_lost_index(gcs_over):
    server = ParamServer(system_id=1, component_id=1)
    gcs, _ = gcs_over(Vehicle(server, CommandServer()), DropParamValues({3: 99}))
    client = ParamClient(gcs.mav.send, *VEHICLE)
    with pytest.raises(ParamError, match="1 of .* missing after 3 tries"):
        client.fetch_all(gcs, timeout=30, retry_interval=0.2)


def test_set_is_confirmed_with_the_stored_value(gcs_over):
    calls = []
    server = ParamServer(on_set=lambda name, value: calls.append((name, value)), system_id=1, component_id=1)
    gcs, _ = gcs_over(Vehicle(server, CommandServer()))
    client = ParamClient(gcs.mav.send, *VEHICLE)
    assert client.set(gcs, "ARC_GAMMA", 12.3) == float32(12.3)
    assert client.set(gcs, "ARC_CTRL", 2) == 2
    assert server.values["ARC_GAMMA"] == float32(12.3) and server.values["ARC_CTRL"] == 2
    assert calls == [("ARC_GAMMA", float32(12.3)), ("ARC_CTRL", 2)]
    assert client.get(gcs, "ARC_GAMMA") == float32(12.3)


@pytest.mark.parametrize(
    "name, value, code",
    [
        ("ARC_K", 150.0, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_K", math.nan, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_K", math.inf, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_K", -math.inf, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_CTRL", 1.5, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_NOPE", 1.0, ParamErrorCode.DOES_NOT_EXIST),
        ("ARC_VERSION", 4.0, ParamErrorCode.READ_ONLY),
    ],
)
def test_refused_set_raises_with_the_reason_and_the_unchanged_value_is_echoed(gcs_over, name, value, code):
    table = PARAMS + (ParamDef("ARC_VERSION", "INT32", 3, 0, 100, "", "firmware version", read_only=True),)
    server = ParamServer(table, system_id=1, component_id=1)
    before = dict(server.values)
    gcs, _ = gcs_over(Vehicle(server, CommandServer()))
    client = ParamClient(gcs.mav.send, *VEHICLE)
    with pytest.raises(ParamError) as refused:
        client.set(gcs, name, value)
    assert (refused.value.name, refused.value.code) == (name, code)
    assert server.values == before
    # the echo of the unchanged value reached the client before the PARAM_ERROR (none for an unknown name)
    assert client.values == ({} if name == "ARC_NOPE" else {name: before[name]})


def test_get_of_an_unknown_parameter_raises(gcs_over):
    gcs, _ = gcs_over(Vehicle(ParamServer(), CommandServer()))
    with pytest.raises(ParamError) as missing:
        ParamClient(gcs.mav.send, *VEHICLE).get(gcs, "ARC_NOPE")
    assert missing.value.code == ParamErrorCode.DOES_NOT_EXIST


def test_lost_ack_is_retried_with_confirmation_and_not_executed_twice(gcs_over):
    # GIVEN an arm command whose first COMMAND_ACK is lost
    arms = []
    commands = CommandServer(system_id=1, component_id=1)
    commands.register(ARM, lambda params, msg: (arms.append(msg.confirmation), (mavlink.MAV_RESULT_ACCEPTED, None, ""))[1])
    lost = []

    def drop_first_ack(frame):
        if frame.msgid == mavlink.MAVLINK_MSG_ID_COMMAND_ACK and not lost:
            lost.append(frame)
            return True
        return False

    gcs, _ = gcs_over(Vehicle(ParamServer(), commands), drop_first_ack)
    # WHEN the GCS sends it
    ack = send_command(gcs, VEHICLE, ARM, [1.0], timeout=0.3, retries=3)
    # THEN the resend is answered without arming twice
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert arms == [0] and len(lost) == 1


def test_unknown_command_comes_back_unsupported(gcs_over):
    gcs, _ = gcs_over(Vehicle(ParamServer(), CommandServer()))
    ack = send_command(gcs, VEHICLE, mavlink.MAV_CMD_DO_SET_SERVO, [1, 1500], timeout=0.5)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_long_command_reports_progress_then_its_result(gcs_over):
    # GIVEN a calibration that answers IN_PROGRESS and finishes over several loop turns
    commands = CommandServer(system_id=1, component_id=1)
    vehicle = Vehicle(ParamServer(), commands)
    state = {"progress": 0}

    def step():
        state["progress"] += 25
        if state["progress"] >= 100:
            vehicle.jobs.remove(step)
            return commands.ack(CALIBRATE, mavlink.MAV_RESULT_ACCEPTED, 255, 190, progress=100, reason="calibrated")
        return commands.ack(CALIBRATE, mavlink.MAV_RESULT_IN_PROGRESS, 255, 190, progress=state["progress"])

    def start(params, msg):
        vehicle.jobs.append(step)
        return mavlink.MAV_RESULT_IN_PROGRESS, 0, ""

    commands.register(CALIBRATE, start)
    gcs, _ = gcs_over(vehicle)
    seen = []
    # WHEN the GCS runs it
    ack = send_command(gcs, VEHICLE, CALIBRATE, [1.0], timeout=0.5, progress=seen.append)
    # THEN it saw the progress reports in order and got the final result
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.progress == 100
    assert seen == [0, 25, 50, 75]


def test_command_to_nobody_times_out():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as nobody:
        nobody.bind(("127.0.0.1", 0))
        gcs = open_link(f"udpout:127.0.0.1:{nobody.getsockname()[1]}", 255, 190)
        try:
            with pytest.raises(CommandTimeout, match="after 3 tries"):
                send_command(gcs, VEHICLE, ARM, [1.0], timeout=0.1, retries=2)
            # the retransmissions really carried a rising confirmation
            reader = hil_codec.FrameReader()
            nobody.setblocking(False)
            while True:
                try:
                    reader.feed(nobody.recv(65535))
                except BlockingIOError:
                    break
            sent = [hil_codec.parse_slow(f.msgid, f.payload) for f in reader.frames()]
            assert [m.confirmation for m in sent] == [0, 1, 2]
        finally:
            gcs.close()
