# How much of the Eco-CACC's saving survives an imperfect V2V forecast
# (issue 11; thesis §7.3.3 leaves "approximate forecast" to future work).
# One-at-a-time design around the thesis's setting (10 s horizon, perfect
# forecast): each grid varies one thing, the others stay at the scenario's
# values. Delay and packet loss are studied with the constant-acceleration
# model (the target sends its speed; the ego extrapolates the last message
# it has): with a perfect forecast the message is the target's whole plan,
# so an older message (delay, loss) still tells the exact future and neither
# changes anything. Behind highway1 (HWFET 300-520 s) and urban
# (UDDS 340-630 s).
# 2 scenarios x (4 + 2 + 3 + 3) = 24 distinct closed-loop runs (packet
# loss with three seeds; deterministic points once): about 40 min on one
# core of a loaded 2-core machine. Shrunk from 60 runs to fit that machine
# in one session: horizons 4 and 8, delay 0.2 s and loss 10 %/25 % were
# dropped, and speed noise is a study of its own (forecast_noise.yaml: a
# noisy forecast costs 5-10x the CPU, the real-time iteration fails and
# IPOPT takes over). Add values freely: completed runs are reused.
#
#   ecocacc sweep configs/studies/forecast_robustness.yaml -o studies/forecast_robustness --workers 2
name: forecast-robustness
description: Savings of the Eco-CACC against MPC horizon, V2V delay, packet loss and forecast model.
scenarios: [../highway1.yaml, ../urban.yaml]
controllers: [eco]          # and the baseline acc; the offline optimum is not needed here
grids:
  - controllers.eco.horizon_s: [2, 6, 10, 12]            # the MPC's own horizon (perfect forecast)
  - forecast.type: [constant-acceleration]
    forecast.delay_s: [0, 0.5, 1.0]                      # V2V latency
  - forecast.type: [constant-acceleration]
    forecast.dropout_prob: [0, 0.5]                      # independent packet loss
  - forecast.type: [perfect, constant-speed, constant-acceleration, sinusoid]
seeds: [1, 2, 3]
