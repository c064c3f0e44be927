# Beyond the paper (b): the drift gain schedule (multi-phase mapping M, core/extensions.py)
# for the start speeds of Fig. 9 (the paper's single M is fig9_speed_*, same scenarios
# otherwise); LT and ST, N = 6 and 10, the paper's setting (goal heading, locked mount).
name: beyond_schedule_short
scenario: lt
set:
  camera_mode: projection
  gain_alpha_max: 0.1
grid:
  trajectory: [LT, ST]
  n_cameras: [6, 10]
  start_speed: [0.0, 0.5, 2.0, 5.0]
  gain_schedule: [drift]
