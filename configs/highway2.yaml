# Thesis §7.3.2, "highway scenario 2": a slow-down on the highway; the target
# first accelerates, then decelerates. Window: HWFET 600-765 s, where the
# real cycle accelerates from 21.6 m/s to 26.3 m/s (t = 600-720 s) and then
# slows down to a stop at the end of the cycle.
name: highway2
description: Highway slow-down, accelerate then decelerate (HWFET 600-765 s), thesis scenario 2.
target:
  trace: ../traces/hwfet.csv
  window_s: [600, 765]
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
  eco: {type: eco-cacc, horizon_s: 10, terminal_costs: [kinetic, distance]}
  optimal: {type: offline-optimal}
