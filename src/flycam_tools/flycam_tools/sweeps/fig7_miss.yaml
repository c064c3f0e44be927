# Paper Fig. 7 (c, d): missed detections with probability p_m per frame, p_m in [0, 0.5], on T1
# and T2 (and LT, ST), two seeds for the spread. The paper's setting (goal heading, locked
# mount), N = 6, projection camera, full trajectories.
name: fig7_miss
scenario: t1
set:
  camera_mode: projection
  n_cameras: 6
grid:
  trajectory: [T1, T2, LT, ST]
  miss_pm: [0.0, 0.25, 0.5]
  seed: [0, 1]
