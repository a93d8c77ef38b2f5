"""Each flavour's firmware release, and what the release decides: AUTOPILOT_VERSION and MAVLink signing.

A vehicle runs one release (``VehicleConfig.firmware_version``, ``--firmware-version``; default: a realistic
one per flavour). ``--signing-key`` is the key provisioned on the vehicle. Whether the vehicle can hold it is
the release's (docs/sitl.md, "Fidelity: MAVLink signing"):

* **PX4 before v1.17 has no MAVLink signing code.** Its MAVLink channels keep the C library's default
  ``mavlink_status_t.signing == NULL``, so (mavlink/c_library_v2 ``mavlink_helpers.h``) every frame goes out
  unsigned (``mavlink_finalize_message_buffer``: ``signing = ... status->signing && ...``), an unsigned frame
  is accepted (``mavlink_frame_char_buffer``: it is refused only ``if (status->signing && ...)``) and a
  signed one is accepted without its signature being checked (``mavlink_signature_check``: ``if (signing ==
  NULL) return true``). The key is ignored.
* **PX4 from v1.17** signs once a key is provisioned, modelled on v1.18's spec-aligned design (key on the SD
  card; PX4 PR #26894); unsigned frames are accepted only for RADIO_STATUS, ADSB_VEHICLE and COLLISION
  (``mavlink_sign_control.cpp``, ``unsigned_messages``). v1.17's ``MAV_SIGN_CFG`` modes are not modelled.
* **ArduPilot** signs once a key was set up with SETUP_SIGNING (``GCS_Signing.cpp``, ``load_signing_key``),
  and then accepts unsigned only RADIO_STATUS and RADIO (``accept_unsigned_callback``). Its exemption of
  channel 0 (SERIAL0, USB) is not modelled: the model's links stand for the companion's own port.

Nothing here depends on the rest of the model, so the restructured vehicle can use it as it is.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

#: the release a vehicle runs unless told otherwise (within the stacks the companion targets: PX4 v1.14-v1.16,
#: ArduPilot Copter-4.5/4.6)
DEFAULT_VERSION: dict[str, tuple[int, int, int]] = {"px4": (1, 15, 0), "ardupilot": (4, 5, 7)}
#: the first PX4 release with MAVLink signing (PX4 docs/en/releases/1.18.md: "If you used signing in v1.17")
PX4_SIGNING_FROM = (1, 17, 0)
#: MAVLink FIRMWARE_VERSION_TYPE_OFFICIAL: the low byte of AUTOPILOT_VERSION.flight_sw_version for a release
FIRMWARE_VERSION_TYPE_OFFICIAL = 255
#: what a signing vehicle still accepts unsigned
UNSIGNED_ACCEPTED: dict[str, frozenset[int]] = {
    "px4": frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS, mavlink2.MAVLINK_MSG_ID_ADSB_VEHICLE,
                      mavlink2.MAVLINK_MSG_ID_COLLISION}),
    "ardupilot": frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS, 166}),  # 166: RADIO (ardupilotmega.xml)
}

_VERSION = re.compile(r"^\s*v?(\d{1,3})\.(\d{1,3})\.(\d{1,3})\s*$")


def parse_version(text: str) -> tuple[int, int, int]:
    """``"1.15.0"`` (or ``"v1.15.0"``) -> (1, 15, 0); ValueError naming the text otherwise."""
    m = _VERSION.match(text)
    if m is None:
        raise ValueError(f"firmware version {text!r}: expected MAJOR.MINOR.PATCH, e.g. 1.15.0 or 4.5.7")
    parts = (int(m.group(1)), int(m.group(2)), int(m.group(3)))
    if any(p > 255 for p in parts):
        raise ValueError(f"firmware version {text!r}: each part must be 0..255 (AUTOPILOT_VERSION packs bytes)")
    return parts


@dataclass(frozen=True)
class Firmware:
    """One release of one flavour."""

    autopilot: str  # "px4" or "ardupilot"
    version: tuple[int, int, int]

    @classmethod
    def of(cls, autopilot: str, version: str | None = None) -> Firmware:
        """The release ``version`` names (None: the flavour's default)."""
        if autopilot not in DEFAULT_VERSION:
            raise ValueError(f"unknown autopilot {autopilot!r}")
        return cls(autopilot, DEFAULT_VERSION[autopilot] if version is None else parse_version(version))

    @property
    def name(self) -> str:
        """E.g. "PX4 1.15.0"."""
        return f"{'PX4' if self.autopilot == 'px4' else 'ArduPilot'} {'.'.join(map(str, self.version))}"

    @property
    def flight_sw_version(self) -> int:
        """AUTOPILOT_VERSION.flight_sw_version: major << 24 | minor << 16 | patch << 8 | type (PX4
        ``Mavlink::send_autopilot_capabilities`` from ``px4_firmware_version()``; ArduPilot
        ``GCS_MAVLINK::send_autopilot_version`` from ``AP_FWVersion``: the same layout)."""
        major, minor, patch = self.version
        return (major << 24) | (minor << 16) | (patch << 8) | FIRMWARE_VERSION_TYPE_OFFICIAL

    @property
    def has_signing(self) -> bool:
        """The release has MAVLink signing code at all."""
        return self.autopilot == "ardupilot" or self.version >= PX4_SIGNING_FROM

    def signing_key(self, provisioned: bytes | None) -> bytes | None:
        """The key the vehicle signs and checks with: the provisioned one, or None (no signing) on a release
        that cannot hold one."""
        return provisioned if self.has_signing else None

    def accepts_unsigned(self, msgid: int) -> bool:
        """With signing active: an unsigned frame of this id is still accepted."""
        return msgid in UNSIGNED_ACCEPTED[self.autopilot]
