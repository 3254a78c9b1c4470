"""Stability maps (Figs. 12, 17-21): the batch route against the single-configuration routes, and the
map regions against the paper's closed forms (eqs. 63, 161/167, 111, 179, Section 6.2.2)."""

import json
import zlib

import numpy as np
import pytest
from pydrake.math import RollPitchYaw

from ptp_drake import cli
from ptp_drake.features import FEATURE_SETS
from ptp_drake.maps import NO_EQUILIBRIUM, STABLE, predicted_radius, rotation_sweep, stable_radius, translation_map
from ptp_drake.plane_fit import fit_plane_global, fit_plane_global_batch
from ptp_drake.stability import (
    NoEquilibriumError,
    StabilityConfig,
    direct_M,
    direct_sigma,
    direct_sigma_batch,
    linearized_sigma,
    rpy_matrices,
)

L, Z = 0.15, 0.60


def _single(cfg, route=direct_sigma):
    try:
        return route(cfg).sigma
    except NoEquilibriumError:
        return None


def _match(got, ref, tol):
    """Multiset equality; a repeated (defective) eigenvalue is only determined to ~eps^(1/3), so it gets 1e-4."""
    gaps = [abs(a - b) for i, a in enumerate(ref) for b in ref[i + 1 :]]
    if gaps and min(gaps) < 1e-3:
        tol = max(tol, 1e-4)
    got = list(got)
    for e in ref:
        i = int(np.argmin([abs(g - e) for g in got]))
        assert abs(got[i] - e) < tol * max(1.0, abs(e)), (got, ref)
        got.pop(i)


@pytest.mark.parametrize("features", list(FEATURE_SETS))
def test_batch_equals_single_routes_at_random_grid_points(features, seed=0):
    """Random cells of a translation grid and of a rotation sweep, plus combined poses (1e-8)."""
    rng = np.random.default_rng(zlib.crc32(features.encode()) + seed)
    grid = np.linspace(-3 * L, 3 * L, 101)
    ang = np.linspace(-89, 89, 179)
    t = np.zeros((12, 3))
    r = np.zeros((12, 3))
    t[:4, :2] = rng.choice(grid, (4, 2))  # translation map cells
    r[4:8, 0] = rng.choice(ang, 2).repeat(2)[:4] * [1, 1, 0, 0]  # Rot X sweep cells
    r[6:8, 1] = rng.choice(ang, 2)  # Rot Y sweep cells
    t[8:, :2] = rng.uniform(-0.6 * L, 0.6 * L, (4, 2))  # combined
    r[8:] = rng.uniform(-25, 25, (4, 3))
    for law in ("constant", "current"):
        out = direct_sigma_batch(features, t, r, law=law)
        for i in range(len(t)):
            cfg = StabilityConfig(features, law, translation=t[i], rotation_deg=r[i])
            ref = _single(cfg)
            assert (ref is None) == (i in out.errors), (i, out.errors.get(i))
            if ref is not None:
                _match(out.sigma[i], ref, 1e-8)
                assert np.allclose(out.M[i], direct_M(cfg), atol=1e-10)
    # and against Drake's Linearize of the diagram at two equilibria
    out = direct_sigma_batch(features, t, r)
    for i in [i for i in range(len(t) - 1, -1, -1) if i not in out.errors][:2]:
        ref = _single(StabilityConfig(features, translation=t[i], rotation_deg=r[i]), linearized_sigma)
        assert ref is not None
        _match(out.sigma[i], ref, 1e-8)


def test_vectorized_rotations_and_plane_fit_match_drake_and_scalar():
    rng = np.random.default_rng(3)
    rpy = rng.uniform(-80, 80, (20, 3))
    R = rpy_matrices(rpy)
    for k in range(20):
        assert np.allclose(R[k], RollPitchYaw(np.radians(rpy[k])).ToRotationMatrix().matrix(), atol=1e-14)
    x_star = np.array([[0, 0.25], [-0.25, 0], [0, -0.25], [0.25, 0]]) + rng.normal(0, 0.02, (6, 4, 2))
    x = x_star * rng.uniform(0.5, 0.9, (6, 1, 1)) + rng.normal(0, 0.05, (6, 4, 2))
    xi, ok = fit_plane_global_batch(x, x_star, Z)
    for k in range(6):
        assert ok[k]
        assert np.allclose(xi[k], fit_plane_global(x[k], x_star[k], Z), atol=1e-9)

        def res(z):  # eq. 52 written out independently of plane_fit
            sx, sy = x_star[k, :, 0] - z[3], x_star[k, :, 1] - z[4]
            pl = z[0] * x[k, :, 0] * Z + z[1] * x[k, :, 1] * Z - Z
            return np.concatenate([sx * pl + z[2] * (x[k, :, 0] - z[3]), sy * pl + z[2] * (x[k, :, 1] - z[4])])

        grid_costs = []
        for ux in np.linspace(-1.5, 1.5, 21):  # the global scan by lstsq (linear in alpha, beta, gamma)
            for uy in np.linspace(-1.5, 1.5, 21):
                r0 = res(np.r_[0, 0, 0, ux, uy])
                A = np.column_stack([res(np.r_[np.eye(3)[j], ux, uy]) - r0 for j in range(3)])
                r = r0 + A @ np.linalg.lstsq(A, -r0, rcond=None)[0]
                grid_costs.append(r @ r)
        c = res(xi[k]) @ res(xi[k])
        assert c <= min(grid_costs) * (1 + 1e-9)
        grad = [(res(xi[k] + h) @ res(xi[k] + h) - res(xi[k] - h) @ res(xi[k] - h)) / 2e-7 for h in 1e-7 * np.eye(5)]
        assert np.abs(grad).max() < 1e-6


def test_points_map_is_the_eq63_disc():
    m = translation_map("points", n=41, extent=3 * L)
    TX, TY = np.meshgrid(m.tx, m.ty)
    r2 = TX**2 + TY**2
    far = np.abs(np.sqrt(r2) - np.sqrt(2) * L) > 1e-9
    assert np.all((m.status == STABLE)[far] == (r2 < 2 * L * L)[far])
    assert m.agreement() == 1.0
    rays = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    assert np.allclose(stable_radius("points", rays, r_max=3 * L), np.sqrt(2) * L, atol=1e-6)


def test_decoupled_map_is_the_eq161_167_square():
    rays = np.linspace(0, 2 * np.pi, 24, endpoint=False) + 0.05
    got = stable_radius("decoupled", rays, r_max=3 * L)
    assert np.allclose(got, L / np.maximum(np.abs(np.cos(rays)), np.abs(np.sin(rays))), atol=1e-6)
    assert np.allclose(got, predicted_radius("decoupled", rays, L), atol=1e-6)
    m = translation_map("decoupled", n=31, extent=2 * L)
    inside = (np.abs(m.tx)[None, :] < L - 1e-9) & (np.abs(m.ty)[:, None] < L - 1e-9)
    outside = (np.abs(m.tx)[None, :] > L + 1e-9) | (np.abs(m.ty)[:, None] > L + 1e-9)
    assert np.all(m.status[inside] == STABLE) and not np.any(m.status[outside] == STABLE)


@pytest.mark.parametrize("features", ["area-angles", "corrected"])
def test_translation_invariant_sets_are_stable_everywhere(features):
    """Eqs. 111 and 179: sigma = 1 (triple) for every (t_x, t_y)."""
    m = translation_map(features, n=15, extent=3 * L)
    assert np.all(m.status == STABLE)
    assert np.allclose(m.sigma, 1.0, atol=2e-5)  # defective eigenvalue: error ~ sqrt(eps)


def test_points_rotation_sweep_is_section_6_2_2():
    ang = np.linspace(-85, 85, 35)
    c = np.cos(np.radians(ang))
    for axis in ("x", "y"):
        sw = rotation_sweep("points", axis, ang, [0.6, 1.1])
        for k in range(2):
            for i in range(len(ang)):
                _match(sw.sigma[k, i], [1.0, (1 + c[i]) / (2 * c[i]), 1 / c[i] ** 2], 1e-9)
        assert np.all(sw.status == STABLE)


def test_decoupled_rotation_sweep_singularity():
    """No equilibrium exactly where y1* (Rot X) or x2* (Rot Y) vanishes: sin(angle) = L/Z*."""
    for Zs in (0.6, 1.1):
        a = np.degrees(np.arcsin(L / Zs))
        for axis in ("x", "y"):
            sw = rotation_sweep("decoupled", axis, [-a, a - 0.5, a, a + 0.5], [Zs])
            assert sw.status[0, 0] == NO_EQUILIBRIUM and sw.status[0, 2] == NO_EQUILIBRIUM
            assert sw.status[0, 1] != NO_EQUILIBRIUM and sw.status[0, 3] != NO_EQUILIBRIUM


@pytest.mark.slow
def test_cli_maps(tmp_path, capsys):
    rc = cli.main(
        [
            "maps",
            "--out",
            str(tmp_path),
            "--features",
            "points",
            "decoupled",
            "--n",
            "11",
            "--angles",
            "9",
            "--depths",
            "0.6",
            "1.1",
            "--no-global",
            "--quiet",
        ]
    )
    assert rc == 0
    s = json.loads((tmp_path / "maps_summary.json").read_text())
    assert np.isclose(
        s["features"]["points"]["translation"]["first_unstable_radius_m"]["min"], np.sqrt(2) * L, atol=1e-6
    )
    assert s["features"]["decoupled"]["translation"]["agreement_with_paper_region"] == 1.0
    for name in (
        "translation_points.png",
        "translation_points.csv",
        "rotation_x_decoupled.png",
        "rotation_y_points.csv",
    ):
        assert (tmp_path / name).stat().st_size > 200
    rows = (tmp_path / "translation_points.csv").read_text().splitlines()
    assert len(rows) == 1 + 121 and rows[0].startswith("tx,ty,status")
    capsys.readouterr()
    for argv, word in (
        (["--n", "3"], "n:"),
        (["--extent", "0"], "extent"),
        (["--angles", "2"], "angles"),
        (["--depths", "0.1"], "depths"),
    ):
        rc = cli.main(["maps", "--out", str(tmp_path / "bad"), "--features", "points", "--quiet"] + argv)
        err = capsys.readouterr().err
        assert rc == 2 and word in err


def test_points_combination_eq74_region_is_a_strip():
    """f of eq. 74 (not the Q of eq. 83): with p = t_x/L, q = t_y/L, M(e*) = [[1, q, 2p], [q, 1+q², pq],
    [p, pq, 1+p²]], so sigma = 1 and the roots of s² - (2+p²+q²) s + 1 - p²: stable iff |t_x| < L
    (a strip), not the disc of eq. 63 that eq. 86 would give."""
    m = translation_map("points-combination", n=21, extent=3 * L)
    for i in range(0, 21, 4):
        for j in range(0, 21, 3):
            p, q = m.tx[j] / L, m.ty[i] / L
            tr = 2 + p * p + q * q
            root = np.sqrt(complex(tr * tr - 4 * (1 - p * p)))
            _match(m.sigma[i, j], [1.0, (tr + root) / 2, (tr - root) / 2], 1e-9)
    strip = np.broadcast_to(np.abs(m.tx)[None, :] < L, m.status.shape)
    far = np.broadcast_to(np.abs(np.abs(m.tx)[None, :] - L) > 1e-9, m.status.shape)
    assert np.all((m.status == STABLE)[far] == strip[far])
    assert m.agreement() < 0.9  # the paper's disc (eq. 86 + eq. 63) is not the region of eq. 74's f
