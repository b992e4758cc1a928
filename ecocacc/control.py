"""The controller protocol shared by every follower.

A controller has ``reset()`` and ``step(t, observation) -> Command``; its
``horizon_steps`` tells the engine how many future target samples it needs
in ``observation.forecast`` (0: none).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from .forecast import Forecast

STATUS_OK = "ok"


@dataclass(frozen=True)
class Observation:
    """What the ego knows at sample k: its own state, the target's, and a forecast."""

    k: int
    ego_pos_m: float
    ego_speed_mps: float
    target_pos_m: float
    target_speed_mps: float
    forecast: Forecast | None = None

    @property
    def gap_m(self) -> float:
        return self.target_pos_m - self.ego_pos_m


@dataclass
class Command:
    """A controller's decision for one step, with solver diagnostics."""

    torque_Nm: float
    brake_N: float = 0.0
    status: str = STATUS_OK
    solve_time_s: float = 0.0
    iterations: int = 0
    fallback: bool = False
    """The step's input came from a fallback (previous plan or safety law)."""
    infeasible: bool = False
    """The solver reported the problem infeasible / failed, or slack was active."""
    plan: dict[str, np.ndarray] | None = field(default=None, repr=False)
    """Optional open-loop plan (arrays over the horizon) for plots."""
    extra: dict[str, Any] = field(default_factory=dict)


class Controller(Protocol):
    name: str
    horizon_steps: int

    def reset(self) -> None: ...

    def step(self, t: float, obs: Observation) -> Command: ...
