"""The vehicle link's non-blocking read (the lockstep's fast path: the next sample is often waiting)."""
import socket
import time

from onboard.node.links import VehicleLink


def test_read_ready_gives_what_is_waiting_none_when_nothing_and_empty_bytes_when_closed():
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    link = VehicleLink(f"tcp:127.0.0.1:{server.getsockname()[1]}")
    assert link.connect()
    peer, _ = server.accept()
    try:
        assert link.read_ready() is None                # nothing sent yet: no wait, no bytes
        peer.sendall(b"\xfd" + bytes(20))
        deadline = time.monotonic() + 2.0
        data = None
        while data is None and time.monotonic() < deadline:
            data = link.read_ready()
        assert data == b"\xfd" + bytes(20)
        assert link.read_ready() is None                # all of it was read
        peer.close()
        deadline = time.monotonic() + 2.0
        data = None
        while data is None and time.monotonic() < deadline:
            data = link.read_ready()
        assert data == b""                              # the simulator closed the link
    finally:
        link.close()
        server.close()
