"""Closed-form behaviour of the decoupled features with the constant law (Section 8.1-8.2, App. D)."""
from __future__ import annotations

import numpy as np


def decoupled_error_closed_form(t: np.ndarray, e0: np.ndarray, lam: float, L: float, Z_star: float) -> np.ndarray:
    """e(t) of eqs. 136-141 (= 243-246), shape (len(t), 3)."""
    t = np.asarray(t, float)
    e10, e20, e30 = e0
    b2 = e20 ** 2 + e30 ** 2
    b = np.sqrt(b2)
    a = np.sqrt(b2 * (np.exp(2 * lam * t) - 1.0) + 4.0 * np.exp(2 * lam * t))
    u = b * (a - 2.0) / (b2 + 2.0 * a)
    e1 = 2.0 * e10 / a - 2.0 * b * Z_star * np.arctan(u) / (a * L)
    return np.column_stack([e1, 2.0 * e20 / a, 2.0 * e30 / a])


def decoupled_error_rates(e: np.ndarray, lam: float, L: float, Z_star: float) -> np.ndarray:
    """Right-hand side of the closed loop, eqs. 133-135."""
    e1, e2, e3 = e
    r2 = e2 * e2 + e3 * e3
    return -lam * np.array([(e1 * (4 * L + r2 * L) + 2 * Z_star * r2) / (4 * L),
                            (e2 ** 3 + 4 * e2 + e2 * e3 * e3) / 4,
                            (e3 ** 3 + 4 * e3 + e3 * e2 * e2) / 4])
