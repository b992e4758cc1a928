# Thesis §7.3.3 as the thesis means it: a target that oscillates widely in
# urban traffic. The published stop-and-go cycle used here is the low-speed
# phase of the WLTC (class 3, UN GTR No. 15), 589 s: 5 stops, repeated waves
# between standstill and 5-15.7 m/s, mean 5.2 m/s (19 km/h), built from
# measured urban driving. (The EPA New York City Cycle, the congested-traffic
# cycle the issue names, is not among the fastsim package's cycles.)
# Source and licence: traces/README.md.
name: stopgo
description: Urban stop-and-go traffic (WLTC class 3 low phase, 589 s), thesis §7.3.3.
target:
  trace: ../traces/wltc_low.csv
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
