# Paper Fig. 5: sensitivity to alpha (Eq. 4): mean and minimum view ratio per N on T1 and T2.
# LT and ST (200 steps) added: there the method works, so the sensitivity is not hidden by
# the T1/T2 failure. Budget (make figures <= 30 min): N = 6 and 10 only, heading hold (where
# the method works; goal is measured in fig4 and the beyond_* sweeps), projection camera.
name: fig5_alpha
scenario: t1
set:
  camera_mode: projection
  heading_mode: hold
grid:
  trajectory: [T1, T2, LT, ST]
  n_cameras: [6, 10]
  alpha: [0.02, 0.05, 0.1, 0.2]
