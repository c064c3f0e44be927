# The projection check: claim_lt_st's grid (LT, ST, N = 6..12, the three heading modes) with the
# projection camera (the ideal detector), compared with claim_lt_st (rendered) run by run: the
# per-step view ratios and the detections must be the same.
name: beyond_heading
scenario: lt
set:
  camera_mode: projection
grid:
  trajectory: [LT, ST]
  n_cameras: [6, 8, 10, 12]
  heading_mode: [goal, velocity, hold]
