"""The camera model (``sitl_mock.camera_model``): zoom."""

from __future__ import annotations

import math

import pytest

from sitl_mock.camera_model import CameraModel
from sitl_mock.config import CameraConfig


def test_camera_model_zoom() -> None:
    cam = CameraModel(CameraConfig(zoom_rate_mm_s=10.0))
    assert cam.command_zoom(3, 28.0) == 0
    cam.step(1.0)
    assert cam.focal_mm == pytest.approx(18.0)
    cam.step(5.0)
    assert cam.focal_mm == pytest.approx(28.0)
    assert cam.zoom_pct == pytest.approx(100 * 27 / 99)
    assert cam.command_zoom(4, math.degrees(2 * math.atan(5 / 20))) == 0  # hfov for 10 mm
    cam.step(10.0)
    assert cam.focal_mm == pytest.approx(10.0)
    assert cam.command_zoom(9, 1.0) == 3
