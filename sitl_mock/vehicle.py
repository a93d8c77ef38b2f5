"""One simulated multicopter: its parts, its mode logic, and the step that advances them.

The parts, each in its own module:
- ``airframe``: the true state and its motion;
- ``navigation``: guidance in each behaviour (take-off, land, return, setpoints, hold);
- ``autopilots``: one class per stack (PX4, ArduPilot) with its modes, failsafes, limits and semantics;
- ``mavlink_io`` (with ``streams``, ``messages``, ``commands``): what goes over the links;
- ``gimbal_model`` and ``camera_model``: the payload.

All behaviour runs on the simulation clock (sim seconds, scaled by ``--speed``). The vehicle never blocks:
it is stepped by the simulator's tick and fed decoded MAVLink messages by its links.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from . import messages as msgs
from . import modes as M
from .airframe import STILL, Airframe
from .altitude import altitude_for
from .autopilots import make_autopilot
from .camera_model import CameraModel
from .config import SimConfig, VehicleConfig
from .faults import Faults
from .firmware import Firmware
from .geometry import LocalTangentPlane, quat_from_euler_zyx, quat_rotate
from .gimbal_model import GimbalModel
from .link import Link
from .mavlink_io import MavlinkIO
from .messages import COMP_CAMERA
from .navigation import Navigator
from .params import ParamStore


class Vehicle:
    """A PX4- or ArduPilot-flavoured multicopter with a gimbal manager (comp 1) and a camera (comp 100)."""

    def __init__(self, cfg: VehicleConfig, sim: SimConfig, now: Callable[[], float],
                 origin: LocalTangentPlane) -> None:
        self.cfg = cfg
        self.sim = sim
        self.now = now
        self.sysid = cfg.sysid
        self.firmware = Firmware.of(cfg.autopilot, cfg.firmware_version)  # the release: version, signing
        self.params = ParamStore(cfg.autopilot, self.sysid, cfg.params)
        self.rng = random.Random(cfg.seed if cfg.seed is not None else 1000 + cfg.instance)
        self.faults = Faults(loss_pct=cfg.loss_pct, latency_ms=cfg.latency_ms, jitter_ms=cfg.jitter_ms)
        self.af = Airframe(math.radians(cfg.spawn_yaw_deg), cfg.battery_capacity_s, cfg.wind_ne_m_s)
        self.autopilot = make_autopilot(cfg.autopilot, self)
        self.nav = Navigator(self.af, self.autopilot)
        self.gimbal = GimbalModel(cfg.gimbal_config(), roll_forced_zero=self.autopilot.gimbal_roll_forced_zero)
        self.camera = CameraModel(cfg.camera)
        self.origin = origin
        lat, lon, _ = origin.enu_to_geodetic(cfg.spawn_e_m, cfg.spawn_n_m, 0.0)
        seed = cfg.seed if cfg.seed is not None else 1000 + cfg.instance
        self.alt = altitude_for(cfg.home_alt_m, cfg.ground_m, cfg.amsl_bias_m, seed)  # ground, home, GPS bias
        self.home = LocalTangentPlane(lat, lon, self.alt.launch_amsl_m)
        self.mode = self.autopilot.initial_mode
        self.mode_since = 0.0  # sim time of the last mode change
        self.failsafe_reason = ""
        self.last_setpoint_t = -1e9  # sim time of the last external setpoint the stack accepted
        self.setpoint_times: deque[float] = deque(maxlen=64)
        self.guided_stop_t: float | None = None  # sim time GUID_TIMEOUT last stopped the vehicle
        self._landed_since: float | None = None
        self._gps_lost_since: float | None = None
        self.rc_present = cfg.rc_present  # a transmitter is on and its receiver bound
        self.rc_throttle = cfg.rc_throttle  # its throttle stick, 0 (down) .. 1 (up)
        self.events: deque[str] = deque(maxlen=50)
        self._geo_cache_t = -1.0
        self._geo: tuple[float, float, float] = (lat, lon, self.alt.launch_amsl_m)
        self.io = MavlinkIO(self, sim.signing_key)

    # ---- plumbing -----------------------------------------------------------------------------
    def attach(self, link: Link) -> None:
        self.io.attach(link)

    def handle(self, msg: Any, link: Link) -> None:
        self.io.handle(msg, link)

    @property
    def links(self) -> list[Link]:
        return self.io.links

    @property
    def sent(self) -> dict[int, int]:
        return self.io.sent

    def event(self, text: str, severity: int = 6) -> None:
        """Log ``text`` in the truth's event list and send it as STATUSTEXT."""
        self.events.append(f"{self.now():.2f} {text}")
        self.io.statustext(text, severity)

    @property
    def behaviour(self) -> str:
        return self.autopilot.behaviour(self.mode)

    @property
    def gps_ok(self) -> bool:
        return not self.faults.gps_loss

    def geodetic(self) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) of the true position (cached per tick)."""
        t = self.now()
        if t != self._geo_cache_t:
            af = self.af
            self._geo = self.home.enu_to_geodetic(af.e, af.n, -af.d)
            self._geo_cache_t = t
        return self._geo

    def noise(self) -> float:
        """One sample of the reported-position noise (m)."""
        s = self.cfg.position_noise_m
        return self.rng.gauss(0.0, s) if s > 0.0 else 0.0

    def set_param(self, name: str, value: float) -> None:
        """Set a parameter out of band (control interface) and announce it as a PARAM_SET would."""
        self.params.set(name, value)
        self.io.send_param(name, None)

    def setpoint_received(self) -> float:
        """The stack counted an external setpoint now; returns the time."""
        t = self.now()
        self.last_setpoint_t = t
        self.setpoint_times.append(t)
        return t

    # ---- the step -----------------------------------------------------------------------------
    def step(self, t: float, dt: float) -> None:
        """Advance physics and logic by dt sim seconds, then send the telemetry that is due."""
        if dt > 0.0:
            self._logic(t)
            self._fly(dt)
            self.gimbal.stuck = self.faults.gimbal_stuck
            self.gimbal.step(dt, self.af.yaw)
            self.camera.step(dt)
            if self.camera.settled_pending:
                self.camera.settled_pending = False
                self.io.emit(msgs.camera_settings(self), COMP_CAMERA)
        self.io.telemetry(t)

    def _fly(self, dt: float) -> None:
        limits = self.autopilot.limits()
        guidance = self.nav.guidance(self.behaviour, limits) if self.af.armed else STILL
        if self.nav.takeoff_reached:
            self.nav.takeoff_reached = False
            after = self.autopilot.mode_after_takeoff
            if after is not None:
                held = self.nav.hold
                self.command_mode(after)
                self.nav.hold = held
        climb = self.autopilot.pilot_climb_m_s() if self.behaviour == M.HOLD else None
        if climb is not None and self.af.armed:
            # the pilot's throttle stick flies the height; the hold point follows it
            guidance = replace(guidance, vd_m_s=-climb)
            if self.nav.hold is not None:
                self.nav.hold = (self.nav.hold[0], self.nav.hold[1], self.af.d)
        if self.af.step(dt, guidance, limits):
            self.event("Landed")

    # ---- modes --------------------------------------------------------------------------------
    def set_mode(self, mode: str, reason: str = "") -> None:
        if mode == self.mode:
            return
        self.mode = mode
        self.mode_since = self.now()
        b = self.behaviour
        self.nav.reset(b)
        if b == M.OFFBOARD:
            # PX4 publishes a trajectory setpoint only once in OFFBOARD: the next one received counts.
            self.nav.setpoint = None
        if reason:
            self.event(f"{mode}: {reason}", 4)

    def request_mode(self, name: str, pilot: bool = False) -> int:
        """A mode change as the stack would judge it; ``pilot`` is the RC/ground-station takeover."""
        ap = self.autopilot
        b = ap.behaviour(name)
        if not ap.may_enter(name):
            return ap.refused
        if ap.needs_position(name) and not self.gps_ok:
            return ap.refused
        if b == M.TAKEOFF and (not self.af.armed or not self.af.landed):
            return ap.refused
        if b == M.TAKEOFF:
            self.nav.takeoff_alt_m = self.params["MIS_TAKEOFF_ALT"]
        self.command_mode(name, "pilot" if pilot else "")
        return mavlink2.MAV_RESULT_ACCEPTED

    def command_mode(self, mode: str, reason: str = "") -> None:
        """A mode selected by a pilot, a ground station or the companion (not by a failsafe)."""
        self.set_mode(mode, reason)
        self.autopilot.on_mode_commanded(mode)

    def arm(self) -> None:
        self.alt.set_home_here(self.af.height_m)  # both stacks put home where the vehicle arms
        self.af.armed = True
        self.af.took_off = False
        self._landed_since = None
        self.event("Armed")

    def disarm(self, reason: str) -> None:
        if self.af.armed:
            self.af.armed = False
            self.event(f"Disarmed: {reason}", 5)

    def set_home(self, p: tuple[float, ...]) -> int:
        """MAV_CMD_DO_SET_HOME (``altitude.py``); ArduPilot sends HOME_POSITION on every change
        (AP_AHRS::set_home), PX4 at the stream's rate."""
        if not self.alt.do_set_home(p, self.af.height_m):
            return mavlink2.MAV_RESULT_DENIED
        if self.autopilot.name == "ardupilot":
            self.io.emit(msgs.home_position(self))
        return mavlink2.MAV_RESULT_ACCEPTED

    # ---- what every stack does ----------------------------------------------------------------
    def _logic(self, t: float) -> None:
        af = self.af
        if not self.faults.gps_loss:
            self._gps_lost_since = None
        elif self._gps_lost_since is None:
            self._gps_lost_since = t
        self.autopilot.check_failsafes(t, af.armed and not af.landed)
        self._auto_disarm(t)

    def position_lost_for_s(self, t: float) -> float:
        """How long the vehicle has had no position estimate (0: it has one)."""
        return 0.0 if self._gps_lost_since is None else t - self._gps_lost_since

    def _auto_disarm(self, t: float) -> None:
        af = self.af
        if not (af.armed and af.landed):
            self._landed_since = None
            return
        if self._landed_since is None:
            self._landed_since = t
        delay = self.autopilot.auto_disarm_delay_s(self.behaviour, af.took_off)
        climbing = self.behaviour == M.TAKEOFF or (self.behaviour == M.OFFBOARD and self.nav.wants_climb())
        if delay > 0 and t - self._landed_since > delay and not climbing:
            self.disarm("auto disarm")

    # ---- the camera's view --------------------------------------------------------------------
    def camera_q_earth(self) -> tuple[float, float, float, float]:
        return self.gimbal.q_earth(self.af.yaw)

    def image_centre(self) -> tuple[float, float, float] | None:
        """Ground point (flat ground at the swarm origin's level) on the optical axis: (lat, lon, alt) or None."""
        d = quat_rotate(self.camera_q_earth(), (1.0, 0.0, 0.0))
        height = self.alt.above_origin_m(self.af.height_m)
        if d[2] <= 1e-6 or height <= 0.0:
            return None
        t = height / d[2]
        return self.home.enu_to_geodetic(self.af.e + t * d[1], self.af.n + t * d[0], -self.alt.ground_m)

    # ---- ground truth -------------------------------------------------------------------------
    def truth(self) -> dict[str, Any]:
        """The true state, for tests and tools (not MAVLink)."""
        lat, lon, alt = self.geodetic()
        af = self.af
        r, p, y = af.attitude()
        centre = self.image_centre()
        cfg = self.cfg
        g = self.gimbal
        last_sp = self.last_setpoint_t if self.last_setpoint_t > 0 else None
        return {
            "instance": cfg.instance, "sysid": self.sysid, "autopilot": cfg.autopilot, "t": self.now(),
            "lat": lat, "lon": lon, "alt_amsl": alt, "relative_alt": self.alt.relative_alt_m(af.height_m),
            "x": cfg.spawn_e_m + af.e, "y": cfg.spawn_n_m + af.n, "z": self.alt.above_origin_m(af.height_m),
            "ground_m": self.alt.ground_m, "amsl_bias_m": self.alt.bias_m, "home_amsl": self.alt.home_amsl_m,
            "local_ned": [af.n, af.e, af.d],
            "vx": af.ve, "vy": af.vn, "vz": -af.vd, "velocity_ned": [af.vn, af.ve, af.vd],
            "heading_deg": math.degrees(af.yaw) % 360.0, "yaw_rad": af.yaw, "yaw_rate_rad_s": af.yaw_rate,
            "roll_rad": r, "pitch_rad": p, "attitude_q": list(quat_from_euler_zyx(r, p, y)),
            "mode": self.mode, "custom_mode": self.autopilot.custom_mode(self.mode),
            "behaviour": self.behaviour, "armed": af.armed, "landed": af.landed,
            "landed_state": msgs.landed_state(self), "battery": af.battery,
            "gimbal_q_vehicle": list(g.q_vehicle()), "gimbal_q_earth": list(self.camera_q_earth()),
            "gimbal_joints_deg": {"yaw": math.degrees(g.yaw), "roll": math.degrees(g.roll),
                                  "pitch": math.degrees(g.pitch)},
            "gimbal_primary": list(g.primary), "gimbal_secondary": list(g.secondary),
            "gimbal_ignored_setpoints": g.ignored_setpoints,
            "focal_mm": self.camera.focal_mm, "zoom_pct": self.camera.zoom_pct,
            "hfov_deg": math.degrees(self.camera.hfov_rad()), "vfov_deg": math.degrees(self.camera.vfov_rad()),
            "image_centre": list(centre) if centre else None,
            "setpoint_age_s": self.now() - self.last_setpoint_t if last_sp is not None else None,
            "last_setpoint_t": last_sp,
            "mode_since": self.mode_since, "guided_timeout_stop_t": self.guided_stop_t,
            "failsafe": self.failsafe_reason, "in_failsafe": self.autopilot.in_failsafe,
            "system_status": self.autopilot.system_status(),
            "rc_present": self.rc_present, "rc_throttle": self.rc_throttle,
            "faults": self.faults.as_dict(self.now()),
            "links": [lk.stats() for lk in self.links],
            "params": dict(self.params.values),
        }
