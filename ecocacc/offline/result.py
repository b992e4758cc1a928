"""The result object every offline solver returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ..vehicle import motor_speed_radps
from .problem import OfflineProblem


@dataclass
class OfflineSolution:
    """A trajectory on a time grid plus its cost, status and diagnostics.

    ``torque_Nm`` and ``brake_N`` are sampled at ``t_s`` (for piecewise-constant
    solvers, the value applied from that instant on; the last sample repeats
    the last interval's value).
    """

    method: str
    t_s: np.ndarray
    speed_mps: np.ndarray
    pos_m: np.ndarray
    torque_Nm: np.ndarray
    brake_N: np.ndarray
    cost_J: float
    success: bool
    status: str
    compute_time_s: float
    message: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def terminal_errors(self, problem: OfflineProblem) -> tuple[float, float]:
        """(position error m, speed error m/s) at the final time."""
        return (float(self.pos_m[-1] - problem.spec.distance_m),
                float(self.speed_mps[-1] - problem.spec.final_speed_mps))

    def summary(self, problem: OfflineProblem) -> dict[str, Any]:
        ds, dv = self.terminal_errors(problem)
        power = self.torque_Nm * motor_speed_radps(self.speed_mps, problem.vehicle)
        return {
            "method": self.method,
            "cost_J": float(self.cost_J),
            "success": bool(self.success),
            "status": self.status,
            "message": self.message,
            "final_position_error_m": ds,
            "final_speed_error_mps": dv,
            "compute_time_s": float(self.compute_time_s),
            "max_mechanical_power_W": float(np.max(np.abs(power))) if len(power) else None,
            **{k: v for k, v in self.extra.items() if not k.startswith("_") and not isinstance(v, np.ndarray)},
        }

    def to_pandas(self) -> pd.DataFrame:
        return pd.DataFrame({
            "method": self.method,
            "t_s": self.t_s,
            "speed_mps": self.speed_mps,
            "pos_m": self.pos_m,
            "motor_torque_Nm": self.torque_Nm,
            "brake_force_N": self.brake_N,
        })


def failed(method: str, message: str, compute_time_s: float = 0.0, status: str = "failed") -> OfflineSolution:
    """A solution object for a solver that did not produce a trajectory."""
    empty = np.zeros(0)
    return OfflineSolution(method, empty, empty, empty, empty, empty, float("nan"), False, status,
                           compute_time_s, message)
