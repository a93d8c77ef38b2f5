"""One benchmark drone: a DroneMeshNode publishing its state at 10 Hz and timing what it receives.

Launched by bench/mesh/run.py; prints one JSON summary line at the end of its window.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from mesh import CameraSpec, DroneMeshNode, MeshConfig
from mesh.events import Event, StateReceived


class TimingSink:
    """Runs in the Zenoh callback thread: stamp each state's age on arrival (HLC now − t)."""

    def __init__(self) -> None:
        self.node: DroneMeshNode | None = None
        self.t0 = self.t1 = 0.0
        self.lat_ms: list[float] = []
        self.received: dict[int, int] = {}

    def put(self, event: Event) -> bool:
        if isinstance(event, StateReceived) and self.node is not None:
            st = event.state
            if self.t0 <= st.t < self.t1:
                self.lat_ms.append((self.node.now() - st.t) * 1000.0)
                self.received[st.drone_id] = self.received.get(st.drone_id, 0) + 1
        return True


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--id", type=int, required=True)
    p.add_argument("--config", required=True)
    p.add_argument("--window", type=float, required=True, help="measurement window, s")
    p.add_argument("--rate", type=float, default=10.0)
    a = p.parse_args()
    cfg = MeshConfig.from_dict(json.loads(a.config))
    sink = TimingSink()
    cam = CameraSpec(3.0, 5.0, 640, 480)
    x = 20.0 * a.id
    fp = [(x - 12, -9), (x + 12, -9), (x + 13, 9), (x - 13, 9)]
    published = 0
    size = 0
    node = DroneMeshNode(cfg, a.id, origin=(47.397742, 8.545594, 488.0), sink=sink, state_events=True,
                         config_refresh_s=0)
    with node:
        sink.node = node
        print(json.dumps({"ready": a.id}), flush=True)
        line = sys.stdin.readline()  # the runner sends the window start once all are ready
        if not line:
            return 1  # the runner has gone
        start = float(line)
        sink.t0, sink.t1 = start, start + a.window
        period = 1.0 / a.rate
        nxt = time.monotonic()
        cpu0 = cpu1 = None
        while True:
            now = node.now()
            if cpu0 is None and now >= sink.t0:
                cpu0 = time.process_time()
            if now >= sink.t1 + 0.5:
                break
            if now >= sink.t1 and cpu1 is None:
                cpu1 = time.process_time()
            st = node.publish_state(x=x, y=0.0, z=40.0, yaw=0.3, pan=0.05, tilt=-0.02, focal_mm=8.0, vx=1.0,
                                    vy=0.5, vz=0.0, speed_limit_m_s=5.0, footprint=fp, camera=cam, force=True)
            assert st is not None
            if sink.t0 <= st.t < sink.t1:
                published += 1
            if not size:
                from mesh.messages import encode
                size = len(encode(st))
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
        out = {"id": a.id, "published": published, "received": sink.received, "lat_ms": sink.lat_ms,
               "cpu_s": (cpu1 or time.process_time()) - (cpu0 or 0.0), "bytes": size,
               "drops": node.drops.snapshot()}
    sys.stdout.write(json.dumps(out) + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
