# Paper Fig. 4: view ratio over time on T1 and T2 (our reconstructions, docs/TRAJECTORIES.md)
# for N = 6, 8, 10, 12, the paper's setting (heading goal, Eq. 10; locked camera mount), default
# parameters, projection camera. Full trajectories (2000 and 4666 steps).
name: fig4_ratio_t1_t2
scenario: t1
set:
  camera_mode: projection
grid:
  trajectory: [T1, T2]
  n_cameras: [6, 8, 10, 12]
