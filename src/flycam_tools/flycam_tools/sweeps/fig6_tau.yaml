# Paper Fig. 6: sensitivity to tau_a (Eq. 3): mean and minimum view ratio per N on T1 and T2.
# LT and ST (200 steps) added: there the method works. Budget: N = 6 and 10, heading hold,
# projection camera, full trajectories.
name: fig6_tau
scenario: t1
set:
  camera_mode: projection
  heading_mode: hold
grid:
  trajectory: [T1, T2, LT, ST]
  n_cameras: [6, 10]
  tau_a: [1, 2, 4, 8]
