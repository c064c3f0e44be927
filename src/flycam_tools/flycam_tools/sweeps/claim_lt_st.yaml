# The paper's claim (Sec. VI): LT and ST give view ratio 1.0 at every step for N = 6, 8, 10, 12,
# default parameters (locked camera mount), rendered cameras; measured for each heading mode
# (SPEC 4): goal (the paper's Eq. 10), velocity and hold.
name: claim_lt_st
scenario: lt
set:
  camera_mode: rendered
grid:
  trajectory: [LT, ST]
  n_cameras: [6, 8, 10, 12]
  heading_mode: [goal, velocity, hold]
