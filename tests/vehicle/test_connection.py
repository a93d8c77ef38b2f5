"""Connection strings."""

from __future__ import annotations

import pytest

from companion.vehicle.connection import parse_connection_string


@pytest.mark.parametrize(
    ("text", "scheme", "host", "port", "device"),
    [
        ("udpin://127.0.0.1:14540", "udpin", "127.0.0.1", 14540, "udpin:127.0.0.1:14540"),
        ("udpin://:14540", "udpin", "0.0.0.0", 14540, "udpin:0.0.0.0:14540"),
        ("udp://:14550", "udpin", "0.0.0.0", 14550, "udpin:0.0.0.0:14550"),
        ("udpout://10.0.0.2:14550", "udpout", "10.0.0.2", 14550, "udpout:10.0.0.2:14550"),
        ("tcp://127.0.0.1:5760", "tcp", "127.0.0.1", 5760, "tcp:127.0.0.1:5760"),
        ("TCP://localhost:5762", "tcp", "localhost", 5762, "tcp:localhost:5762"),
    ],
)
def test_network_forms(text: str, scheme: str, host: str, port: int, device: str) -> None:
    spec = parse_connection_string(text)
    assert (spec.scheme, spec.host, spec.port, spec.pymavlink_device) == (scheme, host, port, device)


def test_serial_with_and_without_baud() -> None:
    spec = parse_connection_string("serial:///dev/ttyAMA0:921600")
    assert (spec.scheme, spec.device, spec.baud, spec.pymavlink_device) == (
        "serial",
        "/dev/ttyAMA0",
        921600,
        "/dev/ttyAMA0",
    )
    assert parse_connection_string("serial:///dev/ttyUSB0").baud == 57600
    assert str(parse_connection_string("serial:///dev/ttyUSB0:115200")) == "serial:///dev/ttyUSB0:115200"


@pytest.mark.parametrize(
    "bad",
    [
        "127.0.0.1:14540",
        "udpin://127.0.0.1",
        "udpin://host:0",
        "udpin://host:70000",
        "ftp://x:1",
        "serial://",
        "tcp://:abc",
    ],
)
def test_bad_strings_are_refused(bad: str) -> None:
    with pytest.raises(ValueError):
        parse_connection_string(bad)
