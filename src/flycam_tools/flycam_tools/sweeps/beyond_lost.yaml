# Beyond the paper (c): forced loss of every detection (p_m = 1) for 25, 50 or 100 steps from
# step 230 of T1 (its first turn, centred at step 250; first 600 steps run), with the paper's
# behaviour (keep v_i(k-1)) and the lost-target memory (keep pushing where the target was last
# seen). N = 6 and 10, hold, projection camera.
name: beyond_lost
scenario: t1
set:
  camera_mode: projection
  heading_mode: hold
  steps: 600
  blackout_start: 230
grid:
  n_cameras: [6, 10]
  blackout_steps: [25, 50, 100]
  lost_strategy: ["off", last_direction]
