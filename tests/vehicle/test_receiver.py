"""The link's receiving side on real loopback sockets: the one reader thread (``Receiver``) and the UDP
transport's peers (``UdpTransport``), without a vehicle model."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.vehicle.connection import ConnectionSpec
from companion.vehicle.receiver import Receiver
from companion.vehicle.transport import UdpTransport
from tests.harness import wait_until

KEY = bytes(range(32))


def _codec(key: bytes | None = None, system: int = 1, component: int = 1) -> Any:
    mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.robust_parsing = True
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = 1
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        mav.signing.sign_outgoing = True
    return mav


def _heartbeat(mav: Any) -> bytes:
    return bytes(mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav))


class Rig:
    """A udpin transport on a free loopback port, its receiver, and what the receiver handed on."""

    def __init__(self, key: bytes | None = None) -> None:
        self.transport = UdpTransport(ConnectionSpec("udpin", "127.0.0.1", 0))  # port 0: the kernel picks
        self.port = self.transport._sock.getsockname()[1]
        self.got: list[tuple[str, str]] = []  # (message type, thread that handed it on)
        self.receiver = Receiver(self.transport, _codec(key), self._on_message, lambda *a: None, lambda: None,
                                 backstop_s=60.0)

    def _on_message(self, msg: Any, rx_realtime_s: float | None) -> None:
        self.got.append((msg.get_type(), threading.current_thread().name))

    def send_from(self, sock: socket.socket, data: bytes) -> None:
        sock.sendto(data, ("127.0.0.1", self.port))


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    r.receiver.start()
    yield r
    r.receiver.stop()
    r.transport.close()


@pytest.fixture
def peer() -> Iterator[socket.socket]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        yield s


def test_every_frame_is_read_on_the_receiver_thread_as_it_comes_until_a_loop_settles(
    rig: Rig, peer: socket.socket
) -> None:
    rig.send_from(peer, _heartbeat(_codec()))
    assert wait_until(lambda: rig.got, 2.0)
    assert rig.got == [("HEARTBEAT", "mavlink-rx")]


def test_once_a_loop_settles_datagrams_wait_for_the_read_just_before_its_next_tick(
    rig: Rig, peer: socket.socket
) -> None:
    rig.receiver.tick_period_s = 0.6
    assert rig.receiver.settle(1.0)  # a tick now: the next one in 0.6 s
    t0 = time.monotonic()
    time.sleep(0.05)  # the wake-up that tells the thread so
    rig.send_from(peer, _heartbeat(_codec()))
    time.sleep(0.3)
    assert rig.got == []  # waiting in the socket: no wake-up per datagram between ticks
    assert wait_until(lambda: rig.got, 2.0, interval_s=0.005)
    read_after_s = time.monotonic() - t0
    assert 0.5 < read_after_s < 0.7  # just before the next tick (0.6 s), not at the 60 s backstop
    assert rig.receiver.settle(1.0)  # the tick: already handled


def test_eager_reads_each_frame_at_once_even_between_ticks(peer: socket.socket) -> None:
    eager = [False]
    transport = UdpTransport(ConnectionSpec("udpin", "127.0.0.1", 0))
    got: list[str] = []
    receiver = Receiver(transport, _codec(), lambda m, t: got.append(m.get_type()), lambda *a: None,
                        lambda: None, backstop_s=60.0, eager=lambda: eager[0])
    receiver.start()
    try:
        assert receiver.settle(1.0)
        eager[0] = True  # e.g. a command waits for its ACK (the link wakes the receiver when one starts)
        receiver.wake()
        time.sleep(0.05)
        peer.sendto(_heartbeat(_codec()), transport._sock.getsockname())
        assert wait_until(lambda: got, 2.0)
    finally:
        receiver.stop()
        transport.close()


def test_settle_returns_only_once_a_read_under_way_has_been_handled(peer: socket.socket) -> None:
    """The tick's settle must not return while the receiver holds a frame it has not handed on yet."""
    handling = threading.Event()
    got: list[str] = []

    def slow(msg: Any, rx_realtime_s: float | None) -> None:
        handling.set()
        time.sleep(0.3)
        got.append(msg.get_type())

    transport = UdpTransport(ConnectionSpec("udpin", "127.0.0.1", 0))  # port 0: the kernel picks
    receiver = Receiver(transport, _codec(), slow, lambda *a: None, lambda: None, backstop_s=60.0,
                        eager=lambda: True)
    receiver.start()
    try:
        assert receiver.settle(1.0)  # nothing queued: at once
        peer.sendto(_heartbeat(_codec()), transport._sock.getsockname())
        assert handling.wait(2.0)
        assert got == []
        assert receiver.settle(2.0)
        assert got == ["HEARTBEAT"]
    finally:
        receiver.stop()
        transport.close()


def test_after_read_runs_every_backstop_when_nothing_comes() -> None:
    checks: list[float] = []
    transport = UdpTransport(ConnectionSpec("udpin", "127.0.0.1", 0))
    receiver = Receiver(transport, _codec(), lambda m, t: None, lambda *a: None,
                        lambda: checks.append(time.monotonic()), backstop_s=0.1)
    receiver.start()
    try:
        assert wait_until(lambda: len(checks) >= 4, 3.0)  # the link's connection check, with no traffic
    finally:
        receiver.stop()
        transport.close()


def test_a_udpin_link_answers_only_peers_that_sent_a_validly_signed_frame(peer: socket.socket) -> None:
    r = Rig(key=KEY)
    r.receiver.start()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
            stranger.bind(("127.0.0.1", 0))
            r.send_from(stranger, _heartbeat(_codec()))  # unsigned
            r.send_from(stranger, _heartbeat(_codec(key=bytes(32))))  # signed with another key
            r.send_from(stranger, b"\xfd\x09garbage")
            time.sleep(0.3)
            assert r.got == [] and r.transport.peers == []
            r.transport.write(b"nobody to send to")  # sends to no one: the stranger gets nothing
            stranger.settimeout(0.2)
            with pytest.raises(TimeoutError):
                stranger.recvfrom(100)
            r.send_from(peer, _heartbeat(_codec(key=KEY)))
            assert wait_until(lambda: r.got, 2.0)
            assert r.transport.peers == [peer.getsockname()]
            r.transport.write(b"to the peer")
            peer.settimeout(1.0)
            assert peer.recvfrom(100)[0] == b"to the peer"
    finally:
        r.receiver.stop()
        r.transport.close()


def test_a_datagram_of_a_dropped_id_is_not_decoded_but_its_sequence_is_reported(peer: socket.socket) -> None:
    drops: list[tuple[int, int, int]] = []
    transport = UdpTransport(ConnectionSpec("udpin", "127.0.0.1", 0))  # port 0: the kernel picks
    got: list[str] = []
    receiver = Receiver(transport, _codec(), lambda m, t: got.append(m.get_type()),
                        lambda *frame: drops.append(frame), lambda: None, backstop_s=60.0)
    receiver.drop_ids.add(mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    receiver.start()
    try:
        mav = _codec(system=3, component=1)
        mav.seq = 41
        local = bytes(mav.local_position_ned_encode(1, 0, 0, 0, 0, 0, 0).pack(mav))
        peer.sendto(local, transport._sock.getsockname())
        peer.sendto(_heartbeat(mav), transport._sock.getsockname())
        assert wait_until(lambda: got, 2.0)
        assert got == ["HEARTBEAT"] and drops == [(3, 1, 41)] and receiver.dropped == 1
    finally:
        receiver.stop()
        transport.close()


def test_a_udpout_link_announces_itself_to_a_far_end_that_answers_only_once_it_has_heard_from_it() -> None:
    """mavlink-router's UDP server endpoints (and many ground stations) send to a client only after the
    client has sent something: the link's heartbeat goes out before any autopilot HEARTBEAT is heard."""
    from companion.vehicle import GeodeticOrigin, LinkConfig, VehicleLink

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as router:
        router.bind(("127.0.0.1", 0))
        router.settimeout(0.05)
        heard: list[int] = []
        stop = threading.Event()

        def serve() -> None:  # an autopilot behind a router: silent until a client speaks, then 10 Hz
            autopilot = _codec(system=1, component=1)
            client = None
            for _ in range(400):  # bounded: 20 s at most
                if stop.is_set():
                    return
                try:
                    data, client = router.recvfrom(300)
                    heard.append(data[7] if data[:1] == b"\xfd" else -1)  # message id's low byte
                except TimeoutError:
                    pass
                if client is not None:
                    router.sendto(_heartbeat(autopilot), client)

        server = threading.Thread(target=serve, daemon=True)
        server.start()
        link = VehicleLink(LinkConfig(f"udpout://127.0.0.1:{router.getsockname()[1]}",
                                      origin=GeodeticOrigin(47.4, 8.5, 500.0)))
        try:
            link.open(timeout_s=5.0, request_streams=False)
            assert link.autopilot is not None and link.target_system == 1
            assert heard and heard[0] == 0  # what it heard first: our HEARTBEAT (message id 0)
        finally:
            link.close()
            stop.set()
            server.join(timeout=2.0)


def test_a_tcp_link_is_read_as_frames_come_again_after_the_far_end_closed_and_it_reconnected() -> None:
    """pymavlink's mavtcp reconnects on EOF with a new socket: the receiver waits on the new one."""
    from companion.vehicle.transport import MavfileTransport

    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(2)
        server.settimeout(5.0)
        spare = socket.socket()  # a lower descriptor, freed before the reconnect: the new socket takes it
        transport = MavfileTransport(ConnectionSpec("tcp", "127.0.0.1", server.getsockname()[1]))
        got: list[str] = []
        receiver = Receiver(transport, _codec(), lambda m, t: got.append(m.get_type()), lambda *a: None,
                            lambda: None, backstop_s=60.0)  # no backstop: only reads as frames come
        receiver.start()
        try:
            first, _ = server.accept()
            with first:
                first.sendall(_heartbeat(_codec()))
                assert wait_until(lambda: len(got) == 1, 3.0)
                old_fd = transport.fileno()
                spare.close()
            second, _ = server.accept()  # the transport reconnected after the EOF
            with second:
                assert wait_until(lambda: transport.fileno() not in (-1, old_fd), 3.0)  # a new descriptor
                second.sendall(_heartbeat(_codec()))
                assert wait_until(lambda: len(got) == 2, 3.0)
        finally:
            receiver.stop()
            transport.close()
