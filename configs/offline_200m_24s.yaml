# Offline benchmark of the thesis, chapter 5: the thesis vehicle (gr = 1) from
# rest to rest over 200 m in 24 s, flat road, no air drag, rolling resistance
# on, eta = 0.9 in the dynamics (eq. 5.11). Solved by Pontryagin, dynamic
# programming and NLP:  ecocacc offline configs/offline_200m_24s.yaml
name: offline_200m_24s
description: Thesis ch. 5 benchmark, 200 m in 24 s from rest to rest.
vehicle:
  preset: thesis
  mass_kg: 1200            # Table I
  wheel_radius_m: 0.3      # Table I
  gear_ratio: 1            # DESIGN §5 (wheel-equivalent motor)
  cr: 0.008                # Table I
  gravity_mps2: 9.81       # Table I
  cd0: 0.22                # Table I (only used by the drag variant)
  frontal_area_m2: 2.0     # Table I (drag variant)
  air_density_kgpm3: 1.22  # Table I (drag variant)
  motor_torque_max_Nm: 700 # ch. 5: |Tm| <= 700 Nm
  brake_force_max_N: 6000  # not in the thesis; DESIGN §5
  transmission_efficiency: 0.9  # eq. 5.11
  power_model: {b1: 1.005, b2: 0.18}   # eq. 4.19 (4.20-4.21)
problem:
  distance_m: 200
  duration_s: 24
  initial_speed_mps: 0
  final_speed_mps: 0
  rolling_resistance: true
  air_drag: false
pmp:
  tolerance: 1.0e-10
dp:
  speed_max_mps: 16
  terminal_penalty_per_m: 1.0e+5
  grid: {speed_points: 121, position_points: 401, accel_points: 61, time_step_s: 0.25}
  compare_grids:
    - {speed_points: 61, position_points: 201, accel_points: 41, time_step_s: 0.5}
nlp:
  intervals: 480
  drag_variant: true
  linear_solver: mumps
