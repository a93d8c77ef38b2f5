"""A vehicle's MAVLink side: encoders per component, sequence numbers per link, the stream scheduler,
and the handlers of incoming messages (commands go to ``commands``, setpoints to the autopilot)."""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink2

from . import messages as msgs
from .commands import CommandHandler
from .link import Link, new_signing_timestamp
from .messages import BUILDERS, COMP_AUTOPILOT, COMP_CAMERA
from .streams import StreamScheduler

if TYPE_CHECKING:
    from .vehicle import Vehicle

_DEBUG = bool(os.environ.get("SITL_MOCK_DEBUG"))


class MavlinkIO:
    """Everything the vehicle sends and receives."""

    def __init__(self, vehicle: Vehicle, signing_key: bytes | None) -> None:
        self.v = vehicle
        sysid = vehicle.sysid
        self.enc = {COMP_AUTOPILOT: mavlink2.MAVLink(None, sysid, COMP_AUTOPILOT),
                    COMP_CAMERA: mavlink2.MAVLink(None, sysid, COMP_CAMERA)}
        key = vehicle.firmware.signing_key(signing_key)  # None: a release without signing ignores the key
        if key is not None:
            for link_id, enc in enumerate(self.enc.values()):
                enc.signing.secret_key = key
                enc.signing.sign_outgoing = True
                enc.signing.link_id = link_id
                enc.signing.timestamp = new_signing_timestamp()
        self.links: list[Link] = []
        self.streams: StreamScheduler[Link] = StreamScheduler(vehicle.autopilot.stream_rates_hz)
        self._tx_seq: dict[tuple[int, int], int] = {}  # (id(link), component) -> next sequence number
        self._camera_heartbeat_due = 0.0
        self.sent: dict[int, int] = {}  # message id -> count
        self.rx_errors = 0
        self.commands = CommandHandler(vehicle, self)
        self.handlers: dict[str, Callable[[Any, Link], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self.commands.on_command_long,
            "COMMAND_INT": self.commands.on_command_int,
            "SET_MODE": self.commands.on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target_local,
            "GIMBAL_MANAGER_SET_ATTITUDE": self._on_gimbal_set_attitude,
            "GIMBAL_MANAGER_SET_PITCHYAW": self._on_gimbal_set_pitchyaw,
            "TIMESYNC": self._on_timesync,
            "REQUEST_DATA_STREAM": lambda msg, link: vehicle.autopilot.on_request_data_stream(msg, link),
        }

    # ---- sending ------------------------------------------------------------------------------
    def attach(self, link: Link) -> None:
        self.links.append(link)
        self.streams.attach(link)

    def emit(self, msg: Any, comp: int = COMP_AUTOPILOT, link: Link | list[Link] | None = None) -> None:
        """Send on ``link`` (one, several, or None: every link), each with its own sequence numbers: PX4
        and ArduPilot count them per MAVLink channel, so a receiver's gaps are its own losses only."""
        lost = self.v.faults.take_send_drop(msg.get_msgId())  # a test fault: lost on the way, on every link
        enc = self.enc[comp]
        for lk in self.links if link is None else (link if isinstance(link, list) else [link]):
            key = (id(lk), comp)
            enc.seq = self._tx_seq.get(key, 0)
            buf = msg.pack(enc)
            self._tx_seq[key] = (enc.seq + 1) & 0xFF
            if not lost:
                lk.send(buf)
        mid = msg.get_msgId()
        self.sent[mid] = self.sent.get(mid, 0) + 1

    def statustext(self, text: str, severity: int) -> None:
        self.emit(mavlink2.MAVLink_statustext_message(severity, text[:50].encode()))

    def telemetry(self, t: float) -> None:
        """Send what is due at ``t`` on each link."""
        for mid, links in self.streams.due(t).items():
            if mid == mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT and not self.v.gps_ok:
                continue  # no global position estimate without GPS
            builder, comp = BUILDERS[mid]
            self.emit(builder(self.v), comp, links)
        if t >= self._camera_heartbeat_due:
            self._camera_heartbeat_due = t + 1.0
            self.emit(msgs.camera_heartbeat(self.v), COMP_CAMERA)

    # ---- receiving ----------------------------------------------------------------------------
    def handle(self, msg: Any, link: Link) -> None:
        if _DEBUG:
            print(f"[sitl_mock {self.v.sysid}] <- {msg}", file=sys.stderr)
        h = self.handlers.get(msg.get_type())
        if h is not None:
            try:
                h(msg, link)
            except Exception as exc:  # a malformed message must not take the vehicle down
                self.rx_errors += 1
                print(f"[sitl_mock {self.v.sysid}] error handling {msg.get_type()}: {exc!r}", file=sys.stderr)

    def targets_me(self, target_system: int) -> bool:
        return target_system in (0, self.v.sysid)

    def _targets_autopilot(self, msg: Any) -> bool:
        return self.targets_me(msg.target_system) and msg.target_component in (0, COMP_AUTOPILOT)

    def _on_heartbeat(self, msg: Any, link: Link) -> None:
        self.v.autopilot.on_heartbeat(msg)

    def _on_timesync(self, msg: Any, link: Link) -> None:
        if msg.tc1 == 0:
            self.emit(mavlink2.MAVLink_timesync_message(int(self.v.now() * 1e9), msg.ts1), link=link)

    def _on_set_position_target_local(self, msg: Any, link: Link) -> None:
        if self._targets_autopilot(msg):
            self.v.autopilot.on_setpoint(msg)

    # ---- gimbal manager -----------------------------------------------------------------------
    def _gimbal_accepts(self, msg: Any) -> bool:
        if not self._targets_autopilot(msg) or msg.gimbal_device_id not in (0, 1):
            return False
        if not self.v.gimbal.in_control(msg.get_srcSystem(), msg.get_srcComponent()):
            self.v.gimbal.ignored_setpoints += 1
            return False
        return True

    def _on_gimbal_set_attitude(self, msg: Any, link: Link) -> None:
        if self._gimbal_accepts(msg):
            q = tuple(float(x) for x in msg.q)
            rates = (msg.angular_velocity_x, msg.angular_velocity_y, msg.angular_velocity_z)
            self.v.gimbal.set_attitude((q[0], q[1], q[2], q[3]), rates, msg.flags)

    def _on_gimbal_set_pitchyaw(self, msg: Any, link: Link) -> None:
        if self._gimbal_accepts(msg):
            self.v.gimbal.set_pitch_yaw(msg.pitch, msg.yaw, msg.pitch_rate, msg.yaw_rate, msg.flags,
                                        both_required=self.v.autopilot.pitchyaw_needs_both)

    # ---- parameters ---------------------------------------------------------------------------
    def send_param(self, name: str, link: Link | None) -> None:
        ps = self.v.params
        self.emit(mavlink2.MAVLink_param_value_message(name.encode(), ps.encode(name), ps.types[name],
                                                       len(ps.names), ps.names.index(name)), link=link)

    def _on_param_request_list(self, msg: Any, link: Link) -> None:
        if self._targets_autopilot(msg):
            for name in self.v.params.names:
                self.send_param(name, link)

    @staticmethod
    def _param_name(raw: Any) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode(errors="replace")
        return str(raw).rstrip("\x00")

    def _on_param_request_read(self, msg: Any, link: Link) -> None:
        if not self._targets_autopilot(msg):
            return
        names = self.v.params.names
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self.send_param(names[msg.param_index], link)
            return
        name = self._param_name(msg.param_id)
        if name in self.v.params.values:
            self.send_param(name, link)

    def _on_param_set(self, msg: Any, link: Link) -> None:
        if not self._targets_autopilot(msg):
            return
        ps = self.v.params
        name = self._param_name(msg.param_id)
        if name not in ps.values or not self.v.autopilot.accepts_param_set(name, msg.param_type):
            return
        value = ps.decode(name, msg.param_value, msg.param_type)
        if not math.isfinite(value):
            return
        ps.set(name, value)
        self.send_param(name, None)
