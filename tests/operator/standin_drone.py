"""A stand-in drone for the operator tests: a DroneMeshNode that publishes a fixed state (10 Hz) and a
status (every 0.2 s, carrying the density version it holds), and acknowledges commands.

    python tests/operator/standin_drone.py --id 2 --config '{"swarm": "t", ...}' [--refuse land] [--no-ack]

Prints one JSON line per event: {"ready": id}, {"density": [epoch, counter]}, {"view_angle": {...}},
{"cmd": action}. Runs until SIGTERM or stdin closes.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading

from mesh import CameraSpec, CommandReceived, ConfigChanged, DroneMeshNode, MeshConfig, ViewAngleChanged

ORIGIN = (47.397742, 8.545594, 488.0)  # paper-case-2's [origin]


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--id", type=int, required=True)
    p.add_argument("--config", required=True, help="MeshConfig as JSON")
    p.add_argument("--refuse", action="append", default=[], help="refuse this action (repeatable)")
    p.add_argument("--no-ack", action="store_true", help="never answer commands (a silent drone)")
    a = p.parse_args()
    cfg = MeshConfig.from_dict(json.loads(a.config))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())

    def wait_eof() -> None:
        sys.stdin.read()
        stop.set()

    threading.Thread(target=wait_eof, daemon=True).start()
    x, y, h = 10.0 * a.id, -5.0 * a.id, 8.0
    fp = [(x - h, y - h), (x + h, y - h), (x + h, y + h), (x - h, y + h)]
    cam = CameraSpec(3.0, 5.0, 640, 480)
    mode = "ready"
    with DroneMeshNode(cfg, a.id, origin=ORIGIN) as node:
        print(json.dumps({"ready": a.id}), flush=True)
        ticks = 0
        while not stop.wait(0.1):
            ticks += 1
            node.publish_state(x=x, y=y, z=40.0 + a.id, yaw=math.radians(30.0), pan=0.0, tilt=0.0, focal_mm=8.0,
                               vx=0.0, vy=0.0, vz=0.0, speed_limit_m_s=5.0, footprint=fp, camera=cam, force=True)
            for ev in node.events.drain():
                if isinstance(ev, ConfigChanged):
                    print(json.dumps({"density": list(ev.config.version)}), flush=True)
                elif isinstance(ev, ViewAngleChanged):
                    va = ev.config
                    print(json.dumps({"view_angle": {"yaw": va.yaw, "pan": va.pan, "tilt": va.tilt,
                                                     "gain": va.gain}}), flush=True)
                elif isinstance(ev, CommandReceived):
                    act = ev.command.action
                    print(json.dumps({"cmd": act}), flush=True)
                    if not a.no_ack:
                        ok = act not in a.refuse
                        node.ack(ev.command, accepted=ok, detail="" if ok else f"{act} refused by test")
                        mode = act if ok else mode
            if ticks % 2 == 0:
                node.publish_status(mode, cost_share=100.0 * a.id, gradient_norm=1.0,
                                    link={"mavlink_age_s": 0.1, "neighbours": 2.0}, force=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
