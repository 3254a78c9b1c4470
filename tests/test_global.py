"""Global analysis of the decoupled features with the constant law (Sections 8.1-8.2, Appendix D).

Independent sources: M(e) from the ideal-model interaction matrix at the plane of eqs. 122-124
(eq. 116, itself checked against Drake autodiff in test_interaction.py) times L*^+; numpy
eigenvalues / determinants; the Drake simulation of the loop (period 0, no noise).
"""

import numpy as np
import pytest

from ptp_drake.analytic import (
    decoupled_error_closed_form,
    decoupled_error_rates,
    decoupled_fixed_point,
    decoupled_fixed_point_limit,
    decoupled_velocities,
)
from ptp_drake.features import DecoupledFeatures, FeatureContext
from ptp_drake.geometry import plane_from_tilt
from ptp_drake.global_analysis import (
    decoupled_det_M,
    decoupled_det_M_printed,
    decoupled_M,
    e1_extremum_f,
    e1_monotonic_exact,
    e1_monotonic_sufficient,
    e1_monotonic_sufficient_pose,
    e1_monotonic_sufficient_pose_printed,
    error_from_plane,
    fig26_data,
    lyapunov_abd,
    lyapunov_sufficient,
    lyapunov_V,
    lyapunov_V_zero_Y,
    lyapunov_XY,
    plot_fig42_43,
    simulate_decoupled_ideal,
    symmetric_part_eigenvalues,
)

L, Z = 0.15, 0.60
FS = DecoupledFeatures()
CTX = FeatureContext(L=L, Z_star=Z)


def M_independent(e, Zs=Z):
    """L_s(e) L*^+ with L_s the eq. 116 model at the plane of eqs. 122-124 (not eq. 125 / 130)."""
    ctx = FeatureContext(L=L, Z_star=Zs)
    n, D = FS.estimate_plane(None, None, np.asarray(e, float), ctx)
    return FS.interaction_model(n, D, ctx) @ np.linalg.pinv(FS.interaction_desired(ctx))


def random_errors(rng, n=25):
    return np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)])


def test_eq130_M_and_eq131_det(rng):
    for e in random_errors(rng):
        M = M_independent(e)
        assert np.allclose(decoupled_M(e, L, Z), M, atol=1e-12)
        assert np.allclose(
            FS.interaction_from_error(e, CTX) @ np.linalg.pinv(FS.interaction_desired(CTX)), M, atol=1e-12
        )  # eq. 125 agrees with eq. 116
        assert abs(decoupled_det_M(e) - np.linalg.det(M)) < 1e-10 * np.linalg.det(M)
        # printed eq. 131 has sqrt(h^2)/4: wrong as soon as the camera is tilted
        assert abs(decoupled_det_M_printed(e) - np.linalg.det(M)) > 0.2
    # printed eq. 130 M22 = e2/4 + 1 is wrong too
    e = np.array([1.0, 2.0, 0.5])
    assert abs(M_independent(e)[1, 1] - (e[1] / 4 + 1)) > 0.4


def test_eq231_233_lyapunov(rng):
    checked = 0
    for e in random_errors(rng, 60) * np.array([1.0, 0.3, 0.3]):
        M = M_independent(e)
        S = 0.5 * (M + M.T)
        ev = np.linalg.eigvalsh(S)
        a, b, d = lyapunov_abd(e, L, Z)
        assert np.allclose(np.sort(symmetric_part_eigenvalues(a, b, d)), ev, atol=1e-9)
        X, Y = lyapunov_XY(e, L, Z)
        # V > 0 iff S positive definite (det S = V/4 with the eq. 229 variables)
        assert np.isclose(np.linalg.det(S), lyapunov_V(X, Y) / 4.0, atol=1e-9 * max(1.0, abs(lyapunov_V(X, Y))))
        if abs(lyapunov_V(X, Y)) > 1e-6:
            assert bool(lyapunov_sufficient(e, L, Z)) == bool(ev.min() > 0)
            checked += 1
    assert checked > 50
    assert np.allclose(lyapunov_V(np.array([0.3, 1.2]), lyapunov_V_zero_Y(np.array([0.3, 1.2]))), 0.0, atol=1e-12)
    # X = sqrt(a^2 + b^2) = tan(tilt) is not confined to [-1, 1] as printed below eq. 233
    n, D = plane_from_tilt(np.radians(60.0), 0.0, 1.0)
    assert np.isclose(lyapunov_XY(error_from_plane(n, D, L, Z), L, Z)[0], np.tan(np.radians(60.0)), atol=1e-12)


def test_fig43_tilt_limit_at_goal_depth():
    """At the goal depth |d| = Z*/L = 4 the condition holds iff tan(tilt) < 2/sqrt(12) (30 deg)."""
    lim = np.arctan(2 / np.sqrt((Z / L) ** 2 - 4))
    assert np.isclose(np.degrees(lim), 30.0)
    for tilt, ok in ((lim - 1e-4, True), (lim + 1e-4, False)):
        n, D = plane_from_tilt(tilt, 0.0, Z * np.cos(tilt))  # plane through (0, 0, Z*)
        e = error_from_plane(n, D, L, Z)
        assert np.isclose(abs(lyapunov_abd(e, L, Z)[2]), Z / L, atol=1e-9)
        assert bool(lyapunov_sufficient(e, L, Z)) == ok
        assert (np.linalg.eigvalsh(0.5 * (M_independent(e) + M_independent(e).T)).min() > 0) == ok


@pytest.fixture(scope="module")
def fig26():
    return fig26_data(30.0)


def test_eq150_trajectory_vs_simulation(fig26):
    d = fig26
    assert np.allclose(d["e0"], [8.5953, 0.5359, 1.1547], atol=1e-4)  # Section 8.7.1
    scale = np.abs(d["X_sim"]).max()
    assert d["max_error"]["X"] < 1e-8 * scale
    assert d["max_error"]["v"] < 1e-9
    assert d["max_error"]["e"] < 1e-8 * np.abs(d["e_sim"]).max()
    # the printed X(t) of eq. 150 (last term +b^3 Z* (a - 2)) does not follow the simulation
    t, e0 = d["t"], d["e0"]
    b = np.hypot(e0[1], e0[2])
    h2, E = b * b + 4, np.exp(d["gain"] * t)
    a = np.sqrt(h2 * E * E - b * b)
    u = b * (a - 2) / (b * b + 2 * a)
    F_printed = (E * b * b * Z * h2 * np.arctan(u) - e0[0] * L * b * (E * h2 - b * b - 2 * a) + b**3 * Z * (a - 2)) / (
        E * h2 * b**3
    )
    assert np.abs(e0[2] * F_printed - d["X_sim"][:, 0]).max() > 0.1


def test_eq154_158_limits_vs_simulated_end_point():
    sc, res = simulate_decoupled_ideal(duration=30.0, gain=0.6)  # e^{-18}: at the limit to 1e-7
    e0 = res.e[0]
    lim = decoupled_fixed_point_limit(e0, L, Z)
    end = res.fixed_point_C()[-1]
    assert np.allclose(end, lim, atol=2e-7)
    assert np.isclose(lim[2], -sc.initial_distance + Z, atol=1e-12)  # eq. 158, D(0) = -1.05 m
    h = np.sqrt(e0[1] ** 2 + e0[2] ** 2 + 4)
    assert abs((e0[0] * L - 2 * Z + h * Z) / h - end[2]) > 1.0  # printed eq. 156


def test_closed_forms_consistent_at_other_poses():
    """e(t), v(t), X(t) from arbitrary e(0) against the simulation (cheap: 2 runs)."""
    for tilt, dist in (((25.0, -35.0), 0.8), ((-10.0, 5.0), 1.4)):
        sc, res = simulate_decoupled_ideal(duration=15.0, initial_tilt_deg=tilt, initial_distance=dist)
        e0 = res.e[0]
        n, D = plane_from_tilt(*np.radians(tilt), dist)
        assert np.allclose(e0, error_from_plane(n, D, L, Z), atol=1e-9)
        assert np.abs(decoupled_error_closed_form(res.t, e0, sc.gain, L, Z) - res.e).max() < 1e-7
        assert np.abs(decoupled_velocities(res.t, e0, sc.gain, L, Z) - res.v[:, 2:5]).max() < 1e-9
        assert np.abs(decoupled_fixed_point(res.t, e0, sc.gain, L, Z) - res.fixed_point_C()).max() < 1e-8


def test_e1_derivative_sign_is_arctan_minus_f(rng):
    """de1/dt = -(2 lambda b Z*/(L a^3)) (a^2 + b^2) (f(u) - arctan u), from eqs. 133 and 136 (finite differences)."""
    lam = 0.12
    for e0 in random_errors(rng, 10):
        t = np.linspace(0.0, 40.0, 401)
        e = decoupled_error_closed_form(t, e0, lam, L, Z)
        de = (
            decoupled_error_closed_form(t + 1e-6, e0, lam, L, Z)[:, 0]
            - decoupled_error_closed_form(t - 1e-6, e0, lam, L, Z)[:, 0]
        )
        b = np.hypot(e0[1], e0[2])
        a = np.sqrt((b * b + 4) * np.exp(2 * lam * t) - b * b)
        u = b * (a - 2) / (b * b + 2 * a)
        pred = -(2 * lam * b * Z / (L * a**3)) * (a * a + b * b) * (e1_extremum_f(u, e0[0], b, L, Z) - np.arctan(u))
        assert np.allclose(de / 2e-6, pred, atol=1e-6 * np.abs(pred).max())
        rates = np.array([decoupled_error_rates(x, lam, L, Z) for x in e])  # eqs. 133-135
        assert np.allclose(pred, rates[:, 0], atol=1e-9 * np.abs(pred).max())
        de_all = (
            decoupled_error_closed_form(t + 1e-6, e0, lam, L, Z) - decoupled_error_closed_form(t - 1e-6, e0, lam, L, Z)
        ) / 2e-6
        assert np.allclose(de_all, rates, atol=1e-6 * np.abs(rates).max())


def _monotonic(x):
    d = np.diff(x)
    tol = 1e-9 * np.abs(x).max()
    return bool(np.all(d <= tol) or np.all(d >= -tol))


@pytest.mark.slow
def test_eq270_274_monotonicity_vs_simulation():
    """Poses with tilt in (-40, 40)^2 deg, distance 0.7-1.5 m, Z* in {0.6, 1.2, 1.6} m (forward and backward)."""
    rng = np.random.default_rng(2024)
    counts = {"n": 0, "sufficient": 0, "sim_monotonic": 0, "printed_273_false_positive": 0}
    gain, T = 0.3, 20.0
    for k in range(24):
        tilt = rng.uniform(-40, 40, 2)
        dist = rng.uniform(0.7, 1.5)
        Zs = (0.6, 1.2, 1.6)[k % 3]
        sc, res = simulate_decoupled_ideal(
            duration=T, gain=gain, initial_tilt_deg=tilt, initial_distance=dist, depth=Zs, log_period=0.04
        )  # fine enough for an early dip (0.12 s)
        assert res.converged and res.t[-1] > T - 0.05
        e0 = res.e[0]
        mono = _monotonic(res.e[:, 0])
        suff = e1_monotonic_sufficient(e0, L, Zs)
        n, D = plane_from_tilt(*np.radians(tilt), dist)
        assert suff == e1_monotonic_sufficient_pose(D, n[2], Zs)  # eqs. 273-274 = eqs. 270-272
        if suff:
            assert mono, (tilt, dist, Zs)
        assert e1_monotonic_exact(e0, L, Zs, gain, res.t[-1]) == mono, (tilt, dist, Zs)
        assert _monotonic(res.e[:, 1]) and _monotonic(res.e[:, 2])  # eq. 143
        counts["n"] += 1
        counts["sufficient"] += suff
        counts["sim_monotonic"] += mono
        counts["printed_273_false_positive"] += e1_monotonic_sufficient_pose_printed(D, n[2], Zs) and not mono
    print(counts)
    assert counts["sufficient"] >= 5 and counts["sim_monotonic"] < counts["n"]  # both outcomes occur


def test_eq270_printed_sign_is_wrong():
    """A forward case (e1(0) > 0) where e1 is monotonic by simulation-free closed form and our eq. 270 holds,
    while the printed Z* < -e1(0) L / (b arctan(b/2)) cannot hold (its right-hand side is negative)."""
    n, D = plane_from_tilt(np.radians(3.0), np.radians(2.0), 1.5)
    e0 = error_from_plane(n, D, L, Z)
    b = np.hypot(e0[1], e0[2])
    assert e0[0] > 0 and e1_monotonic_sufficient(e0, L, Z)
    assert not Z < -e0[0] * L / (b * np.arctan(b / 2))
    t = np.linspace(0, 200, 20001)
    assert _monotonic(decoupled_error_closed_form(t, e0, 0.12, L, Z)[:, 0])


def test_fig42_43_written(tmp_path):
    out = plot_fig42_43(tmp_path)
    data = np.loadtxt(out["csv"], delimiter=",", skiprows=1)
    assert np.allclose(lyapunov_V(data[:, 0], data[:, 1]), 0.0, atol=1e-7)
    assert (tmp_path / "fig42_43_lyapunov.png").stat().st_size > 10000


def test_eq273_printed_bound_is_not_sufficient():
    """Tilt (-29.2, 17.7) deg at 1.12 m, Z* = 1.2 m: the printed eq. 273 promises a monotonic e1, the
    simulation (and eq. 136) show a sign change; our bound -D/(C + sqrt(1-C^2) arccos C) does not promise it."""
    tilt, dist, Zs = (-29.2, 17.7), 1.12, 1.2
    n, D = plane_from_tilt(*np.radians(tilt), dist)
    assert e1_monotonic_sufficient_pose_printed(D, n[2], Zs)
    assert not e1_monotonic_sufficient_pose(D, n[2], Zs)
    sc, res = simulate_decoupled_ideal(
        duration=20.0, gain=0.3, initial_tilt_deg=tilt, initial_distance=dist, depth=Zs, log_period=0.25
    )
    assert not _monotonic(res.e[:, 0]) and res.e[0, 0] > 0 and res.e[:, 0].min() < -0.5
    assert not e1_monotonic_exact(res.e[0], L, Zs, sc.gain, res.t[-1])
