# Paper Fig. 7 (a, b): Gaussian noise sigma_n = p_n W on each image axis, p_n in [0, 0.1], on T1
# and T2 (and LT, ST), two seeds for the spread. The paper's setting (goal heading, locked
# mount), N = 6, projection camera, full trajectories.
name: fig7_noise
scenario: t1
set:
  camera_mode: projection
  n_cameras: 6
grid:
  trajectory: [T1, T2, LT, ST]
  noise_pn: [0.0, 0.05, 0.1]
  seed: [0, 1]
