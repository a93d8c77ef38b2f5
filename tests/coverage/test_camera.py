"""The camera model's conventions (docs/errata.md C2-C4: R_flip, L_l along y, L_w along x, angle directions)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.coverage.camera import (
    CameraSpec,
    CameraState,
    face_normal_focal_derivatives,
    face_normals,
    footprint_corners,
    ground_halfplanes,
    rotation,
)

SPEC = CameraSpec()


def centre(state: CameraState) -> np.ndarray:
    corners = footprint_corners(SPEC, state)
    assert corners is not None
    return corners.mean(axis=0)


def test_nadir_footprint_is_z_lw_over_f_by_z_ll_over_f() -> None:
    corners = footprint_corners(SPEC, CameraState(3, 4, 40, focal_mm=8))
    assert corners is not None
    np.testing.assert_allclose(corners.max(axis=0) - corners.min(axis=0), [40 * 5 / 8, 40 * 3 / 8])
    np.testing.assert_allclose(corners.mean(axis=0), [3, 4])


def test_angle_directions() -> None:
    assert centre(CameraState(0, 0, 40, pan_rad=0.2))[1] > 1  # pan > 0 looks towards +y
    assert centre(CameraState(0, 0, 40, tilt_rad=0.2))[0] > 1  # tilt > 0 looks towards +x
    # yaw > 0 turns the footprint clockwise seen from above: the image-top edge midpoint (north at
    # yaw 0) moves east
    top = footprint_corners(SPEC, CameraState(0, 0, 40, yaw_rad=0.3))
    assert top is not None
    assert top[:2].mean(axis=0)[0] > 0
    # ψ^r is the heading: with pan the view moves forward along the heading (clockwise from north)
    heading = 0.7
    c = centre(CameraState(0, 0, 40, yaw_rad=heading, pan_rad=0.3))
    assert math.atan2(c[0], c[1]) == pytest.approx(heading, abs=1e-9)


def test_face_normals_are_unit_outward_and_e4_mirrors_e2() -> None:
    e = face_normals(SPEC, 8.0)
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0)
    np.testing.assert_allclose(e[3], [-e[1][0], 0, e[1][2]])
    assert np.all(e @ np.array([0, 0, 1.0]) < 0)  # the optical axis is inside


def test_focal_derivatives_match_differences() -> None:
    h = 1e-6
    numeric = (face_normals(SPEC, 8 + h) - face_normals(SPEC, 8 - h)) / (2 * h)
    np.testing.assert_allclose(face_normal_focal_derivatives(SPEC, 8.0), numeric, atol=1e-8)


def test_halfplanes_contain_exactly_the_corners_polygon() -> None:
    state = CameraState(5, -3, 50, 0.4, 0.3, -0.2, 12)
    a, b = ground_halfplanes(SPEC, state)
    corners = footprint_corners(SPEC, state)
    assert corners is not None
    slack = corners @ a.T - b  # every corner lies on two face lines and inside the others
    assert np.all(slack <= 1e-9)
    assert np.all(np.sum(np.abs(slack) < 1e-7, axis=1) == 2)


def test_rotation_is_proper_and_nadir_is_flip() -> None:
    r = rotation(0.3, -0.2, 0.5)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation(0, 0, 0), np.diag([1.0, -1.0, -1.0]))


def test_corner_rays_above_horizon_give_no_corners() -> None:
    assert footprint_corners(SPEC, CameraState(0, 0, 40, pan_rad=1.4)) is None
