"""COMMAND_LONG / COMMAND_INT / SET_MODE: routing to the autopilot or the camera, results and replies."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink2

from . import messages as msgs
from .autopilots.base import int_param
from .link import Link
from .messages import BUILDERS, CAMERA_MESSAGES, COMP_AUTOPILOT, COMP_CAMERA

if TYPE_CHECKING:
    from .mavlink_io import MavlinkIO
    from .vehicle import Vehicle

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
TEMP_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink2.MAV_RESULT_DENIED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
FAILED = mavlink2.MAV_RESULT_FAILED
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force

CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE
CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
CAMERA_COMMANDS = frozenset({
    mavlink2.MAV_CMD_REQUEST_CAMERA_INFORMATION, mavlink2.MAV_CMD_REQUEST_CAMERA_SETTINGS,
    mavlink2.MAV_CMD_REQUEST_STORAGE_INFORMATION, mavlink2.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS,
    mavlink2.MAV_CMD_SET_CAMERA_MODE, mavlink2.MAV_CMD_SET_CAMERA_ZOOM,
})

Reply = Callable[[], None]  # sent after the COMMAND_ACK


class CommandHandler:
    """Commands addressed to the vehicle's autopilot (comp 1) or camera (comp 100)."""

    def __init__(self, vehicle: Vehicle, io: MavlinkIO) -> None:
        self.v = vehicle
        self.io = io

    def on_command_long(self, msg: Any, link: Link) -> None:
        if self.io.targets_me(msg.target_system):
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self._command(msg, link, msg.command, msg.target_component, params)

    def on_command_int(self, msg: Any, link: Link) -> None:
        if self.io.targets_me(msg.target_system):
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
            self._command(msg, link, msg.command, msg.target_component, params)

    def on_set_mode(self, msg: Any, link: Link) -> None:
        """SET_MODE (11): the legacy message; both stacks honour it (no ACK on the wire in ArduPilot,
        PX4 answers with a COMMAND_ACK for DO_SET_MODE)."""
        if msg.target_system != self.v.sysid:
            return
        custom, sub = self.v.autopilot.set_mode_message_fields(msg.custom_mode)
        result = self._set_mode(msg.base_mode, custom, sub)
        self.ack(link, mavlink2.MAV_CMD_DO_SET_MODE, result, (msg.get_srcSystem(), msg.get_srcComponent()),
                 COMP_AUTOPILOT)

    def ack(self, link: Link, command: int, result: int, sender: tuple[int, int], comp: int) -> None:
        if self.v.faults.take_ack_drop(command):
            return
        self.io.emit(mavlink2.MAVLink_command_ack_message(command, result, 0, 0, sender[0], sender[1]), comp,
                     link)

    # ---- routing ------------------------------------------------------------------------------
    def _command(self, msg: Any, link: Link, cmd: int, target_comp: int, p: tuple[float, ...]) -> None:
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        about_camera_message = cmd in (CMD_REQUEST_MESSAGE, CMD_SET_MESSAGE_INTERVAL) and int_param(p[0]) in \
            CAMERA_MESSAGES
        if target_comp == COMP_CAMERA or (target_comp == 0 and (cmd in CAMERA_COMMANDS or about_camera_message)):
            self._camera_command(link, cmd, p, sender)
            return
        proxied = target_comp == COMP_AUTOPILOT and self.v.cfg.camera_proxy and (
            cmd in CAMERA_COMMANDS or (cmd == CMD_REQUEST_MESSAGE and int_param(p[0]) in CAMERA_MESSAGES))
        if proxied:
            self._camera_command(link, cmd, p, sender, proxy=True)
            return
        if target_comp not in (0, COMP_AUTOPILOT):
            return
        result, after = self._autopilot_command(cmd, p, sender, link)
        self.ack(link, cmd, result, sender, COMP_AUTOPILOT)
        if after is not None:
            after()

    def _autopilot_command(self, cmd: int, p: tuple[float, ...], sender: tuple[int, int],
                           link: Link) -> tuple[int, Reply | None]:
        v, io = self.v, self.io
        ap = v.autopilot
        if cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(p), None
        if cmd == mavlink2.MAV_CMD_DO_SET_MODE:
            return self._set_mode(p[0], p[1], p[2]), None
        if cmd == mavlink2.MAV_CMD_NAV_TAKEOFF:
            return ap.takeoff(p[6]), None
        if cmd in (mavlink2.MAV_CMD_NAV_LAND, mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            if not v.af.armed or v.af.landed:
                return ap.refused, None
            v.command_mode(ap.land_mode if cmd == mavlink2.MAV_CMD_NAV_LAND else ap.rtl_mode)
            return ACCEPTED, None
        if cmd == CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int_param(p[0]), p[1], COMP_AUTOPILOT, link), None
        if cmd == mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int_param(p[0])
            return ACCEPTED, lambda: io.emit(
                mavlink2.MAVLink_message_interval_message(mid, io.streams.interval_us(link, mid)), link=link)
        if cmd == CMD_REQUEST_MESSAGE:
            return self._request_message(int_param(p[0]), p[1], COMP_AUTOPILOT, link)
        if cmd == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return ACCEPTED, lambda: io.emit(msgs.autopilot_version(v), link=link)
        if cmd == mavlink2.MAV_CMD_DO_SET_HOME:
            return v.set_home(p), None
        if cmd == mavlink2.MAV_CMD_GET_HOME_POSITION:
            return ACCEPTED, lambda: io.emit(msgs.home_position(v), link=link)
        if cmd == mavlink2.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
            if int_param(p[6]) not in (0, 1):
                return DENIED, None
            before = v.gimbal.primary
            v.gimbal.configure(sender, p[0], p[1], p[2], p[3])
            if not ap.pushes_gimbal_manager_status or v.gimbal.primary == before:
                return ACCEPTED, None  # PX4: at the stream's rate only (0.5 Hz on ONBOARD); ArduPilot: on a change
            return ACCEPTED, lambda: io.emit(msgs.gimbal_manager_status(v))
        if cmd == mavlink2.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
            if int_param(p[6]) not in (0, 1):
                return DENIED, None
            if not v.gimbal.in_control(*sender):
                v.gimbal.ignored_setpoints += 1
                return DENIED, None
            v.gimbal.set_pitch_yaw(math.radians(p[0]), math.radians(p[1]), math.radians(p[2]),
                                   math.radians(p[3]), int_param(p[4]), both_required=ap.pitchyaw_needs_both)
            return ACCEPTED, None
        return UNSUPPORTED, None

    # ---- autopilot commands -------------------------------------------------------------------
    def _arm(self, p: tuple[float, ...]) -> int:
        v, af = self.v, self.v.af
        force = int_param(p[1]) == FORCE_MAGIC
        refuse = v.autopilot.refused
        if p[0] >= 0.5:
            if af.armed:
                return ACCEPTED
            if not v.gps_ok and not force:
                v.event("Arming denied: no GPS fix" if v.autopilot.name == "px4" else "PreArm: Need 3D Fix", 3)
                return refuse
            if af.battery < 0.05 and not force:
                return refuse
            if not v.autopilot.may_arm() and not force:
                return refuse
            v.arm()
            return ACCEPTED
        if not af.armed:
            return ACCEPTED
        if not af.landed and not force:
            return refuse
        v.disarm("command")
        return ACCEPTED

    def _set_mode(self, base: float, custom: float, sub: float) -> int:
        name, result = self.v.autopilot.mode_from_command(base, custom, sub)
        if name is None:
            return result
        return self.v.request_mode(name)

    def _set_interval(self, mid: int, interval_us: float, comp: int, link: Link) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL for the link it came on (the other links keep their rates)."""
        if mid not in BUILDERS or BUILDERS[mid][1] != comp:
            return DENIED
        self.io.streams.set_interval(link, mid, interval_us, self.v.now())
        return ACCEPTED

    def _request_message(self, mid: int, p2: float, comp: int, link: Link) -> tuple[int, Reply | None]:
        v, io = self.v, self.io
        if mid == mavlink2.MAVLINK_MSG_ID_PARAM_VALUE and comp == COMP_AUTOPILOT:
            idx = int(p2)
            if not 0 <= idx < len(v.params.names):
                return DENIED, None
            return ACCEPTED, lambda: io.send_param(v.params.names[idx], link)
        if mid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT and comp == COMP_CAMERA:
            return ACCEPTED, lambda: io.emit(msgs.camera_heartbeat(v), COMP_CAMERA, link)
        entry = BUILDERS.get(mid)
        if entry is None or entry[1] != comp:
            return UNSUPPORTED, None
        if mid == mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT and not v.gps_ok:
            return TEMP_REJECTED, None
        builder = entry[0]
        return ACCEPTED, self._reply(mid, lambda: io.emit(builder(v), comp, link))

    def _reply(self, mid: int, send: Reply) -> Reply:
        """The requested message's sending, unless a test fault drops it (``Faults.drop_reply_for``)."""
        return lambda: None if self.v.faults.take_reply_drop(mid) else send()

    # ---- camera commands ----------------------------------------------------------------------
    def _camera_command(self, link: Link, cmd: int, p: tuple[float, ...], sender: tuple[int, int],
                        proxy: bool = False) -> None:
        """Camera commands, at comp 100, or (``proxy``) at the autopilot for camera_device_id 1."""
        v, io = self.v, self.io
        comp, dev = (COMP_AUTOPILOT, 1) if proxy else (COMP_CAMERA, 0)
        after: Reply | None = None
        one: dict[int, Callable[[Vehicle, int], Any]] = {
            mavlink2.MAV_CMD_REQUEST_CAMERA_INFORMATION: msgs.camera_information,
            mavlink2.MAV_CMD_REQUEST_CAMERA_SETTINGS: msgs.camera_settings,
            mavlink2.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS: msgs.capture_status,
        }
        if cmd == mavlink2.MAV_CMD_SET_CAMERA_ZOOM:
            wrong_camera = proxy and int_param(p[2]) not in (0, 1)  # p3: target camera (0 all, 1-6 proxied)
            result = DENIED if wrong_camera else v.camera.command_zoom(int_param(p[0]), p[1])
            if result == ACCEPTED:
                after = lambda: io.emit(msgs.camera_settings(v, dev), comp)  # noqa: E731
        elif cmd == CMD_REQUEST_MESSAGE and proxy:
            proxied: dict[int, Callable[[Vehicle, int], Any]] = {
                mavlink2.MAVLINK_MSG_ID_CAMERA_INFORMATION: msgs.camera_information,
                mavlink2.MAVLINK_MSG_ID_CAMERA_SETTINGS: msgs.camera_settings,
                mavlink2.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS: msgs.capture_status,
                mavlink2.MAVLINK_MSG_ID_CAMERA_FOV_STATUS: msgs.camera_fov,
            }
            builder = proxied.get(int_param(p[0]))
            if builder is None or int_param(p[1]) not in (0, 1):
                result = UNSUPPORTED
            else:
                result, after = ACCEPTED, self._reply(int_param(p[0]), lambda: io.emit(builder(v, 1), comp, link))
        elif cmd == CMD_REQUEST_MESSAGE:
            result, after = self._request_message(int_param(p[0]), p[1], COMP_CAMERA, link)
        elif cmd == CMD_SET_MESSAGE_INTERVAL and not proxy:
            result = self._set_interval(int_param(p[0]), p[1], COMP_CAMERA, link)
        elif cmd in one:
            b = one[cmd]
            result, after = ACCEPTED, lambda: io.emit(b(v, dev), comp, link)
        elif cmd == mavlink2.MAV_CMD_REQUEST_STORAGE_INFORMATION and not proxy:
            result, after = ACCEPTED, lambda: io.emit(msgs.storage_information(v), COMP_CAMERA, link)
        elif cmd == mavlink2.MAV_CMD_SET_CAMERA_MODE:
            result = ACCEPTED if int_param(p[1]) == 0 else UNSUPPORTED  # image mode only
        else:
            result = UNSUPPORTED
        self.ack(link, cmd, result, sender, comp)
        if after is not None:
            after()
