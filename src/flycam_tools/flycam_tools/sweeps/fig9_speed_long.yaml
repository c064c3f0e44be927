# Paper Fig. 9 (T1, T2): formation speed over time for start speeds 0 .. 5 m/s, N = 6 and 10 (the
# paper's), the paper's setting (goal heading, locked mount), projection camera. Budget: the first
# 1000 steps (40 s) of each, which hold the start transient the figure is about.
name: fig9_speed_long
scenario: t1
set:
  camera_mode: projection
  steps: 1000
grid:
  trajectory: [T1, T2]
  n_cameras: [6, 10]
  start_speed: [0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0]
