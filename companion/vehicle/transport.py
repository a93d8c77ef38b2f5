"""The byte transports under ``VehicleLink``: where MAVLink frames come from and go to.

* ``UdpTransport`` (``udpin://``, ``udpout://``): our own non-blocking socket. Each datagram carries the
  kernel's arrival time (``rx_stamps``), and a ``udpin`` link answers only peers that sent a valid frame
  (with signing: a correctly signed one), which the link confirms after decoding (``confirm_peer``).
* ``MavfileTransport`` (``tcp://``, ``serial://``): pymavlink's ``mavfile`` used through its public byte
  interface (``recv``, ``write``, ``fd``), so its reconnecting TCP client and its serial set-up are reused.

Neither decodes: the link owns one pymavlink ``MAVLink`` codec for all of them. Reading is non-blocking and
is done by one thread only (the link's receiver); ``write`` may be called from any thread under the link's
send lock.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

from companion.vehicle import rx_stamps
from companion.vehicle.connection import ConnectionSpec

READ_MAX_BYTES = 65535  # one UDP datagram at most, as pymavlink's mavudp reads; on TCP/serial what is there
#: a udpin peer silent this long is no longer answered, unless it is the only one (as mavudp with a timeout)
PEER_TIMEOUT_S = 10.0

Address = tuple[Any, ...]


class Chunk(NamedTuple):
    """Bytes read at once: one datagram on UDP, what the stream had on TCP/serial."""

    data: bytes
    address: Address | None  # the sender (UDP), else None
    rx_realtime_s: float | None  # kernel arrival time, CLOCK_REALTIME s (UDP on Linux), else None


class Transport(Protocol):
    """What ``VehicleLink`` needs of a transport."""

    #: chunks carry the kernel's arrival time
    receive_stamps: bool
    #: one chunk is one datagram, so a frame can be judged by peeking at it before decoding
    datagrams: bool
    #: sends the network refused (counted, not raised: a lost frame is what MAVLink expects of a link)
    send_errors: int

    def fileno(self) -> int:
        """The descriptor to wait on for readability, -1 for none now (it may change: TCP reconnects)."""
        ...

    def read(self) -> Chunk | None:
        """The next queued chunk, or None when nothing is queued (never blocks)."""
        ...

    def write(self, buf: bytes) -> None:
        """Send one frame to the peer(s)."""
        ...

    def confirm_peer(self, address: Address | None) -> None:
        """A valid frame came from ``address``: answer it from now on."""
        ...

    def send_once(self, buf: bytes, address: Address | None) -> None:
        """Send one frame to ``address`` (UDP; elsewhere: to the peer) without answering it from now on: a
        request to a peer not confirmed (the signing diagnosis asks an unsigned autopilot its version)."""
        ...

    def close(self) -> None:
        """Release the socket or device."""
        ...


class UdpTransport:
    """``udpin``: bound to host:port, answering the peers that sent valid frames; ``udpout``: sending to
    host:port from an ephemeral port, receiving from anyone."""

    datagrams = True

    def __init__(self, spec: ConnectionSpec, clock: Callable[[], float] = time.monotonic) -> None:
        if spec.scheme not in ("udpin", "udpout"):
            raise ValueError(f"not a UDP connection: {spec}")
        family = socket.AF_INET6 if ":" in spec.host else socket.AF_INET
        self.listening = spec.scheme == "udpin"
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._clock = clock
        self._peers: dict[Address, float] = {}  # confirmed udpin peers -> time of their last valid frame
        self._destination: Address | None = None
        self.send_errors = 0
        try:
            if self.listening:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as mavudp
                self._sock.bind((spec.host, spec.port))
            else:
                info = socket.getaddrinfo(spec.host, spec.port, family, socket.SOCK_DGRAM)
                self._destination = info[0][4]
            self._sock.setblocking(False)
        except OSError:
            self._sock.close()
            raise
        self.receive_stamps = rx_stamps.enable(self._sock)

    @property
    def peers(self) -> list[Address]:
        """The addresses a udpin link answers now."""
        return list(self._peers)

    def fileno(self) -> int:
        return self._sock.fileno()

    def read(self) -> Chunk | None:
        try:
            if self.receive_stamps:
                data, address, stamp = rx_stamps.recv_stamped(self._sock, READ_MAX_BYTES)
                return Chunk(data, address, stamp)
            data, address = self._sock.recvfrom(READ_MAX_BYTES)
            return Chunk(data, address, None)
        except (BlockingIOError, InterruptedError):
            return None
        except ConnectionRefusedError:  # an ICMP error for an earlier send: nothing to read (as mavudp)
            return None

    def confirm_peer(self, address: Address | None) -> None:
        if self.listening and address is not None:
            self._peers[address] = self._clock()

    def send_once(self, buf: bytes, address: Address | None) -> None:
        if self.listening and address is not None:
            self._send_to(buf, address)
        elif not self.listening:
            assert self._destination is not None
            self._send_to(buf, self._destination)

    def write(self, buf: bytes) -> None:
        if not self.listening:
            assert self._destination is not None
            self._send_to(buf, self._destination)
            return
        peers = self._peers
        if len(peers) > 1:  # forget silent peers, but never the last one (as mavudp)
            now = self._clock()
            for address, seen in sorted(peers.items(), key=lambda kv: kv[1])[:-1]:
                if now - seen > PEER_TIMEOUT_S:
                    del peers[address]
        for address in list(peers):
            self._send_to(buf, address)

    def _send_to(self, buf: bytes, address: Address) -> None:
        try:
            self._sock.sendto(buf, address)
        except OSError:  # full buffer, unreachable peer: the frame is lost, as on any link (mavudp ignores it)
            self.send_errors += 1

    def close(self) -> None:
        self._sock.close()


class MavfileTransport:
    """TCP or serial through pymavlink's ``mavfile`` (its reconnecting TCP client, its serial port set-up),
    used only as a byte pipe: the link decodes."""

    datagrams = False
    receive_stamps = False

    def __init__(self, spec: ConnectionSpec) -> None:
        from pymavlink import mavutil

        self.send_errors = 0
        # mavtcp reconnects inside recv and write, replacing its socket: one at a time
        self._lock = threading.Lock()
        if spec.scheme == "tcp":
            # retries as mavutil.mavlink_connection passes them
            self._file = mavutil.mavtcp(f"{spec.host}:{spec.port}", autoreconnect=True, retries=3)
        elif spec.scheme == "serial":
            self._file = mavutil.mavserial(spec.device, baud=spec.baud)
        else:
            raise ValueError(f"not a TCP or serial connection: {spec}")

    def fileno(self) -> int:
        port = getattr(self._file, "port", None)  # mavtcp's fd is not updated on a reconnect; its port is
        try:
            return int(port.fileno()) if port is not None else -1
        except (AttributeError, OSError, ValueError):
            return -1

    def read(self) -> Chunk | None:
        with self._lock:
            data = self._file.recv(READ_MAX_BYTES)  # what is there (without n: what pymavlink's parser needs)
        return Chunk(bytes(data), None, None) if data else None

    def confirm_peer(self, address: Address | None) -> None:
        pass

    def send_once(self, buf: bytes, address: Address | None) -> None:
        self.write(buf)  # one peer: the other end of the TCP connection or serial line

    def write(self, buf: bytes) -> None:
        if not self._lock.acquire(blocking=False):  # reconnecting (for seconds): the frame is lost, not waited on
            self.send_errors += 1
            return
        try:
            self._file.write(buf)
        except OSError:
            self.send_errors += 1
        finally:
            self._lock.release()

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._file.close()


def open_transport(spec: ConnectionSpec) -> Transport:
    """The transport for a parsed connection string; ``OSError`` (or pyserial's error) if it cannot open."""
    if spec.scheme in ("udpin", "udpout"):
        return UdpTransport(spec)
    return MavfileTransport(spec)
