# EPA Highway Fuel Economy Test (HWFET), the whole 765 s cycle.
name: hwfet
description: Full EPA HWFET cycle as the target; the thesis vehicle follows.
target:
  trace: ../traces/hwfet.csv
  window_s: [0, 765]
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
