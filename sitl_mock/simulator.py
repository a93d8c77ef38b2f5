"""Many vehicles in one asyncio loop: one tick for all, one non-blocking UDP socket per link.

Use it in-process::

    sim = Simulator([VehicleConfig(instance=0, target_port=p)], SimConfig())
    sim.start_in_thread()        # returns when every socket is bound
    ...
    sim.stop()

or ``await sim.run()`` inside your own event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import threading
import time
from collections.abc import Callable
from typing import IO, Any

from .config import SimConfig, VehicleConfig
from .geometry import LocalTangentPlane
from .link import Link
from .vehicle import Vehicle


class Clock:
    """Sim time = speed x wall time since start (as PX4_SIM_SPEED_FACTOR scales PX4 SITL)."""

    def __init__(self, speed: float) -> None:
        self.speed = speed
        self.t0 = time.monotonic()

    def __call__(self) -> float:
        return (time.monotonic() - self.t0) * self.speed


class TickStats:
    """Lateness of the simulator tick (wall seconds), for the benchmark and the control interface."""

    def __init__(self) -> None:
        self.lateness: list[float] = []
        self.step_cost: list[float] = []
        self.ticks = 0

    def add(self, late_s: float, cost_s: float) -> None:
        self.ticks += 1
        if len(self.lateness) < 200_000:
            self.lateness.append(late_s)
            self.step_cost.append(cost_s)


class Simulator:
    """Hosts vehicles, their links, the control interface and the truth recorder on one event loop."""

    def __init__(self, vehicles: list[VehicleConfig], sim: SimConfig | None = None) -> None:
        if not vehicles:
            raise ValueError("at least one vehicle")
        self.sim = sim or SimConfig()
        self.clock = Clock(self.sim.speed)
        v0 = vehicles[0]
        self.origin = LocalTangentPlane(v0.home_lat_deg, v0.home_lon_deg, v0.home_alt_m)
        self.vehicles = [Vehicle(c, self.sim, self.clock, self.origin) for c in vehicles]
        self.stats = TickStats()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._transports: list[asyncio.BaseTransport] = []
        self._truth_file: IO[str] | None = None
        self.control_port = self.sim.control_port
        self.error: BaseException | None = None

    # ---- lifecycle ------------------------------------------------------------------------------
    async def _open_links(self) -> None:
        loop = asyncio.get_running_loop()
        for v in self.vehicles:
            c = v.cfg
            shared = c.gcs_shared and c.gcs_port
            pairs = [("api", (c.host, c.target_port), c.local_port)]
            if c.gcs_port and not shared:
                pairs.append(("gcs", (c.host, c.gcs_port), c.gcs_local_port))
            for name, remote, local in pairs:
                link = Link(name, remote, v.faults, v.rng, self.clock, v.handle,
                            v.firmware.signing_key(self.sim.signing_key), v.firmware.accepts_unsigned,
                            mirror=(c.host, c.gcs_port) if shared else None)
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.setblocking(False)
                sock.bind((c.host, local))
                transport, _ = await loop.create_datagram_endpoint(lambda lk=link: lk, sock=sock)  # type: ignore[misc]
                self._transports.append(transport)
                v.attach(link)
        if self.sim.control_port >= 0 and self.sim.control_port != 0:
            from .control import ControlServer

            transport, _ = await loop.create_datagram_endpoint(
                lambda: ControlServer(self), local_addr=("127.0.0.1", self.sim.control_port))
            self._transports.append(transport)
            self.control_port = transport.get_extra_info("sockname")[1]

    async def run(self, on_ready: Callable[[], None] | None = None) -> None:
        """Run until :meth:`stop` (or cancellation)."""
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        try:
            await self._open_links()
            if self.sim.truth_path:
                self._truth_file = open(self.sim.truth_path, "a", buffering=1)  # noqa: SIM115
            self._ready.set()
            if on_ready is not None:
                on_ready()
            await self._tick_loop()
        finally:
            for tr in self._transports:
                tr.close()
            if self._truth_file is not None:
                self._truth_file.close()
            self._ready.set()

    async def _tick_loop(self) -> None:
        assert self._stop is not None
        speed = self.sim.speed
        period = max(1.0 / (self.sim.tick_hz * speed), 0.004)  # wall seconds
        truth_period = 1.0 / self.sim.truth_rate_hz if self.sim.truth_rate_hz > 0 else 0.0
        next_truth = 0.0
        last_t = self.clock()
        next_wall = time.monotonic()
        while not self._stop.is_set():
            now_wall = time.monotonic()
            late = now_wall - next_wall
            t = self.clock()
            dt = min(t - last_t, 0.1 * speed)  # a stalled loop does not teleport vehicles
            last_t = t
            t0 = time.perf_counter()
            for v in self.vehicles:
                v.step(t, dt)
            if self._truth_file is not None and truth_period and t >= next_truth:
                next_truth = t + truth_period
                for v in self.vehicles:
                    self._truth_file.write(json.dumps(v.truth(), separators=(",", ":")) + "\n")
            self.stats.add(max(0.0, late), time.perf_counter() - t0)
            next_wall += period
            delay = next_wall - time.monotonic()
            if delay < -period:  # far behind: don't try to catch up with a burst
                next_wall = time.monotonic()
                delay = 0.0
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), timeout=max(0.0, delay))

    def stop(self) -> None:
        """Ask the loop to stop (thread-safe) and, if started with :meth:`start_in_thread`, join it."""
        loop, ev = self._loop, self._stop
        if loop is not None and ev is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                loop.call_soon_threadsafe(ev.set)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10.0)
            self._thread = None

    def start_in_thread(self, timeout_s: float = 10.0) -> Simulator:
        """Run on a daemon thread with its own loop; returns once every socket is bound."""

        def target() -> None:
            try:
                asyncio.run(self.run())
            except BaseException as exc:  # surfaced to the caller below
                self.error = exc
                self._ready.set()

        self._thread = threading.Thread(target=target, name="sitl_mock", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError("sitl_mock did not start")
        if self.error is not None:
            raise RuntimeError(f"sitl_mock failed to start: {self.error}") from self.error
        return self

    def __enter__(self) -> Simulator:
        return self.start_in_thread()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # ---- thread-safe access for the in-process API ----------------------------------------------
    def call(self, fn: Callable[[], Any], timeout_s: float = 5.0) -> Any:
        """Run fn on the simulator's loop and return its result (from another thread)."""
        loop = self._loop
        if loop is None:
            return fn()
        if threading.current_thread() is not self._thread:

            async def wrapper() -> Any:
                return fn()

            return asyncio.run_coroutine_threadsafe(wrapper(), loop).result(timeout_s)
        return fn()

    def truth(self, instance: int) -> dict[str, Any]:
        result: dict[str, Any] = self.call(lambda: self.vehicles[instance].truth())
        return result
