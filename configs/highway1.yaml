# Thesis §7.3.1, "highway scenario 1": the target accelerates on a highway;
# more than three minutes. Window: HWFET 300-520 s (220 s), where the real
# cycle accelerates from 14.9 m/s to 26.6 m/s (t = 300-420 s) and then
# cruises at 24-26 m/s with small oscillations.
name: highway1
description: Highway, target accelerating (HWFET 300-520 s), thesis scenario 1.
target:
  trace: ../traces/hwfet.csv
  window_s: [300, 520]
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
