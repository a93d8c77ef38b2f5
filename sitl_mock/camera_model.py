"""The zoom camera: focal length that moves at a finite rate, zoom types, field of view."""

from __future__ import annotations

import math

from .config import CameraConfig

ZOOM_TYPE_STEP = 0
ZOOM_TYPE_CONTINUOUS = 1
ZOOM_TYPE_RANGE = 2
ZOOM_TYPE_FOCAL_LENGTH = 3
ZOOM_TYPE_HORIZONTAL_FOV = 4

# COMMAND_ACK results
ACCEPTED, DENIED, UNSUPPORTED = 0, 2, 3


class CameraModel:
    """Zoom lens state. Zoom percent is linear in focal length: 0 % = focal_min, 100 % = focal_max."""

    def __init__(self, cfg: CameraConfig) -> None:
        if not (0.0 < cfg.focal_min_mm <= cfg.focal_mm <= cfg.focal_max_mm):
            raise ValueError("camera needs 0 < focal_min <= focal <= focal_max")
        self.cfg = cfg
        self.focal_mm = cfg.focal_mm
        self.target_mm = cfg.focal_mm
        self.continuous = 0  # -1 zoom out, +1 zoom in
        self.settled_pending = False  # a move just finished: send CAMERA_SETTINGS once

    @property
    def zoom_pct(self) -> float:
        c = self.cfg
        span = c.focal_max_mm - c.focal_min_mm
        return 0.0 if span <= 0 else 100.0 * (self.focal_mm - c.focal_min_mm) / span

    def _pct_to_mm(self, pct: float) -> float:
        c = self.cfg
        return c.focal_min_mm + (c.focal_max_mm - c.focal_min_mm) * pct / 100.0

    def hfov_rad(self) -> float:
        return 2.0 * math.atan(self.cfg.sensor_h_mm / (2.0 * self.focal_mm))

    def vfov_rad(self) -> float:
        return 2.0 * math.atan(self.cfg.sensor_v_mm / (2.0 * self.focal_mm))

    def command_zoom(self, zoom_type: int, value: float) -> int:
        """MAV_CMD_SET_CAMERA_ZOOM; returns the MAV_RESULT."""
        c = self.cfg
        if not math.isfinite(value):
            return DENIED
        if zoom_type == ZOOM_TYPE_CONTINUOUS:
            self.continuous = 0 if value == 0 else (1 if value > 0 else -1)
            if self.continuous == 0:
                self.target_mm = self.focal_mm
            return ACCEPTED
        if zoom_type == ZOOM_TYPE_RANGE:
            if not 0.0 <= value <= 100.0:
                return DENIED
            target = self._pct_to_mm(value)
        elif zoom_type == ZOOM_TYPE_STEP:
            target = min(c.focal_max_mm, max(c.focal_min_mm, self.target_mm + value * 0.1 *
                                             (c.focal_max_mm - c.focal_min_mm)))
        elif zoom_type == ZOOM_TYPE_FOCAL_LENGTH:
            if not c.focal_length_zoom:
                return UNSUPPORTED
            if not c.focal_min_mm <= value <= c.focal_max_mm:
                return DENIED
            target = value
        elif zoom_type == ZOOM_TYPE_HORIZONTAL_FOV:
            if not c.focal_length_zoom:
                return UNSUPPORTED
            if not 0.0 < value < 180.0:
                return DENIED
            target = c.sensor_h_mm / (2.0 * math.tan(math.radians(value) / 2.0))
            if not c.focal_min_mm <= target <= c.focal_max_mm:
                return DENIED
        else:
            return UNSUPPORTED
        self.continuous = 0
        self.target_mm = target
        return ACCEPTED

    def step(self, dt: float) -> None:
        c = self.cfg
        max_step = c.zoom_rate_mm_s * dt
        if self.continuous:
            self.target_mm = c.focal_max_mm if self.continuous > 0 else c.focal_min_mm
        d = self.target_mm - self.focal_mm
        if d == 0.0:
            return
        if abs(d) <= max_step:
            self.focal_mm = self.target_mm
            self.settled_pending = True
            if self.continuous:
                self.continuous = 0
        else:
            self.focal_mm += math.copysign(max_step, d)
