# T1 and T2 (our reconstructions, docs/TRAJECTORIES.md) for N = 6 and 12, rendered cameras,
# the paper's heading (goal) and hold.
name: t1_t2
scenario: t1
set:
  camera_mode: rendered
grid:
  trajectory: [T1, T2]
  n_cameras: [6, 12]
  heading_mode: [goal, hold]
