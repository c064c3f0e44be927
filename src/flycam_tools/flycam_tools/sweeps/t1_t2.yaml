# T1 and T2 (our reconstructions) with rendered cameras, N = 6 and 12, the paper's setting (goal
# heading, locked mount): the rendered counterpart of fig4_ratio_t1_t2, full trajectories.
name: t1_t2
scenario: t1
set:
  camera_mode: rendered
grid:
  trajectory: [T1, T2]
  n_cameras: [6, 12]
