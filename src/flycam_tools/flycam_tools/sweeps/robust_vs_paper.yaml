# Beyond the paper (d): tracking: robust against the paper's law (tracking: paper), projection camera,
# the paper's setting otherwise (goal heading, locked mount). One block per question of issue 18;
# the paper's runs of a block are the same scenarios as the fig4/fig7/fig9/loss sweeps' (found there by
# content). The generated paths (flycam_world/core/generated.py): the training half, then the held-out half.
name: robust_vs_paper
scenario: t1
set:
  camera_mode: projection
grid:
  - trajectory: [T1, T2]               # Fig. 4's cases, full length
    n_cameras: [6, 8, 10, 12]
    tracking: [paper, robust]
  - trajectory: [LT, ST]
    n_cameras: [6, 12]
    tracking: [paper, robust]
  - trajectory: [LT, ST]               # Fig. 9's start speeds
    n_cameras: [6, 10]
    start_speed: [0.0, 0.5, 2.0, 4.0, 5.0]
    tracking: [paper, robust]
  - trajectory: [T1, T2]               # Fig. 9's start speeds, first 1000 steps (as fig9_speed_long)
    n_cameras: [6, 10]
    steps: [1000]
    start_speed: [0.0, 0.5, 2.0, 4.0, 5.0]
    tracking: [paper, robust]
  - trajectory: [T1, T2]               # Fig. 7's noise levels, N = 6
    n_cameras: [6]
    noise_pn: [0.05, 0.1]
    seed: [0]
    tracking: [paper, robust]
  - trajectory: [T1, T2]               # Fig. 7's missed detections, N = 6
    n_cameras: [6]
    miss_pm: [0.25, 0.5]
    seed: [0]
    tracking: [paper, robust]
  - trajectory: [turn_l12, s_slow24, s_fast6, corners60, stopgo_a, ramp20, random1]   # training half
    n_cameras: [6, 10]
    tracking: [paper, robust]
  - trajectory: [turn_r18, s_slow30, s_fast4, corners90, stopgo_b, ramp12, random2]   # held-out half
    n_cameras: [6, 10]
    tracking: [paper, robust]
