"""Auxiliary load block: a constant electrical load at the battery terminals."""

from __future__ import annotations

import numpy as np

from .params import AuxiliaryParams


def auxiliary_power_W(n_steps: int, q: AuxiliaryParams) -> np.ndarray:
    return np.full(n_steps, q.power_W)
