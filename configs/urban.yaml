# Thesis §7.3.3, "urban scenario": wide speed oscillations in traffic.
# Window: UDDS 340-630 s (290 s), seven stop-and-go waves between standstill
# and 11-16 m/s, the stretch of the cycle with the widest repeated
# oscillations after its freeway part.
name: urban
description: Urban stop-and-go with wide speed oscillations (UDDS 340-630 s), thesis urban scenario.
target:
  trace: ../traces/udds.csv
  window_s: [340, 630]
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
