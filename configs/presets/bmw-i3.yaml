# Evaluator preset written by `ecocacc calibrate` (do not edit by hand: re-run the command).
vehicle: bmw-i3
source: ecocacc calibrate 61505019.txt 61505024.txt 61505039.txt --vehicle bmw-i3
evaluator:
  auxiliary:
    power_W: 210.533
  motor:
    copper_loss_scale: 1.41395
    speed_loss_scale: 0.306139
    inverter_loss_scale: 0.443385
  transmission:
    temperature_drag_N: 7.82011
    temperature_drag_per_K: 0.0674739
    warm_rise_K: 27.8047
    warm_time_constant_s: 2978.58
  climate:
    cabin_conductance_W_per_K: 55.9786
    cabin_capacity_J_per_K: 85936.5
    heater_max_W: 5054.41
    cooling_cop: 1.49402
    cooling_max_W: 3480.0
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
      value: 1.41395
      ci95:
      - 1.14528
      - 1.68263
    motor.speed_loss_scale:
      value: 0.306139
      ci95:
      - 0.227995
      - 0.384283
    motor.inverter_loss_scale:
      value: 0.443385
      ci95:
      - 0.285708
      - 0.601062
    transmission.temperature_drag_N:
      value: 7.82011
      ci95:
      - 3.09362
      - 12.5466
    climate.cabin_conductance_W_per_K:
      value: 55.9786
      ci95:
      - 53.0728
      - 58.8843
    climate.cabin_capacity_J_per_K:
      value: 85936.5
      ci95:
      - 81627.7
      - 90245.2
    climate.heater_max_W:
      value: 5054.41
      ci95:
      - 4803.13
      - 5305.7
    climate.cooling_cop:
      value: 1.49402
      ci95:
      - 1.3394
      - 1.64864
    climate.cooling_max_W:
      value: 3480.0
      ci95:
      - 3295.95
      - 3664.06
    transmission.temperature_drag_per_K:
      value: 0.0674739
      ci95:
      - 0.0533267
      - 0.081621
    transmission.warm_rise_K:
      value: 27.8047
      ci95:
      - 21.26
      - 34.3493
    transmission.warm_time_constant_s:
      value: 2978.58
      ci95:
      - 2022.76
      - 3934.41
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
    61505019.txt: 375.456
    61505024.txt: 456.28
    61505039.txt: 1159.21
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
      '1': -3.05638
      '2': 2.30873
      '3': -0.762697
      '4': 0.716614
      '5': 3.81052
      '6': 2.63392
      '7': 3.177
      total: 1.01006
    61505024.txt:
      '1': 1.62816
      '2': -3.10547
      '3': -0.362628
      '4': 0.39302
      '5': 0.49608
      '6': -4.48058
      '7': -0.89014
      total: -0.65924
    61505039.txt:
      '1': -0.222864
      '2': 0.74495
      '3': 0.0727209
      '4': 1.26027
      '5': -0.203769
      '6': -4.25906
      '7': 0.350651
      total: -0.00047146
