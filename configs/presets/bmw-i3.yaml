# Evaluator preset written by `ecocacc calibrate` (do not edit by hand: re-run the command).
vehicle: bmw-i3
source: ecocacc calibrate 61505019.txt 61505024.txt 61505039.txt --vehicle bmw-i3
evaluator:
  auxiliary:
    power_W: 210.533
  motor:
    copper_loss_scale: 1.44166
    speed_loss_scale: 0.311484
    inverter_loss_scale: 0.376291
  transmission:
    temperature_drag_N: 7.34773
    temperature_drag_per_K: 0.0627648
    warm_rise_K: 30.809
    warm_time_constant_s: 3696.18
  climate:
    cabin_conductance_W_per_K: 60.0016
    cabin_capacity_J_per_K: 95069.1
    heater_max_W: 5474.11
    cooling_cop: 1.61274
    cooling_max_W: 3833.9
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
    power, weak priors (100 W per prior sd)'
  parameters:
    auxiliary.power_W:
      value: 210.533
    motor.copper_loss_scale:
      value: 1.44166
      ci95:
      - 1.17347
      - 1.70986
    motor.speed_loss_scale:
      value: 0.311484
      ci95:
      - 0.222275
      - 0.400693
    motor.inverter_loss_scale:
      value: 0.376291
      ci95:
      - 0.229092
      - 0.52349
    transmission.temperature_drag_N:
      value: 7.34773
      ci95:
      - 1.93993
      - 12.7555
    climate.cabin_conductance_W_per_K:
      value: 60.0016
      ci95:
      - 58.9372
      - 61.066
    climate.cabin_capacity_J_per_K:
      value: 95069.1
      ci95:
      - 94309.9
      - 95828.4
    climate.heater_max_W:
      value: 5474.11
      ci95:
      - 5471.16
      - 5477.07
    climate.cooling_cop:
      value: 1.61274
      ci95:
      - 1.45846
      - 1.76703
    climate.cooling_max_W:
      value: 3833.9
      ci95:
      - 3757.48
      - 3910.32
    transmission.temperature_drag_per_K:
      value: 0.0627648
      ci95:
      - 0.048884
      - 0.0766456
    transmission.warm_rise_K:
      value: 30.809
      ci95:
      - 21.7423
      - 39.8758
    transmission.warm_time_constant_s:
      value: 3696.18
      ci95:
      - 2130.38
      - 5261.97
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
  rms_W:
    61505019.txt: 372.033
    61505024.txt: 456.29
    61505039.txt: 1169.1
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
      '1': -3.46108
      '2': 1.44998
      '3': -0.443714
      '4': 0.39842
      '5': 2.63534
      '6': 2.39434
      '7': 3.31903
      total: 0.8701
    61505024.txt:
      '1': 1.97518
      '2': -3.96876
      '3': -0.246391
      '4': 0.0590022
      '5': -0.523878
      '6': -4.74733
      '7': -0.828934
      total: -0.804908
    61505039.txt:
      '1': -0.207793
      '2': 1.34069
      '3': -0.170124
      '4': 2.17298
      '5': 0.381583
      '6': -4.04683
      '7': 0.148334
      total: 0.151083
