# Beyond the paper (b) on T1 and T2 (first 1000 steps, as fig9_speed_long, which holds the
# paper's single M for the same scenarios).
name: beyond_schedule_long
scenario: t1
set:
  camera_mode: projection
  gain_alpha_max: 0.1
  steps: 1000
grid:
  trajectory: [T1, T2]
  n_cameras: [6, 10]
  start_speed: [0.0, 0.5, 2.0, 5.0]
  gain_schedule: [drift]
