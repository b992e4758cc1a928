# EPA Urban Dynamometer Driving Schedule (UDDS, FTP-72), the whole 1369 s cycle.
name: udds
description: Full EPA UDDS cycle (stop-and-go urban driving) as the target; the thesis vehicle follows.
target:
  trace: ../traces/udds.csv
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
