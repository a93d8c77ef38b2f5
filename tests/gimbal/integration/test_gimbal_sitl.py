"""Gimbal manager and camera clients against the real sitl_mock: pointing checked against the model's own
CAMERA_FOV_STATUS, zoom, arbitration, 2-axis gimbal."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
import pytest

from companion.coverage.camera import CameraSpec, CameraState, footprint_corners
from companion.vehicle import GimbalError, VehicleLink
from gimbal.camera import CameraClient
from gimbal.manager import GimbalManagerClient
from gimbal.mapping import quat_to_matrix
from tests.harness import open_link, start_vehicle_model, wait_until

ALTITUDE_M = 40.0


def fov_corners_at(fov: Any, x: float, y: float, z: float) -> np.ndarray:
    """Ground corners from CAMERA_FOV_STATUS's earth-frame q, hfov, vfov (deg), camera at (x, y, z) ENU."""
    r = quat_to_matrix(tuple(float(v) for v in fov.q))  # type: ignore[arg-type]
    th, tv = math.tan(math.radians(fov.hfov) / 2), math.tan(math.radians(fov.vfov) / 2)
    pts = []
    for dy, dz in ((-th, -tv), (th, -tv), (th, tv), (-th, tv)):
        n, e, d = r @ np.array([1.0, dy, dz])
        assert d > 0, "corner ray misses the ground"
        pts.append((x + z / d * e, y + z / d * n))
    return np.array(pts)


class FovWatch:
    """The newest CAMERA_FOV_STATUS with its arrival time."""

    def __init__(self, link: VehicleLink) -> None:
        self.msg: Any = None
        self.t = 0.0
        self.event = threading.Event()
        link.subscribe(("CAMERA_FOV_STATUS",), self._on)

    def _on(self, m: Any) -> None:
        self.msg, self.t = m, time.monotonic()
        self.event.set()

    def fresh(self, after_s: float, timeout_s: float = 3.0) -> Any:
        wait_until(lambda: self.t > after_s, timeout_s, message="no CAMERA_FOV_STATUS")
        return self.msg


def turn_to(link: VehicleLink, heading_rad: float, timeout_s: float = 15.0) -> None:
    """Yaw with yaw-rate setpoints (a P controller) until the heading is reached, then stop."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        h = link.state().heading_rad or 0.0
        err = math.remainder(heading_rad - h, 2 * math.pi)
        if abs(err) < 0.01:
            break
        link.set_velocity(0.0, 0.0, 0.0, max(-0.8, min(0.8, 1.5 * err)))
        time.sleep(0.05)
    link.set_velocity(0.0, 0.0, 0.0, 0.0)
    wait_until(lambda: abs(link.state().yaw_rate_rad_s or 0.0) < 0.005, 3.0)


def check_pointing(
    link: VehicleLink, g: GimbalManagerClient, watch: FovWatch, spec: CameraSpec, pan: float, tilt: float
) -> float:
    """Command pan/tilt; return the largest corner distance (m) between our model and the vehicle's FOV."""
    sent_pan, sent_tilt = g.set_target(pan, tilt)
    assert g.wait_settled(sent_pan, sent_tilt, tol_rad=0.002, timeout_s=6.0) is not None, (pan, tilt)
    fov = watch.fresh(time.monotonic())
    heading = link.state().heading_rad or 0.0
    focal = spec.sensor_width_mm / (2 * math.tan(math.radians(fov.hfov) / 2))
    ours = footprint_corners(spec, CameraState(0.0, 0.0, ALTITUDE_M, heading, sent_pan, sent_tilt, focal))
    assert ours is not None
    theirs = fov_corners_at(fov, 0.0, 0.0, ALTITUDE_M)
    return float(np.max(np.linalg.norm(ours - theirs, axis=1)))


@pytest.mark.timeout(120)
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_pointing_matches_vehicle_fov_status(autopilot: str) -> None:
    deg = math.radians
    if autopilot == "px4":  # 3-axis: roll ±45°, pitch −120..30° -> pan −30..85°, tilt ±45°
        combos = [(0, 0), (-30, 0), (25, 25), (0, -45), (-20, 30), (60, 60)]  # (60, 60) is clamped
        headings = [0.0, -150.0]  # north, and a heading that turns the footprint past 90° (each turn: ~4 s)
    else:  # ArduPilot: pitch/yaw only (roll forced 0), pitch −90..25° -> pan 0..85°, tilt 0
        combos = [(0, 0), (20, 0), (45, 0), (-20, 0), (30, 30)]
        headings = [0.0, -120.0]
    with start_vehicle_model(autopilot) as sitl, open_link(sitl) as link:
        g = GimbalManagerClient(link)
        cam = CameraClient(link)
        spec = cam.discover()
        assert (spec.sensor_width_mm, spec.sensor_length_mm) == (5.0, 3.0)
        limits = g.discover()
        assert ("tilt" in g.drivable_variables) == (autopilot == "px4")
        assert limits.has_roll == (autopilot == "px4")
        g.take_control()
        watch = FovWatch(link)
        # each check waits for a status sent after the gimbal settled: at 10 Hz, not the camera's default 2 Hz
        link.set_message_interval("CAMERA_FOV_STATUS", 10.0, target_component=100)
        link.check_failsafe(override=True)
        link.takeoff(3.0, timeout_s=30.0)
        worst = 0.0
        for heading in headings:
            turn_to(link, deg(heading))
            for pan, tilt in combos:
                worst = max(worst, check_pointing(link, g, watch, spec, deg(pan), deg(tilt)))
        assert worst < 0.5, f"worst corner mismatch {worst:.3f} m"
        if autopilot == "ardupilot":
            assert g.set_target(deg(30), deg(30))[1] == 0.0  # tilt held at 0 on a 2-axis gimbal
        rb = g.readback()
        assert rb is not None
        g.close()
        link.land()


@pytest.mark.timeout(60)
def test_arbitration_another_component_takes_the_gimbal() -> None:
    from pymavlink import mavutil

    with start_vehicle_model("px4") as sitl, open_link(sitl) as link:
        g = GimbalManagerClient(link)
        lost: list[tuple[int, int]] = []
        g.on_control_lost.append(lost.append)
        g.take_control()
        g.set_target(0.2, 0.0)
        wait_until(lambda: g.setpoints_sent > 5, 3.0)
        other = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{sitl.vehicle_port}", source_system=255, source_component=190
        )
        try:
            other.mav.command_long_send(1, 1, 1001, 0, -2, -2, -1, -1, 0, 0, 0)  # "me" as primary
            wait_until(lambda: not g.in_control, 3.0)
        finally:
            other.close()
        assert g.lost_to == (255, 190) and lost == [(255, 190)]
        n = g.setpoints_sent
        time.sleep(0.5)
        assert g.setpoints_sent == n  # stopped commanding at once
        with pytest.raises(GimbalError, match="255"):
            g.set_target(0.0, 0.0)
        g.close()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("range_only", [False, True])
def test_zoom_by_focal_length_and_range_fallback(range_only: bool) -> None:
    extra = ["--focal-range", "2,50"] + (["--camera-range-zoom-only"] if range_only else [])
    with start_vehicle_model("px4", extra=extra) as sitl, open_link(sitl) as link:
        cam = CameraClient(link, focal_range_mm=(2.0, 50.0))
        cam.discover()
        assert cam.focal_mm == pytest.approx(8.0)
        assert cam.set_focal(20.0)
        assert cam.use_range_zoom == range_only
        wait_until(lambda: cam.focal_mm is not None and abs(cam.focal_mm - 20.0) < 0.05, 5.0)
        n = cam.zoom_commands_sent
        assert not cam.set_focal(20.03)  # too small a change: nothing sent
        assert cam.set_focal(60.0)  # clamped to the range
        assert cam.zoom_commands_sent == n + 1 and cam.last_sent_mm == 50.0
        wait_until(lambda: cam.focal_mm is not None and abs(cam.focal_mm - 50.0) < 0.05, 5.0)
        cam.close()
