"""Forecast models and V2V impairments (issue 11): exact answers where there are any."""

from __future__ import annotations

import numpy as np
import pytest

from ecocacc.errors import InputError
from ecocacc.forecast import (
    ConstantSpeedForecast,
    PerfectForecast,
    V2VForecast,
    fit_sinusoid,
    make_forecast,
    unimpaired,
)
from ecocacc.scenario import ForecastSpec
from ecocacc.traces import trace_from_arrays

TS = 0.1


def ramp_trace(v0=10.0, a=0.8, duration=30.0):
    t = np.arange(0, duration + TS / 2, TS)
    return trace_from_arrays(t, v0 + a * t, TS)


def sine_trace(c=12.0, amp=4.0, period=20.0, duration=80.0):
    t = np.arange(0, duration + TS / 2, TS)
    return trace_from_arrays(t, c + amp * np.sin(2 * np.pi * t / period + 0.3), TS)


def spec(**kw):
    return ForecastSpec(**kw)


def test_unimpaired_classic_types_are_the_classic_forecasts():
    tr = ramp_trace()
    assert isinstance(make_forecast(spec(), tr), PerfectForecast)
    assert isinstance(make_forecast(spec(type="constant-speed"), tr), ConstantSpeedForecast)
    assert isinstance(make_forecast("perfect", tr), PerfectForecast)
    # the general model with the same (no) impairments gives the same numbers
    for typ, cls in (("perfect", PerfectForecast), ("constant-speed", ConstantSpeedForecast)):
        v2v, ref = V2VForecast(spec(type=typ), tr), cls(tr)
        for k in (0, 57, tr.steps - 20, tr.steps):
            a, b = v2v(k, 40), ref(k, 40)
            assert np.allclose(a.speed_mps, b.speed_mps, atol=1e-12)
            assert np.allclose(a.pos_m, b.pos_m, atol=1e-9)


def test_constant_acceleration_forecasts_a_uniformly_accelerating_target_exactly():
    tr = ramp_trace(v0=10.0, a=0.8)
    fc = make_forecast(spec(type="constant-acceleration"), tr)
    k, n = 50, 100
    f = fc(k, n)
    truth = PerfectForecast(tr)(k, n)
    assert np.max(np.abs(f.speed_mps - truth.speed_mps)) < 1e-9
    assert np.max(np.abs(f.pos_m - truth.pos_m)) < 1e-8
    # a constant-speed forecast is wrong on the same target by a·t at the horizon's end
    cs = make_forecast(spec(type="constant-speed"), tr)(k, n)
    assert cs.speed_mps[-1] - truth.speed_mps[-1] == pytest.approx(-0.8 * n * TS, abs=1e-9)


def test_constant_acceleration_stops_a_braking_target_at_rest():
    t = np.arange(0, 10 + TS / 2, TS)
    tr = trace_from_arrays(t, np.maximum(20.0 - 4.0 * t, 0.0), TS)
    f = make_forecast(spec(type="constant-acceleration"), tr)(20, 100)   # at 16 m/s, braking at 4 m/s²
    assert f.speed_mps[0] == pytest.approx(12.0)
    assert f.speed_mps[10] == pytest.approx(8.0)
    assert np.all(f.speed_mps >= 0) and f.speed_mps[-1] == 0.0
    assert f.pos_m[-1] - f.pos_m[0] == pytest.approx(12.0 ** 2 / (2 * 4.0), abs=1e-9)


def test_sinusoid_forecasts_a_sinusoidal_target():
    tr = sine_trace(period=20.0)
    fc = make_forecast(spec(type="sinusoid"), tr)
    k, n = 400, 120
    f = fc(k, n)
    truth = PerfectForecast(tr)(k, n)
    assert np.max(np.abs(f.speed_mps - truth.speed_mps)) < 1e-4
    assert np.max(np.abs(f.pos_m - truth.pos_m)) < 1e-3
    # constant acceleration cannot follow the turn of the wave
    ca = make_forecast(spec(type="constant-acceleration"), tr)(k, n)
    assert np.max(np.abs(ca.speed_mps - truth.speed_mps)) > 0.5


def test_fit_sinusoid_recovers_period():
    t = np.arange(-30, 0 + TS / 2, TS)
    w, (c, a, b) = fit_sinusoid(t, 5 + 2 * np.sin(2 * np.pi * t / 17.0), max_period_s=60.0)
    assert 2 * np.pi / w == pytest.approx(17.0, rel=1e-6)
    assert c == pytest.approx(5.0, abs=1e-6) and np.hypot(a, b) == pytest.approx(2.0, abs=1e-6)
    assert fit_sinusoid(t, np.full_like(t, 3.0), max_period_s=60.0) is None


def test_sinusoid_falls_back_to_constant_speed_early():
    tr = sine_trace()
    f = make_forecast(spec(type="sinusoid"), tr)(5, 30)
    assert np.all(f.speed_mps == tr.speed_mps[5])


@pytest.mark.parametrize("typ", ["perfect", "constant-speed", "constant-acceleration"])
def test_delay_uses_the_message_sent_delay_earlier(typ):
    tr = ramp_trace(a=0.5)
    d = 7
    delayed = make_forecast(spec(type=typ, delay_s=d * TS), tr)
    plain = V2VForecast(spec(type=typ), tr)
    k, n = 100, 50
    f = delayed(k, n)
    g = plain(k - d, n + d)              # the undelayed forecast from the message the ego holds
    assert np.allclose(f.speed_mps, g.speed_mps[d:], atol=1e-12)
    assert np.allclose(f.pos_m, g.pos_m[d:], atol=1e-9)
    assert delayed.message_at(k) == k - d
    assert delayed.message_at(3) == 0    # before the first message arrives: message 0


def test_delay_with_constant_speed_is_the_old_speed_extrapolated_to_now():
    tr = ramp_trace(v0=10.0, a=1.0)
    f = make_forecast(spec(type="constant-speed", delay_s=0.5), tr)(100, 10)
    v_msg = tr.speed_mps[95]
    assert np.all(f.speed_mps == v_msg)
    assert f.pos_m[0] == pytest.approx(tr.pos_m[95] + 5 * TS * v_msg, abs=1e-9)


def test_perfect_with_horizon_holds_the_speed_after_it():
    tr = ramp_trace(a=0.5)
    f = make_forecast(spec(horizon_s=2.0), tr)(10, 50)
    assert np.allclose(f.speed_mps[:21], tr.speed_mps[10:31])
    assert np.all(f.speed_mps[21:] == tr.speed_mps[30])
    # with a delay the horizon counts from the message's time
    g = make_forecast(spec(horizon_s=2.0, delay_s=0.5), tr)(10, 50)
    assert np.all(g.speed_mps[16:] == tr.speed_mps[25])


def test_dropout_holds_the_last_received_message():
    tr = ramp_trace()
    fc = make_forecast(spec(type="constant-speed", dropout_prob=0.3, seed=4), tr)
    lost = ~fc.received
    assert 0.2 < lost.mean() < 0.4 and fc.received[0]
    for k in range(1, 200):
        j = fc.message_at(k)
        assert fc.received[j] and not fc.received[j + 1:k + 1].any()
        f = fc(k, 5)
        assert np.all(f.speed_mps == tr.speed_mps[j])
        assert f.pos_m[0] == pytest.approx(tr.pos_m[j] + (k - j) * TS * tr.speed_mps[j])


def test_dropout_bursts_have_the_burst_length():
    tr = ramp_trace(duration=200.0)
    fc = make_forecast(spec(type="constant-speed", dropout_prob=0.5, dropout_burst_s=1.0, seed=1), tr)
    lost = ~fc.received
    # slots of 10 samples are lost or kept whole (message 0 is kept)
    slots = lost[10:2000].reshape(-1, 10)
    assert np.all(slots.all(axis=1) | ~slots.any(axis=1))
    assert 0.4 < slots.all(axis=1).mean() < 0.6


def test_noise_is_seeded_reproducible_and_per_message():
    tr = ramp_trace()
    a = make_forecast(spec(type="constant-speed", noise_std_mps=0.5, seed=3), tr)
    b = make_forecast(spec(type="constant-speed", noise_std_mps=0.5, seed=3), tr)
    c = make_forecast(spec(type="constant-speed", noise_std_mps=0.5, seed=4), tr)
    assert np.array_equal(a(40, 20).speed_mps, b(40, 20).speed_mps)
    assert not np.array_equal(a(40, 20).speed_mps, c(40, 20).speed_mps)
    err = a.noise_mps
    assert np.std(err) == pytest.approx(0.5, rel=0.15) and abs(np.mean(err)) < 0.1
    # the noise is on the speed only: the message position is exact
    f = a(40, 20)
    assert f.pos_m[0] == tr.pos_m[40]
    assert f.speed_mps[0] == pytest.approx(tr.speed_mps[40] + err[40])
    # a plan is offset by its message's error, so its first-step deceleration is the true one
    p = make_forecast(spec(noise_std_mps=0.5, seed=3), tr)(40, 20)
    assert np.allclose(np.diff(p.speed_mps), np.diff(tr.speed_mps[40:61]))


def test_impairments_compose_and_the_streams_are_separate():
    tr = ramp_trace()
    both = make_forecast(spec(type="constant-acceleration", noise_std_mps=0.3, dropout_prob=0.2, delay_s=0.3,
                              seed=9), tr)
    noise_only = make_forecast(spec(type="constant-acceleration", noise_std_mps=0.3, seed=9), tr)
    drop_only = make_forecast(spec(type="constant-acceleration", dropout_prob=0.2, seed=9), tr)
    assert np.array_equal(both.noise_mps, noise_only.noise_mps)
    assert np.array_equal(both.received, drop_only.received)
    for k in (0, 3, 50, tr.steps):
        f = both(k, 30)
        assert len(f.speed_mps) == 31 and np.all(f.speed_mps >= 0) and np.all(np.isfinite(f.pos_m))


def test_times_must_be_multiples_of_ts():
    tr = ramp_trace()
    with pytest.raises(InputError, match=r"s.yaml: forecast.delay_s: 0.25 is not accepted; a multiple of ts_s"):
        make_forecast(spec(delay_s=0.25), tr, "s.yaml")
    with pytest.raises(InputError, match="forecast.horizon_s"):
        make_forecast(spec(horizon_s=1.05), tr)


def test_unimpaired_strips_only_impairments():
    s = spec(type="sinusoid", delay_s=0.5, noise_std_mps=1, dropout_prob=0.1, horizon_s=3, seed=2)
    u = unimpaired(s)
    assert u.type == "sinusoid" and u.delay_s == 0 and u.noise_std_mps == 0 and u.dropout_prob == 0
    assert u.horizon_s is None


ALL_IMPAIRMENTS = {"horizon_s": 2.0, "delay_s": 1.0, "noise_std_mps": 1.0, "dropout_prob": 0.5, "dropout_burst_s": 0.5}
SUDDEN_BRAKE_CASES = {
    # the failing combination of issue 11: min gap 0.67-0.79 m (the MPC crept up on the stopped target)
    "sinusoid, noise 1 m/s": {"type": "sinusoid", "noise_std_mps": 1.0},
    **{f"{t}, every impairment": {"type": t, **ALL_IMPAIRMENTS}
       for t in ("perfect", "constant-speed", "constant-acceleration", "sinusoid")},
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(SUDDEN_BRAKE_CASES))
def test_eco_cacc_stays_safe_behind_sudden_braking_with_every_impairment(tmp_path, case):
    """configs/sudden_brake.yaml (−6 m/s² from 25 m/s to rest at 20 s), 12-34 s: 8 s cruise, the stop, 10 s at rest.

    Zero collisions, and gap ≥ dmin − 1 cm at every sample before the first whose measured state made
    that impossible even with full braking (ecocacc.mpc.safety.first_impossible_sample). About 20-40 s each.
    """
    import yaml

    from ecocacc.mpc.safety import GAP_TOLERANCE_M, first_impossible_sample
    from ecocacc.runner import run_scenario
    from ecocacc.scenario import load_scenario

    from .paths import CONFIGS, TRACES

    raw = yaml.safe_load((CONFIGS / "sudden_brake.yaml").read_text())
    raw["target"]["trace"] = str(TRACES / "sudden_brake_6mps2.csv")
    raw["target"]["window_s"] = [12, 34]
    raw["controllers"] = {"acc": raw["controllers"]["acc"], "eco": raw["controllers"]["eco"]}
    raw["forecast"] = {**SUDDEN_BRAKE_CASES[case], "seed": 3}
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(raw))
    sc = load_scenario(f)
    res = run_scenario(sc, evaluate=False)
    eco, acc = res.summaries["eco"], res.summaries["acc"]
    c = res.trajectories["eco"].columns
    dmin = sc.controllers["eco"].dmin_m
    k = first_impossible_sample(c["gap_m"], c["ego_speed_mps"], c["target_speed_mps"], TS, dmin - GAP_TOLERANCE_M,
                                sc.preset.vehicle)
    upto = len(c["gap_m"]) if k is None else k
    assert not eco["collision"] and eco["min_gap_m"] > 0
    assert c["gap_m"][:upto].min() >= dmin - GAP_TOLERANCE_M - 1e-9, (case, k, eco["min_gap_m"])
    assert eco["final_speed_mps"] < 0.2       # at rest behind the stopped target (or creeping, held at the margin)
    # the baseline got the unimpaired forecast (of the same type): it does not chase the noise; behind −6 m/s²
    # its fixed-gap law lags to 10.9 m with a constant-speed or -acceleration forecast, 12 m with a perfect one
    assert not acc["collision"] and acc["min_gap_m"] > 10.5
    print(f"{case}: eco min gap {eco['min_gap_m']:.4f} m, first impossible sample {k}, fallback steps {eco['fallback_steps']}")
