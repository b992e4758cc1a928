# Speed noise on the V2V messages (issue 11), the perfect forecast (the
# target's plan offset by each message's speed error), three seeds, behind
# highway1 and urban: 2 x (1 + 2x3) = 14 distinct runs. Not run to the end
# yet: a noisy forecast makes the real-time iteration fail and IPOPT take
# over, 5-10x the CPU of a clean run (about 3-4 min of CPU each on the
# thesis car; roughly 1 h with --workers 2 on an idle 2-core machine).
#
#   ecocacc sweep configs/studies/forecast_noise.yaml -o studies/forecast_noise --workers 2
name: forecast-noise
description: Savings of the Eco-CACC against the speed noise of the V2V messages.
scenarios: [../highway1.yaml, ../urban.yaml]
controllers: [eco]
grid:
  forecast.noise_std_mps: [0, 0.5, 1.0]
seeds: [1, 2, 3]
