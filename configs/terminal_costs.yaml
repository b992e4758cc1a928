# Thesis §6.5 (figures 9-10): the effect of the terminal costs.
# Target at a constant 22 m/s; the ego starts 12 m behind at 22 m/s; no
# slipstream (cd1 = 0), so the gap has no energy value of its own. Three
# Eco-CACC variants: no terminal cost, kinetic only (p1, eq. 6.9), both
# (p1 and p2, eq. 6.17). Without terminal costs every plan ends slowing down
# and falling back to dmax; with both the ego holds its speed and gap.
name: terminal_costs
description: Constant-speed target (22 m/s), no slipstream, Eco-CACC with 0, 1 and 2 terminal costs (thesis §6.5).
target:
  trace: ../traces/constant_22mps.csv
  initial_gap_m: 12
ego:
  initial_speed_mps: 22
vehicle: {preset: thesis, cd1_m: 0}
ts_s: 0.1
forecast: {type: perfect}
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 12}
  tgap: {type: time-gap, time_gap_s: 1.5}
  idm: {type: idm}
  eco_none: {type: eco-cacc, terminal_costs: []}
  eco_kinetic: {type: eco-cacc, terminal_costs: [kinetic]}
  eco_both: {type: eco-cacc, terminal_costs: [kinetic, distance]}
