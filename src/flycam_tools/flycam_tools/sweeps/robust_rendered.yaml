# Beyond the paper (d): tracking: robust with rendered cameras (pybullet TinyRenderer + the OpenCV
# detector): LT and ST at N = 6..12 and T1 at N = 6 (the paper's rendered runs: claim_lt_st, t1_t2).
name: robust_rendered
scenario: lt
set:
  camera_mode: rendered
  tracking: robust
grid:
  - trajectory: [LT, ST]
    n_cameras: [6, 8, 10, 12]
  - trajectory: [T1]
    n_cameras: [6]
