"""Global analysis of the decoupled features s with the constant law (Sections 8.1-8.2, Appendix D).

Ideal sensor: e = s - s* obeys e_dot = -lambda M(e) e with M(e) = L_s(e) L*^+ (eqs. 128, 130).
The closed forms of e(t), the twist and the camera trajectory live in :mod:`ptp_drake.analytic`;
this module adds det M (eq. 131), the Lyapunov sufficient condition (eqs. 229-233), the
monotonicity conditions of e1(t) (eqs. 251-274) and the figures 26, 42 and 43.
Where the print is wrong the function computes the corrected formula and the docstring
gives the printed one (docs/maps_and_global.md lists both values).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .analytic import (
    decoupled_a_b_u,
    decoupled_error_closed_form,
    decoupled_fixed_point,
    decoupled_fixed_point_limit,
    decoupled_velocities,
)


# ------------------------------------------------------------------ eqs. 130-131, 227-228
def decoupled_M(e: np.ndarray, L: float, Z_star: float) -> np.ndarray:
    """M(e) = L_s(e) L*^+ of eq. 130, with M22 = e2^2/4 + 1 (printed e2/4 + 1)."""
    e1, e2, e3 = (float(v) for v in e)
    k = (e1 * L + 2.0 * Z_star) / (4.0 * L)
    return np.array(
        [[1.0, e2 * k, e3 * k], [0.0, e2 * e2 / 4.0 + 1.0, e2 * e3 / 4.0], [0.0, e2 * e3 / 4.0, e3 * e3 / 4.0 + 1.0]]
    )


def decoupled_det_M(e: np.ndarray) -> np.ndarray:
    """det M(e) = 1/C^2 = h^2/4 = (e2^2 + e3^2 + 4)/4 (eqs. 123, 131; the print puts a square root on it).

    Args: e (..., 3). Returns det M (...).
    """
    e = np.asarray(e, float)
    return (e[..., 1] ** 2 + e[..., 2] ** 2 + 4.0) / 4.0


def decoupled_det_M_printed(e: np.ndarray) -> np.ndarray:
    """The printed right-hand side of eq. 131, sqrt(e2^2 + e3^2 + 4)/4 (kept to document the misprint)."""
    e = np.asarray(e, float)
    return np.sqrt(e[..., 1] ** 2 + e[..., 2] ** 2 + 4.0) / 4.0


# ------------------------------------------------------------------ Lyapunov, eqs. 229-233
def lyapunov_abd(e: np.ndarray, L: float, Z_star: float) -> np.ndarray:
    """(a, b, d) = (A/C, B/C, D/(C L)) of eq. 229 from e via eqs. 122-124: (-e3/2, -e2/2, -(e1 L + 2 Z*)/(2 L)).

    Args: e (..., 3). Returns (..., 3).
    """
    e = np.asarray(e, float)
    return np.stack([-e[..., 2] / 2.0, -e[..., 1] / 2.0, -(e[..., 0] * L + 2.0 * Z_star) / (2.0 * L)], -1)


def symmetric_part_eigenvalues(a, b, d) -> np.ndarray:
    """Eigenvalues (1, sigma_2, sigma_3) of S = (M + M^T)/2, eq. 231, shape (..., 3)."""
    r = np.asarray(a, float) ** 2 + np.asarray(b, float) ** 2
    root = np.sqrt(r * (r + np.asarray(d, float) ** 2))
    return np.stack([np.ones_like(r), (2.0 + r + root) / 2.0, (2.0 + r - root) / 2.0], -1)


def lyapunov_V(X, Y) -> np.ndarray:
    """V = 4 + X^2 (4 - Y^2) of eq. 233 (X^2 = a^2 + b^2, Y^2 = d^2); S > 0 iff V > 0 (eq. 232)."""
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    return 4.0 + X * X * (4.0 - Y * Y)


def lyapunov_XY(e: np.ndarray, L: float, Z_star: float) -> np.ndarray:
    """(X, Y) = (sqrt(a^2 + b^2), |d|) of eq. 233 for errors e (..., 3); X = tan of the camera-plane tilt."""
    abd = lyapunov_abd(e, L, Z_star)
    return np.stack([np.hypot(abd[..., 0], abd[..., 1]), np.abs(abd[..., 2])], -1)


def lyapunov_V_zero_Y(X) -> np.ndarray:
    """The V = 0 curve of Fig. 43: |Y| = sqrt(4 + 4/X^2) (from eq. 233)."""
    X = np.asarray(X, float)
    with np.errstate(divide="ignore"):
        return np.sqrt(4.0 + 4.0 / (X * X))


def lyapunov_sufficient(e: np.ndarray, L: float, Z_star: float) -> np.ndarray:
    """True where S(e) is positive definite (V > 0, eq. 233): a sufficient condition along a trajectory."""
    X, Y = np.moveaxis(lyapunov_XY(e, L, Z_star), -1, 0)
    return lyapunov_V(X, Y) > 0.0


# ------------------------------------------------------------------ monotonicity of e1, eqs. 251-274
def e1_extremum_f(u: np.ndarray, e10: float, b: float, L: float, Z_star: float) -> np.ndarray:
    """f(u) of eq. 253, derived from eq. 251 with a = b (2 + u b)/(b - 2u) (eq. 252 inverted).

    f(u) = e1(0) L/(b Z*) + (2 + u b)(b - 2 u)/((b^2 + 4)(1 + u^2)); de1/dt has the sign of
    arctan(u) - f(u). (The printed eq. 254 is garbled; its values at u = 0, (b-2)/(b+2) agree
    with this one, its value at u = b/2, eq. 268, does not.)
    """
    u = np.asarray(u, float)
    return e10 * L / (b * Z_star) + (2.0 + u * b) * (b - 2.0 * u) / ((b * b + 4.0) * (1.0 + u * u))


def e1_monotonic_sufficient(e0: np.ndarray, L: float, Z_star: float) -> bool:
    """Sufficient condition for a monotonic e1(t) (eqs. 270, 272; 270 with its sign corrected).

    * b = 0: linear equation, monotonic.
    * min f > max arctan u on [0, b/2] (eq. 270 corrected): Z* < e1(0) L / (b arctan(b/2))
      (printed: Z* < -e1(0) L / (b arctan(b/2)), which can never hold when e1(0) > 0, the
      forward case the paper assigns it to).
    * max f < 0 (eq. 272): b <= 2: Z* < -e1(0) L (b^2 + 4)/(2 b^2); b > 2: Z* < -2 L e1(0)/b.
    """
    e10, e20, e30 = (float(v) for v in e0)
    b = np.hypot(e20, e30)
    if b == 0.0:
        return True
    if Z_star < e10 * L / (b * np.arctan(b / 2.0)):
        return True
    if b <= 2.0:
        return Z_star < -e10 * L * (b * b + 4.0) / (2.0 * b * b)
    return Z_star < -2.0 * L * e10 / b


def e1_monotonic_exact(
    e0: np.ndarray, L: float, Z_star: float, lam: float = 1.0, t_max: float = np.inf, n: int = 4001
) -> bool:
    """Whether e1(t) of eq. 136 is monotonic on [0, t_max]: arctan(u) - f(u) keeps its sign for u in [0, u(t_max)]."""
    e10, e20, e30 = (float(v) for v in e0)
    b = np.hypot(e20, e30)
    if b == 0.0:
        return True
    u_max = b / 2.0 if not np.isfinite(t_max) else float(decoupled_a_b_u(np.array([t_max]), e0, lam)[2][0])
    u = np.linspace(0.0, u_max, n)
    g = np.arctan(u) - e1_extremum_f(u, e10, b, L, Z_star)
    g = g[np.abs(g) > 1e-12 * max(1.0, np.abs(g).max())]
    return bool(np.all(g > 0) or np.all(g < 0))


def e1_monotonic_sufficient_pose(D0: float, C0: float, Z_star: float) -> bool:
    """The conditions of :func:`e1_monotonic_sufficient` written in the initial plane (n_z = C(0), D(0) < 0).

    Forward case (eq. 273, ours): Z* < -D(0) / (C(0) + sqrt(1 - C(0)^2) arccos C(0))
    (printed: Z* < -2 D(0) / (C(0) (2 + sqrt(1 - C(0)^2) arctan(sqrt(1 - C(0)^2)/2)))).
    Backward case (eq. 274, as printed): tilt <= 45 deg (b <= 2): Z* > -D(0)/C(0)^3;
    b > 2: Z* > -2 D(0)/(2 C(0) - sqrt(1 - C(0)^2)) when 2 C(0) > sqrt(1 - C(0)^2), never otherwise.
    """
    s = np.sqrt(max(0.0, 1.0 - C0 * C0))
    if s == 0.0:
        return True
    if Z_star < -D0 / (C0 + s * np.arccos(C0)):
        return True
    if s <= C0:  # b = 2 s / C <= 2
        return Z_star > -D0 / C0**3
    return bool(2 * C0 > s and Z_star > -2 * D0 / (2 * C0 - s))


def e1_monotonic_sufficient_pose_printed(D0: float, C0: float, Z_star: float) -> bool:
    """Eqs. 273-274 exactly as printed (to document how eq. 273 differs from ours)."""
    s = np.sqrt(max(0.0, 1.0 - C0 * C0))
    if Z_star < -2 * D0 / (C0 * (2 + s * np.arctan(s / 2))):
        return True
    if s <= C0:
        return Z_star > -D0 / C0**3
    return bool(Z_star > -2 * D0 / (2 * C0 - s))


def error_from_plane(n_C: np.ndarray, D: float, L: float, Z_star: float) -> np.ndarray:
    """e = s - s* of the ideal sensor for the plane n.X + D = 0 in the camera frame (eq. 121)."""
    A, B, C = n_C
    return np.array([-2.0 * (D + C * Z_star) / (L * C), -2.0 * B / C, -2.0 * A / C])


# ------------------------------------------------------------------ figures
def plot_fig42_43(out_dir: Path, x_max: float = 1.5, y_max: float = 8.0, n: int = 121) -> dict:
    """Figs. 42 (V(X, Y) surface, eq. 233) and 43 (V = 0 curve) into ``out_dir``/fig42_43_lyapunov.png.

    Returns: {"png", "csv"} paths; the CSV holds the V = 0 curve |Y|(X).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import style_3d_axes

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    X, Y = np.meshgrid(np.linspace(-x_max, x_max, n), np.linspace(-y_max, y_max, n))
    V = lyapunov_V(X, Y)
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot_surface(X, Y, np.clip(V, -60, None), cmap="viridis", linewidth=0, antialiased=True)
    style_3d_axes(ax, ("X = √(a²+b²)", "Y = D/(CL)", "V"), unit="")
    ax.set_title("Fig. 42: V = 4 + X²(4 - Y²) (eq. 233)")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.contourf(X, Y, V > 0, levels=[-0.5, 0.5, 1.5], colors=["#f4c7c3", "#c8e6c9"])
    ax2.contour(X, Y, V, levels=[0.0], colors="k")
    Z_over_L = 0.60 / 0.15
    ax2.axhline(Z_over_L, color="C0", ls="--", lw=1)
    ax2.axhline(-Z_over_L, color="C0", ls="--", lw=1, label="goal |d| = Z*/L = 4")
    xs = 2.0 / np.sqrt(Z_over_L**2 - 4.0)
    ax2.plot(
        [xs, -xs],
        [Z_over_L, -Z_over_L],
        "o",
        color="C0",
        label=f"V = 0 at X = {xs:.4f} (tilt {np.degrees(np.arctan(xs)):.1f}°)",
    )
    ax2.set_xlabel("X")
    ax2.set_ylabel("Y")
    ax2.set_title("Fig. 43: V = 0 (green: S > 0)")
    ax2.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    png = out_dir / "fig42_43_lyapunov.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    xc = np.linspace(0.05, x_max, 60)
    csv = out_dir / "fig43_V0_curve.csv"
    np.savetxt(
        csv, np.column_stack([xc, lyapunov_V_zero_Y(xc)]), delimiter=",", header="X,absY_V0", comments="", fmt="%.10g"
    )
    return {"png": str(png), "csv": str(csv)}


def simulate_decoupled_ideal(
    duration: float = 30.0,
    gain: float | None = None,
    initial_tilt_deg=None,
    initial_distance: float | None = None,
    depth: float | None = None,
    log_period: float | None = None,
):
    """The continuous, noise-free run of Section 8.7.1 (decoupled s, constant law, ideal sensor) behind eqs. 136-158."""
    from .config import load_scenario
    from .simulate import simulate

    sc = load_scenario("ideal")
    sc.period, sc.pixel_noise_std, sc.duration, sc.image_bounds = 0.0, 0.0, float(duration), False
    if gain is not None:
        sc.gain = float(gain)
    if initial_tilt_deg is not None:
        sc.initial_tilt_deg = [float(v) for v in initial_tilt_deg]
    if initial_distance is not None:
        sc.initial_distance = float(initial_distance)
    if depth is not None:
        sc.depth = float(depth)
    return sc, simulate(sc, "decoupled", "constant", log_period=log_period)


def fig26_data(duration: float = 30.0) -> dict:
    """Closed forms (eqs. 136-150) and simulation of Fig. 26 on the simulated time grid, plus their max errors."""
    sc, res = simulate_decoupled_ideal(duration)
    L, Zs, lam = sc.cross.baseline, sc.depth, sc.gain
    e0 = res.e[0]
    t = res.t
    out = {
        "t": t,
        "e0": e0,
        "L": L,
        "Z_star": Zs,
        "gain": lam,
        "e_closed": decoupled_error_closed_form(t, e0, lam, L, Zs),
        "e_sim": res.e,
        "v_closed": decoupled_velocities(t, e0, lam, L, Zs),
        "v_sim": res.v[:, [2, 3, 4]],
        "X_closed": decoupled_fixed_point(t, e0, lam, L, Zs),
        "X_sim": res.fixed_point_C(),
        "X_limit": decoupled_fixed_point_limit(e0, L, Zs),
    }
    out["max_error"] = {k: float(np.abs(out[f"{k}_closed"] - out[f"{k}_sim"]).max()) for k in ("e", "v", "X")}
    return out


def plot_fig26(out_dir: Path, duration: float = 30.0) -> dict:
    """Fig. 26 (e(t), twist, fixed point of eqs. 136-150, 3-D) over the simulation: ``out_dir``/fig26_analytic_vs_sim.png.

    Returns: {"png", "csv", "max_error": {"e", "v", "X"}, "X_limit", "X_end"}.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import style_3d_axes

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    d = fig26_data(duration)
    t = d["t"]
    fig = plt.figure(figsize=(12, 9))
    panels = [
        ("e", ["e1", "e2", "e3"], "a) e(t) (eqs. 136-138)"),
        ("v", ["Vz (m/s)", "Ωx (rad/s)", "Ωy (rad/s)"], "b) velocities (eq. 147)"),
        ("X", ["X", "Y", "Z"], "c) camera trajectory: start point in the camera frame (eq. 150, m)"),
    ]
    for k, (key, names, title) in enumerate(panels):
        ax = fig.add_subplot(2, 2, k + 1)
        for j, name in enumerate(names):
            ax.plot(t, d[f"{key}_closed"][:, j], color=f"C{j}", lw=2.5, alpha=0.5, label=f"{name} closed form")
            ax.plot(t[::10], d[f"{key}_sim"][::10, j], "x", color=f"C{j}", ms=4, label=f"{name} simulation")
        ax.set_title(f"{title}; max |diff| {d['max_error'][key]:.1e}", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=6, ncol=2)
    ax = fig.add_subplot(2, 2, 4, projection="3d")
    Xc, Xs = d["X_closed"], d["X_sim"]
    ax.plot(Xc[:, 0], Xc[:, 1], Xc[:, 2], lw=2.5, alpha=0.5, label="closed form (eq. 150)")
    ax.plot(Xs[::10, 0], Xs[::10, 1], Xs[::10, 2], "x", ms=3, label="simulation")
    ax.plot(*Xc[0], "o", color="k")
    ax.plot(*Xc[-1], "*", color="k", ms=10)
    ax.plot(*d["X_limit"], "s", color="r", label="t → ∞ (eqs. 154-158)")
    ax.set_title("d) camera trajectory, 3-D ('o' start, '*' end)", fontsize=9)
    style_3d_axes(ax)
    ax.legend(fontsize=7)
    fig.suptitle(f"Fig. 26: decoupled s, constant law, ideal sensor, e(0) = {np.round(d['e0'], 4)}", fontsize=10)
    fig.tight_layout()
    png = out_dir / "fig26_analytic_vs_sim.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)
    csv = out_dir / "fig26_analytic_vs_sim.csv"
    cols = [t] + [d[f"{k}_{w}"][:, j] for k in ("e", "v", "X") for w in ("closed", "sim") for j in range(3)]
    header = "t," + ",".join(f"{k}{j + 1}_{w}" for k in ("e", "v", "X") for w in ("closed", "sim") for j in range(3))
    np.savetxt(csv, np.column_stack(cols), delimiter=",", header=header, comments="", fmt="%.12g")
    return {
        "png": str(png),
        "csv": str(csv),
        "max_error": d["max_error"],
        "X_limit": d["X_limit"].tolist(),
        "X_end": d["X_sim"][-1].tolist(),
        "e0": d["e0"].tolist(),
    }
