# Evaluator preset written by `ecocacc calibrate` (do not edit by hand: re-run the command).
vehicle: bmw-i3
source: ecocacc calibrate 61505019.txt 61505024.txt 61505039.txt --vehicle bmw-i3
evaluator:
  auxiliary:
    power_W: 210.533
  motor:
    copper_loss_scale: 1.41482
    speed_loss_scale: 0.305988
    inverter_loss_scale: 0.432
  transmission:
    temperature_drag_N: 9.41751
    temperature_drag_per_K: 0.0642217
    warm_rise_K: 28.1141
    warm_time_constant_s: 2763.75
  climate:
    cabin_conductance_W_per_K: 55.8822
    cabin_capacity_J_per_K: 85459.7
    heater_max_W: 5029.22
    cooling_cop: 1.48276
    cooling_max_W: 3462.19
  battery:
    resistance_activation_energy_J_per_mol: 19744.0
fit:
  files:
  - 61505019.txt
  - 61505024.txt
  - 61505039.txt
  phases:
  - 1
  - 2
  - 3
  - 4
  - 5
  - 6
  - 7
  ambient_C:
    61505019.txt: 22.7493
    61505024.txt: 35.4321
    61505039.txt: -5.97364
  method: 'variable projection: non-negative linear least squares inside scipy least_squares, 10-s means of battery
    power, weak priors (1000 W per prior sd)'
  parameters:
    auxiliary.power_W:
      value: 210.533
    motor.copper_loss_scale:
      value: 1.41482
      ci95:
      - 1.14615
      - 1.68349
    motor.speed_loss_scale:
      value: 0.305988
      ci95:
      - 0.228328
      - 0.383647
    motor.inverter_loss_scale:
      value: 0.432
      ci95:
      - 0.274327
      - 0.589673
    transmission.temperature_drag_N:
      value: 9.41751
      ci95:
      - 4.25774
      - 14.5773
    climate.cabin_conductance_W_per_K:
      value: 55.8822
      ci95:
      - 52.9739
      - 58.7905
    climate.cabin_capacity_J_per_K:
      value: 85459.7
      ci95:
      - 81151.6
      - 89767.7
    climate.heater_max_W:
      value: 5029.22
      ci95:
      - 4777.87
      - 5280.56
    climate.cooling_cop:
      value: 1.48276
      ci95:
      - 1.32975
      - 1.63578
    climate.cooling_max_W:
      value: 3462.19
      ci95:
      - 3278.35
      - 3646.02
    transmission.temperature_drag_per_K:
      value: 0.0642217
      ci95:
      - 0.0513734
      - 0.0770701
    transmission.warm_rise_K:
      value: 28.1141
      ci95:
      - 22.0595
      - 34.1688
    transmission.warm_time_constant_s:
      value: 2763.75
      ci95:
      - 1938.4
      - 3589.1
    battery.resistance_activation_energy_J_per_mol:
      value: 19744.0
      ci95:
      - -21468.8
      - 60956.8
  fixed:
    motor.regen_torque_max_Nm: 83.5
    climate.heating_set_point_C: 22.0
    climate.cooling_set_point_C: 23.0
    climate.heater_efficiency: 1.0
    transmission.temperature_reference_C: 23.0
  not_informed: []
  rms_W:
    61505019.txt: 370.402
    61505024.txt: 458.418
    61505039.txt: 1159.58
  battery_resistance:
    activation_energy_J_per_mol: 19744.0
    points:
    - file: 61505019.txt
      ambient_C: 22.7493
      resistance_mohm: 76.876
      steps: 363
    - file: 61505024.txt
      ambient_C: 35.4321
      resistance_mohm: 67.1746
      steps: 325
    - file: 61505039.txt
      ambient_C: -5.97364
      resistance_mohm: 210.471
      steps: 296
    ci95:
    - -21468.8
    - 60956.8
  phase_error_pct:
    61505019.txt:
      '1': -2.3791
      '2': 2.5294
      '3': -0.664749
      '4': 0.814247
      '5': 3.64911
      '6': 2.55154
      '7': 3.17302
      total: 1.12154
    61505024.txt:
      '1': 1.85864
      '2': -3.15455
      '3': -0.4572
      '4': 0.333221
      '5': 0.245029
      '6': -4.63281
      '7': -1.01264
      total: -0.73204
    61505039.txt:
      '1': -0.179485
      '2': 0.575448
      '3': -0.0701815
      '4': 1.34468
      '5': -0.20686
      '6': -4.22343
      '7': 0.48641
      total: -0.0150255
