"""What the controller is told about the target over its horizon.

A forecast is the target's position and speed at the next ``n + 1`` sample
instants t_k, t_k+1, ..., t_k+n (the first entry is the present).

The V2V link (scenario key ``forecast:``) is modelled as one message per
sample t_m that the target sends: its position s_m, its speed v_m (plus
noise) and, for ``perfect``, its own plan. What the ego makes of the latest
message it has received is the forecast model (``type``):

``perfect``
    The message carries the target's plan: the true trace from t_m on
    (for ``horizon_s`` if given). Past the plan's end, and past the end of
    the trace, the target holds its last speed.
``constant-speed``
    The target keeps the speed of the message.
``constant-acceleration``
    The acceleration is the least-squares slope of the speeds received over
    the last ``fit_window_s`` (default 1 s, our choice: ten messages, long
    enough to average noise, short enough to follow a braking target); the
    target keeps it from the message's speed, until it stops (speed ≥ 0).
    Exact for a target that accelerates uniformly.
``sinusoid``
    Thesis §7.3.3: v(t) = c + a·sin ωt + b·cos ωt fitted by least squares to
    the speeds received over the last ``fit_window_s`` (default 30 s, our
    choice: three quarters of a UDDS stop-and-go wave), ω searched over
    periods from 3 s to twice the window and refined; the fitted curve is
    extrapolated from the message's speed (v_m + f(t) − f(t_m)), speed ≥ 0.
    Falls back to constant speed while fewer than 10 messages are in the
    window. Exact for a sinusoidal target.

Impairments, applied on top of any type and composable:

``delay_s``
    A message sent at t_m arrives at t_m + delay (messages are time-stamped,
    so the ego extrapolates it to the present by the same model). Until the
    first message has arrived, message 0 is used (the link was up before the
    run started).
``dropout_prob``, ``dropout_burst_s``
    Time is cut into slots of ``dropout_burst_s`` (default: one sample);
    each slot's messages are lost together with probability
    ``dropout_prob``. The ego holds the last received message and
    extrapolates it over the longer gap. Message 0 is never lost.
``noise_std_mps``
    Each message's speed carries an independent Gaussian error (a speed
    sensor error of the sender; a plan is offset by its message's error).
    Positions are not noisy; forecast positions are the message's position
    plus the trapezoidal integral of the forecast speeds (the traces'
    convention).
``horizon_s``
    The transmitted forecast covers ``horizon_s`` from the message's time;
    beyond it the ego holds its last speed (for constant-speed this changes
    nothing).
``seed``
    Noise and dropouts are drawn once per run from ``seed`` (separate
    streams, so changing the dropout does not change the noise).

``ecocacc.runner.run_scenario`` gives this forecast to every controller but the
baseline, which gets the same type unimpaired (:func:`unimpaired`): the
reference of every saving does not move with the impairment studied.

The emergency monitor of the Eco-CACC (``ecocacc/mpc/safety.py``) uses
measurements only (the gap and both speeds, the plant's true values; the
target's deceleration from its measured speeds), never the forecast, and
checks the command about to be applied: whatever the forecast says, the gap
stays ≥ dmin − 1 cm whenever the measured state allows it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .traces import TargetTrace

if TYPE_CHECKING:  # the scenario module imports this one (via the controllers)
    from .scenario import ForecastSpec

CONST_ACC_WINDOW_S = 1.0
SINUSOID_WINDOW_S = 30.0
SINUSOID_MIN_POINTS = 10
SINUSOID_MIN_PERIOD_S = 3.0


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
        if 0 <= k and k + n <= last:  # inside the trace: copies of two slices (what the general case gives)
            return Forecast(tr.pos_m[k:k + n + 1].copy(), tr.speed_mps[k:k + n + 1].copy())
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


def _steps(value_s: float, ts_s: float, key: str, file: str | None) -> int:
    """``value_s`` as a whole number of samples; InputError if it is not a multiple of Ts."""
    k = round(value_s / ts_s)
    if abs(k * ts_s - value_s) > 1e-9 * max(1.0, value_s):
        from .errors import InputError

        raise InputError(file, key, value_s, f"a multiple of ts_s = {ts_s} s")
    return int(k)


def fit_line_slope(t: np.ndarray, v: np.ndarray) -> float:
    """Least-squares slope of v(t); 0 with fewer than two points."""
    if len(t) < 2:
        return 0.0
    tc = t - t.mean()
    den = float(tc @ tc)
    return float(tc @ (v - v.mean()) / den) if den > 0 else 0.0


def fit_sinusoid(t: np.ndarray, v: np.ndarray, max_period_s: float,
                 min_period_s: float = SINUSOID_MIN_PERIOD_S) -> tuple[float, np.ndarray] | None:
    """Least-squares v ≈ c + a·sin ωt + b·cos ωt: (ω, [c, a, b]), or None if no ω beats a constant.

    ω is searched on 64 log-spaced periods in [min_period_s, max_period_s],
    then refined by a bounded scalar search between the neighbours of the
    best grid point. ``t`` should be centred near zero for conditioning.
    """
    from scipy.optimize import minimize_scalar

    def sse(w: float) -> tuple[float, np.ndarray]:
        X = np.column_stack([np.ones_like(t), np.sin(w * t), np.cos(w * t)])
        coef, *_ = np.linalg.lstsq(X, v, rcond=None)
        r = v - X @ coef
        return float(r @ r), coef

    periods = np.geomspace(min_period_s, max_period_s, 64)
    omegas = 2 * np.pi / periods
    errs = [sse(w)[0] for w in omegas]
    i = int(np.argmin(errs))
    lo, hi = omegas[min(i + 1, len(omegas) - 1)], omegas[max(i - 1, 0)]
    w = omegas[i]
    if hi > lo:
        res = minimize_scalar(lambda x: sse(x)[0], bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-10 * w})
        if res.fun <= errs[i]:
            w = float(res.x)
    err, coef = sse(w)
    const = v - v.mean()
    if err >= float(const @ const):
        return None
    return w, coef


class V2VForecast:
    """A forecast model with V2V impairments (module docstring); deterministic for a given seed."""

    def __init__(self, spec: "ForecastSpec", trace: TargetTrace, file: str | None = None):
        self.spec = spec
        self.kind = spec.type
        self.trace = trace
        ts = trace.ts_s
        self.delay_k = _steps(spec.delay_s, ts, "forecast.delay_s", file)
        self.horizon_k = None if spec.horizon_s is None else _steps(spec.horizon_s, ts, "forecast.horizon_s", file)
        burst_k = 1 if spec.dropout_burst_s is None else _steps(spec.dropout_burst_s, ts, "forecast.dropout_burst_s", file)
        if burst_k < 1:
            from .errors import InputError

            raise InputError(file, "forecast.dropout_burst_s", spec.dropout_burst_s, f"at least ts_s = {ts} s")
        default_w = SINUSOID_WINDOW_S if spec.type == "sinusoid" else CONST_ACC_WINDOW_S
        self.window_k = max(1, round((spec.fit_window_s or default_w) / ts))
        n_msg = trace.steps + 1
        self.noise_mps = (np.random.default_rng([spec.seed, 1]).normal(0.0, spec.noise_std_mps, n_msg)
                          if spec.noise_std_mps > 0 else np.zeros(n_msg))
        received = np.ones(n_msg, dtype=bool)
        if spec.dropout_prob > 0:
            slots = -(-n_msg // burst_k)
            lost = np.random.default_rng([spec.seed, 2]).random(slots) < spec.dropout_prob
            received = ~np.repeat(lost, burst_k)[:n_msg]
            received[0] = True
        self.received = received
        # latest received message index at or before m
        self.latest = np.maximum.accumulate(np.where(received, np.arange(n_msg), 0))
        self.sent_speed_mps = trace.speed_mps + self.noise_mps
        self._cache: dict[int, Any] = {}

    # -- what the ego has ------------------------------------------------------
    def message_at(self, k: int) -> int:
        """Index of the message the ego uses at sample k."""
        m = min(max(k - self.delay_k, 0), self.trace.steps)
        return int(self.latest[m])

    def _received_window(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        lo = max(0, j - self.window_k)
        m = np.arange(lo, j + 1)
        m = m[self.received[lo:j + 1]]
        return (m - j) * self.trace.ts_s, self.sent_speed_mps[m]

    def _model_speeds(self, j: int, length: int) -> np.ndarray:
        """Forecast speeds at t_j + i·Ts, i = 0..length, from message j (before the horizon cap)."""
        tr = self.trace
        i = np.arange(length + 1)
        vj = self.sent_speed_mps[j]
        if self.kind == "perfect":
            return tr.speed_mps[np.minimum(j + i, tr.steps)] + self.noise_mps[j]
        if self.kind == "constant-speed":
            return np.full(length + 1, vj)
        if self.kind == "constant-acceleration":
            if j not in self._cache:
                self._cache = {j: fit_line_slope(*self._received_window(j))}
            return vj + self._cache[j] * i * tr.ts_s
        if self.kind == "sinusoid":
            if j not in self._cache:
                t, v = self._received_window(j)
                fit = None
                if len(t) >= SINUSOID_MIN_POINTS:
                    fit = fit_sinusoid(t, v, max_period_s=max(2.0 * self.window_k * tr.ts_s, 2 * SINUSOID_MIN_PERIOD_S))
                self._cache = {j: fit}
            fit = self._cache[j]
            if fit is None:
                return np.full(length + 1, vj)
            w, (c, a, b) = fit
            tau = i * tr.ts_s
            return vj + a * (np.sin(w * tau) - 0.0) + b * (np.cos(w * tau) - 1.0)
        raise ValueError(f"unknown forecast type {self.kind!r}")

    def __call__(self, k: int, n: int) -> Forecast:
        tr = self.trace
        j = self.message_at(k)
        age = k - j
        length = age + n
        v = self._model_speeds(j, length)
        if self.horizon_k is not None and self.horizon_k < length:
            v[self.horizon_k + 1:] = v[self.horizon_k]
        v = np.maximum(v, 0.0)
        pos = tr.pos_m[j] + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * tr.ts_s)])
        return Forecast(pos[age:age + n + 1], v[age:age + n + 1])


def is_unimpaired(spec: Any) -> bool:
    return (spec.delay_s == 0 and spec.dropout_prob == 0 and spec.noise_std_mps == 0
            and spec.horizon_s is None)


def make_forecast(spec: "ForecastSpec | str", trace: TargetTrace, file: str | None = None):
    """The forecast callable ``(k, n) -> Forecast`` of a scenario's ``forecast:`` block (or a type name).

    An unimpaired ``perfect`` or ``constant-speed`` forecast is the exact
    classic one (:class:`PerfectForecast`, :class:`ConstantSpeedForecast`).
    InputError (naming ``file``) if a time is not a multiple of Ts.
    """
    if isinstance(spec, str):
        if spec in FORECASTS:
            return FORECASTS[spec](trace)
        from .scenario import ForecastSpec

        spec = ForecastSpec(type=spec)
    if spec.type in FORECASTS and is_unimpaired(spec):
        return FORECASTS[spec.type](trace)
    return V2VForecast(spec, trace, file)


def unimpaired(spec: "ForecastSpec") -> "ForecastSpec":
    """The same forecast type without delay, dropout, noise or horizon cap (what the baseline receives)."""
    return spec.replace(delay_s=0.0, dropout_prob=0.0, dropout_burst_s=None, noise_std_mps=0.0, horizon_s=None)
