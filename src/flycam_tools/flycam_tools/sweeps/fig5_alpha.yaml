# Paper Fig. 5: sensitivity to alpha (Eq. 4): mean and minimum view ratio per N on T1 and T2,
# plus LT and ST. The paper's setting (goal heading, locked mount), the paper's N set, projection
# camera, full trajectories.
name: fig5_alpha
scenario: t1
set:
  camera_mode: projection
grid:
  trajectory: [T1, T2, LT, ST]
  n_cameras: [6, 8, 10, 12]
  alpha: [0.02, 0.05, 0.1, 0.2]
