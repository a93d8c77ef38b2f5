"""``VehicleLink``: the companion's pymavlink connection to its own autopilot.

Use::

    link = VehicleLink(LinkConfig("udpin://127.0.0.1:14540", origin=GeodeticOrigin(47.397742, 8.545594, 488)))
    link.open()                          # waits for an autopilot HEARTBEAT, detects PX4 / ArduPilot
    report = link.check_failsafe()       # reads failsafe parameters; FailsafeConfigError if refused
    link.take_control()                  # PX4: stream > 1 s then OFFBOARD; ArduPilot: GUIDED
    link.set_velocity(1.0, 0.0, 0.0, 0.1)   # swarm ENU m/s + yaw rate rad/s; every control tick
    s = link.state()                     # VehicleState snapshot (never blocks)
    link.report_healthy()                # every tick: heartbeats stop ~3 s after the last call
    ...
    link.close()

Threads (docs/architecture.md, "Threads and tasks"): the **receiver** (``mavlink-rx``, ``receiver.py``) is
the only reader of the transport; it decodes, updates the state, and feeds waits (COMMAND_ACK, PARAM_VALUE,
...) and subscribers. A control loop calls ``set_tick_period`` and then ``settle()`` once per tick, before it
reads ``state()``: the receiver reads just before each tick, so ``settle()`` usually returns at once. The
**heartbeat** thread (1 Hz, onboard
computer, component 191); the **setpoint streamer** thread (``link.streamer``: a setpoint at least every
1 / ``setpoint_rate_hz``; ``set_velocity(..., send_now=True)`` sends from the caller at once); and one
**jobs** thread, started when first needed, for the blocking follow-ups the receiver must not wait on itself
(stream rates re-requested after a reconnect). Sending is safe from any thread: sends are serialised by one
lock. Nothing here touches an asyncio loop, so the loop never blocks on MAVLink: read ``state()`` and
``health()`` per tick, call blocking operations through the ``*_async`` wrappers (``asyncio.to_thread``), and
use ``subscribe_queue`` to get chosen messages into the loop.

Wire: MAVLink 2 through one pymavlink codec per link (``pymavlink.dialects.v20.ardupilotmega``), over our own
UDP socket or pymavlink's TCP/serial ``mavfile`` (``transport.py``); no process-wide pymavlink setting.

Control: ``in_control`` is True from a successful ``take_control`` until we hold/land/RTL, or until anyone
else — a pilot, a ground station, the autopilot's own failsafe — switches the vehicle out of OFFBOARD/GUIDED.
The latter ends our control: the stream stops at once, ``takeover`` holds a ``ControlLost`` (the new mode and
the HEARTBEAT.system_status that came with it: ``by_failsafe`` tells the autopilot's failsafe from a person)
and ``on_control_lost`` callbacks get it; the link never switches back, and ``take_control`` then refuses
unless called with ``after_takeover=True`` (an explicit operator start).

Link loss: ``health().connected`` is False when no autopilot HEARTBEAT arrived for ``heartbeat_timeout_s``;
the link keeps streaming (the autopilot's own loss timeouts apply) and resumes by itself when heartbeats
return (stream rates are re-requested; ``reconnects`` counts it).

Signing: ``LinkConfig.signing_key_path`` enables MAVLink 2 signing (outgoing signed, unsigned incoming
rejected); the timestamp is persisted beside the key. An autopilot heard only unsigned (PX4 before v1.17
cannot sign; ArduPilot signs only with a key set up on it) is diagnosed from its unsigned HEARTBEAT and
AUTOPILOT_VERSION, which go nowhere else, and ``open`` raises ``UnsignedAutopilotError`` naming its stack and
release within a few seconds (``signing_check.py``); the link never falls back to unsigned traffic.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Collection, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from companion.vehicle import rx_stamps
from companion.vehicle.autopilot import Autopilot, autopilot_for
from companion.vehicle.commands import CommandSender, MessageWaiters
from companion.vehicle.connection import ConnectionSpec, parse_connection_string
from companion.vehicle.errors import CommandError, ControlError, VehicleLinkError
from companion.vehicle.failsafe import FailsafeReport
from companion.vehicle.frames import GeodeticOrigin
from companion.vehicle.home import SOURCE_CONFIGURED, HomeChange
from companion.vehicle.params import (
    ParamEncoding,
    ParamEncodingError,
    decode_param_value,
    encoding_for_autopilot,
    encoding_from_capabilities,
)
from companion.vehicle.receiver import Receiver
from companion.vehicle.setpoints import SetpointStreamer
from companion.vehicle.signing import TimestampStore, load_signing_key
from companion.vehicle.signing_check import (
    DIAGNOSED_IDS,
    MSG_ID_AUTOPILOT_VERSION,
    UnsignedAutopilotWatch,
    frame_id_if_unsigned,
)
from companion.vehicle.state import (
    MAV_MODE_FLAG_SAFETY_ARMED,
    ControlLost,
    LinkHealth,
    LossMeter,
    RateMeter,
    StateTracker,
    VehicleState,
)
from companion.vehicle.stream_check import StreamWatch
from companion.vehicle.transport import Transport, open_transport

log = logging.getLogger(__name__)

MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_STATE_ACTIVE = 4
MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
#: how long (wall s) ``request_message`` asks for a message by default: under 20 % loss each way about one
#: request in three goes unanswered, so 5 s of them (one every 0.5 s) all do about four times in 100 000
REQUEST_MESSAGE_TIMEOUT_S = 5.0
#: with at least this share of the vehicle's frames lost the link counts as lossy (``VehicleLink.lossy``):
#: loss is usually alike both ways on a radio or a congested link
LOSSY_LINK_FRACTION = 0.05

#: Telemetry requested at start-up (message name -> Hz; 0 turns a stream off on this link). PX4 and
#: ArduPilot set rates per MAVLink instance (channel), so what is turned off here is off only on the
#: companion's link, not on the ground station's.
DEFAULT_STREAM_RATES_HZ: dict[str, float] = {
    "GLOBAL_POSITION_INT": 10.0,
    "ATTITUDE": 10.0,
    "EXTENDED_SYS_STATE": 2.0,
    "SYS_STATUS": 1.0,
    "GPS_RAW_INT": 1.0,
    "HOME_POSITION": 0.5,
    # the gimbal's read-back at the control rate, its manager's status (who is in control); PX4's ONBOARD
    # defaults are 1 and 0.5 Hz, ArduPilot's SR_EXTRA3 and none: 0 (docs/vehicle.md)
    "GIMBAL_DEVICE_ATTITUDE_STATUS": 10.0,
    "GIMBAL_MANAGER_STATUS": 1.0,
    # streamed by default and read by nothing here: not sent at all costs neither side anything (the
    # drop_messages filter below is for autopilots that refuse to turn them off)
    "LOCAL_POSITION_NED": 0.0,
    "POSITION_TARGET_LOCAL_NED": 0.0,
}


@dataclass
class LinkConfig:
    """Everything the link needs. Times in seconds."""

    connection: str
    origin: GeodeticOrigin
    target_system: int | None = None  # None: the first autopilot heard
    source_system: int | None = None  # None: the target's system id (components of one drone share it)
    source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER
    autopilot_component: int = MAV_COMP_ID_AUTOPILOT1
    stream_rates_hz: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_STREAM_RATES_HZ))
    setpoint_rate_hz: float = 20.0  # of wall time
    time_scale: float = 1.0  # the vehicle's clock runs this much faster than the wall (a simulation's --speed)
    heartbeat_timeout_s: float = 3.0  # MAVSDK declares a system lost after 3 s
    health_timeout_s: float | None = 3.0  # heartbeats stop this long after the last report_healthy()
    signing_key_path: str | None = None
    signing_link_id: int = 1
    #: the receiver reads on its own at least this often (wall s; ``set_tick_period`` makes it 1.5 periods)
    backstop_s: float = 0.1
    #: telemetry no one here reads, dropped by message id before decoding (UDP links; subscribing to or
    #: requesting one of them keeps it)
    drop_messages: tuple[str, ...] = ("LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED")
    command_tries: int = 4
    command_retry_s: float = 0.5
    #: the home's altitude (m AMSL) where the vehicle's GPS altitude is not trusted: z uses it instead of
    #: HOME_POSITION.altitude (companion.vehicle.home)
    home_amsl_m: float | None = None
    #: the autopilot's MAVLink instance is shared with a ground station (e.g. through mavlink-router): a
    #: rate set here is set for it too (PX4), so streams are never turned off or lowered, only raised
    shared_instance: bool = False


class VehicleLink:
    """The companion's MAVLink link to one autopilot. See the module docstring."""

    def __init__(self, config: LinkConfig) -> None:
        self.config = config
        self.spec: ConnectionSpec = parse_connection_string(config.connection)
        self.autopilot: Autopilot | None = None
        self.target_system: int | None = config.target_system
        self.waiters = MessageWaiters()
        self.commands = CommandSender(
            self._send_command_long, self.waiters, config.command_tries, config.command_retry_s
        )
        self.streamer = SetpointStreamer(self._send_position_target, config.setpoint_rate_hz,
                                         time_scale=config.time_scale)
        self.takeover: ControlLost | None = None  # the mode change someone else made, and its system_status
        self.on_control_lost: list[Callable[[ControlLost], None]] = []
        #: called on the receiver thread when HOME_POSITION's altitude moves (keep it short)
        self.on_home_changed: list[Callable[[HomeChange], None]] = []
        self._armed = False
        self._transport: Transport | None = None
        self._mav: Any = None  # pymavlink's MAVLink codec: encodes our sends, decodes on the receiver
        self._mavlink: Any = None  # the generated dialect module (message ids by name)
        self._receiver: Receiver | None = None
        self._jobs: concurrent.futures.ThreadPoolExecutor | None = None
        self._send_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._tracker = StateTracker(config.origin, home_amsl_m=config.home_amsl_m)
        self._rates = RateMeter()
        self._loss = LossMeter()
        self._streams = StreamWatch()
        self._stream_requests: dict[str, tuple[float, int]] = {}  # name -> (rate Hz vehicle time, component)
        self._streams_checked_s = 0.0
        self._stop = threading.Event()
        self.waiters.on_register = self._wake_receiver  # an answer is expected: read each frame as it comes
        self._threads: list[threading.Thread] = []
        self._subscribers: list[tuple[frozenset[str] | None, Callable[[Any], None]]] = []
        self._sub_lock = threading.Lock()
        self._in_control = False
        self._expect_mode_change_until = 0.0
        self._silence_limit_s: float | None = None
        self._last_autopilot_frame_s: float | None = None
        self._silenced = False
        self._last_healthy_s = time.monotonic()
        self._unhealthy = False
        self._connected = False
        self._reconnects = 0
        self._send_errors = 0
        self._boot_s = time.monotonic()
        self._timestamps: TimestampStore | None = None
        self._last_ts_save_s = 0.0
        self._refused: VehicleLinkError | None = None
        self._unsigned: UnsignedAutopilotWatch | None = None  # with a key: what an unsigned autopilot said
        self._plain: Any = None  # a codec with no key, for that diagnosis only
        self._unsigned_lock = threading.Lock()
        self._position_watcher: Callable[[], None] | None = None
        self._positions_settled = 0  # position_updates at the last settle()
        self.position_updates = 0  # GLOBAL_POSITION_INT messages from our autopilot (a new fix for a tick)
        self.receive_stamps = False  # datagrams carry the kernel's arrival time (UDP on Linux; rx_stamps)
        self._param_encoding: ParamEncoding | None = None
        self.param_encoding_source = ""  # what decided param_encoding(), for logs and tests
        #: MAV_CMD_REQUEST_MESSAGEs sent again because the message did not come (``request_message``)
        self.message_request_resends = 0

    # ---- life cycle ---------------------------------------------------------------------------------
    def open(self, timeout_s: float = 10.0, request_streams: bool = True) -> VehicleLink:
        """Connect, wait for an autopilot HEARTBEAT, set up signing, request stream rates."""
        from pymavlink.dialects.v20 import ardupilotmega as mavlink2

        self._mavlink = mavlink2
        try:
            self._transport = open_transport(self.spec)
        except Exception as exc:  # OSError, or pyserial's SerialException
            raise VehicleLinkError(f"cannot open {self.spec}: {exc}") from exc
        src_sys = self.config.source_system or self.config.target_system or 1
        self._mav = mavlink2.MAVLink(self._transport, srcSystem=src_sys, srcComponent=self.config.source_component)
        self._mav.robust_parsing = True  # a broken frame is BAD_DATA, not an exception
        if self.config.signing_key_path:
            self._setup_signing(self.config.signing_key_path)
        self.receive_stamps = self._transport.receive_stamps
        self._receiver = Receiver(self._transport, self._mav, self._handle, self._on_drop, self._check_connection,
                                  self.config.backstop_s, eager=self._read_eagerly,
                                  on_rejected=self._on_rejected if self._unsigned is not None else None)
        self._receiver.drop_ids.update(self._known_ids(self.config.drop_messages))
        self._stop.clear()
        self._receiver.start()
        # udpout: the far end (a mavlink-router UDP server endpoint, a GCS) may answer only once it has heard
        # from us, so our heartbeat goes out from the start, as MAVSDK's does; udpin and TCP start it below
        announce = self.spec.scheme == "udpout"
        if announce:
            self._start_thread(self._heartbeat_loop, "mavlink-heartbeat")
        deadline = time.monotonic() + timeout_s
        while self.autopilot is None and self._refused is None and time.monotonic() < deadline:
            if self._unsigned is not None:
                self._diagnose_unsigned()
            time.sleep(0.02)
        if self.autopilot is None:
            self.close()
            if self._refused is not None:
                raise self._refused
            raise VehicleLinkError(f"no autopilot HEARTBEAT on {self.spec} within {timeout_s:g} s")
        if not announce:
            self._start_thread(self._heartbeat_loop, "mavlink-heartbeat")
        if request_streams:
            self.request_streams()
            self.request_home()
        return self

    def close(self) -> None:
        """Stop streaming and threads, persist the signing timestamp, close the connection."""
        self.streamer.stop()
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        self._threads = []
        if self._receiver is not None:
            self._receiver.stop()
            self._receiver = None
        if self._jobs is not None:
            self._jobs.shutdown(wait=False, cancel_futures=True)
            self._jobs = None
        self._save_timestamp(force=True)
        if self._transport is not None:
            with contextlib.suppress(Exception):
                self._transport.close()
            self._transport = None

    def __enter__(self) -> VehicleLink:
        return self.open() if self._transport is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- health -------------------------------------------------------------------------------------
    def report_healthy(self) -> None:
        """The application is alive: call every control tick (keeps the 1 Hz HEARTBEAT going)."""
        self._last_healthy_s = time.monotonic()
        self._unhealthy = False

    def report_unhealthy(self) -> None:
        """Stop sending HEARTBEATs now (the autopilot / ground station then sees the companion as gone)."""
        self._unhealthy = True

    @property
    def application_healthy(self) -> bool:
        """Heartbeats are being sent."""
        if self._unhealthy:
            return False
        t = self.config.health_timeout_s
        return t is None or time.monotonic() - self._last_healthy_s <= t

    def health(self) -> LinkHealth:
        """Link health now."""
        last = self._tracker.last_heartbeat_s
        age = None if last is None else time.monotonic() - last
        signing = self._mav.signing if self._mav is not None and self._mav.signing.secret_key else None
        bad_signature = int(signing.badsig_count) if signing is not None else 0
        rejected = self._receiver.signature_rejected if self._receiver is not None else 0
        return LinkHealth(
            connected=age is not None and age <= self.config.heartbeat_timeout_s,
            heartbeat_age_s=age,
            messages_received=self._rates.total,
            message_rates_hz=dict(self._rates.rates_hz),
            reconnects=self._reconnects,
            bad_signature=bad_signature,
            unsigned_rejected=max(0, rejected - bad_signature),
            send_errors=self._send_errors + (self._transport.send_errors if self._transport is not None else 0),
            loss_fraction=self._loss.fraction,
            command_resends=self.commands.resends,
            stream_rerequests=self._streams.rerequests,
            stream_rates_hz=self._streams.measured_hz(),
        )

    @property
    def lossy(self) -> bool:
        """At least LOSSY_LINK_FRACTION of the vehicle's frames were lost over the last window."""
        return self._loss.fraction >= LOSSY_LINK_FRACTION

    # ---- state --------------------------------------------------------------------------------------
    def state(self) -> VehicleState:
        """The latest vehicle state (a snapshot; never blocks on the link)."""
        with self._state_lock:
            return self._tracker.snapshot()

    def wait_state(self, predicate: Callable[[VehicleState], bool], timeout_s: float) -> VehicleState | None:
        """Block until the state satisfies ``predicate`` (checked every 50 ms); None on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            s = self.state()
            if predicate(s):
                return s
            if time.monotonic() >= deadline or self._stop.is_set():
                return None
            time.sleep(0.05)

    def wait_message(self, predicate: Callable[[Any], bool], timeout_s: float) -> Any | None:
        """Block until a message matching ``predicate`` arrives (None on timeout)."""
        return self.waiters.wait_for(predicate, timeout_s)

    def subscribe(self, types: Iterable[str] | None, callback: Callable[[Any], None]) -> Callable[[], None]:
        """Call ``callback(msg)`` on the reader thread for each message of these types (None: all) from the
        target system. Keep it short. Returns an unsubscribe function."""
        entry = (None if types is None else frozenset(types), callback)
        self._keep(entry[0])
        with self._sub_lock:
            self._subscribers.append(entry)

        def unsubscribe() -> None:
            with self._sub_lock:
                if entry in self._subscribers:
                    self._subscribers.remove(entry)

        return unsubscribe

    def subscribe_queue(
        self, types: Iterable[str], loop: asyncio.AbstractEventLoop | None = None, maxsize: int = 100
    ) -> asyncio.Queue[Any]:
        """An asyncio.Queue fed with these message types (oldest dropped when full). Call from the loop."""
        loop = loop or asyncio.get_running_loop()
        q: asyncio.Queue[Any] = asyncio.Queue(maxsize)

        def put(msg: Any) -> None:
            if q.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()
            q.put_nowait(msg)

        def deliver(msg: Any) -> None:
            loop.call_soon_threadsafe(put, msg)

        self.subscribe(types, deliver)
        return q

    # ---- sending ------------------------------------------------------------------------------------
    @property
    def mav(self) -> Any:
        """pymavlink's MAVLink codec (its ``srcSystem`` / ``srcComponent`` are who we are on the wire; send
        through ``send``, which serialises)."""
        if self._mav is None:
            raise VehicleLinkError("link is not open")
        return self._mav

    def send(self, method: str, *args: Any) -> None:
        """Thread-safe ``mav.<method>(*args)``, e.g. ``send("gimbal_manager_set_attitude_send", ...)``."""
        mav = self._mav
        if mav is None or self._transport is None:
            raise VehicleLinkError("link is not open")
        try:
            with self._send_lock:
                getattr(mav, method)(*args)
        except OSError:
            self._send_errors += 1
            raise
        self._save_timestamp()

    def time_boot_ms(self) -> int:
        """Milliseconds since the link was created (for setpoint time stamps)."""
        return int((time.monotonic() - self._boot_s) * 1000) & 0xFFFFFFFF

    def _target(self) -> int:
        if self.target_system is None:
            raise VehicleLinkError("no autopilot detected yet")
        return self.target_system

    def _send_command_long(
        self, target_system: int, target_component: int, command: int, confirmation: int, p: Sequence[float]
    ) -> None:
        self.send("command_long_send", target_system, target_component, command, confirmation, *p)

    def stop_streaming_after_silence(self, silence_s: float | None) -> None:
        """Send no more setpoints once nothing has come from the autopilot for ``silence_s`` (wall s; None:
        never), until the next ``take_control``. For PX4, whose offboard-loss fallback ends by itself when
        setpoints reach it again: after a silence it may have fallen back, and setpoints still streaming
        when the link returns would put it back in OFFBOARD without an operator's ``start``."""
        self._silence_limit_s = silence_s

    @property
    def streaming_stopped_by_silence(self) -> bool:
        """The setpoints stopped after a silence of the autopilot (``stop_streaming_after_silence``)."""
        return self._silenced

    def _silent_too_long(self) -> bool:
        limit, last = self._silence_limit_s, self._last_autopilot_frame_s
        if self._silenced:
            return True
        if limit is None or last is None or not self._in_control or self._receiver is None:
            return False
        # silent only if a read of the socket that ended ``limit`` after the last frame found nothing: a
        # receiver starved of CPU has not looked, and the frames may be waiting in the socket
        if self._receiver.last_read_s - last <= limit:
            return False
        self._silenced = True
        log.warning("nothing from the autopilot for %.2f s: setpoints stop, so that its failsafe is not ended "
                    "by them when the link returns; an operator start takes control again", limit,
                    extra={"event": "silence"})
        return True

    def _send_position_target(self, f: dict[str, float | int]) -> None:
        if self._silent_too_long():
            return
        self.send(
            "set_position_target_local_ned_send",
            self.time_boot_ms(),
            self._target(),
            self.config.autopilot_component,
            f["coordinate_frame"],
            f["type_mask"],
            f["x"],
            f["y"],
            f["z"],
            f["vx"],
            f["vy"],
            f["vz"],
            f["afx"],
            f["afy"],
            f["afz"],
            f["yaw"],
            f["yaw_rate"],
        )

    def command(
        self,
        command: int,
        params: Sequence[float] = (),
        target_component: int | None = None,
        tries: int | None = None,
    ) -> Any:
        """Acknowledged COMMAND_LONG to the target system; raises ``CommandError``."""
        comp = self.config.autopilot_component if target_component is None else target_component
        return self.commands.send(self._target(), comp, command, params, tries)

    async def command_async(
        self, command: int, params: Sequence[float] = (), target_component: int | None = None
    ) -> Any:
        """``command`` without blocking the event loop."""
        return await asyncio.to_thread(self.command, command, params, target_component)

    def message_id(self, name: str) -> int:
        """MAVLink message id by name (e.g. "GIMBAL_MANAGER_INFORMATION" -> 280)."""
        return int(getattr(self._mavlink, f"MAVLINK_MSG_ID_{name}"))

    def set_message_interval(self, name: str, rate_hz: float, target_component: int | None = None) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL (``rate_hz`` in the vehicle's time; 0 turns the stream off), then
        watched: a stream that does not keep the rate is asked for again (``stream_check``). On a shared
        instance (``LinkConfig.shared_instance``) a stream is never turned off or lowered."""
        comp = self.config.autopilot_component if target_component is None else target_component
        if self.config.shared_instance:
            current = self.message_interval_hz(name, comp)
            if rate_hz <= 0 or (current is not None and current >= rate_hz):
                log.info("shared instance: %s left at %s Hz (wanted %g Hz)", name,
                         "its" if current is None else f"{current:g}", rate_hz)
                self._streams.requested(name, 0.0 if rate_hz <= 0 else (current or 0.0) * self.config.time_scale)
                return
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        self.command(MAV_CMD_SET_MESSAGE_INTERVAL, (self.message_id(name), interval_us), comp)
        self._stream_requests[name] = (rate_hz, comp)
        self._streams.requested(name, rate_hz * self.config.time_scale)

    def message_interval_hz(self, name: str, target_component: int | None = None,
                            timeout_s: float = 1.0) -> float | None:
        """The rate (Hz, vehicle time) ``name`` streams at now (MAV_CMD_GET_MESSAGE_INTERVAL); 0 when off, None
        when the autopilot did not say."""
        comp = self.config.autopilot_component if target_component is None else target_component
        mid = self.message_id(name)
        target = self._target()
        self._keep(("MESSAGE_INTERVAL",))
        waiter = self.waiters.register(lambda m: m.get_type() == "MESSAGE_INTERVAL" and m.message_id == mid
                                       and m.get_srcSystem() == target)
        try:
            self.command(MAV_CMD_GET_MESSAGE_INTERVAL, (mid,), comp)
            if not waiter.event.wait(timeout_s):
                return None
            us = int(waiter.message.interval_us)
            return 0.0 if us <= 0 else 1e6 / us
        except VehicleLinkError:
            return None
        finally:
            self.waiters.unregister(waiter)

    def request_message(self, name: str, target_component: int | None = None,
                        timeout_s: float = REQUEST_MESSAGE_TIMEOUT_S) -> Any:
        """MAV_CMD_REQUEST_MESSAGE and wait for the message from that component, asking again while it does
        not come: a reply lost after its ACK is not made good by anyone else (ArduPilot streams none of
        AUTOPILOT_VERSION, *_INFORMATION, HOME_POSITION, GIMBAL_MANAGER_STATUS by default).

        One request, then another ``command_retry_s`` after each ACK with no message, until ``timeout_s``
        (wall s) has passed; the command layer resends an unacknowledged one as usual, and a message answering
        any copy counts. Each request after the first is counted in ``message_request_resends`` and in the
        link health's ``command_resends``. Raises ``CommandError``: at once when refused (DENIED,
        UNSUPPORTED...), after the command's tries when nothing at all came from that component (it is not
        there), else once ``timeout_s`` passed without the message."""
        comp = self.config.autopilot_component if target_component is None else target_component
        target = self._target()
        self._keep((name,))
        mid = self.message_id(name)
        retry_s = self.config.command_retry_s
        waiter = self.waiters.register(
            lambda m: m.get_type() == name and m.get_srcSystem() == target and m.get_srcComponent() == comp
        )
        heard = self.waiters.register(lambda m: m.get_srcSystem() == target and m.get_srcComponent() == comp)
        deadline = time.monotonic() + timeout_s
        requests = 0
        try:
            while True:
                remaining = deadline - time.monotonic()
                if requests:
                    self.message_request_resends += 1
                    self.commands.resends += 1
                requests += 1
                acked = True
                try:  # no more command tries than fit in what is left
                    self.command(MAV_CMD_REQUEST_MESSAGE, (mid,), comp,
                                 tries=max(1, min(self.commands.tries, math.ceil(remaining / retry_s))))
                except CommandError as exc:
                    if waiter.event.is_set():  # answered: only the ACKs were lost
                        return waiter.message
                    if not exc.timed_out or not heard.event.is_set():
                        raise
                    acked = False
                if waiter.event.wait(min(retry_s, max(0.0, deadline - time.monotonic())) if acked else 0.0):
                    return waiter.message
                if time.monotonic() >= deadline:
                    raise CommandError(MAV_CMD_REQUEST_MESSAGE, None,
                                       f"{name} from component {comp} not received after {requests} request(s) "
                                       f"in {timeout_s:g} s")
        finally:
            self.waiters.unregister(waiter)
            self.waiters.unregister(heard)

    def request_streams(self) -> None:
        """Ask for the configured telemetry rates (failures are logged, not fatal)."""
        for name, hz in self.config.stream_rates_hz.items():
            try:
                self.set_message_interval(name, hz)
            except (VehicleLinkError, AttributeError) as exc:  # CommandError, or the link closed meanwhile
                log.warning("stream %s at %g Hz not set: %s", name, hz, exc)

    def _check_streams(self) -> None:
        """On the receiver, at most twice a second: ask again for streams short of their rate (off the
        receiver: a command waits for its ACK, which the receiver must read)."""
        now = time.monotonic()
        if now - self._streams_checked_s < 0.5 or not self._connected:
            return
        self._streams_checked_s = now
        short = self._streams.due(self._loss.fraction)
        if short:
            self._run_job(lambda: self._rerequest(short))

    def _rerequest(self, names: list[str]) -> None:
        measured = self._streams.measured_hz()
        for name in names:
            hz, comp = self._stream_requests.get(name, (self.config.stream_rates_hz.get(name, 0.0), 0))
            log.warning("%s arrives at %.2f Hz of %g Hz asked for: asking again", name,
                        measured.get(name, 0.0) / self.config.time_scale, hz, extra={"event": "stream_rerequest"})
            try:
                self.set_message_interval(name, hz, comp or None)
            except (VehicleLinkError, AttributeError) as exc:
                log.warning("stream %s at %g Hz not set again: %s", name, hz, exc)

    def request_home(self, timeout_s: float = REQUEST_MESSAGE_TIMEOUT_S) -> bool:
        """Ask for HOME_POSITION now (MAV_CMD_REQUEST_MESSAGE 242): z needs a home altitude, and ArduPilot
        streams HOME_POSITION in no default group. False, logged, when none came (no home yet: PX4 has none
        without a position fix; it is streamed once there is one)."""
        try:
            self.request_message("HOME_POSITION", timeout_s=timeout_s)
            return True
        except (VehicleLinkError, AttributeError) as exc:  # CommandError, or the link closed meanwhile
            log.warning("no HOME_POSITION yet (%s): the drone will not fly until it has a home altitude", exc)
            return False

    def param_encoding(self, timeout_s: float = REQUEST_MESSAGE_TIMEOUT_S) -> ParamEncoding:
        """How this autopilot puts integers in PARAM_VALUE (``companion.vehicle.params``), found once.

        AUTOPILOT_VERSION's capabilities decide (asked for with MAV_CMD_REQUEST_MESSAGE); if it never comes,
        or declares neither encoding, HEARTBEAT.autopilot does (PX4 bytewise, ArduPilot C cast). Never the
        float's value. Raises ``VehicleLinkError`` if neither tells."""
        if self._param_encoding is not None:
            return self._param_encoding
        encoding: ParamEncoding | None = None
        try:
            version = self.request_message("AUTOPILOT_VERSION", timeout_s=timeout_s)
            encoding = encoding_from_capabilities(int(version.capabilities))
            source = f"AUTOPILOT_VERSION capabilities {int(version.capabilities):#x}"
        except VehicleLinkError as exc:
            source = f"no AUTOPILOT_VERSION ({exc})"
        if encoding is None:
            ap = self._ap()
            encoding = encoding_for_autopilot(ap.mav_autopilot)
            if encoding is None:
                raise VehicleLinkError(f"{source}, and {ap.name} has no known parameter encoding")
            source += f"; {ap.name}'s own, by HEARTBEAT.autopilot"
        log.info("parameter encoding: %s (%s)", encoding.value, source)
        self._param_encoding, self.param_encoding_source = encoding, source
        return encoding

    def read_params(self, names: Iterable[str], tries: int = 3, timeout_s: float = 0.5) -> dict[str, float | None]:
        """PARAM_REQUEST_READ each name; values as the autopilot holds them (``int`` for an integer type,
        decoded by ``param_encoding()``), None for those the vehicle never answered or sent undecodable."""
        encoding = self.param_encoding()
        out: dict[str, float | None] = {}
        target = self._target()
        for name in names:
            out[name] = None

            def is_value(m: Any, n: str = name) -> bool:
                return bool(m.get_type() == "PARAM_VALUE" and m.param_id == n and m.get_srcSystem() == target
                            and m.get_srcComponent() == self.config.autopilot_component)

            w = self.waiters.register(is_value)
            try:
                for _ in range(tries):
                    self.send(
                        "param_request_read_send",
                        target,
                        self.config.autopilot_component,
                        name.encode("ascii"),
                        -1,
                    )
                    if w.event.wait(timeout_s):
                        m = w.message
                        try:
                            out[name] = decode_param_value(name, float(m.param_value), int(m.param_type), encoding)
                        except ParamEncodingError as exc:
                            log.warning("parameter not read: %s", exc)
                        break
            finally:
                self.waiters.unregister(w)
        return out

    # ---- control ------------------------------------------------------------------------------------
    def _ap(self) -> Autopilot:
        if self.autopilot is None:
            raise VehicleLinkError("no autopilot detected yet")
        return self.autopilot

    def check_failsafe(self, override: bool | Collection[str] = ()) -> FailsafeReport:
        """Read the failsafe parameters and judge them; raises ``FailsafeConfigError`` naming every refused
        parameter not in ``override`` (names; ``True``: all, for tools and tests)."""
        ap = self._ap()
        # many tries: on a lossy link an unanswered read would refuse the flight (10 × 0.5 s at most)
        report = ap.check_failsafe(self.read_params(ap.failsafe_params, tries=10))
        log.info("%s", report.summary())
        for f in report.enforce(override):
            log.warning("failsafe check overridden: %s", f.line(), extra={"event": "failsafe_override"})
        return report

    @property
    def in_control(self) -> bool:
        """We are streaming setpoints to a vehicle in OFFBOARD/GUIDED."""
        return self._in_control

    def expect_mode_change(self) -> None:
        """The next mode change (within 5 s) is ours, not a takeover."""
        self._expect_mode_change_until = time.monotonic() + 5.0

    def take_control(self, after_takeover: bool = False, timeout_s: float = 5.0) -> None:
        """Enter OFFBOARD (PX4) / GUIDED (ArduPilot) with the setpoint stream running at zero velocity."""
        if self.takeover is not None and not after_takeover:
            raise ControlError(
                f"the vehicle was taken over (switched to {self.takeover.mode}); not taking control "
                "back without an explicit operator start"
            )
        self.takeover = None
        self._silenced = False
        self._ap().take_control(self, timeout_s)
        self._expect_mode_change_until = 0.0
        self._in_control = True

    def takeoff(self, altitude_m: float, timeout_s: float = 60.0) -> None:
        """Arm, climb to ``altitude_m`` above home and end in control (streaming zero velocity)."""
        self.takeover = None
        self._silenced = False
        self._ap().takeoff(self, altitude_m, timeout_s)
        self._expect_mode_change_until = 0.0
        self._in_control = True

    def arm(self) -> None:
        """Arm (acknowledged, then confirmed by HEARTBEAT)."""
        self._ap().arm(self)

    def hold(self) -> None:
        """Leave control: stop streaming, autopilot hold mode."""
        self._in_control = False
        self._ap().hold(self)

    def land(self) -> None:
        """Leave control: stop streaming, land."""
        self._in_control = False
        self._ap().land(self)

    def rtl(self) -> None:
        """Leave control: stop streaming, return to launch."""
        self._in_control = False
        self._ap().rtl(self)

    def set_velocity(
        self, vx_m_s: float, vy_m_s: float, vz_m_s: float, yaw_rate_rad_s: float, validity_s: float = 0.5,
        send_now: bool = False,
    ) -> None:
        """New velocity command, swarm ENU m/s and yaw rate rad/s (clockwise = dψ^r/dt); ``send_now`` sends it
        from this thread at once instead of at the streamer's next turn. Ignored when not in control (after a
        takeover the stream is stopped and stays stopped)."""
        if self._in_control:
            self.streamer.set_velocity(vx_m_s, vy_m_s, vz_m_s, yaw_rate_rad_s, validity_s)
            if send_now:
                self.streamer.send_now()

    async def take_control_async(self, after_takeover: bool = False) -> None:
        """``take_control`` without blocking the loop."""
        await asyncio.to_thread(self.take_control, after_takeover)

    async def hold_async(self) -> None:
        """``hold`` without blocking the loop."""
        await asyncio.to_thread(self.hold)

    async def land_async(self) -> None:
        """``land`` without blocking the loop."""
        await asyncio.to_thread(self.land)

    async def rtl_async(self) -> None:
        """``rtl`` without blocking the loop."""
        await asyncio.to_thread(self.rtl)

    # ---- internals ----------------------------------------------------------------------------------
    def _start_thread(self, fn: Callable[[], None], name: str) -> None:
        t = threading.Thread(target=fn, name=name, daemon=True)
        self._threads.append(t)
        t.start()

    def _is_autopilot_heartbeat(self, msg: Any) -> bool:
        return (
            msg.get_type() == "HEARTBEAT"
            and msg.autopilot != MAV_AUTOPILOT_INVALID
            and msg.type != MAV_TYPE_GCS
            and msg.get_srcComponent() == self.config.autopilot_component
            and (self.target_system is None or msg.get_srcSystem() == self.target_system)
        )

    def _setup_signing(self, key_path: str) -> None:
        key = load_signing_key(key_path)
        self._timestamps = TimestampStore(key_path)
        signing = self._mav.signing  # as pymavlink's mavfile.setup_signing sets it up
        signing.secret_key = key
        signing.sign_outgoing = True
        signing.allow_unsigned_callback = None  # unsigned frames are rejected
        signing.link_id = self.config.signing_link_id
        signing.timestamp = self._timestamps.initial()
        self._save_timestamp(force=True)
        self._unsigned = UnsignedAutopilotWatch(self.config.autopilot_component, self.config.target_system)
        self._plain = type(self._mav)(None)  # no key: reads a rejected frame for the diagnosis, nothing more
        self._plain.robust_parsing = True

    def _on_rejected(self, frame: bytes, address: Any) -> None:
        """On the receiver: a frame signing refused. Before the autopilot is found, an unsigned HEARTBEAT or
        AUTOPILOT_VERSION is read for the diagnosis only (never for the state, the waits, the subscribers or
        the peer list)."""
        watch = self._unsigned
        if watch is None or self.autopilot is not None or frame_id_if_unsigned(frame) not in DIAGNOSED_IDS:
            return
        try:
            msg = self._plain.decode(bytearray(frame))
        except Exception:  # pymavlink's MAVError, or a struct error: not a frame to diagnose by
            return
        with self._unsigned_lock:
            first = watch.system is None
            if watch.feed(msg, address, time.monotonic()) and first:
                log.warning("system %d sends unsigned MAVLink, and this link holds a signing key: finding out why",
                            msg.get_srcSystem())

    def _diagnose_unsigned(self) -> None:
        """In ``open``'s wait: ask the unsigned autopilot its version (signed; such a stack checks nothing),
        and refuse once the diagnosis has its verdict."""
        watch = self._unsigned
        assert watch is not None
        now = time.monotonic()
        with self._unsigned_lock:
            verdict = watch.verdict(now)
            ask = verdict is None and watch.next_request(now)
            system, address = watch.system, watch.address
        if verdict is not None:  # raised by open(): its caller logs it
            self._refused = verdict
        elif ask and system is not None:
            self._request_unconfirmed(system, address, MSG_ID_AUTOPILOT_VERSION)

    def _request_unconfirmed(self, system: int, address: Any, message_id: int) -> None:
        """One MAV_CMD_REQUEST_MESSAGE to a peer heard only unsigned, to that address alone: it is not
        answered from now on (``Transport.send_once``) and its reply is not awaited here."""
        mav, transport = self._mav, self._transport
        if mav is None or transport is None:
            return
        msg = mav.command_long_encode(system, self.config.autopilot_component, MAV_CMD_REQUEST_MESSAGE, 0,
                                      message_id, 0, 0, 0, 0, 0, 0)
        with self._send_lock:
            buf = msg.pack(mav)  # signed, as everything this link sends
            mav.seq = (mav.seq + 1) % 256
            transport.send_once(buf, address)

    def _save_timestamp(self, force: bool = False) -> None:
        if self._timestamps is None or self._mav is None:
            return
        now = time.monotonic()
        if force or now - self._last_ts_save_s > 10.0:
            self._last_ts_save_s = now
            try:
                self._timestamps.save(self._mav.signing.timestamp)
            except OSError as exc:
                log.warning("cannot persist the signing timestamp: %s", exc)

    def _heartbeat_loop(self) -> None:
        first = True
        while first or not self._stop.wait(1.0):
            first = False
            # before the autopilot is found (a udpout link announcing itself) no loop reports health yet
            if self.autopilot is not None and not self.application_healthy:
                continue
            with contextlib.suppress(OSError, VehicleLinkError):
                self.send(
                    "heartbeat_send",
                    MAV_TYPE_ONBOARD_CONTROLLER,
                    MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    MAV_STATE_ACTIVE,
                )

    # ---- the receiver's side ------------------------------------------------------------------------
    def settle(self, timeout_s: float = 0.05) -> bool:
        """Make sure everything queued now has been handled (False after ``timeout_s`` wall s): at once when
        nothing is queued and no read is under way, else by waking the receiver and waiting for it. A
        control loop calls it once per tick, right before ``state()``."""
        done = self._receiver.settle(timeout_s) if self._receiver is not None else False
        self._positions_settled = self.position_updates
        return done

    def watch_positions(self, callback: Callable[[], None] | None) -> None:
        """Call ``callback()`` on the receiver thread for each new GLOBAL_POSITION_INT from the autopilot,
        read as it arrives (None: stop); at once, from the caller, if one came since the last ``settle()``.
        For a loop that ticks on telemetry, while it waits for one."""
        self._position_watcher = callback
        if callback is None:
            return
        if self.position_updates != self._positions_settled:  # one came since the last settle: now
            callback()
        self._wake_receiver()  # read as frames come from now

    def set_tick_period(self, seconds: float) -> None:
        """The control loop settles every ``seconds`` (wall s): the receiver reads just before each tick and
        falls back to reading on its own 1.5 periods after its last read. The companion sets it, and again
        whenever its governor moves the tick rate."""
        if not seconds > 0:
            raise ValueError("the tick period must be positive")
        self.config = replace(self.config, backstop_s=1.5 * seconds)
        if self._receiver is not None:
            self._receiver.tick_period_s = seconds
            self._receiver.backstop_s = 1.5 * seconds

    def _wake_receiver(self) -> None:
        if self._receiver is not None:
            self._receiver.wake()

    def _read_eagerly(self) -> bool:
        """Each frame is wanted as it comes: an answer is awaited, the autopilot is not found yet, or a
        loop waits for a position."""
        return self.waiters.pending or self.autopilot is None or self._position_watcher is not None

    @property
    def dropped(self) -> int:
        """Frames dropped unparsed (``LinkConfig.drop_messages``)."""
        return self._receiver.dropped if self._receiver is not None else 0

    def _on_drop(self, system: int, component: int, seq: int) -> None:
        if system == self.target_system:  # a dropped frame's sequence number still counts for the loss
            self._loss.observe(component, seq)

    def _known_ids(self, names: Iterable[str]) -> set[int]:
        """The message ids of those names the dialect knows."""
        ids = (getattr(self._mavlink, f"MAVLINK_MSG_ID_{name}", None) for name in names)
        return {int(mid) for mid in ids if mid is not None}

    def _keep(self, names: frozenset[str] | tuple[str, ...] | None) -> None:
        """Stop dropping these message types (None: all)."""
        if self._receiver is None:
            return
        if names is None:
            self._receiver.drop_ids.clear()
        else:
            self._receiver.drop_ids.difference_update(self._known_ids(names))

    def _run_job(self, fn: Callable[[], None]) -> None:
        """Run a blocking follow-up off the receiver (which must keep reading for it to finish)."""
        if self._jobs is None:
            self._jobs = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="mavlink-jobs")
        with contextlib.suppress(RuntimeError):  # shut down: closing
            self._jobs.submit(fn)

    def _check_connection(self) -> None:
        """On the receiver, after each read: is the autopilot's HEARTBEAT still coming?"""
        last = self._tracker.last_heartbeat_s
        alive = last is not None and time.monotonic() - last <= self.config.heartbeat_timeout_s
        if alive and not self._connected and last is not None and self.autopilot is not None:
            if self._rates.total > 0 and self._had_connection:
                self._reconnects += 1
                log.warning("link to system %s back", self.target_system)
                self._run_job(self.request_streams)
            self._had_connection = True
        elif not alive and self._connected:
            log.warning(
                "link to system %s lost (no HEARTBEAT for %.1f s)",
                self.target_system,
                self.config.heartbeat_timeout_s,
            )
        self._connected = alive
        if alive:
            self._check_streams()

    _had_connection = False

    def _handle(self, msg: Any, rx_realtime_s: float | None = None) -> None:
        """One decoded message, on the receiver thread (``rx_realtime_s``: its datagram's kernel stamp)."""
        mtype = msg.get_type()
        src = msg.get_srcSystem()
        if self.autopilot is None and self._refused is None and self._is_autopilot_heartbeat(msg):
            self._detect(msg)
        if self.target_system is None or src != self.target_system:
            self.waiters.dispatch(msg)
            return
        self._rates.count(mtype)
        self._streams.count(mtype)
        self._loss.observe(msg.get_srcComponent(), msg.get_seq())
        from_autopilot = msg.get_srcComponent() == self.config.autopilot_component
        if from_autopilot:
            self._last_autopilot_frame_s = time.monotonic()
        if mtype != "HEARTBEAT" or from_autopilot:
            received_s = None
            if mtype == "GLOBAL_POSITION_INT" and rx_realtime_s is not None:
                received_s = rx_stamps.to_monotonic(rx_realtime_s)
            with self._state_lock:
                change = self._tracker.update(msg, received_s)
            if change is not None:
                self._home_changed(change)
        if mtype == "HEARTBEAT" and from_autopilot:
            self._watch_arming(bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED))
            self._watch_mode()
            if not self._connected:  # the heartbeat that ends a loss: counted now, as health() sees it
                self._check_connection()
        elif mtype == "GLOBAL_POSITION_INT":
            self.position_updates += 1
            watcher = self._position_watcher
            if watcher is not None and from_autopilot:
                try:
                    watcher()
                except Exception:
                    log.exception("position watcher failed")
        self.waiters.dispatch(msg)
        with self._sub_lock:
            subs = list(self._subscribers)
        for types, cb in subs:
            if types is None or mtype in types:
                try:
                    cb(msg)
                except Exception:
                    log.exception("subscriber failed on %s", mtype)

    def _watch_arming(self, armed: bool) -> None:
        """On arming both stacks move home to where the vehicle stands: ask for the new HOME_POSITION at once
        rather than wait for the stream (up to 2 s on PX4's Onboard link)."""
        if armed and not self._armed:
            self._run_job(self._request_home_after_arming)
        self._armed = armed

    def _request_home_after_arming(self) -> None:
        self.request_home(timeout_s=1.0)

    def _home_changed(self, change: HomeChange) -> None:
        source = self._tracker.home.source or "?"
        if change.warn:
            log.warning("%s", change.text(source) + (" (the configured home moved with it)"
                                                     if source == SOURCE_CONFIGURED else ""),
                        extra={"event": "home_changed"})
        else:
            log.info("%s", change.text(source))
        for cb in list(self.on_home_changed):
            try:
                cb(change)
            except Exception:
                log.exception("on_home_changed callback failed")

    def _detect(self, hb: Any) -> None:
        try:
            ap = autopilot_for(int(hb.autopilot))
        except VehicleLinkError as exc:
            log.error("%s", exc)
            self._refused = exc
            return
        self.autopilot = ap
        self.target_system = hb.get_srcSystem()
        self._tracker.mode_namer = ap.mode_name
        if self.config.source_system is None:
            self._mav.srcSystem = self.target_system  # the companion is a component of this drone
        log.info("autopilot %s, system %d", ap.name, self.target_system)

    def _watch_mode(self) -> None:
        if not self._in_control or self.autopilot is None:
            return
        st = self._tracker.snapshot()
        if self.autopilot.in_our_mode(st):
            return
        self._in_control = False
        self.streamer.stop_moving()
        self.streamer.stop(wait=False)  # the receiver must not wait for the streamer's thread
        if time.monotonic() < self._expect_mode_change_until:
            return
        # the system_status of the heartbeat that carried the new mode: the autopilot's failsafe or a person
        lost = self.takeover = ControlLost(st.mode, st.system_status)
        log.warning("vehicle switched to %s (system_status %s) by %s: stopped commanding; not switching back",
                    st.mode, lost.status_name, "its own failsafe" if lost.by_failsafe else "someone else")
        for cb in list(self.on_control_lost):
            try:
                cb(lost)
            except Exception:
                log.exception("on_control_lost callback failed")

