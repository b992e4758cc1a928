# What the controller's power model does to the savings (issues 4 and 8): the
# highway 1 window (HWFET 300-520 s) with the Eco-CACC using the thesis's
# published coefficients (eq. 4.19, b1 = 1.005, b2 = 0.18) and the ones
# fitted to the evaluator's map (`ecocacc fit-powertrain`: b1 ≈ 1.016,
# b2 ≈ 0.021). The default (configs/highway1.yaml) is `power_model:
# evaluator`. The terminal weights (bk of eq. 6.9 and the price per metre of
# eq. 6.17) are derived from each power model (ecocacc/mpc/README.md), so no
# variant sets bk by hand any more (the fitted one used to need bk: 1.05).
name: power_models
description: Highway 1 with the Eco-CACC on the thesis and on the fitted power model.
target:
  trace: ../traces/hwfet.csv
  window_s: [300, 520]
  initial_gap_m: 12
vehicle: thesis
ts_s: 0.1
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 12}
  tgap: {type: time-gap, time_gap_s: 1.5}
  idm: {type: idm}
  eco_thesis: {type: eco-cacc, power_model: thesis}
  eco_fitted: {type: eco-cacc, power_model: fitted}
