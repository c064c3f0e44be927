# Beyond the paper (a) and the projection check: claim_lt_st's grid (LT, ST, N = 6..12, the three
# heading modes) with the projection camera; compared with claim_lt_st (rendered) run by run.
name: beyond_heading
scenario: lt
set:
  camera_mode: projection
grid:
  trajectory: [LT, ST]
  n_cameras: [6, 8, 10, 12]
  heading_mode: [goal, velocity, hold]
