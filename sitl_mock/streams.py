"""Telemetry streams: which message is due on which link, at the rate each link was given.

Both stacks keep message intervals per MAVLink instance, so a SET_MESSAGE_INTERVAL on one link leaves
the others at their rates.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Generic, TypeVar

from pymavlink.dialects.v20 import common as mavlink2

L = TypeVar("L")

#: Default stream rates (Hz, sim time). Close to PX4's "onboard" link, thinned so that 32 vehicles stay
#: cheap: ~70 messages/s per vehicle.
DEFAULT_RATES_HZ: dict[int, float] = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 5.0,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    mavlink2.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: 5.0,
    mavlink2.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: 10.0,
    mavlink2.MAVLINK_MSG_ID_CAMERA_SETTINGS: 2.0,
    mavlink2.MAVLINK_MSG_ID_CAMERA_FOV_STATUS: 2.0,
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

    def interval_us(self, link: L, mid: int) -> int:
        """MESSAGE_INTERVAL.interval_us for ``mid`` on ``link`` (-1: not streamed)."""
        st = self.streams[link].get(mid)
        return -1 if st is None or st[0] <= 0 else int(st[0] * 1e6)
