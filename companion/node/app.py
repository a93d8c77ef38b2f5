"""The companion application: one asyncio process per drone.

``CompanionApp(config).run(stop)`` connects the vehicle link (its own receiver, heartbeat and setpoint
threads), the gimbal manager and camera clients, and the mesh node (Zenoh callbacks hand events into the
loop with ``AsyncioSink``), then runs, in one TaskGroup:

* the **control loop** (``FixedRateLoop`` at ``control.rate_hz``): settle MAVLink and drain the neighbours' states
  -> read-back -> mesh state out -> controller -> velocity and gimbal setpoints sent at once (the link's
  streamer thread is the backstop: it sends the last command whenever a tick is late, and zero once that
  command has expired) and the zoom target -> flight record. One tick, one set of setpoints: no thread
  wakes between ticks while the loop keeps time;
* the **action worker**: operator commands (start, hold, land, rtl) run one at a time in threads, so a
  30-second take-off never blocks the loop;
* the **zoom worker**: acknowledged zoom commands off the loop;
* **housekeeping** (1 Hz): status to the operator, mesh-silence watch.

Shutdown (``stop`` set by SIGINT/SIGTERM): if in control or taking off (a take-off is not waited for), the
vehicle is put in its hold mode; the gimbal is released; the mesh session and the link are closed.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Awaitable
from dataclasses import replace
from typing import Any, TypeVar

from companion.coverage.camera import CameraSpec
from companion.coverage.view_angle import AngleReference
from companion.node.clock import Clock, ScaledClock
from companion.node.config import CompanionConfig
from companion.node.cpu_load import CpuLoadMeter
from companion.node.governor import RateChange, RateGovernor
from companion.node.loop import FixedRateLoop
from companion.node.states import CONTROLLING, IN_CONTROL, FlightState, accept, stagger_altitude_m, status_mode
from companion.node.tick import ControlCore, MapRefused, ReadBack, mesh_to_controller_neighbour, parse_operator_map
from companion.record.format import RecordWriter
from companion.vehicle.errors import FailsafeConfigError, UnsignedAutopilotError
from companion.vehicle.state import ControlLost

log = logging.getLogger("companion")
T = TypeVar("T")

#: the autopilot parameters after which it stops flying a dead companion's last setpoint (s)
SETPOINT_LOSS_PARAMS = ("COM_OF_LOSS_T", "GUID_TIMEOUT")
#: the share of the setpoint-loss timeout of silence from the autopilot after which setpoints stop (PX4)
SILENCE_SHARE = 0.5
#: the process's exit status when the start-up check refused the vehicle's failsafe configuration (the
#: systemd unit does not restart on it: restarting does not change the parameters)
EXIT_REFUSED = 3
#: ... when it holds a MAVLink signing key and the autopilot sends unsigned (PX4 before v1.17 cannot sign; an
#: ArduPilot with no key set up): nor does restarting fix that
EXIT_SIGNING_REFUSED = 4
#: a take-off must climb at least this far above the drone's own home (m)
MIN_TAKEOFF_ABOVE_HOME_M = 2.0
#: why ``start`` is refused before the drone has a home altitude (its z is unknown until then)
NO_HOME = ("no home altitude: waiting for the autopilot's HOME_POSITION (or set vehicle.home_amsl_m); "
           "z is unknown until then")


class CompanionApp:
    """One drone's companion. See the module docstring."""

    def __init__(self, config: CompanionConfig, clock: Clock | None = None) -> None:
        self.config = config
        self.clock = clock or ScaledClock(config.time_scale)
        self.state = FlightState.CONNECTING
        self.paused_reason: str | None = "starting"
        self.link: Any = None
        self.gimbal: Any = None
        self.camera_client: Any = None
        self.node: Any = None
        self.core: ControlCore | None = None
        self.record: RecordWriter | None = None
        rate = config.gains.rate_hz
        governor = (RateGovernor(rate, config.min_rate_hz)
                    if config.adaptive_rate and not config.tick_on_telemetry else None)
        # the loop's thread (this one: the event loop runs here) measures its own wait for a CPU
        self._cpu_load = CpuLoadMeter(scale=config.time_scale) if governor is not None else None
        self.loop_runner = FixedRateLoop(self.clock, rate, governor=governor, on_rate_change=self._on_rate_change,
                                         setpoint_gap=self._recent_setpoint_gap_s, cpu_load=self._cpu_load)
        self._actions: asyncio.Queue[tuple[str, Any]] = asyncio.Queue()
        self._busy = False
        self._zoom_target: float | None = None
        self._zoom_event = asyncio.Event()
        self._t0 = self.clock.now()
        self._last = None
        self._stagger: tuple[float, str] | None = None
        self._mesh_ok_since: float | None = None
        self._mesh_silent = False
        self._cost_share = 0.0
        self._grad_norm = 0.0
        self._aloop: asyncio.AbstractEventLoop | None = None
        self._position_age_s = 0.0  # (vehicle) s: how old the position of the last read-back was
        self._position_rx_s: float | None = None  # time.monotonic() its datagram arrived (None: unstamped)
        self._lossy: list[Any] = []
        self._telemetry = asyncio.Event()  # new position telemetry: the control loop ticks on it

    # ------------------------------------------------------------------ helpers
    def t(self) -> float:
        """Simulated seconds since start."""
        return self.clock.now() - self._t0

    def _set_state(self, new: FlightState, detail: str = "") -> None:
        if new is self.state:
            return
        log.info("state %s -> %s", self.state.value, new.value, extra={"event": "state", "from": self.state.value,
                                                                         "to": new.value, "detail": detail})
        self.state = new
        if self.record is not None:
            self.record.write("event", t=self.t(), event="state", detail=f"{new.value} {detail}".strip())

    def _event(self, name: str, detail: str) -> None:
        log.info("%s: %s", name, detail, extra={"event": name})
        if self.record is not None:
            self.record.write("event", t=self.t(), event=name, detail=detail)

    def _refuse(self, exc: FailsafeConfigError) -> None:
        """The start-up check refused the vehicle's failsafe configuration: say why, in the log and in the
        flight record (an ``event`` named ``refused`` with every refused parameter), before exiting."""
        log.error("refused to fly: %s", exc, extra={"event": "refused"})
        if self.record is not None:
            self.record.write("event", t=self.t(), event="refused", detail=exc.reason, autopilot=exc.autopilot,
                              refused=[{"param": f.param, "value": f.value, "text": f.text} for f in exc.refused])

    def _refuse_unsigned(self, exc: UnsignedAutopilotError) -> None:
        """The link holds a signing key and the autopilot sends unsigned MAVLink: one log line naming the stack
        and the release, and a ``refused`` event in the flight record, before exiting."""
        log.error("refused to fly: %s", exc, extra={"event": "refused"})
        if self.record is not None:
            self.record.write("event", t=self.t(), event="refused", detail=str(exc), autopilot=exc.autopilot,
                              version=exc.version, system=exc.system)

    # ------------------------------------------------------------------ set-up
    def _open_vehicle(self) -> None:
        from companion.vehicle import GeodeticOrigin, LinkConfig, VehicleLink
        from gimbal.camera import CameraClient
        from gimbal.manager import GimbalManagerClient

        c, v, k = self.config, self.config.vehicle, self.config.time_scale
        link_cfg = LinkConfig(
            connection=v.connection, origin=GeodeticOrigin(*c.origin), target_system=v.target_system,
            setpoint_rate_hz=v.setpoint_rate_hz * k, time_scale=k, signing_key_path=v.signing_key,
            heartbeat_timeout_s=max(1.0, 3.0 / k), home_amsl_m=v.home_amsl_m, shared_instance=v.shared_instance,
        )
        self.link = VehicleLink(link_cfg).open(timeout_s=v.connect_timeout_s)
        self.link.on_home_changed.append(lambda change: self._from_thread(self._on_home_changed, change))
        self.link.set_tick_period(1.0 / (c.gains.rate_hz * k))  # the receiver reads just before each tick
        setpoint_loss_s: float | None = None
        if v.check_failsafe:
            report = self.link.check_failsafe(override=v.failsafe_override)
            setpoint_loss_s = max((float(f.value) for f in report.findings
                                   if f.param in SETPOINT_LOSS_PARAMS and f.value is not None), default=None)
        # no gimbal thread: its setpoint rides on the velocity setpoint (sent by the tick, or the backstop)
        self.gimbal = GimbalManagerClient(self.link, component=v.gimbal_component, rate_hz=None)
        self.link.streamer.add_extra(self.gimbal.send_once)
        drivable = {"x", "y", "z", "yaw"}
        limits = c.limits
        try:
            glim = self.gimbal.discover()
            drivable |= set(self.gimbal.drivable_variables) - {"focal"}
            lo, hi = glim.pan_range_rad
            tlo, thi = glim.tilt_range_rad
            limits = replace(limits, pan_rad=(max(lo, limits.pan_rad[0]), min(hi, limits.pan_rad[1])),
                             tilt_rad=(max(tlo, limits.tilt_rad[0]), min(thi, limits.tilt_rad[1])))
        except Exception as exc:  # no gimbal manager: fly with a fixed camera
            log.warning("no gimbal: %s", exc)
            self.gimbal = None
        spec = c.camera
        self.camera_client = CameraClient(self.link, component=v.camera_component, focal_range_mm=c.focal_range_mm)
        try:
            found = self.camera_client.discover()
            spec = spec or found
            if self.camera_client.can_zoom:
                drivable.add("focal")
            # the focal read-back at the tick rate only when the controller drives the zoom
            zoom_hz = c.gains.rate_hz if "focal" in drivable and "focal" in c.free else 1.0
            with contextlib.suppress(Exception):
                self.link.set_message_interval("CAMERA_SETTINGS", zoom_hz, v.camera_component)
        except Exception as exc:
            log.warning("no camera information: %s", exc)
            self.camera_client.close()
            self.camera_client = None
        if self.gimbal is not None:
            self.gimbal.on_control_lost.append(lambda who: self._from_thread(self._event, "gimbal_lost", str(who)))
        self.link.on_control_lost.append(lambda mode: self._from_thread(self._on_takeover, mode))
        if setpoint_loss_s is not None and self.link.autopilot.fallback_ends_with_setpoints:
            # PX4 leaves OFFBOARD COM_OF_LOSS_T after our last setpoint reached it and returns to it when one
            # does again: stop streaming well before, measured by what we hear from it (docs/safety.md)
            self.link.stop_streaming_after_silence(SILENCE_SHARE * setpoint_loss_s / k)
        if setpoint_loss_s is not None and setpoint_loss_s > c.gains.response_time_s:
            # if this process dies, the vehicle flies our last command that long: the avoidance barrier, the
            # geofence and the altitude margin must allow for it, not only for the vehicle's lag
            log.info("response time %.1f s: the autopilot's setpoint-loss timeout", setpoint_loss_s,
                     extra={"event": "response_time"})
            c = replace(c, gains=replace(c.gains, response_time_s=setpoint_loss_s))
        self.core = ControlCore(c, spec or CameraSpec(), frozenset(drivable), limits)
        log.info("vehicle ready: %s, drivable %s", self.link.autopilot.name, sorted(drivable),
                 extra={"event": "vehicle"})
        st = self.link.state()
        if st.home_known:
            log.info("home %.2f m AMSL (%s), %.2f m above the origin's ground", st.home_amsl_m, st.home_source,
                     (st.home_amsl_m or 0.0) - c.origin[2], extra={"event": "home"})
        else:
            log.warning("%s", NO_HOME, extra={"event": "no_home"})

    def _open_mesh(self) -> None:
        from mesh import AsyncioSink, DroneMeshNode, MeshConfig

        assert self._aloop is not None
        cfg = MeshConfig.from_dict(self.config.mesh)
        av = self.config.avoidance
        self.node = DroneMeshNode(cfg, self.config.drone_id, origin=self.config.origin,
                                  sink=AsyncioSink(self._aloop, self._on_mesh_event), poll_states=True,
                                  far_clearance_m=av.R_m if av is not None else 0.0,
                                  drain_slowdown=gov.max_divisor if (gov := self.loop_runner.governor) else 1)
        self.node.start()
        c = self.config
        if c.mesh_loss_pct > 0 or c.mesh_latency_ms > 0:  # test-only fault injection ([sim], docs/config.md)
            from companion.node.mesh_faults import LossyPublisher

            latency_s = c.mesh_latency_ms / 1000.0 / c.time_scale
            self.node._pub_state = LossyPublisher(self.node._pub_state, c.mesh_loss_pct, latency_s)
            self.node._pub_status = LossyPublisher(self.node._pub_status, c.mesh_loss_pct, latency_s)
            self._lossy = [self.node._pub_state, self.node._pub_status]
            log.warning("mesh faults injected: %.0f %% loss, %.0f ms latency", c.mesh_loss_pct, c.mesh_latency_ms,
                        extra={"event": "mesh_faults"})

    def _from_thread(self, fn: Any, *args: Any) -> None:
        if self._aloop is not None:
            with contextlib.suppress(RuntimeError):
                self._aloop.call_soon_threadsafe(fn, *args)

    # ------------------------------------------------------------------ run
    async def run(self, stop: asyncio.Event) -> int:
        """Run until ``stop``; returns the process exit code."""
        self._aloop = asyncio.get_running_loop()
        c = self.config
        if c.record_path:
            self.record = RecordWriter(c.record_path)
        try:
            try:
                await asyncio.to_thread(self._open_vehicle)
            except FailsafeConfigError as exc:
                self._refuse(exc)
                return EXIT_REFUSED
            except UnsignedAutopilotError as exc:
                self._refuse_unsigned(exc)
                return EXIT_SIGNING_REFUSED
            await asyncio.to_thread(self._open_mesh)
            assert self.core is not None
            if self.record is not None:
                sp = self.core.camera
                self.record.header(
                    drone_id=c.drone_id, swarm=c.swarm, origin=list(c.origin), free=sorted(self.core.free),
                    camera={"sensor_length_mm": sp.sensor_length_mm, "sensor_width_mm": sp.sensor_width_mm,
                            "pixels_length": sp.pixels_length, "pixels_width": sp.pixels_width},
                    limits={"altitude_m": list(c.limits.altitude_m), "focal_mm": list(c.limits.focal_mm),
                            "max_speed_m_s": c.limits.max_speed_m_s},
                    geofence=[list(p) for p in c.geofence.exterior.coords[:-1]],
                    avoidance=None if c.avoidance is None else {"r": c.avoidance.r_m, "R": c.avoidance.R_m,
                                                                 "distance": c.avoidance.distance},
                    rate_hz=c.gains.rate_hz, time_scale=c.time_scale,
                )
            self._set_state(FlightState.READY)
            self._mesh_ok_since = self.clock.now()
            trigger = self._telemetry if c.tick_on_telemetry else None
            phase = self._position_arrival if c.lock_to_telemetry and self.link.receive_stamps else None
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self.loop_runner.run(self._tick, stop, trigger=trigger, arm=self._watch_telemetry,
                                                    phase=phase))
                tg.create_task(self._action_worker(stop))
                tg.create_task(self._zoom_worker(stop))
                tg.create_task(self._housekeeping(stop))
            return 0
        finally:
            if self.link is not None:
                self.link.watch_positions(None)
            if self._cpu_load is not None:
                self._cpu_load.close()
            await asyncio.to_thread(self._shutdown)

    def _position_arrival(self) -> float | None:
        """Clock time at which the position the last tick read reached the socket (the loop's phase lock)."""
        rx = self._position_rx_s
        if rx is None:
            return None
        return self.clock.now() - (time.monotonic() - rx) * self.config.time_scale

    def _watch_telemetry(self, on: bool) -> None:
        """While the loop waits for its next tick: the receiver reads as frames come and a new position
        triggers the tick (between ticks datagrams wait in the socket: no wake-up for each)."""
        self.link.watch_positions(self._on_position if on else None)

    def _on_position(self) -> None:
        """On the receiver thread: a new position arrived while the loop waits for one."""
        self._from_thread(self._telemetry.set)

    def _shutdown(self) -> None:
        """Leave the vehicle holding, release the gimbal, close everything (each step on its own)."""
        was = self.state
        self.state = FlightState.STOPPED
        if self.link is not None and (self.link.in_control or was is FlightState.TAKING_OFF):
            try:
                self.link.hold()
                log.info("shutdown: vehicle left holding", extra={"event": "shutdown"})
            except Exception as exc:
                log.error("shutdown: hold failed: %s", exc)
        for closer in (self.gimbal, self.camera_client):
            if closer is not None:
                with contextlib.suppress(Exception):
                    closer.close()
        for lossy in self._lossy:
            lossy.close()
        if self.node is not None:
            with contextlib.suppress(Exception):
                self.node.close()
        if self.link is not None:
            with contextlib.suppress(Exception):
                self.link.close()
        if self.record is not None:
            self.record.write("event", t=self.t(), event="stopped", detail=was.value)
            self.record.close()

    # ------------------------------------------------------------------ the control tick
    def _readback(self) -> tuple[ReadBack | None, str | None]:
        st = self.link.state()
        if st.x_m is None or st.position_time_s is None:
            return None, "no position"
        # from its arrival at the socket where the kernel stamped it, else from its decoding
        self._position_rx_s = st.position_rx_s
        age = (time.monotonic() - (st.position_rx_s or st.position_time_s)) * self.config.time_scale
        self._position_age_s = max(age, 0.0)
        heading = st.heading_rad if st.heading_rad is not None else 0.0
        yaw, pan, tilt = heading, 0.0, 0.0
        if self.gimbal is not None:
            rb = self.gimbal.readback()
            if rb is not None:
                yaw, pan, tilt = rb.yaw_rad, rb.pan_rad, rb.tilt_rad
        focal = None
        if self.camera_client is not None:
            focal = self.camera_client.focal_mm
        if focal is None:
            focal = 8.0 if self.core is None else float(min(max(8.0, self.core.limits.focal_mm[0]),
                                                            self.core.limits.focal_mm[1]))
        values = (st.x_m, st.y_m, st.z_m, st.vx_m_s or 0.0, st.vy_m_s or 0.0, st.vz_m_s or 0.0, yaw, pan, tilt, focal)
        if any(v is None for v in values):
            return None, "no position"
        rb_ = ReadBack(*[float(v) for v in values])
        bad = rb_.implausible()
        if bad is not None:  # NaN or absurd: never act on it (nor publish it)
            return None, bad
        if not self.link.health().connected:
            return rb_, "autopilot link lost"
        if age > self.config.vehicle.stale_telemetry_s:
            return rb_, "telemetry stale"
        return rb_, None

    def _tick(self, now: float, dt: float) -> None:
        core, node, link = self.core, self.node, self.link
        assert core is not None
        link.report_healthy()
        link.settle()  # everything queued is handled: the tick sees the newest telemetry
        link.streamer.lossy = redundant_setpoints(link.lossy, self.loop_runner.recent_max_interval_s,
                                                  self.loop_runner.period_s)
        node.drain_states()  # and the neighbours' newest states, held in Zenoh since the last tick
        rb, problem = self._readback()
        if rb is None:
            self._hold_in_place(problem or "no read-back")
            return
        state = rb.camera_state()
        fp = core.footprint(state)
        if problem is None:  # only fresh positions: a silent drone's neighbours grow its uncertainty instead
            with contextlib.suppress(Exception):  # an unpublishable state must not stop the loop
                node.publish_state(x=rb.x_m, y=rb.y_m, z=rb.z_m, yaw=rb.yaw_rad, pan=rb.pan_rad,
                                   tilt=rb.tilt_rad, focal_mm=rb.focal_mm, vx=rb.vx_m_s, vy=rb.vy_m_s,
                                   vz=rb.vz_m_s, speed_limit_m_s=core.limits.max_speed_m_s, footprint=fp,
                                   camera=_mesh_camera(core.camera))
        if self.state is FlightState.STAGGERING:
            if problem is not None:  # no fresh altitude: stop the vertical move until it is back
                link.set_velocity(0.0, 0.0, 0.0, 0.0, validity_s=0.5 / self.config.time_scale, send_now=True)
                return
            self._stagger_tick(rb)
            return
        if self.state is not FlightState.COVERING:
            return
        if problem is None and not link.in_control:
            problem = self.paused_reason or "not in control"
        if problem is None and self._mesh_silent:
            problem = "mesh silent"
        if problem is None and not core.ready:
            problem = "no operator map"
        if problem is not None:
            self._hold_in_place(problem)
            return
        if self.paused_reason is not None:
            self._event("resumed", f"inputs back after: {self.paused_reason}")
            self.paused_reason = None
            core.reset_targets(rb)
        hlc = node.now()
        cov = node.neighbours.coverage_neighbours(fp, hlc)
        ids = {n.drone_id for n in cov}
        nbrs = [mesh_to_controller_neighbour(n, True) for n in cov]
        av = self.config.avoidance
        if av is not None:
            for n in node.neighbours.avoidance_neighbours((rb.x_m, rb.y_m, rb.z_m), av.R_m, hlc, av.distance):
                if n.drone_id not in ids:
                    nbrs.append(mesh_to_controller_neighbour(n, False))
        # the command stands until the next tick, a period away (longer once the governor has slowed the
        # loop), which on a loaded machine may come as late as the recent worst, and it acts on a position
        # already this old: the barrier and the fence plan over both
        loop = self.loop_runner
        horizon = max(dt, loop.period_s, loop.recent_max_interval_s) + self._position_age_s
        out = core.step(rb, nbrs, dt, horizon)
        if out.newly_stuck:
            self._event("gimbal_stuck", f"{', '.join(out.newly_stuck)} not following commands: covering with "
                                        f"{', '.join(sorted(core.free))}")
        cmd = out.command
        k = self.config.time_scale
        vx, vy, vz = cmd.velocity_enu_m_s
        if self.gimbal is not None and self.gimbal.in_control:
            with contextlib.suppress(Exception):
                self.gimbal.set_target(out.pan_target_rad, out.tilt_target_rad)
        # out now, with the gimbal target: telemetry-to-setpoint latency is this tick's compute time
        link.set_velocity(vx, vy, vz, cmd.yaw_rate_rad_s, validity_s=self._command_validity_s(), send_now=True)
        rx = self._position_rx_s  # real time from the position on the socket to this setpoint on the wire
        latency_ms = None if rx is None else round(1e3 * (time.monotonic() - rx), 2)
        if "focal" in core.free and self.camera_client is not None:
            self._zoom_target = out.focal_target_mm
            self._zoom_event.set()
        d = cmd.diagnostics
        self._cost_share = float(d.cost_share)
        self._grad_norm = float(math.sqrt(float((d.gradient ** 2).sum())))
        if self.record is not None:
            self.record.write(
                "tick", t=self.t(), dt=dt, state="covering",
                own=[rb.x_m, rb.y_m, rb.z_m, rb.yaw_rad, rb.pan_rad, rb.tilt_rad, rb.focal_mm],
                vel=[rb.vx_m_s, rb.vy_m_s, rb.vz_m_s], cmd=list(cmd.rates()),
                targets=[out.pan_target_rad, out.tilt_target_rad, out.focal_target_mm],
                neighbours=[list(p) for p in out.neighbours_used], coverage=list(out.coverage_ids),
                cost_share=self._cost_share,
                grad_norm=self._grad_norm, limits=sorted(d.active_limits), position_scale=out.position_scale,
                setpoint_gap_s=link.streamer.max_gap_s * k, telemetry_to_setpoint_ms=latency_ms,
            )

    def _command_validity_s(self) -> float:
        """How long a tick's velocity command stands (wall s): 0.5 s of the vehicle's time, or 1.5 control
        periods once the governor has slowed the loop below 3 Hz (so that a tick on time never finds the
        previous command expired and the vehicle stopping in between)."""
        return max(0.5, 1.5 * self.loop_runner.period_s) / self.config.time_scale

    def _recent_setpoint_gap_s(self) -> float:
        """The setpoint stream's largest gap since the last call (vehicle s), for the governor."""
        if self.link is None:
            return 0.0
        return float(self.link.streamer.take_recent_max_gap_s()) * self.config.time_scale

    def _on_rate_change(self, change: RateChange) -> None:
        """The governor moved the tick rate: the receiver's read before each tick and the records follow."""
        log.warning("tick rate %.3g -> %.3g Hz (%s)", change.from_hz, change.to_hz, change.reason,
                    extra={"event": "tick_rate", "from_hz": change.from_hz, "to_hz": change.to_hz})
        if self.record is not None:
            self.record.write("event", t=self.t(), event="tick_rate",
                              detail=f"{change.from_hz:.3g} -> {change.to_hz:.3g} Hz ({change.reason})")
        if self.link is not None:
            self.link.set_tick_period(self.loop_runner.period_s / self.config.time_scale)

    def _hold_in_place(self, why: str) -> None:
        """Inputs lost while in control: zero velocity (the stream keeps going), say so once."""
        if self.link.in_control:
            self.link.set_velocity(0.0, 0.0, 0.0, 0.0, validity_s=0.5 / self.config.time_scale, send_now=True)
        if self.state is FlightState.COVERING and self.paused_reason != why:
            self._event("paused", why)
            self.paused_reason = why

    def _stagger_tick(self, rb: ReadBack) -> None:
        if self._stagger is None:  # reached: the handover to the autopilot is queued or running; stay put
            self.link.set_velocity(0.0, 0.0, 0.0, 0.0, validity_s=0.5 / self.config.time_scale, send_now=True)
            return
        target_m, then = self._stagger
        err = target_m - rb.z_m
        lim = self.config.limits.max_climb_m_s
        if abs(err) < 1.0:
            self.link.set_velocity(0.0, 0.0, 0.0, 0.0, validity_s=0.5 / self.config.time_scale, send_now=True)
            self._stagger = None
            self._actions.put_nowait(("handover", then))
            return
        vz = max(-lim, min(lim, 0.8 * err))
        self.link.set_velocity(0.0, 0.0, vz, 0.0, validity_s=self._command_validity_s(), send_now=True)

    # ------------------------------------------------------------------ mesh events (in the loop)
    def _on_mesh_event(self, ev: Any) -> None:
        from mesh.events import CommandReceived, ConfigChanged, ViewAngleChanged

        try:
            if isinstance(ev, ConfigChanged):
                self._on_map(ev.config)
            elif isinstance(ev, ViewAngleChanged):
                self._on_view_angle(ev.config)
            elif isinstance(ev, CommandReceived):
                self._on_command(ev.command)
        except Exception:
            log.exception("mesh event %s failed", type(ev).__name__)

    def _on_map(self, msg: Any) -> None:
        assert self.core is not None
        try:
            m = parse_operator_map(msg, self.config.geofence, self.config.origin)
        except MapRefused as exc:
            self._event("map_refused", str(exc))
            return
        self.core.set_map(m)
        self._event("map", f"density configuration {m.version} in force")
        if self.record is not None:
            self.record.write("map", t=self.t(), version=list(m.version), region=[list(p) for p in m.region_ring],
                              density=m.density_table, baseline=m.baseline_m2_per_px,
                              aoi_threshold=m.aoi_threshold, target=m.target_coverage)

    def _on_view_angle(self, msg: Any) -> None:
        assert self.core is not None
        refs = {name: AngleReference(float(getattr(msg, name)), 0.0)
                for name in ("yaw", "pan", "tilt") if getattr(msg, name) is not None}
        self.core.set_view_angles(refs, msg.gain)
        self._event("view_angle", ", ".join(f"{k}={math.degrees(v.angle_rad):.1f}°" for k, v in refs.items())
                    or "cleared")

    def _on_command(self, cmd: Any) -> None:
        ok, why = accept(self.state, cmd.action, self._busy)
        if ok and cmd.action == "start" and not self._home_known():
            ok, why = False, NO_HOME
        self.node.ack(cmd, accepted=ok, detail=why)
        self._event("command", f"{cmd.action}: {'accepted' if ok else 'refused'} ({why})")
        if ok and not (cmd.action == "start" and why.startswith("already")):
            self._actions.put_nowait((cmd.action, None))

    def _on_home_changed(self, change: Any) -> None:
        """HOME_POSITION's altitude moved (on the loop): z follows it (companion.vehicle.home). The link has
        logged it (a warning for an in-flight move beyond HOME_CHANGE_WARN_M); the flight record gets it."""
        detail = change.text(self.link.state().home_source or "?")
        if self.record is not None:
            self.record.write("event", t=self.t(), event="home_changed", detail=detail,
                              in_flight=bool(change.in_flight), delta_m=round(float(change.delta_m), 3))

    def _home_known(self) -> bool:
        return bool(self.link is not None and self.link.state().home_known)

    def _on_takeover(self, lost: ControlLost) -> None:
        """A mode change we did not command (``ControlLost``; the link has already stopped commanding): always
        the end of our control, whoever made it, however soon after an outage. Named by the system_status
        of the heartbeat that carried it; only an operator command leaves either state."""
        if self.state not in CONTROLLING:
            return
        self._stagger = None
        new = FlightState.AUTOPILOT_FAILSAFE if lost.by_failsafe else FlightState.TAKEN_OVER
        self._set_state(new, f"vehicle switched to {lost.mode} (system_status {lost.status_name})")

    # ------------------------------------------------------------------ workers
    async def _action_worker(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            item = await _next_or_stop(self._actions.get(), stop)
            if item is None:
                return
            action, arg = item
            self._busy = True
            task = asyncio.ensure_future(self._do(action, arg))
            try:
                stopper = asyncio.ensure_future(stop.wait())
                try:
                    await asyncio.wait((task, stopper), return_when=asyncio.FIRST_COMPLETED)
                finally:
                    stopper.cancel()
                if not task.done() and self.state is FlightState.TAKING_OFF:
                    # a take-off waits, in a thread, up to minutes for its altitude: a stop does not wait for
                    # it. The shutdown holds the vehicle where it is and closes the link, which ends that
                    # thread's wait. (Other actions are short and run to their end: a land is sent whole.)
                    task.cancel()
                    self._event("interrupted", f"{action}: stopped while taking off")
                    return
                await task
            except asyncio.CancelledError:  # the worker itself cancelled (its TaskGroup failed): the action too
                task.cancel()
                raise
            except Exception as exc:
                self._event("action_failed", f"{action}: {exc}")
                if self.state is FlightState.TAKING_OFF:
                    self._set_state(FlightState.READY, "take-off failed")
            finally:
                self._busy = False

    async def _do(self, action: str, arg: Any) -> None:
        link = self.link
        if action == "start":
            st = link.state()
            if st.z_m is None or st.relative_alt_m is None:
                raise RuntimeError(NO_HOME)
            if not st.in_air or st.relative_alt_m < 1.0:
                alt = self.config.flight.takeoff_altitude_m
                if alt is None:
                    raise RuntimeError("on the ground and no flight.takeoff_altitude_m configured")
                home_z = st.z_m - st.relative_alt_m  # the home's height above the origin's ground
                above_home = alt - home_z  # the autopilot climbs above its own home
                if above_home < MIN_TAKEOFF_ABOVE_HOME_M:
                    raise RuntimeError(f"flight.takeoff_altitude_m {alt:g} m is {above_home:.1f} m above this "
                                       f"drone's home ({home_z:.1f} m above the origin's ground): at least "
                                       f"{MIN_TAKEOFF_ABOVE_HOME_M:g} m needed")
                self._set_state(FlightState.TAKING_OFF, f"to {alt:g} m ({above_home:.1f} m above home)")
                await asyncio.to_thread(link.takeoff, above_home, 120.0)
            else:
                await asyncio.to_thread(link.take_control, True)
            await self._take_gimbal()
            rb, _ = self._readback()
            if rb is not None and self.core is not None:
                self.core.reset_targets(rb)
            self.paused_reason = "starting"
            self._set_state(FlightState.COVERING)
        elif action == "hold":
            self._stagger = None
            if link.in_control:
                await asyncio.to_thread(link.hold)
            self._set_state(FlightState.HOLDING)
        elif action in ("land", "rtl"):
            f = self.config.flight
            rank = f.stagger_rank if f.stagger_rank is not None else self.config.drone_id - 1
            target = stagger_altitude_m(f.stagger_base_m, f.stagger_step_m, rank)
            if action == "rtl":  # the autopilot climbs to its RTL altitude if lower: stagger above it
                name, to_m = getattr(link.autopilot, "rtl_altitude_param", ("", 1.0))
                rtl_alt = (await asyncio.to_thread(link.read_params, [name])).get(name) if name else None
                st = link.state()
                if rtl_alt is not None and st.z_m is not None and st.relative_alt_m is not None:
                    home_z = st.z_m - st.relative_alt_m  # RTL altitudes count from the drone's own home
                    target = max(target, home_z + rtl_alt * to_m + f.stagger_step_m * rank)
            lo, hi = self.config.limits.altitude_m
            if not lo <= target <= hi:
                log.warning("stagger altitude %.1f m outside the altitude band: clamped", target)
            target = min(max(target, lo), hi)
            if not link.state().in_air:
                self._set_state(FlightState.READY, "on the ground")
                return
            if not link.in_control:
                await asyncio.to_thread(link.take_control, True)
            self._stagger = (target, action)
            self._set_state(FlightState.STAGGERING, f"to {target:g} m, then {action}")
        elif action == "handover":
            if arg == "land":
                await asyncio.to_thread(link.land)
                self._set_state(FlightState.LANDING)
            else:
                await asyncio.to_thread(link.rtl)
                self._set_state(FlightState.RETURNING)

    async def _take_gimbal(self) -> None:
        if self.gimbal is None or self.gimbal.in_control:
            return
        try:
            await asyncio.to_thread(self.gimbal.take_control)
        except Exception as exc:
            self._event("gimbal_refused", str(exc))

    async def _zoom_worker(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            if await _next_or_stop(self._zoom_event.wait(), stop) is None:
                return
            self._zoom_event.clear()
            target = self._zoom_target
            if target is None or self.camera_client is None:
                continue
            try:
                await asyncio.to_thread(self.camera_client.set_focal, target)
            except Exception as exc:
                log.warning("zoom failed: %s", exc)

    async def _housekeeping(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            await self.clock.sleep(1.0)
            with contextlib.suppress(Exception):
                self._check_mesh()
                self._landed_check()
                self._publish_status()

    def _check_mesh(self) -> None:
        info = self.node.session.info
        connected = bool(list(info.routers_zid()) or list(info.peers_zid()))
        now = self.clock.now()
        if connected:
            self._mesh_ok_since = now
            if self._mesh_silent:
                self._mesh_silent = False
                self._event("mesh", "connected again")
        elif (self._mesh_ok_since is not None and not self._mesh_silent
              and now - self._mesh_ok_since > self.config.flight.mesh_silent_s):
            self._mesh_silent = True
            self._event("mesh", "silent: no router or peer connected")

    def _landed_check(self) -> None:
        if self.state in (FlightState.LANDING, FlightState.RETURNING):
            st = self.link.state()
            if not st.armed and not st.in_air:
                self._set_state(FlightState.READY, "landed")

    def _publish_status(self) -> None:
        link = self.link
        h = link.health()
        k = self.config.time_scale
        stats = self.loop_runner.stats
        gov = self.loop_runner.governor
        running = self.core.operator_map if self.core is not None else None
        self.node.publish_status(
            status_mode(self.state, self.paused_reason is not None, self._home_known()), cost_share=self._cost_share,
            gradient_norm=self._grad_norm, config_version=None if running is None else running.version,
            link={"mavlink_age_s": (h.heartbeat_age_s or 0.0) * k, "connected": float(h.connected),
                  "setpoint_gap_s": link.streamer.max_gap_s * k, "tick_rate_hz": stats.rate_hz(),
                  "tick_rate_target_hz": self.loop_runner.rate_hz,
                  "overruns": float(stats.overruns), "in_control": float(link.in_control),
                  "gimbal_stuck": float(bool(self.core is not None and self.core.stuck))},
        )
        if self.record is not None:  # per-reason drop counts and loop health, for tests and the soak bench
            self.record.write("stats", t=self.t(), drops=self.node.drops.snapshot(), ticks=stats.ticks,
                              overruns=stats.overruns, setpoint_gap_s=link.streamer.max_gap_s * k,
                              tick_rate_target_hz=round(self.loop_runner.rate_hz, 3),
                              cpu_wait_share=_rounded(None if gov is None else gov.wait_share, 3),
                              machine_cpu_busy=_rounded(None if gov is None else gov.machine_busy, 3),
                              command_resends=h.command_resends, link_loss_fraction=round(h.loss_fraction, 3),
                              states_superseded=self.node.superseded_states,
                              states_far_deferred=self.node.far_states_deferred,
                              phase_error_ms=_rounded(None if stats.phase_error_s is None
                                                      else 1e3 * stats.phase_error_s, 2))

    @property
    def in_control_state(self) -> bool:
        return self.state in IN_CONTROL


def _rounded(value: float | None, digits: int) -> float | None:
    return None if value is None else round(value, digits)


async def _next_or_stop(aw: Awaitable[T], stop: asyncio.Event) -> T | None:
    """``aw``'s result, or None once ``stop`` is set first (``aw`` is then cancelled). Idle workers wait
    here without waking the loop on a timeout."""
    task = asyncio.ensure_future(aw)
    stopper = asyncio.ensure_future(stop.wait())
    try:
        await asyncio.wait((task, stopper), return_when=asyncio.FIRST_COMPLETED)
    finally:
        stopper.cancel()
    if task.done() and not task.cancelled() and task.exception() is None:
        return task.result()
    task.cancel()
    return None


def redundant_setpoints(lossy_link: bool, recent_max_interval_s: float, period_s: float) -> bool:
    """Whether the setpoint streamer should fill in between ticks (``SetpointStreamer.lossy``): on a lossy
    link, unless this process is starved (ticks coming over twice as far apart as they should). A starved
    companion's gaps are its own, its socket may overflow into "loss", and more sends would only deepen
    them (64 drones on 2 cores: largest gap 0.45 s without, 0.98 s with)."""
    return lossy_link and recent_max_interval_s <= 2.0 * period_s


def _mesh_camera(spec: CameraSpec) -> Any:
    from mesh import CameraSpec as MeshCameraSpec

    return MeshCameraSpec(spec.sensor_length_mm, spec.sensor_width_mm, spec.pixels_length, spec.pixels_width)
