"""Robust pieces of the calibration: a line through 3-D spots that outvotes wrong spots, and the assignment of
each view's spots to the lasers by the best permutation against the current lines.

A spot given to the wrong laser (lasers swapped in a view, one spot with another laser's label) is a gross outlier
of the line it is written under but fits another laser's line. :func:`robust_line` (least median of squares over
pairs of spots, then total least squares on the inliers) keeps such a spot out of the initial lines;
:func:`relabel_views` then gives each view's spots to the lasers by the injective map of least truncated squared
reprojection error, and changes a view's labels only when the written ones leave a spot beyond the threshold and
the new ones put every moved spot within it.
"""

import dataclasses as dc
import functools
import itertools
import math

import numpy as np

from ..camera import project
from ..config import Intrinsics
from .observations import Observations, spots_on_planes

#: Candidate lines (pairs of spots) scored by the least-median-of-squares start; all pairs below this.
LMEDS_PAIRS = 300
#: Spots of one laser used to score a candidate line (a fixed subsample of the larger sets).
LMEDS_SCORE_POINTS = 4000
#: Inliers of the best candidate: within this many robust standard deviations (Rousseeuw's LMedS scale).
LMEDS_INLIER_SIGMA = 2.5
#: The 24 assignments of four slots to four lasers.
PERMUTATIONS = np.array(list(itertools.permutations(range(4))))
#: Views relabelled at once (the 24 x 4 errors of each view are held for these only; with N lasers, N! x N errors
#: a view, so that many fewer views).
RELABEL_CHUNK_VIEWS = 20_000
#: Most lasers relabelled by trying every permutation at once; more: scipy's linear_sum_assignment view by view.
MAX_PERMUTED_LASERS = 6


@functools.cache
def permutations(n: int) -> np.ndarray:
    """The n! assignments of n slots to n lasers (PERMUTATIONS for four)."""
    return PERMUTATIONS if n == 4 else np.array(list(itertools.permutations(range(n))))


@dc.dataclass
class Relabelled:
    """A spot written under laser ``written`` in ``view`` that the lines give to laser ``assigned``: its
    reprojection error (px) under each label."""

    view: int
    written: int
    assigned: int
    residual_written_px: float
    residual_assigned_px: float


def _tls(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and principal direction (Z >= 0) of points (n, 3) from the 3x3 scatter matrix (linear in n)."""
    c = P.mean(axis=0)
    Q = P - c
    w, V = np.linalg.eigh(Q.T @ Q)
    u = V[:, -1]
    return c, (u if u[2] >= 0 else -u)


def _distances(P: np.ndarray, c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Distances of the points (n, 3) to the line c + s u (u unit)."""
    Q = P - c
    return np.linalg.norm(Q - np.outer(Q @ u, u), axis=1)


def robust_line(P: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroid, unit direction with Z >= 0, inlier mask) of the line through 3-D spots (n, 3): the pair of spots
    whose line has the least median squared distance to the others, then total least squares on the spots within
    LMEDS_INLIER_SIGMA robust standard deviations of it. Two spots give their line; memory linear in n."""
    n = len(P)
    if n <= 2:
        c, u = _tls(P)
        return c, u, np.ones(n, bool)
    rng = np.random.default_rng(seed)
    if n * (n - 1) // 2 <= LMEDS_PAIRS:
        pairs = np.array(list(itertools.combinations(range(n), 2)))
    else:
        pairs = rng.integers(0, n, (LMEDS_PAIRS, 2))
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    score_pts = P if n <= LMEDS_SCORE_POINTS else P[rng.choice(n, LMEDS_SCORE_POINTS, replace=False)]
    u = P[pairs[:, 1]] - P[pairs[:, 0]]
    norm = np.linalg.norm(u, axis=1)
    pairs, u = pairs[norm > 1e-9], u[norm > 1e-9] / norm[norm > 1e-9, None]
    if not len(pairs):
        c, u = _tls(P)
        return c, u, np.ones(n, bool)
    med = np.empty(len(pairs))
    step = max(1, 2_000_000 // len(score_pts))  # candidates scored at once: memory bounded
    for a in range(0, len(pairs), step):
        Q = score_pts[None, :, :] - P[pairs[a : a + step, 0]][:, None, :]
        along = np.einsum("kni,ki->kn", Q, u[a : a + step])
        d2 = np.einsum("kni,kni->kn", Q, Q) - along**2
        med[a : a + step] = np.median(d2, axis=1)
    q = int(np.argmin(med))
    best, best_med = (P[pairs[q, 0]], u[q]), max(float(med[q]), 0.0)
    scale = 1.4826 * (1.0 + 5.0 / max(n - 2, 1)) * math.sqrt(best_med)
    inlier = _distances(P, *best) <= max(LMEDS_INLIER_SIGMA * scale, 1e-9)
    if inlier.sum() < 2:
        inlier[:] = True
    c, u = _tls(P[inlier])
    return c, u, inlier


def predicted_pixels(p_CO: np.ndarray, u_C: np.ndarray, obs: Observations, intr: Intrinsics) -> np.ndarray:
    """(m, N, 2): the pixel of each of the N lasers' rays on each row's plane (NaN where the ray misses it)."""
    n = len(p_CO)
    out = np.full((len(obs), n, 2), np.nan)
    for k in range(n):
        P, ok = spots_on_planes(
            np.broadcast_to(p_CO[k], obs.n.shape), np.broadcast_to(u_C[k], obs.n.shape), obs.n, obs.d
        )
        out[ok, k] = project(intr, P[ok])
    return out


def _slots(obs: Observations, n: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """(view ids (V,), row index of each view's laser slot (V, n), -1 where not observed)."""
    views, vi = np.unique(obs.view, return_inverse=True)
    idx = np.full((len(views), n), -1)
    idx[vi, obs.laser - 1] = np.arange(len(obs))
    return views, idx


def relabel_views(obs: Observations, pred: np.ndarray, threshold_px: float) -> tuple[np.ndarray, list[Relabelled]]:
    """(labels (m,), the changed spots): per view, the injective map of its spots to the lasers of least total
    min(e^2, threshold^2) (e the reprojection error against the lines' predictions ``pred``, (m, N, 2)); a view's
    labels change only if every spot the map moves has e > threshold under its written label and e <= threshold
    under its new one (the other spots of the view, even outliers, keep their labels)."""
    n = pred.shape[1]
    all_views, all_idx = _slots(obs, n)
    labels = obs.laser.copy()
    out: list[Relabelled] = []
    if n > MAX_PERMUTED_LASERS:
        _relabel_assignment(obs, pred, threshold_px, all_views, all_idx, labels, out)
        return labels, out
    chunk = max(1, RELABEL_CHUNK_VIEWS * 24 * 4 // (len(permutations(n)) * n))
    for a in range(0, len(all_views), chunk):
        c = slice(a, a + chunk)
        _relabel_chunk(obs, pred, threshold_px, all_views[c], all_idx[c], labels, out)
    return labels, out


def _relabel_chunk(obs, pred, threshold_px, views, idx, labels, out) -> None:
    """relabel_views on the views ``views`` (their slots ``idx``), writing into ``labels`` and ``out``."""
    seen = idx >= 0
    rows = np.where(seen, idx, 0)
    err = np.linalg.norm(obs.uv[rows][:, :, None, :] - pred[rows], axis=3)  # (V, slot, laser)
    err = np.where(np.isfinite(err), err, np.inf)
    cap = threshold_px**2
    perms = permutations(idx.shape[1])
    slot = np.arange(idx.shape[1])
    # cost[v, q] = sum over observed slots s of min(err[v, s, perm_q[s]]^2, cap); ties prefer fewer changes.
    e_perm = err[:, slot[None, :], perms]  # (V, N!, N)
    changed = perms != slot[None, :]
    cost = np.sum(np.where(seen[:, None, :], np.minimum(e_perm**2, cap) + 1e-9 * cap * changed, 0.0), axis=2)
    q = np.argmin(cost, axis=1)
    e_best = e_perm[np.arange(len(views)), q]
    e_written = err[:, slot, slot]
    move = seen & changed[q]  # observed spots the best map gives to another laser
    moves = np.any(move, axis=1) & np.all(~move | ((e_written > threshold_px) & (e_best <= threshold_px)), axis=1)
    for v in np.flatnonzero(moves):
        for s in np.flatnonzero(seen[v] & changed[q[v]]):
            k = int(perms[q[v], s])
            labels[idx[v, s]] = k + 1
            out.append(Relabelled(int(views[v]), int(s + 1), k + 1, float(e_written[v, s]), float(e_best[v, s])))


def _relabel_assignment(obs, pred, threshold_px, views, idx, labels, out) -> None:
    """relabel_views for more than MAX_PERMUTED_LASERS lasers: each view's least-cost injective map of its observed
    spots to the lasers by scipy's linear_sum_assignment (the same cost as the permutations'), the same rule for
    changing labels."""
    from scipy.optimize import linear_sum_assignment

    cap = threshold_px**2
    for v in range(len(views)):
        slots = np.flatnonzero(idx[v] >= 0)
        rows = idx[v, slots]
        err = np.linalg.norm(obs.uv[rows][:, None, :] - pred[rows], axis=2)  # (observed slot, laser)
        err = np.where(np.isfinite(err), err, np.inf)
        cost = np.minimum(err**2, cap) + 1e-9 * cap * (slots[:, None] != np.arange(err.shape[1])[None, :])
        _, lasers = linear_sum_assignment(cost)
        e_written, e_best = err[np.arange(len(slots)), slots], err[np.arange(len(slots)), lasers]
        move = lasers != slots
        if move.any() and np.all(~move | ((e_written > threshold_px) & (e_best <= threshold_px))):
            for j in np.flatnonzero(move):
                labels[rows[j]] = lasers[j] + 1
                out.append(Relabelled(int(views[v]), int(slots[j] + 1), int(lasers[j] + 1), float(e_written[j]),
                                      float(e_best[j])))  # fmt: skip
