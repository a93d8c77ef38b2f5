"""A minimal companion for tests: a DroneMeshNode publishing a fixed state at its state rate.

    python tests/mesh/drone_proc.py --id 2 --config '{"swarm": "t", ...}' --x 10 --half 6
Prints one JSON line per report period: coverage and avoidance neighbour ids, alive ids,
density config version, drop counters. Runs until SIGTERM or stdin closes.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

from mesh import CameraSpec, DroneMeshNode, MeshConfig


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--id", type=int, required=True)
    p.add_argument("--config", required=True, help="MeshConfig as JSON")
    p.add_argument("--origin", default="47.397742,8.545594,488.0")
    p.add_argument("--x", type=float, default=0.0)
    p.add_argument("--y", type=float, default=0.0)
    p.add_argument("--half", type=float, default=10.0, help="footprint half-width, m")
    p.add_argument("--report-s", type=float, default=0.1)
    p.add_argument("--radius", type=float, default=1000.0, help="avoidance detection radius, m")
    a = p.parse_args()
    cfg = MeshConfig.from_dict(json.loads(a.config))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())

    def wait_eof() -> None:
        sys.stdin.read()
        stop.set()

    threading.Thread(target=wait_eof, daemon=True).start()
    origin = tuple(float(v) for v in a.origin.split(","))
    h = a.half
    fp = [(a.x - h, a.y - h), (a.x + h, a.y - h), (a.x + h, a.y + h), (a.x - h, a.y + h)]
    cam = CameraSpec(3.0, 5.0, 640, 480)
    with DroneMeshNode(cfg, a.id, origin=origin) as node:
        print(json.dumps({"ready": a.id}), flush=True)
        next_report = 0.0
        while not stop.wait(1.0 / cfg.state_rate_hz):
            node.publish_state(x=a.x, y=a.y, z=40.0, yaw=0.0, pan=0.0, tilt=0.0, focal_mm=8.0, vx=0.0,
                               vy=0.0, vz=0.0, speed_limit_m_s=5.0, footprint=fp, camera=cam, force=True)
            if time.monotonic() >= next_report:
                next_report = time.monotonic() + a.report_s
                now = node.now()
                d = node.density
                print(json.dumps({
                    "id": a.id,
                    "coverage": [n.drone_id for n in node.neighbours.coverage_neighbours(fp, now)],
                    "avoid": [[n.drone_id, round(n.uncertainty_m, 2)] for n in
                              node.neighbours.avoidance_neighbours((a.x, a.y, 40.0), a.radius, now)],
                    "alive": sorted(node.neighbours.alive_ids()),
                    "density": list(d.version) if d else None,
                    "drops": node.drops.snapshot(),
                }), flush=True)
            for _ in node.events.drain():
                pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
