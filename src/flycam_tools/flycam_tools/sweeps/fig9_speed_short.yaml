# Paper Fig. 9 (LT, ST): formation speed over time for start speeds 0 .. 5 m/s, N = 6 and 10, the
# paper's setting (goal heading, locked mount), projection camera, the whole 200 steps.
name: fig9_speed_short
scenario: lt
set:
  camera_mode: projection
grid:
  trajectory: [LT, ST]
  n_cameras: [6, 10]
  start_speed: [0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0]
