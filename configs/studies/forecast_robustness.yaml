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
# Speed noise is applied to the perfect forecast (the target's plan offset by
# each message's speed error). 2 scenarios x (4 horizons + 3 delays + 2 loss
# levels x 3 seeds + 2 noise levels x 3 seeds + 2 more forecast types) = 42
# distinct closed-loop runs (the zero points and the perfect and
# constant-acceleration types are shared between grids): about 1.5 h with
# --workers 2 on a loaded 2-core machine (a noisy forecast makes the
# real-time iteration fail and IPOPT take over, several times the CPU of a
# clean run). Add values freely: completed runs are reused.
#
#   ecocacc sweep configs/studies/forecast_robustness.yaml -o studies/forecast_robustness --workers 2
name: forecast-robustness
description: Savings of the Eco-CACC against MPC horizon, V2V delay, packet loss, speed noise and forecast model.
scenarios: [../highway1.yaml, ../urban.yaml]
controllers: [eco]          # and the baseline acc; the offline optimum is not needed here
grids:
  - controllers.eco.horizon_s: [2, 6, 10, 12]            # the MPC's own horizon (perfect forecast)
  - forecast.type: [constant-acceleration]
    forecast.delay_s: [0, 0.5, 1.0]                      # V2V latency
  - forecast.type: [constant-acceleration]
    forecast.dropout_prob: [0, 0.25, 0.5]                # independent packet loss
  - forecast.noise_std_mps: [0, 0.5, 1.0]                # speed error of each message (perfect forecast:
                                                         # the target's plan offset by that error)
  - forecast.type: [perfect, constant-speed, constant-acceleration, sinusoid]
seeds: [1, 2, 3]
