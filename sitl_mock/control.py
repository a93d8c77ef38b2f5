"""The test control interface: JSON request/response over UDP on 127.0.0.1:--control-port.

Request: ``{"id": 7, "op": "truth", "instance": 0, ...}``; reply: ``{"id": 7, "ok": true, "result": ...}``
or ``{"id": 7, "ok": false, "error": "..."}``. One datagram each way. Operations:

- ``ping`` -> ``{"instances": N, "t": sim_time, "speed": K}``
- ``truth`` (instance) -> the vehicle's true state (see docs/sitl.md)
- ``truths`` (fields) -> every vehicle's true state at one simulated instant, in instance order, each with
  only ``fields`` (all when left out; one datagram holds 64 vehicles of a dozen fields). Monitors use this:
  32 ``truth`` requests to a loaded simulator span seconds, and distances between such samples are wrong
- ``set_fault`` (instance, loss_pct, latency_ms, jitter_ms, blackout_s, gps_loss, gimbal_stuck,
  drop_ack_for, drop_ack_count, drop_reply_for, drop_reply_count, drop_sent_for, drop_sent_count) -> the
  fault state; keys left out are unchanged. Test faults: ``drop_reply_for`` is a message id whose next
  ``drop_reply_count`` replies to REQUEST_MESSAGE are dropped (the ACK still goes), ``drop_sent_for`` one whose
  next ``drop_sent_count`` sendings are, whatever sends it (-1: all)
- ``clear_faults`` (instance)
- ``pilot_mode`` (instance, mode) -> MAV_RESULT of the takeover (a pilot's mode change)
- ``set_rc`` (instance, present, throttle) -> the transmitter: switched on or off, its throttle stick 0..1
- ``set_param`` (instance, name, value) / ``get_param`` (instance, name)
- ``set_home`` (instance, current | alt_amsl) -> MAV_RESULT and the home AMSL now reported: what a ground
  station's MAV_CMD_DO_SET_HOME does (``current``: here; ``alt_amsl``: at that AMSL, the vehicle's frame)
- ``stats`` -> tick lateness and per-vehicle message counts
"""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import socket
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from . import modes as M

if TYPE_CHECKING:
    from .simulator import Simulator


#: the largest reply sent (one UDP datagram on loopback)
MAX_REPLY_BYTES = 65000


class ControlServer(asyncio.DatagramProtocol):
    """Serves the control operations for one simulator."""

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        req_id: Any = None
        try:
            req = json.loads(data)
            if not isinstance(req, dict):
                raise ValueError("request must be a JSON object")
            req_id = req.get("id")
            reply = {"id": req_id, "ok": True, "result": self._dispatch(req)}
        except Exception as exc:  # every bad request gets an error reply, never a crash
            reply = {"id": req_id, "ok": False, "error": f"{type(exc).__name__}: {exc}"}
        out = json.dumps(reply, default=str).encode()
        if len(out) > MAX_REPLY_BYTES:
            out = json.dumps({"id": req_id, "ok": False, "error": f"reply of {len(out)} bytes is over one datagram "
                                                                  "(ask ``truths`` for fewer fields)"}).encode()
        if self.transport is not None:
            self.transport.sendto(out, addr)

    def _vehicle(self, req: dict[str, Any]) -> Any:
        i = int(req.get("instance", 0))
        if not 0 <= i < len(self.sim.vehicles):
            raise IndexError(f"no instance {i}")
        return self.sim.vehicles[i]

    def _dispatch(self, req: dict[str, Any]) -> Any:
        op = req.get("op")
        if op == "ping":
            return {"instances": len(self.sim.vehicles), "t": self.sim.clock(), "speed": self.sim.sim.speed}
        if op == "stats":
            st = self.sim.stats
            since = int(req.get("since_tick", 0))
            lat = sorted(st.lateness[since:]) or [0.0]
            cost = st.step_cost[since:] or [0.0]
            return {"ticks": st.ticks, "lateness_p50_s": lat[len(lat) // 2],
                    "lateness_p99_s": lat[min(len(lat) - 1, int(0.99 * len(lat)))],
                    "lateness_max_s": lat[-1], "step_cost_mean_s": sum(cost) / len(cost),
                    "sent": [{str(k): n for k, n in v.sent.items()} for v in self.sim.vehicles]}
        if op == "truths":
            fields = req.get("fields")
            if fields is not None and not (isinstance(fields, list) and all(isinstance(f, str) for f in fields)):
                raise ValueError("fields must be a list of names")
            out = []
            for v in self.sim.vehicles:  # one callback of the loop that steps them: one instant
                tr = v.truth()
                out.append(tr if fields is None else {f: tr[f] for f in fields if f in tr})
            return out
        v = self._vehicle(req)
        if op == "truth":
            return v.truth()
        if op == "set_fault":
            f = v.faults
            if "loss_pct" in req:
                f.loss_pct = float(req["loss_pct"])
            if "latency_ms" in req:
                f.latency_ms = float(req["latency_ms"])
            if "jitter_ms" in req:
                f.jitter_ms = float(req["jitter_ms"])
            if "blackout_s" in req:
                f.blackout_until = self.sim.clock() + float(req["blackout_s"])
            if "gps_loss" in req:
                f.gps_loss = bool(req["gps_loss"])
            if "gimbal_stuck" in req:
                f.gimbal_stuck = bool(req["gimbal_stuck"])
            if req.get("drop_ack_for") is not None:
                f.drop_ack_for[int(req["drop_ack_for"])] = int(req.get("drop_ack_count", 1))
            if req.get("drop_reply_for") is not None:
                f.drop_reply_for[int(req["drop_reply_for"])] = int(req.get("drop_reply_count", 1))
            if req.get("drop_sent_for") is not None:
                f.drop_sent_for[int(req["drop_sent_for"])] = int(req.get("drop_sent_count", 1))
            return f.as_dict(self.sim.clock())
        if op == "clear_faults":
            f = v.faults
            f.loss_pct = f.latency_ms = f.jitter_ms = 0.0
            f.blackout_until = -1.0
            f.gps_loss = f.gimbal_stuck = False
            f.drop_ack_for.clear()
            f.drop_reply_for.clear()
            f.drop_sent_for.clear()
            return f.as_dict(self.sim.clock())
        if op == "pilot_mode":
            name = M.mode_by_name(v.cfg.autopilot, str(req["mode"]))
            if name is None:
                raise ValueError(f"unknown mode {req['mode']!r} for {v.cfg.autopilot}")
            return {"result": v.request_mode(name, pilot=True), "mode": v.mode}
        if op == "set_rc":  # a pilot's transmitter switched on or off, or its throttle stick moved
            throttle = float(req.get("throttle", v.rc_throttle))
            if not 0.0 <= throttle <= 1.0:  # checked before anything changes
                raise ValueError(f"set_rc: throttle must be 0..1, got {req['throttle']!r}")
            if "present" in req:
                v.rc_present = bool(req["present"])
            v.rc_throttle = throttle
            return {"present": v.rc_present, "throttle": v.rc_throttle}
        if op == "set_param":
            v.set_param(str(req["name"]), float(req["value"]))
            return {"name": req["name"], "value": v.params[str(req["name"])]}
        if op == "get_param":
            return {"name": req["name"], "value": v.params[str(req["name"])]}
        if op == "set_home":  # as a ground station's MAV_CMD_DO_SET_HOME
            alt = req.get("alt_amsl")
            p = (1.0 if req.get("current") else 0.0, 0.0, 0.0, 0.0, math.nan, math.nan,
                 math.nan if alt is None else float(alt))
            return {"result": v.set_home(p), "home_amsl_reported": v.alt.reported_home_amsl_m}
        raise ValueError(f"unknown op {op!r}")


class ControlError(RuntimeError):
    """The simulator answered with an error."""


class ControlClient:
    """Blocking client for the control interface (tests, ``ptzcov sim``)."""

    def __init__(self, port: int, host: str = "127.0.0.1", timeout_s: float = 2.0) -> None:
        self.addr = (host, port)
        self.timeout_s = timeout_s
        self._ids = itertools.count(1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(timeout_s)

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> ControlClient:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def request(self, op: str, **kw: Any) -> Any:
        """Send one request (retried up to 3 times on timeout) and return its result."""
        req_id = next(self._ids)
        data = json.dumps({"id": req_id, "op": op, **kw}).encode()
        for _ in range(3):
            self.sock.sendto(data, self.addr)
            try:
                while True:
                    raw, _ = self.sock.recvfrom(65535)
                    reply = json.loads(raw)
                    if reply.get("id") == req_id:
                        break
            except TimeoutError:
                continue
            if not reply.get("ok"):
                raise ControlError(reply.get("error"))
            return reply.get("result")
        raise TimeoutError(f"no reply from sitl_mock control port {self.addr[1]}")

    def ping(self) -> dict[str, Any]:
        return self.request("ping")

    def truth(self, instance: int = 0) -> dict[str, Any]:
        return self.request("truth", instance=instance)

    def truths(self, fields: Sequence[str] | None = None) -> list[dict[str, Any]]:
        """Every vehicle's truth at one simulated instant (only ``fields`` of each, if given)."""
        return list(self.request("truths", **({} if fields is None else {"fields": list(fields)})))

    def set_fault(self, instance: int = 0, **faults: Any) -> dict[str, Any]:
        return self.request("set_fault", instance=instance, **faults)

    def clear_faults(self, instance: int = 0) -> dict[str, Any]:
        return self.request("clear_faults", instance=instance)

    def pilot_mode(self, instance: int, mode_name: str) -> dict[str, Any]:
        return self.request("pilot_mode", instance=instance, mode=mode_name)

    def set_rc(self, instance: int, present: bool | None = None, throttle: float | None = None) -> dict[str, Any]:
        """Switch a pilot's transmitter on or off (``present``) or move its throttle stick (0..1)."""
        kw: dict[str, Any] = {}
        if present is not None:
            kw["present"] = present
        if throttle is not None:
            kw["throttle"] = throttle
        return self.request("set_rc", instance=instance, **kw)

    def set_param(self, instance: int, name: str, value: float) -> dict[str, Any]:
        return self.request("set_param", instance=instance, name=name, value=value)

    def get_param(self, instance: int, name: str) -> float:
        return float(self.request("get_param", instance=instance, name=name)["value"])

    def set_home(self, instance: int, current: bool = False, alt_amsl: float | None = None) -> dict[str, Any]:
        """MAV_CMD_DO_SET_HOME as a ground station sends it: the current position, or an AMSL altitude."""
        return self.request("set_home", instance=instance, current=current, alt_amsl=alt_amsl)

    def stats(self, since_tick: int = 0) -> dict[str, Any]:
        return self.request("stats", since_tick=since_tick)
