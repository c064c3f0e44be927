# Paper Fig. 6: sensitivity to tau_a (Eq. 3): mean and minimum view ratio per N on T1 and T2,
# plus LT and ST. The paper's setting (goal heading, locked mount), the paper's N set, projection
# camera, full trajectories.
name: fig6_tau
scenario: t1
set:
  camera_mode: projection
grid:
  trajectory: [T1, T2, LT, ST]
  n_cameras: [6, 8, 10, 12]
  tau_a: [1, 2, 4, 8]
