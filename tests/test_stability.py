"""Local stability at the goal: Drake linearization vs the direct M(e*), and the paper's closed forms.

Where our numbers disagree with the printed formula the test asserts an
independent closed form (derived in docs/stability_vs_paper.md) and checks that
the printed one is indeed different, so the disagreement stays documented.
"""

import json
import zlib

import numpy as np
import pytest

from ptp_drake.diagrams import make_sensor_model
from ptp_drake.features import FEATURE_SETS, plane_features_jacobian
from ptp_drake.geometry import intersect_plane, reference_points_X0
from ptp_drake.interaction import spots_interaction
from ptp_drake.stability import (
    NoEquilibriumError,
    StabilityConfig,
    direct_M,
    direct_sigma,
    direct_sigma_batch,
    linearized_sigma,
    spots_interaction_batch,
)
from ptp_drake.table2 import NOT_DECIDED

L, Z = 0.15, 0.60
TOL = 1e-9


def sig(features, t=(0, 0, 0), r=(0, 0, 0), k=(1, 1, 0, 0), depth=Z, law="constant"):
    out = direct_sigma(
        StabilityConfig(features, law, depth=depth, baseline=L, translation=t, rotation_deg=r, intrinsics_error=k)
    )
    return out.sigma


def assert_same_spectrum(got, expected, tol=TOL):
    """Multiset equality of eigenvalues (greedy nearest matching), tolerance relative to max(1, spectral radius)
    (an eigenvalue moves by about eps |M|: a small one beside a 1e5 one is not known to 1e-10 of itself)."""
    got = list(np.asarray(got, complex))
    assert len(got) == len(expected)
    scale = max(1.0, float(np.max(np.abs(np.asarray(expected, complex)), initial=0.0)))
    for e in np.asarray(expected, complex):
        i = int(np.argmin([abs(g - e) for g in got]))
        assert abs(got[i] - e) < tol * scale, (got, expected)
        got.pop(i)


def random_configs(rng, features, n=10):
    """Translations in a disc of 0.5 L, rotations within +-20 deg, K in (0.7, 1.4), small U0, V0."""
    out = []
    while len(out) < n:
        r, a = 0.5 * L * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        t = (r * np.cos(a), r * np.sin(a), rng.uniform(-0.05, 0.05))
        k = (*rng.uniform(0.7, 1.4, 2), *rng.uniform(-0.03, 0.03, 2))
        cfg = StabilityConfig(
            features,
            rng.choice(["constant", "current"]),
            translation=t,
            rotation_deg=tuple(rng.uniform(-20, 20, 3)),
            intrinsics_error=k,
        )
        try:
            direct_sigma(cfg)
        except NoEquilibriumError:
            continue  # e.g. decoupled features singular at the goal: checked elsewhere
        out.append(cfg)
    return out


# ---------------------------------------------------------------- (a) two routes agree
@pytest.mark.parametrize("features", list(FEATURE_SETS))
def test_linearize_matches_direct(features):
    rng = np.random.default_rng(zlib.crc32(features.encode()))  # the same draws in every process
    for cfg in random_configs(rng, features):
        a, b = linearized_sigma(cfg), direct_sigma(cfg)
        assert np.allclose(a.sigma, b.sigma, atol=1e-8, rtol=0), (cfg, a, b)
        assert a.stable == b.stable
        ev = a.A_eigenvalues
        assert np.sum(np.abs(ev) < 1e-9) == 3  # structural zeros of the plane-to-plane link
        assert_same_spectrum(ev[np.abs(ev) >= 1e-9], -cfg.gain * a.sigma, tol=1e-9)


@pytest.mark.parametrize("features", list(FEATURE_SETS))
def test_batch_matches_direct(features):
    rng = np.random.default_rng(7)
    cfgs = [c for c in random_configs(rng, features, 6)]
    for law in ("constant", "current"):
        out = direct_sigma_batch(
            features,
            [c.translation for c in cfgs],
            [c.rotation_deg for c in cfgs],
            [c.intrinsics_error for c in cfgs],
            law=law,
        )
        for c, s in zip(cfgs, out.sigma):
            c.law = law
            assert_same_spectrum(s, direct_sigma(c).sigma, tol=1e-10)


def test_batch_reports_missing_equilibria():
    out = direct_sigma_batch("decoupled", [[0, 0.15, 0], [0, 0, 0.7], [0, 0, 0]], np.zeros((3, 3)))
    assert set(out.errors) == {0, 1} and out.stable.tolist() == [False, False, True]
    assert "singular_features" in out.errors[0] and "laser_missed_plane" in out.errors[1]


def test_vectorized_pieces_match_reference():
    sc = StabilityConfig(
        "plane", translation=(0.02, -0.03, 0.01), rotation_deg=(4, -6, 9), intrinsics_error=(1.1, 0.9, 0.01, -0.02)
    ).scenario()
    sm = make_sensor_model(sc, "plane")
    n = np.array([0.0, 0.0, 1.0])
    p_CS = intersect_plane(n, -Z, sm.p_CO, sm.u_C)
    X0 = reference_points_X0(sm.p_CO, sm.u_C)
    ref = spots_interaction(X0, p_CS, n)
    got = spots_interaction_batch(X0[None], (p_CS[:, :2] / p_CS[:, 2:])[None], p_CS[None, :, 2])[0]
    assert np.allclose(got, ref, atol=1e-12)
    J_ad = sm.features.jacobian(sm.ctx.x_star, sm.ctx)  # AutoDiffXd through the plane fit
    J_ift = plane_features_jacobian(sm.ctx.x_star, Z, sm.ctx.u_prior, sm.ctx.prior_weight)
    assert np.allclose(J_ift, J_ad, atol=1e-9 * np.abs(J_ad).max())


# ---------------------------------------------------------------- (b) closed forms
SWEEP = np.array([-35.0, -20.0, -7.0, 3.0, 12.0, 28.0, 40.0])


def eq63(tx, ty):
    t2 = tx * tx + ty * ty
    root = np.sqrt(t2 * t2 + 6 * L * L * t2)
    return [1.0, (t2 + 2 * L * L + root) / (2 * L * L), (t2 + 2 * L * L - root) / (2 * L * L)]


@pytest.mark.parametrize(
    "tx,ty,tz", [(0.05, 0.0, 0.0), (0.0, -0.08, 0.03), (0.1, 0.12, -0.04), (-0.2, 0.05, 0.0), (0.15, -0.15, 0.1)]
)
def test_eq63_points_translation(tx, ty, tz):
    s = sig("points", (tx, ty, tz))
    assert_same_spectrum(s, eq63(tx, ty))
    assert np.all(s.real > 0) == (tx * tx + ty * ty < 2 * L * L)


def test_section_6_2_2_points_rotations():
    for a in SWEEP:
        c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
        for r in ((a, 0, 0), (0, a, 0)):
            assert_same_spectrum(sig("points", r=r), [1.0, (1 + c) / (2 * c), 1 / c**2])
        # cos^2 +- sqrt(cos^2 (cos^2 - 1)) = cos^2 +- i cos sin
        assert_same_spectrum(sig("points", r=(0, 0, a)), [c, c * c + 1j * c * abs(s), c * c - 1j * c * abs(s)])


@pytest.mark.parametrize("k", [(1.2, 0.8, 0.0, 0.0), (0.7, 1.4, 0.05, -0.04), (1.3, 1.1, -0.1, 0.1)])
def test_eq73_points_intrinsics(k):
    KU, KV = k[:2]
    assert_same_spectrum(sig("points", k=k), [(KU + KV) / 2, KV, KU])


@pytest.mark.parametrize("tx,ty", [(0.04, 0.03), (-0.1, 0.12), (0.2, -0.3)])
def test_eq111_area_angles_translation(tx, ty):
    M = direct_M(StabilityConfig("area-angles", translation=(tx, ty, 0.05)))
    paper = np.array([[1, -3 * ty / (4 * L), 3 * tx / (4 * L)], [0, 1, 0], [0, 0, 1]])
    assert np.allclose(M, paper, atol=1e-9)
    assert_same_spectrum(sig("area-angles", (tx, ty, 0.05)), [1, 1, 1], tol=1e-7)  # defective: sqrt(eps)


def test_section_7_2_2_area_angles_rotations():
    for a in SWEEP:
        c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
        paper = [2 * c * np.sqrt(1 / c) / (c * c + 1), 2 * c * c * np.sqrt(1 / c) / (c * c + 1), c * np.sqrt(1 / c)]
        for r in ((a, 0, 0), (0, a, 0)):
            assert_same_spectrum(sig("area-angles", r=r), paper)
        assert_same_spectrum(sig("area-angles", r=(0, 0, a)), [1, c + 1j * abs(s), c - 1j * abs(s)])


@pytest.mark.parametrize("k", [(1.2, 0.8, 0.0, 0.0), (0.7, 1.4, 0.05, -0.04), (1.0, 1.0, 0.1, 0.1)])
def test_eq114_area_angles_intrinsics(k):
    """Ours: 1/sqrt(Ku Kv) and twice 2 sqrt(Ku Kv)/(Ku^2 + Kv^2); the printed eq. 114 is not this."""
    KU, KV = k[:2]
    s = sig("area-angles", k=k)
    ours = [1 / np.sqrt(KU * KV)] + [2 * np.sqrt(KU * KV) / (KU**2 + KV**2)] * 2
    assert_same_spectrum(s, ours, tol=1e-7)
    paper = [(KU + KV) / 2, np.sqrt(2) * L * KV / (np.sqrt(KU) * Z), np.sqrt(2 * KU) * L / Z]
    assert max(abs(np.sort(s.real) - np.sort(paper))) > 0.05


@pytest.mark.parametrize("tx,ty", [(0.04, 0.03), (-0.1, 0.12), (0.14, -0.05), (0.0, 0.1)])
def test_eq160_decoupled_translation(tx, ty):
    M = direct_M(StabilityConfig("decoupled", translation=(tx, ty, 0.02)))
    a, b = L * L - ty * ty, L * L - tx * tx
    paper = np.array([[L * L / a, 0, tx * L / a], [-ty * L / a, 1, -tx * ty / a], [-tx * L / b, -tx * ty / b, 1]])
    assert np.allclose(M, paper, atol=1e-9)
    root = np.sqrt(complex(tx * tx * (tx * tx - L * L)))
    assert_same_spectrum(np.linalg.eigvals(M), [L * L / a, (b + root) / b, (b - root) / b], tol=1e-7)


def test_eq160_stability_region_is_the_square():
    for tx, ty, stable in ((0.14, 0.14, True), (0.16, 0.0, False), (0.0, 0.16, False), (0.2, 0.01, False)):
        assert np.all(sig("decoupled", (tx, ty, 0)).real > 0) == stable


def test_eq168_decoupled_rot_z():
    for a in SWEEP:
        c, t = np.cos(np.radians(a)), np.tan(np.radians(a))
        assert_same_spectrum(sig("decoupled", r=(0, 0, a)), [1 / c, 1 + 1j * t, 1 - 1j * t])


def test_decoupled_rot_x_y_singular_and_unstable_band():
    """No printed closed form (Figs. 18-21). x2* = 0 (Rot Y) and y1* = 0 (Rot X) at sin = L/Z*;
    past the Rot-Y singularity there is an unstable band, contrary to Table 2's check mark."""
    a_sing = np.degrees(np.arcsin(L / Z))
    for r in ((a_sing, 0, 0), (0, a_sing, 0)):
        with pytest.raises(NoEquilibriumError, match="singular_features"):
            direct_sigma(StabilityConfig("decoupled", rotation_deg=r))
    assert not np.all(sig("decoupled", r=(0, 17, 0)).real > 0)
    assert np.all(sig("decoupled", r=(0, 10, 0)).real > 0) and np.all(sig("decoupled", r=(0, 25, 0)).real > 0)
    assert np.all(sig("decoupled", r=(30, 0, 0)).real > 0) and not np.all(sig("decoupled", r=(45, 0, 0)).real > 0)


@pytest.mark.parametrize("k", [(1.2, 0.8, 0.0, 0.0), (0.7, 1.4, 0.0, 0.0)])
def test_decoupled_intrinsics(k):
    """Table 2 leaves it '?'. With U0 = V0 = 0: sigma = 1/Kv, 1/Kv, 1/Ku."""
    KU, KV = k[:2]
    assert_same_spectrum(sig("decoupled", k=k), [1 / KV, 1 / KV, 1 / KU])


@pytest.mark.parametrize("tx,ty", [(0.04, 0.03), (-0.1, 0.12), (0.3, -0.2)])
def test_eq179_corrected_translation(tx, ty):
    M = direct_M(StabilityConfig("corrected", translation=(tx, ty, 0.05)))
    ours = np.array([[1, 2 * ty / L, tx / L], [0, 1, 0], [0, 0, 1]])  # paper prints 2 t_x / L at (1, 2)
    assert np.allclose(M, ours, atol=1e-9)
    assert_same_spectrum(np.linalg.eigvals(M), [1, 1, 1], tol=1e-6)


def test_eq182_eq185_eq188_corrected_rotations():
    for a in SWEEP:
        c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
        MX = direct_M(StabilityConfig("corrected", rotation_deg=(a, 0, 0)))
        assert np.allclose(MX, [[c, -Z * s / L, 0], [0, 1, 0], [0, 0, 1]], atol=1e-9)  # paper: +Z* s / L
        MY = direct_M(StabilityConfig("corrected", rotation_deg=(0, a, 0)))
        assert np.allclose(MY, [[1, 0, Z * s / (L * c)], [0, 1, 0], [0, 0, 1]], atol=1e-9)  # paper: -
        MZ = direct_M(StabilityConfig("corrected", rotation_deg=(0, 0, a)))
        assert np.allclose(MZ, [[1, 0, 0], [0, c, -s], [0, s, c]], atol=1e-9)  # paper: transposed
        assert_same_spectrum(np.linalg.eigvals(MZ), [1, c + 1j * s, c - 1j * s])


@pytest.mark.parametrize("k", [(1.2, 0.8, 0.0, 0.0), (0.7, 1.4, 0.05, -0.04), (1.3, 1.1, -0.1, 0.1)])
def test_eq191_corrected_intrinsics(k):
    """Ours: diag(1/Kv, 1/Kv, 1/Ku) (U0, V0 cancel in x_g); the paper prints diag(Kv, Kv, Ku)."""
    KU, KV = k[:2]
    s = sig("corrected", k=k)
    assert_same_spectrum(s, [1 / KV, 1 / KV, 1 / KU])
    assert max(abs(np.sort(s.real) - np.sort([KV, KV, KU]))) > 0.05


def test_current_law_equals_constant_at_goal():
    cfg = StabilityConfig(
        "corrected",
        "current",
        translation=(0.03, -0.02, 0.01),
        rotation_deg=(5, 8, -12),
        intrinsics_error=(1.1, 0.9, 0.01, 0.02),
    )
    a = linearized_sigma(cfg)
    cfg.law = "constant"
    assert np.allclose(a.sigma, linearized_sigma(cfg).sigma, atol=1e-10)


# ---------------------------------------------------------------- CLI
def _run(argv, capsys):
    from ptp_drake.cli import main

    return main(argv), capsys.readouterr()  # errors go through main: one "ptp-drake <command>: error:" line


def test_cli_stability_json(capsys):
    rc, out = _run(["stability", "--features", "points", "--translation", "0.05", "0.05", "0", "--json"], capsys)
    assert rc == 0
    d = json.loads(out.out)
    assert set(d) >= {"sigma", "stable", "A_eigenvalues"} and d["stable"] is True
    assert_same_spectrum([x + 1j * y for x, y in d["sigma"]], eq63(0.05, 0.05), tol=1e-9)
    assert len(d["A_eigenvalues"]) == 6


def test_cli_stability_human_and_errors(capsys):
    rc, out = _run(["stability", "--features", "decoupled", "--rotation", "0", "17", "0"], capsys)
    assert rc == 0 and "NOT locally stable" in out.out
    rc, out = _run(["stability", "--features", "decoupled", "--translation", "0", "0.15", "0"], capsys)
    assert rc == 2 and "singular_features" in out.err and out.out == ""
    rc, out = _run(["stability", "--features", "points", "--intrinsics-error", "-1", "1", "0", "0"], capsys)
    assert rc == 2 and "KU" in out.err
    rc, out = _run(["stability", "--features", "points", "--translation", "0", "0", "0.7"], capsys)
    assert rc == 2 and out.err


def test_cli_table2(capsys):
    rc, out = _run(["table2", "--points", "31", "--json"], capsys)
    assert rc == 0
    rows = {r["features"]: r["ours"] for r in json.loads(out.out)}
    assert rows["points"]["t"] == "tx²+ty²<2L²" and rows["decoupled"]["t"] == "|tx,y|<L"
    assert {r["global"] for r in rows.values()} == {NOT_DECIDED}  # the paper's Global column: not a local test
    assert all(v.startswith("✓") for k, v in rows["corrected"].items() if k != "global")
    assert all(v.startswith("✓") for k, v in rows["area-angles"].items() if k != "global")
    assert not rows["decoupled"]["ry"].startswith("✓")  # paper: check mark
    rc, out = _run(["table2", "--points", "1"], capsys)
    assert rc == 2 and out.err
