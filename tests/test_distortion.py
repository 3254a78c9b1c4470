"""Lens distortion (OpenCV's plumb_bob and rational_polynomial) on every route, and camera_info files."""

import dataclasses as dc

import cv2
import numpy as np
import pytest

from ptp_drake.camera import measurement_jacobian, normalize, project, undistort_pixels
from ptp_drake.config import Intrinsics
from ptp_drake.scalar import jacobian

#: The lens of the checks: strong barrel distortion (about 40 px at the image corners) and some decentering.
PLUMB_BOB = [-0.25, 0.08, 0.001, -0.0005, 0.0]
RATIONAL = [-0.25, 0.08, 0.001, -0.0005, 0.01, 0.02, -0.01, 0.005]
LENS = Intrinsics(distortion=PLUMB_BOB)


def _points_C(n: int = 60, seed: int = 0) -> np.ndarray:
    """Camera-frame points whose pinhole pixels cover the 782 x 582 image and a little beyond."""
    rng = np.random.default_rng(seed)
    Z = rng.uniform(0.5, 1.2, n)
    x = rng.uniform(-0.42, 0.42, n)
    y = rng.uniform(-0.31, 0.31, n)
    return np.column_stack([x * Z, y * Z, Z])


@pytest.mark.parametrize("d", [PLUMB_BOB, RATIONAL], ids=["plumb_bob", "rational_polynomial"])
def test_projection_is_opencvs(d):
    intr = Intrinsics(distortion=d)
    P = _points_C()
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), intr.matrix(), np.array(d))
    assert np.abs(project(intr, P) - ref.reshape(-1, 2)).max() < 1e-9
    batch = P.reshape(15, 4, 3)  # the batch axis of the batched routes gives the same pixels
    np.testing.assert_array_equal(project(intr, batch).reshape(-1, 2), project(intr, P))


def test_projection_derivative_is_finite_differences():
    P = _points_C(4, seed=1)
    J = jacobian(lambda p: project(LENS, p.reshape(4, 3)).reshape(8), P.ravel())
    h = 1e-6
    fd = np.column_stack(
        [(project(LENS, (P.ravel() + h * e).reshape(4, 3)) - project(LENS, (P.ravel() - h * e).reshape(4, 3))).ravel()
         / (2 * h) for e in np.eye(12)]
    )  # fmt: skip
    assert np.abs(J - fd).max() < 1e-6 * np.abs(J).max()
    # the undistortion's derivative too: normalize(project(p)) = (X/Z, Y/Z), whose Jacobian is closed-form
    Jn = jacobian(lambda p: normalize(LENS, project(LENS, p.reshape(4, 3))).reshape(8), P.ravel())
    X, Y, Z = P.T
    closed = np.zeros((8, 12))
    for i in range(4):
        closed[2 * i, 3 * i : 3 * i + 3] = [1 / Z[i], 0, -X[i] / Z[i] ** 2]
        closed[2 * i + 1, 3 * i : 3 * i + 3] = [0, 1 / Z[i], -Y[i] / Z[i] ** 2]
    assert np.abs(Jn - closed).max() < 1e-9


@pytest.mark.parametrize("d", [PLUMB_BOB, RATIONAL], ids=["plumb_bob", "rational_polynomial"])
def test_undistortion_returns_the_pinhole_pixel(d):
    intr = Intrinsics(distortion=d)
    P = _points_C()
    pinhole = project(intr.pinhole(), P)
    distorted = project(intr, P)
    assert np.abs(undistort_pixels(intr, distorted) - pinhole).max() < 1e-6
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    ref = cv2.undistortPoints(distorted.reshape(-1, 1, 2), intr.matrix(), np.array(d), None, intr.matrix(),
                              criteria=criteria)  # fmt: skip
    assert np.abs(undistort_pixels(intr, distorted) - ref.reshape(-1, 2)).max() < 1e-6
    np.testing.assert_allclose(normalize(intr, distorted), P[:, :2] / P[:, 2:], atol=1e-12)


def test_zero_distortion_is_the_pinhole_bit_for_bit():
    P = _points_C()
    x = P[:, :2] / P[:, 2:]
    pinhole = np.column_stack([LENS.fku * x[:, 0] + LENS.u0, LENS.fkv * x[:, 1] + LENS.v0])  # eq. 64
    for intr in (Intrinsics(), Intrinsics(distortion=[0.0] * 5), Intrinsics(distortion=[0.0] * 8)):
        np.testing.assert_array_equal(project(intr, P), pinhole)
        np.testing.assert_array_equal(normalize(intr, pinhole), (pinhole - [intr.u0, intr.v0]) / [intr.fku, intr.fkv])


def test_measurement_jacobian_is_eq71_without_distortion_and_identity_with_a_known_lens():
    x = (_points_C(8)[:, :2] / _points_C(8)[:, 2:]).reshape(2, 4, 2)
    est = Intrinsics().with_errors(1.2, 0.9, 0.01, -0.02)
    J = measurement_jacobian(Intrinsics(), est, x)
    np.testing.assert_allclose(J, np.broadcast_to(np.diag([1.2, 0.9]), J.shape), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(measurement_jacobian(LENS, LENS, x), np.broadcast_to(np.eye(2), J.shape), atol=1e-9)
    wrong = dc.replace(LENS, distortion=[-0.2, 0.08, 0.001, -0.0005, 0.0])
    assert np.abs(measurement_jacobian(LENS, wrong, x) - np.eye(2)).max() > 1e-3
