"""Connection strings as PX4/MAVSDK users write them, turned into a pymavlink device.

Accepted forms::

    udpin://127.0.0.1:14540     listen (the usual companion side of PX4 SITL / a MAVLink router)
    udpin://:14540              listen on all interfaces (host defaults to 0.0.0.0)
    udp://:14540                MAVSDK's legacy spelling of udpin
    udpout://192.168.1.10:14550 send to a fixed address (e.g. a MAVLink router's UDP server endpoint)
    tcp://127.0.0.1:5760        TCP client (ArduPilot SITL, mavlink-router TCP server)
    serial:///dev/ttyAMA0:921600  serial port with baud rate (``serial:///dev/ttyUSB0`` = 57600 baud)

``parse_connection_string`` is pure; ``companion.vehicle.transport`` opens what it names, and
``ConnectionSpec.pymavlink_device`` gives the same as ``pymavlink.mavutil.mavlink_connection`` would take it
(for tools). Serial links need ``pyserial`` installed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

Scheme = Literal["udpin", "udpout", "tcp", "serial"]

DEFAULT_SERIAL_BAUD = 57600

_HOSTPORT = re.compile(r"^(?P<host>\[[^\]]*\]|[^:/\[\]]*):(?P<port>\d+)$")


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection string: scheme, host/port for networks, device/baud for serial."""

    scheme: Scheme
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def pymavlink_device(self) -> str:
        """The device string for ``mavutil.mavlink_connection`` (baud is passed separately for serial)."""
        if self.scheme == "serial":
            return self.device
        return f"{self.scheme}:{self.host}:{self.port}"

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        return f"{self.scheme}://{self.host}:{self.port}"


def _host_port(rest: str, original: str, default_host: str) -> tuple[str, int]:
    m = _HOSTPORT.match(rest)
    if not m:
        raise ValueError(f"connection string {original!r}: expected host:port after the scheme")
    host = m.group("host").strip("[]") or default_host
    port = int(m.group("port"))
    if not 0 < port < 65536:
        raise ValueError(f"connection string {original!r}: port {port} out of range 1..65535")
    return host, port


def parse_connection_string(text: str) -> ConnectionSpec:
    """Parse ``udpin://``, ``udp://``, ``udpout://``, ``tcp://`` or ``serial://`` strings.

    Raises ``ValueError`` with the accepted forms on anything else.
    """
    s = text.strip()
    scheme, sep, rest = s.partition("://")
    if not sep:
        raise ValueError(
            f"connection string {text!r} has no scheme; use udpin://host:port, udpout://host:port, "
            "tcp://host:port or serial:///dev/ttyX:baud"
        )
    scheme = scheme.lower()
    if scheme in ("udpin", "udp"):
        host, port = _host_port(rest, text, "0.0.0.0")
        return ConnectionSpec("udpin", host, port)
    if scheme == "udpout":
        host, port = _host_port(rest, text, "127.0.0.1")
        return ConnectionSpec("udpout", host, port)
    if scheme == "tcp":
        host, port = _host_port(rest, text, "127.0.0.1")
        return ConnectionSpec("tcp", host, port)
    if scheme == "serial":
        if not rest.startswith("/") and not re.match(r"^[A-Za-z]+\d+", rest):
            raise ValueError(f"connection string {text!r}: expected serial:///dev/ttyX[:baud]")
        device, colon, baud_text = rest.rpartition(":")
        if not colon or not baud_text.isdigit():
            device, baud = rest, DEFAULT_SERIAL_BAUD
        else:
            baud = int(baud_text)
        if not device or baud <= 0:
            raise ValueError(f"connection string {text!r}: bad serial device or baud rate")
        return ConnectionSpec("serial", device=device, baud=baud)
    raise ValueError(f"connection string {text!r}: unknown scheme {scheme!r} (use udpin, udpout, tcp or serial)")
