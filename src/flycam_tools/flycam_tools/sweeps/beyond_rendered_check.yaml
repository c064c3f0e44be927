# Projection camera against rendered cameras on a subset of claim_lt_st (same scenarios, so
# its cached results are reused): LT and ST, N = 6 and 12, goal and hold. Compared run by run
# with beyond_heading (projection).
name: beyond_rendered_check
scenario: lt
set:
  camera_mode: rendered
grid:
  trajectory: [LT, ST]
  n_cameras: [6, 12]
  heading_mode: [goal, hold]
