"""Camera client: CAMERA_INFORMATION -> the paper's camera model, zoom by focal length, read-back.

Use (with an open link: any ``gimbal.link.GimbalLink``, e.g. ``companion.vehicle.VehicleLink``)::

    cam = CameraClient(link, component=100, focal_range_mm=(1.0, 100.0))
    spec = cam.discover()          # CameraSpec from CAMERA_INFORMATION (camera component, else the autopilot)
    cam.set_focal(12.0)            # MAV_CMD_SET_CAMERA_ZOOM, ZOOM_TYPE_FOCAL_LENGTH; if the camera refuses
                                   # it (UNSUPPORTED/DENIED), ZOOM_TYPE_RANGE over focal_range_mm from then on
    cam.focal_mm                   # read back: CAMERA_SETTINGS.zoomLevel over the range, else CAMERA_FOV_STATUS

Zoom commands go out only when the target moved by more than ``min_change_mm`` (or ``min_change_rel``) from
the last one sent: zoom is an acknowledged command, not a stream. The range fallback assumes zoom percent
is linear in focal length (0 % = min, 100 % = max); configure the range your camera really has.

CameraSpec mapping: sensor_size_h (image horizontal, camera x) is the paper's L_w, sensor_size_v is L_l;
resolution_h / resolution_v are N_w / N_l (only their product enters the model).
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

from companion.coverage.camera import CameraSpec
from gimbal.errors import CameraError, LinkCommandError
from gimbal.link import GimbalLink

log = logging.getLogger(__name__)

MAV_CMD_SET_CAMERA_ZOOM = 531
ZOOM_TYPE_RANGE = 2
ZOOM_TYPE_FOCAL_LENGTH = 3
CAMERA_CAP_FLAGS_HAS_BASIC_ZOOM = 64
MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED = 2, 3


def spec_from_information(msg: Any) -> CameraSpec:
    """CameraSpec from CAMERA_INFORMATION; CameraError when the sizes are missing (NaN/0)."""
    h, v = float(msg.sensor_size_h), float(msg.sensor_size_v)
    rh, rv = int(msg.resolution_h), int(msg.resolution_v)
    if not (math.isfinite(h) and math.isfinite(v) and h > 0 and v > 0 and rh > 0 and rv > 0):
        raise CameraError(
            f"CAMERA_INFORMATION lacks sensor size/resolution ({h} x {v} mm, {rh} x {rv} px); "
            "configure the camera model instead"
        )
    return CameraSpec(sensor_length_mm=v, sensor_width_mm=h, pixels_length=rv, pixels_width=rh)


class CameraClient:
    """One MAVLink camera (own component, or proxied by the autopilot). See the module docstring."""

    def __init__(
        self,
        link: GimbalLink,
        component: int = 100,
        camera_device_id: int = 0,
        focal_range_mm: tuple[float, float] | None = None,
        min_change_mm: float = 0.05,
        min_change_rel: float = 0.01,
    ) -> None:
        if focal_range_mm is not None and not (0 < focal_range_mm[0] < focal_range_mm[1]):
            raise ValueError("focal_range_mm must be (min, max) with 0 < min < max")
        self.link = link
        self.component = component
        self.camera_device_id = camera_device_id
        self.focal_range_mm = focal_range_mm
        self.min_change_mm = min_change_mm
        self.min_change_rel = min_change_rel
        self.spec: CameraSpec | None = None
        self.can_zoom = True
        self.use_range_zoom = False
        self.last_sent_mm: float | None = None
        self.zoom_commands_sent = 0
        self._focal_info_mm: float | None = None
        self._focal_settings_mm: float | None = None
        self._focal_fov_mm: float | None = None
        self._settings_event = threading.Event()
        self._unsubscribe = link.subscribe(
            ("CAMERA_SETTINGS", "CAMERA_FOV_STATUS", "CAMERA_INFORMATION"), self._on_message
        )

    def close(self) -> None:
        """Stop listening."""
        self._unsubscribe()

    def discover(self, timeout_s: float = 5.0) -> CameraSpec:
        """CAMERA_INFORMATION from the camera component, else from the autopilot (proxied camera)."""
        errors = []
        for comp in dict.fromkeys((self.component, 1)):
            try:
                info = self.link.request_message("CAMERA_INFORMATION", comp, timeout_s)
            except LinkCommandError as exc:
                errors.append(f"component {comp}: {exc}")
                continue
            self.component = comp
            self.spec = spec_from_information(info)
            self.can_zoom = bool(int(info.flags) & CAMERA_CAP_FLAGS_HAS_BASIC_ZOOM)
            if math.isfinite(info.focal_length) and info.focal_length > 0:
                self._focal_info_mm = float(info.focal_length)
            return self.spec
        raise CameraError("no CAMERA_INFORMATION: " + "; ".join(errors))

    @property
    def focal_mm(self) -> float | None:
        """Read-back focal length (mm): CAMERA_SETTINGS over the range, else CAMERA_FOV_STATUS, else INFO."""
        for v in (self._focal_settings_mm, self._focal_fov_mm, self._focal_info_mm):
            if v is not None:
                return v
        return None

    def _pct(self, focal_mm: float) -> float:
        assert self.focal_range_mm is not None
        lo, hi = self.focal_range_mm
        return 100.0 * (min(max(focal_mm, lo), hi) - lo) / (hi - lo)

    def needs_update(self, focal_mm: float) -> bool:
        """The target differs enough from the last command to send a new one."""
        if self.last_sent_mm is None:
            return True
        d = abs(focal_mm - self.last_sent_mm)
        return d > self.min_change_mm and d > self.min_change_rel * self.last_sent_mm

    def set_focal(self, focal_mm: float, force: bool = False) -> bool:
        """Zoom to ``focal_mm`` (clamped to the focal range if known). Returns False when nothing was sent
        (change too small). Raises CameraError when the camera refuses and no fallback is possible."""
        if not (math.isfinite(focal_mm) and focal_mm > 0):
            raise CameraError(f"bad focal length {focal_mm!r}")
        if not self.can_zoom:
            raise CameraError("camera reports no zoom (CAMERA_CAP_FLAGS_HAS_BASIC_ZOOM unset)")
        if self.focal_range_mm is not None:
            focal_mm = min(max(focal_mm, self.focal_range_mm[0]), self.focal_range_mm[1])
        if not force and not self.needs_update(focal_mm):
            return False
        if not self.use_range_zoom:
            try:
                self.link.command(
                    MAV_CMD_SET_CAMERA_ZOOM, (ZOOM_TYPE_FOCAL_LENGTH, focal_mm, self.camera_device_id), self.component
                )
                self._sent(focal_mm)
                return True
            except LinkCommandError as exc:
                if exc.result not in (MAV_RESULT_UNSUPPORTED, MAV_RESULT_DENIED) or self.focal_range_mm is None:
                    raise CameraError(f"focal-length zoom to {focal_mm:g} mm refused: {exc}") from exc
                log.warning(
                    "camera refused focal-length zoom (%s): using ZOOM_TYPE_RANGE over %s mm", exc, self.focal_range_mm
                )
                self.use_range_zoom = True
        try:
            self.link.command(
                MAV_CMD_SET_CAMERA_ZOOM, (ZOOM_TYPE_RANGE, self._pct(focal_mm), self.camera_device_id), self.component
            )
        except LinkCommandError as exc:
            raise CameraError(f"range zoom to {focal_mm:g} mm refused: {exc}") from exc
        self._sent(focal_mm)
        return True

    def _sent(self, focal_mm: float) -> None:
        self.last_sent_mm = focal_mm
        self.zoom_commands_sent += 1

    def _on_message(self, msg: Any) -> None:
        if msg.get_srcComponent() != self.component:
            return
        t = msg.get_type()
        if t == "CAMERA_SETTINGS":
            z = float(msg.zoomLevel)
            if self.focal_range_mm is not None and math.isfinite(z):
                lo, hi = self.focal_range_mm
                self._focal_settings_mm = lo + (hi - lo) * z / 100.0
            self._settings_event.set()
        elif t == "CAMERA_FOV_STATUS" and self.spec is not None:
            hfov = math.radians(float(msg.hfov))
            if math.isfinite(hfov) and 0 < hfov < math.pi:
                self._focal_fov_mm = self.spec.sensor_width_mm / (2.0 * math.tan(hfov / 2.0))
        elif t == "CAMERA_INFORMATION" and math.isfinite(msg.focal_length) and msg.focal_length > 0:
            self._focal_info_mm = float(msg.focal_length)
