"""Gimbal manager v2 client: discover, take primary control, stream attitude, watch arbitration, read back.

Use (with an open link: any ``gimbal.link.GimbalLink``, e.g. ``companion.vehicle.VehicleLink``)::

    g = GimbalManagerClient(link)        # manager at the autopilot (component 1)
    limits = g.discover()                # GIMBAL_MANAGER_INFORMATION -> GimbalLimits (axes, joint limits)
    g.drivable_variables                 # e.g. {"yaw", "pan", "tilt", "focal"}; no roll axis -> no "tilt"
    g.take_control()                     # MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: us as primary, confirmed by a
                                         # GIMBAL_MANAGER_STATUS asked for; raises GimbalError
    g.set_target(pan_rad, tilt_rad)      # clamped to the limits; streamed at rate_hz by our own thread
                                         # (rate_hz=None: no thread; call send_once() per control tick)
    g.readback()                         # GimbalReadback from GIMBAL_DEVICE_ATTITUDE_STATUS in paper angles
    g.release()                          # give primary control back (also on close())

Arbitration: GIMBAL_MANAGER_STATUS is watched; the moment it names another primary controller, streaming
stops, ``lost_to`` holds that (sysid, compid), ``on_control_lost`` callbacks fire and ``set_target`` raises
``GimbalError``. We never take the gimbal back on our own (call ``take_control`` again explicitly).

Setpoints go out as GIMBAL_MANAGER_SET_ATTITUDE in yaw-follow (flags ROLL_LOCK | PITCH_LOCK = 12) with the
quaternion of ``gimbal.mapping.gimbal_quaternion`` (see that module for the frames).
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gimbal.errors import GimbalError, LinkCommandError, LinkError
from gimbal.link import GimbalLink
from gimbal.mapping import GimbalLimits, Quat, gimbal_quaternion, paper_angles

log = logging.getLogger(__name__)

MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE = 1001
CAP_HAS_ROLL_AXIS = 4
CAP_HAS_PITCH_AXIS = 32
CAP_HAS_YAW_AXIS = 256
FLAG_ROLL_LOCK = 4
FLAG_PITCH_LOCK = 8
FLAG_YAW_LOCK = 16
FLAG_YAW_IN_VEHICLE_FRAME = 32
FLAG_YAW_IN_EARTH_FRAME = 64
YAW_FOLLOW_FLAGS = FLAG_ROLL_LOCK | FLAG_PITCH_LOCK
#: PX4 streams GIMBAL_MANAGER_STATUS every 2 s on an Onboard link and sends none on a configure; ArduPilot
#: sends one on a change of control and streams none by default (docs/gimbal.md): control is confirmed by
#: asking for it, and allowed three such periods
STATUS_PERIOD_S = 2.0
CONFIRM_TIMEOUT_S = 3 * STATUS_PERIOD_S
#: a status that still names the previous primary is asked for again this long after (s)
STATUS_ASK_AGAIN_S = 0.2


def limits_from_information(msg: Any) -> GimbalLimits:
    """GimbalLimits from a GIMBAL_MANAGER_INFORMATION message."""
    flags = int(msg.cap_flags)

    def val(x: float, default: float) -> float:
        return float(x) if math.isfinite(x) else default

    return GimbalLimits(
        has_roll=bool(flags & CAP_HAS_ROLL_AXIS) and msg.roll_max > msg.roll_min,
        has_pitch=bool(flags & CAP_HAS_PITCH_AXIS),
        has_yaw=bool(flags & CAP_HAS_YAW_AXIS),
        roll_min_rad=val(msg.roll_min, 0.0),
        roll_max_rad=val(msg.roll_max, 0.0),
        pitch_min_rad=val(msg.pitch_min, -math.pi / 2),
        pitch_max_rad=val(msg.pitch_max, 0.0),
        yaw_min_rad=val(msg.yaw_min, -math.pi),
        yaw_max_rad=val(msg.yaw_max, math.pi),
    )


def yaw_in_earth_frame(flags: int) -> bool:
    """GIMBAL_DEVICE_ATTITUDE_STATUS frame rule: explicit frame flags win, else YAW_LOCK means earth frame."""
    if flags & FLAG_YAW_IN_EARTH_FRAME:
        return True
    if flags & FLAG_YAW_IN_VEHICLE_FRAME:
        return False
    return bool(flags & FLAG_YAW_LOCK)


@dataclass(frozen=True)
class GimbalReadback:
    """The camera's attitude read back, in the paper's angles (rad) at ``time_s`` (time.monotonic())."""

    yaw_rad: float
    pan_rad: float
    tilt_rad: float
    q: Quat
    heading_rad: float
    time_s: float


class GimbalManagerClient:
    """One gimbal behind a MAVLink gimbal manager. See the module docstring."""

    def __init__(
        self, link: GimbalLink, component: int = 1, gimbal_device_id: int = 0, rate_hz: float | None = 10.0
    ) -> None:
        self.link = link
        self.component = component
        self.gimbal_device_id = gimbal_device_id
        self.period_s = None if rate_hz is None else 1.0 / rate_hz
        self.limits: GimbalLimits | None = None
        self.lost_to: tuple[int, int] | None = None
        self.on_control_lost: list[Callable[[tuple[int, int]], None]] = []
        self.setpoints_sent = 0
        self._in_control = False
        self._target: tuple[float, float] | None = None
        self._q: Quat | None = None
        self._readback: GimbalReadback | None = None
        self._primary: tuple[int, int] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._unsubscribe = link.subscribe(("GIMBAL_MANAGER_STATUS", "GIMBAL_DEVICE_ATTITUDE_STATUS"), self._on_message)

    # ---- discovery and control -------------------------------------------------------------------
    def discover(self, timeout_s: float = 5.0) -> GimbalLimits:
        """Request GIMBAL_MANAGER_INFORMATION; raises GimbalError when there is no manager."""
        try:
            info = self.link.request_message("GIMBAL_MANAGER_INFORMATION", self.component, timeout_s)
        except LinkCommandError as exc:
            raise GimbalError(f"no gimbal manager at component {self.component}: {exc}") from exc
        self.limits = limits_from_information(info)
        if self.gimbal_device_id == 0:
            self.gimbal_device_id = int(info.gimbal_device_id)
        log.info("gimbal manager: %s", self.limits)
        return self.limits

    @property
    def drivable_variables(self) -> frozenset[str]:
        """Paper variables the controller may drive through this gimbal (``limits.drivable_variables``)."""
        if self.limits is None:
            return frozenset({"yaw", "focal"})
        return self.limits.drivable_variables

    @property
    def in_control(self) -> bool:
        """We are the primary controller and stream setpoints."""
        return self._in_control

    def _me(self) -> tuple[int, int]:
        return int(self.link.mav.srcSystem), int(self.link.mav.srcComponent)

    def take_control(self, timeout_s: float = CONFIRM_TIMEOUT_S) -> None:
        """Become primary controller and start streaming: MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, then a
        GIMBAL_MANAGER_STATUS naming us, asked for (MAV_CMD_REQUEST_MESSAGE) until one does or ``timeout_s``
        (wall s) has passed; a streamed or pushed one counts too. Raises GimbalError."""
        if self.limits is None:
            self.discover()
        me = self._me()
        deadline = time.monotonic() + timeout_s
        try:
            self.link.command(
                MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                (me[0], me[1], -1, -1, 0, 0, self.gimbal_device_id),
                self.component,
            )
        except LinkCommandError as exc:
            if exc.result is not None:
                raise GimbalError(f"gimbal manager refused control: {exc}") from exc
            # no ACK after every resend: a copy may have got through and only its ACKs were lost
            log.info("no ACK for the gimbal configure: the gimbal manager's status decides")
        self._confirm(me, deadline, timeout_s)
        self.lost_to = None
        self._in_control = True
        self._start()

    def _confirm(self, me: tuple[int, int], deadline: float, timeout_s: float) -> None:
        """Until a GIMBAL_MANAGER_STATUS names ``me`` primary: asked for again while the reply names another
        (PX4 publishes the new primary at the gimbal's next attitude update) or does not come; only watched
        for when the manager will not send it on request."""
        ask = True
        while self._primary != me:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise GimbalError(f"gimbal manager still reports primary {self._primary} {timeout_s:g} s after "
                                  "configure")
            if not ask:
                time.sleep(min(0.05, remaining))
                continue
            try:
                status = self.link.request_message("GIMBAL_MANAGER_STATUS", self.component, remaining)
            except LinkCommandError as exc:
                if exc.result is not None:  # refused on request: its stream (or a push) decides
                    ask = False
                    log.info("GIMBAL_MANAGER_STATUS not sent on request (%s): waiting for its stream", exc)
                continue
            self._primary = (int(status.primary_control_sysid), int(status.primary_control_compid))
            if self._primary != me:
                time.sleep(min(STATUS_ASK_AGAIN_S, max(0.0, deadline - time.monotonic())))

    def release(self) -> None:
        """Stop streaming and hand primary control back (only if we still have it)."""
        was = self._in_control
        self._in_control = False
        self._stop_thread()
        if was:
            with contextlib.suppress(LinkCommandError):
                self.link.command(
                    MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                    (-3, -3, -1, -1, 0, 0, self.gimbal_device_id),
                    self.component,
                    tries=2,
                )

    def close(self) -> None:
        """Release and unsubscribe."""
        self.release()
        self._unsubscribe()

    # ---- setpoints and read-back -----------------------------------------------------------------
    def set_target(self, pan_rad: float, tilt_rad: float) -> tuple[float, float]:
        """New pan/tilt target (rad); clamped to the limits (tilt 0 without roll axis). Returns what is sent."""
        if not self._in_control:
            who = f" (taken by {self.lost_to})" if self.lost_to else ""
            raise GimbalError(f"not in control of the gimbal{who}")
        if not (math.isfinite(pan_rad) and math.isfinite(tilt_rad)):
            raise GimbalError("pan/tilt target must be finite")
        limits = self.limits or GimbalLimits()
        pan, tilt = limits.clamp(pan_rad, tilt_rad)
        with self._lock:
            self._target = (pan, tilt)
            self._q = gimbal_quaternion(pan, tilt)
        return pan, tilt

    def readback(self) -> GimbalReadback | None:
        """The latest GIMBAL_DEVICE_ATTITUDE_STATUS in paper angles (None before the first)."""
        return self._readback

    def wait_settled(
        self, pan_rad: float, tilt_rad: float, tol_rad: float = 0.01, timeout_s: float = 5.0
    ) -> GimbalReadback | None:
        """Block until the read-back pan/tilt is within ``tol_rad`` of the given values and the image is
        not turned against the heading (paper yaw = heading, yaw-follow); None on timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            rb = self._readback
            if (
                rb is not None
                and abs(rb.pan_rad - pan_rad) <= tol_rad
                and abs(rb.tilt_rad - tilt_rad) <= tol_rad
                and abs(math.remainder(rb.yaw_rad - rb.heading_rad, 2 * math.pi)) <= tol_rad
            ):
                return rb
            time.sleep(0.05)
        return None

    def send_once(self) -> None:
        """Send the current target now (the streaming thread calls this)."""
        with self._lock:
            q = self._q
        if q is None or not self._in_control:
            return
        nan = math.nan
        self.link.send(
            "gimbal_manager_set_attitude_send",
            self.link.target_system,
            self.component,
            YAW_FOLLOW_FLAGS,
            self.gimbal_device_id,
            list(q),
            nan,
            nan,
            nan,
        )
        self.setpoints_sent += 1

    # ---- internals -------------------------------------------------------------------------------
    def _start(self) -> None:
        if self.period_s is None or (self._thread is not None and self._thread.is_alive()):
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="gimbal-setpoints", daemon=True)
        self._thread.start()

    def _stop_thread(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None

    def _run(self) -> None:
        assert self.period_s is not None
        while not self._stop.wait(self.period_s):
            try:
                self.send_once()
            except (OSError, GimbalError, LinkError) as exc:  # link closing: just stop quietly
                log.debug("gimbal setpoint send failed: %s", exc)

    def _on_message(self, msg: Any) -> None:
        if msg.get_srcComponent() != self.component:
            return
        if msg.get_type() == "GIMBAL_MANAGER_STATUS":
            self._primary = (int(msg.primary_control_sysid), int(msg.primary_control_compid))
            if self._in_control and self._primary != self._me():
                self._in_control = False
                self._stop.set()
                self.lost_to = self._primary
                log.warning("gimbal taken over by %s: stopped commanding it", self._primary)
                for cb in list(self.on_control_lost):
                    try:
                        cb(self._primary)
                    except Exception:
                        log.exception("on_control_lost callback failed")
            return
        heading = self.link.state().heading_rad
        q = tuple(float(v) for v in msg.q)
        if heading is None or not all(math.isfinite(v) for v in q):
            return
        qq: Quat = (q[0], q[1], q[2], q[3])
        yaw, pan, tilt = paper_angles(heading, qq, yaw_in_earth_frame(int(msg.flags)))
        self._readback = GimbalReadback(yaw, pan, tilt, qq, heading, time.monotonic())
