"""Items 7, 8, 14 and 18 of docs/paper_differences.md (where this project and the paper differ), by computation.

* Item 8: of the 48 readings (6 rotation orders x 8 sign patterns) of the Section 5.1.2 rotation
  "12 deg about Z, 9 deg about Y, -15 deg about X", exactly 3 put the four desired spots in the
  782x582 image; the spots come from a numpy composition of the cross (rays along the rotated Z of
  the cross, cut by the plane Z = Z*, pinhole eqs. 64-65) and are checked against the project's
  sensor model. Item 7: in those 3 readings `points` diverges (as Section 6.4.2 reports), even
  with the image bounds enforced, while the robust sets converge.
* Item 14: a counterexample to the printed eq. 273 inside the range the paper states it for
  (forward motion, Z* < -D(0)), by simulation and by the closed form of eq. 136.
* Item 18: eq. 178 entry by entry, L_s'(e*) by central differences of the features of the moved
  spots (geometry only, no interaction matrix), against the printed matrix.
* The page quotes the values these tests compute.
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import pytest

from ptp_drake.analytic import decoupled_error_closed_form
from ptp_drake.config import load_scenario
from ptp_drake.diagrams import make_sensor_model
from ptp_drake.geometry import intersect_plane, plane_from_tilt
from ptp_drake.global_analysis import (
    e1_monotonic_exact,
    e1_monotonic_sufficient_pose,
    e1_monotonic_sufficient_pose_printed,
    error_from_plane,
    simulate_decoupled_ideal,
)
from ptp_drake.se3 import so3_exp
from ptp_drake.simulate import simulate
from ptp_drake.stability import StabilityConfig, direct_M, sensor_and_law

ORDERS = ("xyz", "xzy", "yxz", "yzx", "zxy", "zyx")
#: Section 5.1.2: "rotated 12 deg about its Z axis, 9 deg about Y and -15 deg about X".
ANGLES = {"x": -15.0, "y": 9.0, "z": 12.0}
#: The three readings that keep the desired spots in the image: every sign flipped, these orders.
IN_IMAGE = {"zxy": 6.21, "xzy": 1.90, "zyx": 0.09}  # smallest distance of a spot to the border (px)


def _elementary(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _R_CL(order: str, signs: tuple[int, int, int]) -> np.ndarray:
    deg = {ax: sg * ANGLES[ax] for ax, sg in zip("xyz", signs)}
    R = np.eye(3)
    for ax in order:
        R = R @ _elementary(ax, deg[ax])
    return R


def _desired_pixels_numpy(sc, R: np.ndarray) -> np.ndarray:
    """Desired spots: lasers at t + R (L a_i) along R e_z, cut by Z = Z*, projected (eqs. 64-65)."""
    L, t, intr = sc.cross.baseline, np.asarray(sc.cross.translation), sc.intrinsics
    axes = np.array([[0, 1, 0], [-1, 0, 0], [0, -1, 0], [1, 0, 0]], float)  # lasers 1-4 on +Y, -X, -Y, +X
    o = t + L * axes @ R.T
    d = R[:, 2]
    p = o + ((sc.depth - o[:, 2]) / d[2])[:, None] * d
    return np.column_stack([intr.fku * p[:, 0] / p[:, 2] + intr.u0, intr.fkv * p[:, 1] / p[:, 2] + intr.v0])


def _scenario(R: np.ndarray, image_bounds: bool = False):
    from pydrake.math import RollPitchYaw, RotationMatrix

    sc = load_scenario("misaligned")
    sc.cross.rpy_deg = np.degrees(RollPitchYaw(RotationMatrix(R)).vector()).tolist()
    sc.image_bounds = image_bounds
    return sc.validate()


def _margin(sc, px: np.ndarray) -> float:
    W, H = sc.intrinsics.width, sc.intrinsics.height
    return float(np.min([px[:, 0], W - px[:, 0], px[:, 1], H - px[:, 1]]))


def test_three_of_48_readings_put_the_desired_spots_in_the_image():
    margins = {}
    for order, signs in itertools.product(ORDERS, itertools.product((1, -1), repeat=3)):
        R = _R_CL(order, signs)
        sc = _scenario(R)
        px = _desired_pixels_numpy(sc, R)
        ours = make_sensor_model(sc, "points").x_star_pixels.reshape(4, 2)
        np.testing.assert_allclose(ours, px, rtol=0, atol=1e-8)  # the project's sensor agrees with numpy
        margins[(order, signs)] = _margin(sc, px)
    assert len(margins) == 48
    inside = {k: m for k, m in margins.items() if m >= 0}
    assert set(inside) == {(o, (-1, -1, -1)) for o in IN_IMAGE}  # +15 about X, -9 about Y, -12 about Z
    for (order, _), m in inside.items():
        assert m == pytest.approx(IN_IMAGE[order], abs=0.005)
    # the reading of the scenario (zyx, as printed) misses by 390 px: spot 1 at v = 981
    assert margins[("zyx", (1, 1, 1))] == pytest.approx(582 - 981.0, abs=1.0)


@pytest.mark.parametrize("order", sorted(IN_IMAGE))
def test_in_those_readings_points_diverges_and_the_robust_sets_converge(order):
    """With the image bounds enforced (the desired image is valid there), Section 6.4.2's divergence of
    s = (y1, x2, y3, x4) appears, and s' still converges: every claim of Sections 5-8 holds."""
    sc = _scenario(_R_CL(order, (-1, -1, -1)), image_bounds=True)
    r = simulate(sc, "points", "constant")
    grow = np.linalg.norm(r.e, axis=1) / np.linalg.norm(r.e[0])
    assert r.reason == "laser_missed_plane" and 7.5 < r.t[-1] < 9.0 and grow.max() > 1.8
    r = simulate(sc, "corrected", "constant")
    assert r.reason == "converged" and np.linalg.norm(r.e[-1]) < 0.03 * np.linalg.norm(r.e[0])


def _monotonic(x: np.ndarray) -> bool:
    d = np.diff(x)
    return bool(np.all(d <= 1e-12) or np.all(d >= -1e-12))


def test_eq273_printed_bound_fails_in_its_own_forward_range():
    """Tilt (45, 20) deg at D(0) = -2.0 m, Z* = 1.9 m < -D(0): the camera goes forward, the case the
    paper states eq. 273 for. The printed bound (2.59 m) promises a monotonic e1; simulated and closed
    form (eq. 136) e1 go 13.61 -> -0.62 -> 0; our bound (1.56 m) does not promise it."""
    tilt, dist, Zs, L = (45.0, 20.0), 2.0, 1.9, 0.15
    n, D = plane_from_tilt(*np.radians(tilt), dist)
    C, s = n[2], np.sqrt(1 - n[2] ** 2)
    assert Zs < -D  # forward: inside the range of eq. 273
    assert -2 * D / (C * (2 + s * np.arctan(s / 2))) == pytest.approx(2.5908, abs=1e-4)
    assert -D / (C + s * np.arccos(C)) == pytest.approx(1.5628, abs=1e-4)
    assert e1_monotonic_sufficient_pose_printed(D, C, Zs) and not e1_monotonic_sufficient_pose(D, C, Zs)
    sc, res = simulate_decoupled_ideal(
        duration=30.0, gain=0.3, initial_tilt_deg=tilt, initial_distance=dist, depth=Zs, log_period=0.04
    )
    e1 = res.e[:, 0]
    assert res.converged and not _monotonic(e1)
    assert e1[0] == pytest.approx(13.608, abs=1e-3) and e1.min() == pytest.approx(-0.620, abs=2e-3)
    np.testing.assert_allclose(res.e[0], error_from_plane(n, D, L, Zs), atol=1e-9)
    closed = decoupled_error_closed_form(res.t, res.e[0], sc.gain, L, Zs)[:, 0]
    np.testing.assert_allclose(e1, closed, rtol=0, atol=1e-4 * abs(e1[0]))
    assert not e1_monotonic_exact(res.e[0], L, Zs, sc.gain, res.t[-1])


@pytest.mark.parametrize("tx,ty,tz", [(0.04, 0.03, 0.05), (-0.1, 0.12, 0.0), (0.3, -0.2, -0.05)])
def test_eq178_entry_by_entry(tx, ty, tz):
    """L_s'(e*) under a cross translation: every entry as printed except (1, 4): -4 t_y / L, printed -4 t_x / L
    (-0.8 and -1.0667 at t = (0.04, 0.03)); M = L_s'(e*) L*^+ is then eq. 179 with its 2 t_y / L."""
    L, Z = 0.15, 0.60
    cfg = StabilityConfig("corrected", translation=(tx, ty, tz))
    sc, sensor, law = sensor_and_law(cfg)

    def features_after(v: np.ndarray) -> np.ndarray:
        """s' once the camera moved by the small body displacement v (plane static)."""
        R, p = so3_exp(v[3:]), v[:3]
        n1, D1 = R.T @ np.array([0.0, 0.0, 1.0]), -sc.depth + p[2]
        p_CS = intersect_plane(n1, D1, sensor.p_CO, sensor.u_C)
        return np.asarray(sensor.features.value(p_CS[:, :2] / p_CS[:, 2:3], sensor.ctx), float)

    h = 1e-6
    L_s = np.column_stack([(features_after(h * e) - features_after(-h * e)) / (2 * h) for e in np.eye(6)])
    printed = np.array(
        [[0, 0, -2 / L, -4 * tx / L, 2 * tx / L, 0], [0, 0, 0, -2, 0, 0], [0, 0, 0, 0, 2, 0]], dtype=float
    )
    ours = printed.copy()
    ours[0, 3] = -4 * ty / L
    np.testing.assert_allclose(L_s, ours, rtol=0, atol=1e-6)
    differs = np.argwhere(~np.isclose(L_s, printed, rtol=0, atol=1e-6))
    assert differs.tolist() == ([[0, 3]] if abs(tx - ty) > 1e-9 else [])
    np.testing.assert_allclose(L_s @ np.linalg.pinv(law.L_star), direct_M(cfg), rtol=0, atol=1e-6)
    assert Z == sc.depth


def _item(n: int) -> str:
    """Item n of the numbered list of docs/paper_differences.md."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "paper_differences.md").read_text(encoding="utf-8")
    m = re.search(rf"^{n}\. (.*?)(?=^\d+\. |^#|\Z)", text, re.MULTILINE | re.DOTALL)
    assert m, n
    return " ".join(m.group(1).split())


def test_the_page_quotes_the_computed_values():
    """Item 8's margins (IN_IMAGE, computed above), item 14's bounds and item 18's entries as the tests find them."""
    a, b, c = (f"{m:.1f}" for m in IN_IMAGE.values())
    assert f"3 keep all four inside, by {a}, {b} and {c} px" in _item(8)
    n, D = plane_from_tilt(*np.radians((45.0, 20.0)), 2.0)  # the counterexample of item 14
    C, s = n[2], np.sqrt(1 - n[2] ** 2)
    printed, ours = -2 * D / (C * (2 + s * np.arctan(s / 2))), -D / (C + s * np.arccos(C))
    item14 = _item(14)
    assert f"printed bound ({printed:.4f} m)" in item14 and f"ours ({ours:.4f} m)" in item14
    L, t = 0.15, (0.04, 0.03)
    item18 = _item(18)
    assert f"({-4 * t[1] / L:.1f} at t = (0.04, 0.03) m)" in item18 and f"({-4 * t[0] / L:.4f})" in item18
