"""Auxiliary load block: a constant electrical load at the battery terminals, plus an optional warm-up excess."""

from __future__ import annotations

import numpy as np

from .params import AuxiliaryParams


def warmup_factor(t_s, q: AuxiliaryParams) -> np.ndarray:
    """exp(−t/τ) for t ≥ 0 (time since key-on), 1 before."""
    t = np.maximum(np.asarray(t_s, float), 0.0)
    return np.exp(-t / q.warmup_time_constant_s)


def auxiliary_power_W(t_s, q: AuxiliaryParams) -> np.ndarray:
    """Load at the battery terminals over each step starting at ``t_s``."""
    t = np.asarray(t_s, float)
    if q.warmup_extra_W == 0.0:
        return np.full(t.shape, q.power_W)
    return q.power_W + q.warmup_extra_W * warmup_factor(t, q)
