"""The paper's metrics: MSE with a scaling factor k (section 5.1) and the mean absolute torque."""

from __future__ import annotations

import numpy as np


def window_mask(t: np.ndarray, last: float | None = None) -> np.ndarray:
    """All samples, or those of the last ``last`` seconds (the paper's exo4 window is 4 s)."""
    if last is None:
        return np.ones_like(t, dtype=bool)
    return t >= t[-1] - last + 1e-12


def mse(e: np.ndarray, t: np.ndarray, k: float = 100.0, last: float | None = None) -> np.ndarray:
    """Per joint: (1/N) sum k e(i)^2 over the window (section 5.1, k = 100)."""
    m = window_mask(t, last)
    return k * np.mean(np.asarray(e)[m] ** 2, axis=0)


def mean_abs(u: np.ndarray, t: np.ndarray, last: float | None = None) -> np.ndarray:
    """Per joint: (1/N) sum |u(i)| over the window (Tables 3 and 7)."""
    m = window_mask(t, last)
    return np.mean(np.abs(np.asarray(u)[m]), axis=0)


__all__ = ["mean_abs", "mse", "window_mask"]
