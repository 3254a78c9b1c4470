"""Stability maps at the goal (Figs. 12, 17-21): computation first, plotting functions at the end.

* :func:`translation_map`: status of the goal equilibrium over the cross-centre offset (t_x, t_y)
  (Figs. 12 and 17), with the paper's predicted region (:func:`predicted_translation_region`).
* :func:`stable_radius`: the first unstable offset along rays from the origin, by bisection.
* :func:`rotation_sweep`: sigma_1..3 vs the cross rotation psi (Rot X) or theta (Rot Y) over a
  range of desired depths Z* (Figs. 18-21: "Zg = Z*" is the depth axis of panel a, panel b is Z* = 1.1 m).

Every function returns numpy arrays computed by :func:`ptp_drake.stability.direct_sigma_batch`.
"""

from __future__ import annotations

import dataclasses as dc
from collections.abc import Callable, Sequence

import numpy as np

from .errors import ConfigError
from .features import make_feature_set
from .stability import NO_EQUILIBRIUM, STABLE, STATUS_NAMES, UNSTABLE, direct_sigma_batch  # noqa: F401 (re-exported)


def _check_features(features: str) -> None:
    """ConfigError unless ``features`` names a registered feature set."""
    make_feature_set(features)


@dc.dataclass
class TranslationMap:
    """Goal stability over a square grid of cross-centre offsets (t_x, t_y), t_z = 0, no rotation."""

    features: str
    law: str
    baseline: float
    depth: float
    tx: np.ndarray  #: (n,) m
    ty: np.ndarray  #: (n,) m
    sigma: np.ndarray  #: (n_ty, n_tx, 3) complex, NaN without equilibrium
    status: np.ndarray  #: (n_ty, n_tx) STABLE / UNSTABLE / NO_EQUILIBRIUM
    predicted: np.ndarray | None  #: (n_ty, n_tx) bool, the paper's stable region, None if it gives none

    def agreement(self) -> float | None:
        """Fraction of cells where our stable/not-stable verdict equals the paper's region."""
        if self.predicted is None:
            return None
        return float(np.mean((self.status == STABLE) == self.predicted))


def predicted_translation_region(features: str, tx: np.ndarray, ty: np.ndarray, L: float) -> np.ndarray | None:
    """The paper's local-stability region over (t_x, t_y) (bool array of the broadcast shape), or None.

    Asked of the feature set (``FeatureSet.translation_region``): points and points-combination the
    disc of eq. 63 (eq. 86 claims the same dynamics), decoupled the square of eqs. 161/167,
    area-angles (eq. 111) and corrected (eq. 179) everywhere, plane none (Table 2 '?').
    """
    return make_feature_set(features).translation_region(tx, ty, L)


def predicted_radius(features: str, angle: np.ndarray, L: float) -> np.ndarray:
    """Distance from the origin to the paper's region boundary along direction ``angle`` (rad); inf if unbounded."""
    return make_feature_set(features).region_radius(np.asarray(angle, float), L)


def translation_map(
    features: str,
    n: int = 101,
    extent: float = 0.45,
    law: str = "constant",
    depth: float = 0.60,
    baseline: float = 0.15,
    progress: Callable[[int], None] | None = None,
    chunk: int = 4096,
) -> TranslationMap:
    """Figs. 12/17: status over (t_x, t_y) in [-extent, extent]^2 (m) on an n x n grid.

    Args:
        progress: called with the number of configurations done after each chunk.
    """
    _check_features(features)
    tx = np.linspace(-extent, extent, n)
    TX, TY = np.meshgrid(tx, tx)
    t = np.column_stack([TX.ravel(), TY.ravel(), np.zeros(TX.size)])
    sig = np.full((len(t), 3), np.nan, complex)
    st = np.empty(len(t), int)
    for lo in range(0, len(t), chunk):
        sl = slice(lo, min(len(t), lo + chunk))
        out = direct_sigma_batch(
            features, t[sl], np.zeros((sl.stop - sl.start, 3)), depth=depth, baseline=baseline, law=law
        )
        sig[sl], st[sl] = out.sigma, out.status
        if progress is not None:
            progress(sl.stop - sl.start)
    return TranslationMap(
        features,
        law,
        baseline,
        depth,
        tx,
        tx.copy(),
        sig.reshape(n, n, 3),
        st.reshape(n, n),
        predicted_translation_region(features, TX, TY, baseline),
    )


def stable_radius(
    features: str,
    angles: np.ndarray,
    r_max: float = 0.6,
    n_coarse: int = 121,
    n_bisect: int = 40,
    law: str = "constant",
    depth: float = 0.60,
    baseline: float = 0.15,
) -> np.ndarray:
    """First offset |t| (m) along each ray t = r (cos a, sin a, 0) where the goal stops being stable.

    A coarse scan over [0, r_max] then bisection (to r_max 2^-n_bisect / n_coarse). inf where the ray
    stays stable up to r_max. Returns (len(angles),).
    """
    _check_features(features)
    angles = np.asarray(angles, float)
    r = np.linspace(0.0, r_max, n_coarse)
    R, A = np.meshgrid(r, angles)
    t = np.column_stack([(R * np.cos(A)).ravel(), (R * np.sin(A)).ravel(), np.zeros(R.size)])
    ok = direct_sigma_batch(features, t, np.zeros_like(t), depth=depth, baseline=baseline, law=law).stable
    ok = ok.reshape(R.shape)
    first_bad = np.where(np.all(ok, axis=1), -1, np.argmax(~ok, axis=1))
    out = np.full(len(angles), np.inf)
    rows = np.flatnonzero(first_bad > 0)
    if rows.size:
        lo, hi = r[first_bad[rows] - 1], r[first_bad[rows]]
        dirs = np.column_stack([np.cos(angles[rows]), np.sin(angles[rows]), np.zeros(rows.size)])
        for _ in range(n_bisect):
            mid = 0.5 * (lo + hi)
            s = direct_sigma_batch(
                features, dirs * mid[:, None], np.zeros_like(dirs), depth=depth, baseline=baseline, law=law
            ).stable
            lo, hi = np.where(s, mid, lo), np.where(s, hi, mid)
        out[rows] = 0.5 * (lo + hi)
    out[first_bad == 0] = 0.0
    return out


@dc.dataclass
class RotationSweep:
    """sigma_1..3 (sorted by real part) over (Z*, angle) for a cross rotated about one camera axis."""

    features: str
    law: str
    axis: str  #: "x" (psi, Figs. 18-19) or "y" (theta, Figs. 20-21)
    baseline: float
    angles_deg: np.ndarray  #: (n_a,)
    depths: np.ndarray  #: (n_z,) Z* (m)
    sigma: np.ndarray  #: (n_z, n_a, 3) complex, NaN without equilibrium
    status: np.ndarray  #: (n_z, n_a)

    def at_depth(self, depth: float) -> np.ndarray:
        """sigma (n_a, 3) at the grid depth closest to ``depth``."""
        return self.sigma[int(np.argmin(np.abs(self.depths - depth)))]

    def stable_interval(self, depth: float) -> tuple[float, float]:
        """The widest angle interval around 0 where every sample at ``depth`` is stable (deg; NaN if 0 is not)."""
        st = self.status[int(np.argmin(np.abs(self.depths - depth)))] == STABLE
        i0 = int(np.argmin(np.abs(self.angles_deg)))
        if not st[i0]:
            return (float("nan"), float("nan"))
        lo = i0
        while lo > 0 and st[lo - 1]:
            lo -= 1
        hi = i0
        while hi < len(st) - 1 and st[hi + 1]:
            hi += 1
        return float(self.angles_deg[lo]), float(self.angles_deg[hi])


def rotation_sweep(
    features: str,
    axis: str,
    angles_deg: Sequence[float] | np.ndarray,
    depths: Sequence[float] | np.ndarray,
    law: str = "constant",
    baseline: float = 0.15,
    progress: Callable[[int], None] | None = None,
) -> RotationSweep:
    """Figs. 18-21: sigma vs the cross rotation about camera X (psi = roll) or Y (theta = pitch), per Z*."""
    _check_features(features)
    if axis not in ("x", "y"):
        raise ConfigError(f"axis: must be 'x' or 'y', got {axis!r}")
    angles = np.asarray(angles_deg, float)
    depths_m = np.asarray(depths, float)
    r = np.zeros((len(angles), 3))
    r[:, 0 if axis == "x" else 1] = angles
    sig = np.full((len(depths_m), len(angles), 3), np.nan, complex)
    st = np.empty((len(depths_m), len(angles)), int)
    for k, Z in enumerate(depths_m):
        out = direct_sigma_batch(features, np.zeros_like(r), r, depth=float(Z), baseline=baseline, law=law)
        sig[k], st[k] = out.sigma, out.status
        if progress is not None:
            progress(len(angles))
    return RotationSweep(features, law, axis, baseline, angles, depths_m, sig, st)


# ------------------------------------------------------------------ plotting (separate from computation)
def plot_translation_map(
    m: TranslationMap, path, radius: np.ndarray | None = None, radius_angles: np.ndarray | None = None
) -> None:
    """Figs. 12/17: status map, the paper's boundary dashed, our bisected boundary as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    L = m.baseline
    fig, ax = plt.subplots(figsize=(5.6, 5))
    ax.imshow(
        m.status,
        origin="lower",
        extent=(m.tx[0] / L, m.tx[-1] / L, m.ty[0] / L, m.ty[-1] / L),
        cmap=ListedColormap(["#c8e6c9", "#f4c7c3", "#bdbdbd"]),
        vmin=-0.5,
        vmax=2.5,
        interpolation="nearest",
    )
    if m.predicted is not None and not np.all(m.predicted):
        TX, TY = np.meshgrid(m.tx, m.ty)
        ax.contour(TX / L, TY / L, m.predicted.astype(float), levels=[0.5], colors="k", linestyles="--")
    if radius is not None and radius_angles is not None:
        fin = np.isfinite(radius)
        ax.plot(
            radius[fin] * np.cos(radius_angles[fin]) / L,
            radius[fin] * np.sin(radius_angles[fin]) / L,
            ".",
            color="C0",
            ms=3,
        )
    handles: list = [plt.Rectangle((0, 0), 1, 1, color=c) for c in ("#c8e6c9", "#f4c7c3", "#bdbdbd")]
    labels = ["stable", "unstable", "no equilibrium"]
    if m.predicted is not None and not np.all(m.predicted):
        handles.append(plt.Line2D([], [], color="k", ls="--"))
        labels.append("paper's boundary")
    if radius is not None:
        handles.append(plt.Line2D([], [], color="C0", marker=".", ls=""))
        labels.append("bisected boundary")
    ax.legend(handles, labels, loc="upper right", fontsize=7)
    ax.set_xlabel("t_x / L")
    ax.set_ylabel("t_y / L")
    ax.set_title(
        f"{m.features}, {m.law} law: goal stability vs cross offset\n(L = {L} m, Z* = {m.depth} m; Figs. 12, 17)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_sigma_map(fig, ax, sw: RotationSweep, j: int, ext: list, name: str) -> None:
    """Re sigma_j over (angle, Z*) on a compressed colour scale, with its zero level (Figs. 18-21, top)."""
    re = sw.sigma[..., j].real
    shown = np.sign(re) * np.minimum(np.abs(re), 3.0) ** 0.3  # compressed so that small negatives show
    im = ax.imshow(
        shown,
        origin="lower",
        aspect="auto",
        extent=ext,
        cmap="RdYlGn",
        vmin=-(3**0.3),
        vmax=3**0.3,
        interpolation="nearest",
    )
    if len(sw.depths) > 1 and np.any(np.isfinite(re)) and np.nanmin(re) < 0 < np.nanmax(re):
        A, Zg = np.meshgrid(sw.angles_deg, sw.depths)
        ax.contour(A, Zg, np.nan_to_num(re, nan=1.0), levels=[0.0], colors="k", linewidths=0.8)
    cb = fig.colorbar(im, ax=ax)
    ticks = np.array([-3.0, -1.0, -0.1, 0.0, 0.1, 1.0, 3.0])  # Re sigma, on the compressed scale
    cb.set_ticks(np.sign(ticks) * np.abs(ticks) ** 0.3, labels=[f"{v:g}" for v in ticks])
    cb.set_label(f"Re σ{j + 1} (> 0: stable)", fontsize=10)
    ax.set_facecolor("#bdbdbd")
    ax.set_title(f"σ{j + 1} (ordered by real part)", fontsize=11)
    ax.set_xlabel(f"{name} (deg)")
    ax.set_ylabel("Z* (m)")


def plot_rotation_sweep(sw: RotationSweep, path, curve_depths: Sequence[float] = (0.60, 1.10)) -> None:
    """Figs. 18-21: top, Re sigma_1..3 over (angle, Z*); bottom, sigma vs angle at the ``curve_depths``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name = "ψ (Rot X)" if sw.axis == "x" else "θ (Rot Y)"
    figs = "18-19" if sw.axis == "x" else "20-21"
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    z_lo, z_hi = sw.depths[0], sw.depths[-1]
    if z_hi - z_lo < 1e-9:  # one depth: a band of finite height
        z_lo, z_hi = z_lo - 0.05, z_hi + 0.05
    ext = [sw.angles_deg[0], sw.angles_deg[-1], z_lo, z_hi]
    for j in range(3):
        _plot_sigma_map(fig, axes[0, j], sw, j, ext, name)
    for k, Z in enumerate(curve_depths[:2]):
        ax = axes[1, k]
        s = sw.at_depth(Z)
        for j in range(3):
            ax.plot(sw.angles_deg, s[:, j].real, color=f"C{j}", label=f"Re σ{j + 1}")
            ax.plot(sw.angles_deg, s[:, j].imag, color=f"C{j}", ls=":", label=f"Im σ{j + 1}")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylim(-3, 3)
        ax.set_title(f"σ at Z* = {sw.depths[int(np.argmin(np.abs(sw.depths - Z)))]:.2f} m", fontsize=11)
        ax.set_xlabel(f"{name} (deg)")
        ax.legend(fontsize=7, ncol=2)
    ax = axes[1, 2]
    for k, Z in enumerate(curve_depths[:2]):
        st = sw.status[int(np.argmin(np.abs(sw.depths - Z)))]
        ax.plot(sw.angles_deg, st + 0.04 * k, ".", ms=3, label=f"Z* = {Z} m")
    ax.set_yticks([0, 1, 2], ["stable", "unstable", "no equilibrium"])
    ax.set_title("goal stability at these depths", fontsize=11)
    ax.set_xlabel(f"{name} (deg)")
    ax.legend(fontsize=7)
    fig.suptitle(
        f"Figs. {figs}: {sw.features} features, {sw.law} law, laser cross rotated about the camera "
        f"{sw.axis.upper()} axis (L = {sw.baseline} m; grey: no equilibrium)",
        fontsize=12,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
