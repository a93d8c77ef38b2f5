"""Telemetry streams: which message is due on which link, at the rate each link was given.

Both stacks keep message intervals per MAVLink instance, so a SET_MESSAGE_INTERVAL on one link leaves
the others at their rates.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Generic, TypeVar

from pymavlink.dialects.v20 import common as mavlink2

L = TypeVar("L")

_M = mavlink2

#: The camera component's own streams (a MAVLink camera, not the autopilot's; issue 22 models cameras).
CAMERA_RATES_HZ: dict[int, float] = {
    _M.MAVLINK_MSG_ID_CAMERA_SETTINGS: 2.0,
    _M.MAVLINK_MSG_ID_CAMERA_FOV_STATUS: 2.0,
}

#: PX4's ONBOARD-mode defaults for the messages the model sends (``mavlink_main.cpp``,
#: ``Mavlink::configure_streams_to_default``, ``case MAVLINK_MODE_ONBOARD``, v1.14/v1.15; HEARTBEAT from
#: ``Mavlink::task_main``). GPS_RAW_INT is "unlimited" there (sent on every GPS update): 5 Hz here.
PX4_ONBOARD_RATES_HZ: dict[int, float] = {
    _M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    _M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    _M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    _M.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    _M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    _M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    _M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    _M.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: 0.5,
    _M.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: 1.0,
    **CAMERA_RATES_HZ,
}

#: ArduPilot Copter's stream groups, for the messages the model sends (``ArduCopter/GCS_Mavlink.cpp``,
#: ``STREAM_*_msgs[]``, 4.5): MAV_DATA_STREAM id -> messages. HOME_POSITION, EXTENDED_SYS_STATE,
#: GIMBAL_MANAGER_STATUS and POSITION_TARGET_LOCAL_NED are in none: only an interval or a request sends them.
ARDUPILOT_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    _M.MAV_DATA_STREAM_EXTENDED_STATUS: (_M.MAVLINK_MSG_ID_SYS_STATUS, _M.MAVLINK_MSG_ID_GPS_RAW_INT),
    _M.MAV_DATA_STREAM_POSITION: (_M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    _M.MAV_DATA_STREAM_EXTRA1: (_M.MAVLINK_MSG_ID_ATTITUDE,),
    _M.MAV_DATA_STREAM_EXTRA3: (_M.MAVLINK_MSG_ID_BATTERY_STATUS, _M.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS),
}
#: ArduPilot's defaults: every SRn_ rate is 0 on Copter (``GCS_MAVLINK_Parameters::var_info``), so a port
#: sends nothing but HEARTBEAT (``initialise_message_intervals_from_streamrates``) until asked.
ARDUPILOT_RATES_HZ: dict[int, float] = {_M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, **CAMERA_RATES_HZ}

#: What the model streamed before it carried the stacks' tables (kept for tools that want a light load).
DEFAULT_RATES_HZ: dict[int, float] = {
    _M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    _M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    _M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    _M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    _M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 5.0,
    _M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    _M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    _M.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: 5.0,
    _M.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: 10.0,
    **CAMERA_RATES_HZ,
}


class StreamScheduler(Generic[L]):
    """Per link: message id -> [interval (sim s, <= 0: off), next due time (sim s)]."""

    def __init__(self, defaults_hz: Mapping[int, float]) -> None:
        self.defaults_hz = dict(defaults_hz)
        self.streams: dict[L, dict[int, list[float]]] = {}

    def attach(self, link: L) -> None:
        self.streams[link] = {mid: [1.0 / hz, 0.0] for mid, hz in self.defaults_hz.items() if hz > 0}

    def due(self, t: float) -> dict[int, list[L]]:
        """The messages due at ``t``, each with the links it is due on; advances their next due time."""
        due: dict[int, list[L]] = {}
        for link, table in self.streams.items():
            for mid, st in table.items():
                interval = st[0]
                if interval <= 0.0 or t < st[1]:
                    continue
                st[1] += interval
                if st[1] < t:
                    st[1] = t + interval
                due.setdefault(mid, []).append(link)
        return due

    def set_interval(self, link: L, mid: int, interval_us: float, now: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL's semantics: < 0 off, 0 the default rate, else that interval."""
        table = self.streams[link]
        if interval_us < 0:
            table[mid] = [0.0, 0.0]
        elif interval_us == 0:
            hz = self.defaults_hz.get(mid, 0.0)
            table[mid] = [1.0 / hz if hz else 0.0, now]
        else:
            table[mid] = [max(interval_us / 1e6, 1e-3), now]

    def set_rate(self, link: L, mid: int, rate_hz: float, now: float) -> None:
        """Stream ``mid`` on ``link`` at ``rate_hz`` (0: off), e.g. a whole REQUEST_DATA_STREAM group."""
        self.streams[link][mid] = [1.0 / rate_hz, now] if rate_hz > 0 else [0.0, 0.0]

    def interval_us(self, link: L, mid: int) -> int:
        """MESSAGE_INTERVAL.interval_us for ``mid`` on ``link`` (-1: not streamed)."""
        st = self.streams[link].get(mid)
        return -1 if st is None or st[0] <= 0 else int(st[0] * 1e6)
