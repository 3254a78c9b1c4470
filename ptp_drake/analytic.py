"""Closed-form behaviour of the decoupled features with the constant law (Section 8.1-8.2, App. D)."""

from __future__ import annotations

import numpy as np


def decoupled_a_b_u(t: np.ndarray, e0: np.ndarray, lam: float):
    """(a(t), b, u(t)) of eqs. 139-141 (= 245, 246, 252).

    Args:
        t: times (s); e0: e(0) = (e1, e2, e3); lam: gain lambda (1/s).
    Returns:
        a(t) (len(t),), b (float), u(t) (len(t),).
    """
    t = np.asarray(t, float)
    b2 = float(e0[1]) ** 2 + float(e0[2]) ** 2
    b = np.sqrt(b2)
    E2 = np.exp(2 * lam * t)
    a = np.sqrt(b2 * (E2 - 1.0) + 4.0 * E2)
    u = b * (a - 2.0) / (b2 + 2.0 * a)
    return a, b, u


def decoupled_error_closed_form(t: np.ndarray, e0: np.ndarray, lam: float, L: float, Z_star: float) -> np.ndarray:
    """e(t) of eqs. 136-141 (= 243-246), shape (len(t), 3)."""
    e10, e20, e30 = e0
    a, b, u = decoupled_a_b_u(t, e0, lam)
    e1 = 2.0 * e10 / a - 2.0 * b * Z_star * np.arctan(u) / (a * L)
    return np.column_stack([e1, 2.0 * e20 / a, 2.0 * e30 / a])


def decoupled_error_rates(e: np.ndarray, lam: float, L: float, Z_star: float) -> np.ndarray:
    """Right-hand side of the closed loop, eqs. 133-135."""
    e1, e2, e3 = e
    r2 = e2 * e2 + e3 * e3
    return -lam * np.array(
        [
            (e1 * (4 * L + r2 * L) + 2 * Z_star * r2) / (4 * L),
            (e2**3 + 4 * e2 + e2 * e3 * e3) / 4,
            (e3**3 + 4 * e3 + e3 * e2 * e2) / 4,
        ]
    )


def decoupled_velocities(t: np.ndarray, e0: np.ndarray, lam: float, L: float, Z_star: float) -> np.ndarray:
    """(V_z, Omega_x, Omega_y)(t) of eq. 147 (v = -lambda L*^+ e, eq. 145), shape (len(t), 3)."""
    e = decoupled_error_closed_form(t, e0, lam, L, Z_star)
    return lam * np.column_stack([0.5 * L * e[:, 0], 0.5 * e[:, 1], -0.5 * e[:, 2]])


def decoupled_fixed_point(t: np.ndarray, e0: np.ndarray, lam: float, L: float, Z_star: float) -> np.ndarray:
    """X(t) of eq. 150: the initial camera origin in the current camera frame, shape (len(t), 3).

    Solves eq. 149 with X(0) = 0. Two misprints of eq. 150 are corrected (checked by
    integrating eq. 149 and against the simulation): the last term of X(t), Y(t) is
    -b^3 Z* (a - 2) (printed +), and Z(t) has a '+' before 2 Z* (a - 2 e^{lambda t})
    (printed without operator). With b = 0 (parallel start) X = Y = 0.
    """
    t = np.asarray(t, float)
    e10, e20, e30 = (float(v) for v in e0)
    a, b, u = decoupled_a_b_u(t, e0, lam)
    E = np.exp(lam * t)
    h2 = b * b + 4.0  # h(0)^2, eq. 123
    Zt = -(-b * b * Z_star * (E - 1.0) + e10 * L * (a - 2.0) + 2.0 * Z_star * (a - 2.0 * E)) / (h2 * E)
    if b == 0.0:
        return np.column_stack([0.0 * t, 0.0 * t, Zt])
    F = (
        E * b * b * Z_star * h2 * np.arctan(u) - e10 * L * b * (E * h2 - b * b - 2.0 * a) - b**3 * Z_star * (a - 2.0)
    ) / (E * h2 * b**3)
    return np.column_stack([e30 * F, e20 * F, Zt])


def decoupled_fixed_point_limit(e0: np.ndarray, L: float, Z_star: float) -> np.ndarray:
    """lim X(t) for t -> inf, eqs. 154-157 with eq. 156 corrected to (h Z* - e1 L - 2 Z*)/h = D(0) + Z* (eq. 158).

    Eq. 156 prints (e1(0) L - 2 Z* + h(0) Z*)/h(0): the sign of e1(0) L is wrong.
    """
    e10, e20, e30 = (float(v) for v in e0)
    b = np.hypot(e20, e30)
    h = np.sqrt(b * b + 4.0)
    Zinf = (h * Z_star - e10 * L - 2.0 * Z_star) / h
    if b == 0.0:
        return np.array([0.0, 0.0, Zinf])
    G = (
        -2 * b * b * Z_star * (h * np.arctan(2.0 / b) + b) + np.pi * b * b * Z_star * h + 2 * b * e10 * L * (2.0 - h)
    ) / (2 * b**3 * h)  # eq. 157
    return np.array([e30 * G, e20 * G, Zinf])
