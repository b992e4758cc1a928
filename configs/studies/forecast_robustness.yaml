# How much of the Eco-CACC's saving survives an imperfect V2V forecast
# (issue 11; thesis §7.3.3 leaves "approximate forecast" to future work).
# One-at-a-time design around the thesis's setting (10 s horizon, perfect
# forecast): each grid varies one thing, the others stay at the scenario's
# values. Behind highway1 (HWFET 300-520 s) and urban (UDDS 340-630 s).
# 2 scenarios x (1 + 3 + 3 + 2x3 + 2x3 + 3) = 44 distinct closed-loop runs
# (the random impairments with three seeds each; deterministic points once),
# about 30 min on one loaded core. Shrunk from 60 runs (horizons 4 and 8,
# loss 10 % and noise 0.25 m/s dropped) so that it fits a shared machine;
# add them back freely: completed runs are reused.
#
#   ecocacc sweep configs/studies/forecast_robustness.yaml -o studies/forecast_robustness --workers 2
name: forecast-robustness
description: Savings of the Eco-CACC against MPC horizon, V2V delay, packet loss, speed noise and forecast model.
scenarios: [../highway1.yaml, ../urban.yaml]
controllers: [eco]          # and the baseline acc; the offline optimum is not needed here
grids:
  - controllers.eco.horizon_s: [2, 6, 10, 12]            # the MPC's own horizon (perfect forecast)
  - forecast.delay_s: [0, 0.2, 0.5, 1.0]                 # V2V latency
  - forecast.dropout_prob: [0, 0.25, 0.5]                # independent packet loss
  - forecast.noise_std_mps: [0, 0.5, 1.0]                # speed error of each message
  - forecast.type: [perfect, constant-speed, constant-acceleration, sinusoid]
seeds: [1, 2, 3]
