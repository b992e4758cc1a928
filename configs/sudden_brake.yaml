# Robustness: the target cruises at 25 m/s for 20 s, then brakes at -6 m/s²
# to rest (traces/sudden_brake_6mps2.csv, scripts/make_sudden_brake_trace.py),
# while the forecast says it keeps its present speed (constant-speed), so the
# Eco-CACC learns about the braking one sample at a time. The run must stay
# collision-free; the steps where the hard gap/speed-difference constraints
# cannot be met (slack active) or the solver fails (fallback) are counted
# in summary.json (infeasible_steps, fallback_steps).
name: sudden_brake
description: Target brakes at -6 m/s² from 25 m/s to rest; constant-speed forecast.
target:
  trace: ../traces/sudden_brake_6mps2.csv
  initial_gap_m: 12
ego:
  initial_speed_mps: null
vehicle: thesis
ts_s: 0.1
forecast: {type: constant-speed}
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 12}
  tgap: {type: time-gap, time_gap_s: 1.5}
  idm: {type: idm}
  eco: {type: eco-cacc}
