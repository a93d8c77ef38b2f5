"""The vehicle model (``python -m sitl_mock``) as a real child process on free loopback ports.

``start_vehicle_model`` starts it and waits for its READY line; the ``vehicle_model`` fixture (one
vehicle model per test, parametrisable indirectly with a dict of ``start_vehicle_model``'s keywords) and
the ``vehicle_models`` factory fixture (any number per test) stop every one by pid when the test ends;
``with start_vehicle_model(...) as vm:`` does the same in a test's body, and ``open_link`` opens the
vehicle link to it.
Every UDP port comes from ``companion.sim.procs.free_udp_block`` (never one handed out twice)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from companion.sim.procs import free_udp_block
from tests.harness.proc import ChildProcess

#: sitl_mock's default home (its --home)
HOME = (47.397742, 8.545594, 488.0)
#: vehicle parameters for a quick take-off in tests that fly a whole mission: each stack's climb limit at
#: 5 m/s (PX4 caps MPC_TKO_SPEED at MPC_Z_VEL_MAX_UP, whose default is 3; both stay within their ranges)
FAST_CLIMB_PX4: dict[str, float] = {"MPC_TKO_SPEED": 5.0, "MPC_Z_VEL_MAX_UP": 5.0}
FAST_CLIMB_ARDUPILOT: dict[str, float] = {"WPNAV_SPEED_UP": 500.0}


def sitl_param_args(params: Mapping[str, float]) -> list[str]:
    """``ptzcov sim``'s ``--sitl-param NAME=VALUE`` arguments for these parameters."""
    return [a for k, v in params.items() for a in ("--sitl-param", f"{k}={v:g}")]


@dataclass
class VehicleModel:
    """A running vehicle model: vehicle i sends to ``ports[i]`` (the companion's or GCS's udpin port) from
    ``local_ports[i]``; ``control_port`` is its JSON test control port (0: off)."""

    child: ChildProcess
    autopilot: str
    ports: list[int]
    local_ports: list[int]
    control_port: int
    ready_line: str
    args: list[str] = field(default_factory=list)

    @property
    def port(self) -> int:
        """The first vehicle's client port (we listen here)."""
        return self.ports[0]

    @property
    def vehicle_port(self) -> int:
        """The first vehicle's own port (it sends from here)."""
        return self.local_ports[0]

    @property
    def proc(self) -> Any:
        return self.child.proc

    @property
    def pid(self) -> int:
        return self.child.pid

    def connection(self, i: int = 0) -> str:
        """The vehicle link's connection string to vehicle ``i``."""
        return f"udpin://127.0.0.1:{self.ports[i]}"

    def control(self) -> Any:
        """A ``sitl_mock.control.ControlClient`` on the control port (close it, or use ``with``)."""
        from sitl_mock.control import ControlClient

        assert self.control_port, "started with control=False"
        return ControlClient(self.control_port)

    def stop(self, grace_s: float = 5.0) -> int | None:
        return self.child.stop(grace_s)

    def __enter__(self) -> VehicleModel:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def link_config(self, i: int = 0, **kw: Any) -> Any:
        """A ``companion.vehicle.LinkConfig`` for vehicle ``i`` (origin: the model's default home)."""
        from companion.vehicle import GeodeticOrigin, LinkConfig

        return LinkConfig(self.connection(i), GeodeticOrigin(*HOME), **kw)


@contextlib.contextmanager
def open_link(vm: VehicleModel, i: int = 0, **kw: Any) -> Iterator[Any]:
    """A ``companion.vehicle.VehicleLink`` to vehicle ``i`` (``LinkConfig`` keywords ``kw``), opened and
    closed on the way out."""
    from companion.vehicle import VehicleLink

    link = VehicleLink(vm.link_config(i, **kw))
    try:
        link.open(timeout_s=10.0)
        yield link
    finally:
        link.close()


def start_vehicle_model(autopilot: str = "px4", instances: int = 1, params: Mapping[str, object] | None = None,
                        speed: float | None = None, extra: Sequence[str] = (), control: bool = True,
                        local_port_base: int | None = None, log_path: Path | None = None,
                        ready_timeout_s: float = 30.0) -> VehicleModel:
    """Start ``python -m sitl_mock`` (``instances`` vehicles of ``autopilot`` flavour, px4 or ardupilot) on
    fresh ports, no GCS link, with parameter overrides ``params`` (NAME: value, ``--param``), clock scale
    ``speed`` and any other ``extra`` options; the vehicles send from ``local_port_base`` + i (None: a fresh
    block; 0: any port). Waits for READY; a start-up failure raises with the model's log tail."""
    import sys

    base = free_udp_block(instances)
    local = free_udp_block(instances) if local_port_base is None else local_port_base
    control_port = free_udp_block(1) if control else 0
    args = ["--instances", str(instances), "--autopilot", autopilot, "--base-port", str(base),
            "--local-port-base", str(local), "--gcs-port", "0", "--control-port", str(control_port)]
    if speed is not None:
        args += ["--speed", f"{speed:g}"]
    if autopilot == "ardupilot":  # flown without a transmitter (docs/vehicle.md); ``params`` may override
        params = {"FS_THR_ENABLE": 0, **(params or {})}
    for k, v in (params or {}).items():
        args += ["--param", f"{k}={v}"]
    args += list(extra)
    child = ChildProcess([sys.executable, "-m", "sitl_mock", *args], name=f"sitl_mock-{autopilot}",
                         log_path=log_path)
    try:
        line = child.wait_ready("READY", ready_timeout_s)
    except BaseException:
        child.stop()
        raise
    return VehicleModel(child, autopilot, list(range(base, base + instances)),
                        [local + i if local else 0 for i in range(instances)], control_port, line, args)


@pytest.fixture
def vehicle_models(tmp_path: Path) -> Iterator[Callable[..., VehicleModel]]:
    """A factory of vehicle models (``start_vehicle_model``'s keywords); each one is stopped by pid when
    the test ends. Logs in the test's ``tmp_path``."""
    started: list[VehicleModel] = []

    def factory(**kw: Any) -> VehicleModel:
        kw.setdefault("log_path", tmp_path / f"sitl_mock-{len(started)}.log")
        vm = start_vehicle_model(**kw)
        started.append(vm)
        return vm

    try:
        yield factory
    finally:
        for vm in reversed(started):
            vm.stop()


@pytest.fixture
def vehicle_model(request: pytest.FixtureRequest, vehicle_models: Callable[..., VehicleModel]) -> VehicleModel:
    """One vehicle model for the test: ``start_vehicle_model``'s keywords from indirect parametrisation
    (``@pytest.mark.parametrize("vehicle_model", [{"autopilot": "ardupilot", "speed": 2}], indirect=True)``;
    a bare string is the autopilot flavour), else a PX4 vehicle at real time."""
    kw = getattr(request, "param", None) or {}
    if isinstance(kw, str):
        kw = {"autopilot": kw}
    return vehicle_models(**kw)
