"""What the controller is told about the target over its horizon.

A forecast is the target's position and speed at the next ``n + 1`` sample
instants t_k, t_k+1, ..., t_k+n (the first entry is the present).

``perfect``
    The true trace. Past the end of the trace the target holds its last
    speed (and its position grows accordingly).
``constant-speed``
    The target is assumed to keep its current speed over the horizon.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .traces import TargetTrace


@dataclass(frozen=True)
class Forecast:
    pos_m: np.ndarray
    speed_mps: np.ndarray


class PerfectForecast:
    kind = "perfect"

    def __init__(self, trace: TargetTrace):
        self.trace = trace

    def __call__(self, k: int, n: int) -> Forecast:
        tr = self.trace
        last = tr.steps
        idx = np.arange(k, k + n + 1)
        inside = np.minimum(idx, last)
        pos = tr.pos_m[inside].copy()
        speed = tr.speed_mps[inside].copy()
        beyond = idx > last
        if beyond.any():
            pos[beyond] = tr.pos_m[last] + tr.speed_mps[last] * (idx[beyond] - last) * tr.ts_s
        return Forecast(pos, speed)


class ConstantSpeedForecast:
    kind = "constant-speed"

    def __init__(self, trace: TargetTrace):
        self.trace = trace

    def __call__(self, k: int, n: int) -> Forecast:
        tr = self.trace
        k = min(k, tr.steps)
        steps = np.arange(n + 1)
        v = tr.speed_mps[k]
        return Forecast(tr.pos_m[k] + v * steps * tr.ts_s, np.full(n + 1, v))


FORECASTS = {"perfect": PerfectForecast, "constant-speed": ConstantSpeedForecast}


def make_forecast(kind: str, trace: TargetTrace):
    return FORECASTS[kind](trace)
