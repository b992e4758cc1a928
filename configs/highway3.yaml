# Thesis "highway scenario 3": the target accelerates, then brakes suddenly;
# the thesis uses a 12 s horizon here. No real cycle we ship brakes hard
# (the steepest HWFET deceleration is 1.5 m/s²), so the trace is the real
# HWFET acceleration 300-380 s followed by a synthetic -5 m/s² braking to
# 8 m/s, held for 30 s (scripts/make_synthetic_traces.py).
name: highway3
description: Highway, accelerate then sudden braking at -5 m/s² (HWFET 300-380 s + synthetic brake).
target:
  trace: ../traces/highway3_sudden_brake.csv
  initial_gap_m: 12
ego:
  initial_speed_mps: null
vehicle: thesis
ts_s: 0.1
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 12}
  tgap: {type: time-gap, time_gap_s: 1.5}
  idm: {type: idm}
  eco: {type: eco-cacc, horizon_s: 12, terminal_costs: [kinetic, distance]}  # thesis: 12 s horizon here
  optimal: {type: offline-optimal}
