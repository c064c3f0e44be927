# Camera mount x heading mode (SPEC 2 and 4) on all four trajectories: the paper's setting is
# locked + goal; follow (yaw with the body) and rigid (the camera fixed to the body) against the
# three heading modes. N = 6, default parameters, projection camera (the ideal detector: the
# same trajectories as rendered cameras, docs/DESIGN.md), full trajectories.
name: mount_heading
scenario: lt
set:
  camera_mode: projection
  n_cameras: 6
grid:
  trajectory: [LT, ST, T1, T2]
  camera_mount: [locked, follow, rigid]
  heading_mode: [goal, velocity, hold]
