"""The paper's PTZ camera model (eqs. 1–21) with the corrections and conventions of ``docs/errata.md``.

Frames: the swarm frame is ENU (x east, y north, z up, metres); the ground is the plane z = 0. A ground
vector ``v`` is seen by camera i as ``R_i (v − p_i)`` with ``R_i = R_tilt(ψt) R_pan(ψp) R_yaw(ψr) R_flip``
and ``R_flip = diag(1, −1, −1)``. In the camera frame the optical axis is +z, L_w (sensor width) lies
along camera x and L_l (sensor length) along camera y. A point is inside the field of view when
``e_kᵀ R_i (v − p_i) ≤ 0`` for the four outward face normals e_k (docs/errata.md E1 fixes e_4).

Everything here is pure numpy: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

R_FLIP: FloatArray = np.diag([1.0, -1.0, -1.0])

#: The order of the seven state variables everywhere in the engine.
STATE_VARIABLES: tuple[str, ...] = ("x", "y", "z", "yaw", "pan", "tilt", "focal")


@dataclass(frozen=True)
class CameraSpec:
    """An image sensor and lens. Millimetres for the sensor, pixels for the resolution.

    ``sensor_length_mm`` is the paper's L_l (along camera y, the image's vertical), ``sensor_width_mm``
    its L_w (along camera x, the image's horizontal); ``pixels_length`` is N_l and ``pixels_width`` N_w.
    """

    sensor_length_mm: float = 3.0
    sensor_width_mm: float = 5.0
    pixels_length: int = 640
    pixels_width: int = 480

    def __post_init__(self) -> None:
        for name in ("sensor_length_mm", "sensor_width_mm", "pixels_length", "pixels_width"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"camera {name} must be a positive finite number, got {value!r}")

    @property
    def pixel_count(self) -> float:
        """N_l · N_w."""
        return float(self.pixels_length) * float(self.pixels_width)

    def information_gain(self, focal_mm: float) -> float:
        """K with 1/g(q) = K / ‖q − p‖²: K = N_l N_w f² / (L_l L_w), pixels per m² at 1 m (docs/errata.md C5: C_fov)."""
        return self.pixel_count * focal_mm**2 / (self.sensor_length_mm * self.sensor_width_mm)


@dataclass(frozen=True)
class CameraState:
    """χ_i = [x, y, z, yaw, pan, tilt, f]: metres (swarm ENU), radians, millimetres."""

    x: float
    y: float
    z: float
    yaw_rad: float = 0.0
    pan_rad: float = 0.0
    tilt_rad: float = 0.0
    focal_mm: float = 8.0

    @classmethod
    def from_vector(cls, chi: FloatArray | list[float] | tuple[float, ...]) -> CameraState:
        """From the seven-vector in STATE_VARIABLES order."""
        v = [float(c) for c in chi]
        if len(v) != 7:
            raise ValueError(f"a camera state has 7 components, got {len(v)}")
        return cls(*v)

    def as_vector(self) -> FloatArray:
        """The seven-vector in STATE_VARIABLES order."""
        return np.array(
            [self.x, self.y, self.z, self.yaw_rad, self.pan_rad, self.tilt_rad, self.focal_mm], dtype=float
        )

    @property
    def position(self) -> FloatArray:
        """p_i, metres, swarm ENU."""
        return np.array([self.x, self.y, self.z], dtype=float)


def _r_yaw(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def _r_pan(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def _r_tilt(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def _dr_yaw(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, c, 0.0], [-c, -s, 0.0], [0.0, 0.0, 0.0]])


def _dr_pan(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[0.0, 0.0, 0.0], [0.0, -s, c], [0.0, -c, -s]])


def _dr_tilt(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, 0.0, -c], [0.0, 0.0, 0.0], [c, 0.0, -s]])


def rotation(yaw_rad: float, pan_rad: float, tilt_rad: float) -> FloatArray:
    """R_i (eq. 18 with R_flip): maps a swarm-frame vector to the camera frame."""
    return _r_tilt(tilt_rad) @ _r_pan(pan_rad) @ _r_yaw(yaw_rad) @ R_FLIP


def rotation_derivatives(yaw_rad: float, pan_rad: float, tilt_rad: float) -> tuple[FloatArray, ...]:
    """(∂R/∂yaw, ∂R/∂pan, ∂R/∂tilt)."""
    ry, rp, rt = _r_yaw(yaw_rad), _r_pan(pan_rad), _r_tilt(tilt_rad)
    return (
        rt @ rp @ _dr_yaw(yaw_rad) @ R_FLIP,
        rt @ _dr_pan(pan_rad) @ ry @ R_FLIP,
        _dr_tilt(tilt_rad) @ rp @ ry @ R_FLIP,
    )


def face_normals(spec: CameraSpec, focal_mm: float) -> FloatArray:
    """The four outward unit normals e_1..e_4 in the camera frame (eqs. 1–4, docs/errata.md E1), shape (4, 3)."""
    f, ll, lw = focal_mm, spec.sensor_length_mm, spec.sensor_width_mm
    sl, sw = math.hypot(ll, 2 * f), math.hypot(lw, 2 * f)
    return np.array(
        [[0.0, 2 * f / sl, -ll / sl], [2 * f / sw, 0.0, -lw / sw], [0.0, -2 * f / sl, -ll / sl],
         [-2 * f / sw, 0.0, -lw / sw]]
    )


def face_normal_focal_derivatives(spec: CameraSpec, focal_mm: float) -> FloatArray:
    """∂e_k/∂f, shape (4, 3), per mm (eqs. A13–A16 with docs/errata.md E2–E3)."""
    f, ll, lw = focal_mm, spec.sensor_length_mm, spec.sensor_width_mm
    sl3, sw3 = (ll**2 + 4 * f**2) ** 1.5, (lw**2 + 4 * f**2) ** 1.5
    return np.array(
        [[0.0, 2 * ll**2 / sl3, 4 * f * ll / sl3], [2 * lw**2 / sw3, 0.0, 4 * f * lw / sw3],
         [0.0, -2 * ll**2 / sl3, 4 * f * ll / sl3], [-2 * lw**2 / sw3, 0.0, 4 * f * lw / sw3]]
    )


def ground_halfplanes(spec: CameraSpec, state: CameraState) -> tuple[FloatArray, FloatArray]:
    """B_i as four ground half-planes ``a_k · q ≤ b_k`` (eq. 19).

    Returns ``(a, b)`` with ``a`` of shape (4, 2) and ``b`` of shape (4,): with the world-frame normal
    n_k = R_iᵀ e_k, ``n_kᵀ([q, 0] − p) ≤ 0`` is ``n_k[:2] · q ≤ n_k · p``.
    """
    normals_world = face_normals(spec, state.focal_mm) @ rotation(state.yaw_rad, state.pan_rad, state.tilt_rad)
    return normals_world[:, :2].copy(), normals_world @ state.position


def footprint_corners(spec: CameraSpec, state: CameraState) -> FloatArray | None:
    """Ground points of the four image corners, shape (4, 2), in image order (top-left, top-right,
    bottom-right, bottom-left, image top = −y_camera); None if any corner ray misses the ground."""
    half_w, half_l = spec.sensor_width_mm / 2, spec.sensor_length_mm / 2
    corners_cam = np.array(
        [[-half_w, -half_l, state.focal_mm], [half_w, -half_l, state.focal_mm],
         [half_w, half_l, state.focal_mm], [-half_w, half_l, state.focal_mm]]
    )
    directions = corners_cam @ rotation(state.yaw_rad, state.pan_rad, state.tilt_rad)  # rows: Rᵀ c
    if np.any(directions[:, 2] >= -1e-12) or state.z <= 0:
        return None
    t = -state.z / directions[:, 2]
    return np.column_stack([state.x + t * directions[:, 0], state.y + t * directions[:, 1]])


def optical_axis(state: CameraState) -> FloatArray:
    """The optical axis (camera +z) as a swarm-frame unit vector."""
    return rotation(state.yaw_rad, state.pan_rad, state.tilt_rad)[2].copy()
