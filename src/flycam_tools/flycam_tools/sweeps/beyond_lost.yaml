# Beyond the paper (c): forced loss of the detections (p_m = 1) for 25, 50 or 100 steps from
# step 50, of every agent (blackout_agents 0) or of agents 1..3, on LT and ST (where the paper's
# method keeps ratio 1.0 without the loss), with the paper's behaviour (keep v_i(k-1)) and with
# the lost-target memory (keep pushing where the target was last seen). N = 6 and 10, the
# paper's setting (goal heading, locked mount), projection camera, the whole 200 steps.
name: beyond_lost
scenario: lt
set:
  camera_mode: projection
  blackout_start: 50
grid:
  trajectory: [LT, ST]
  blackout_agents: [0, 3]
  n_cameras: [6, 10]
  blackout_steps: [25, 50, 100]
  lost_strategy: ["off", last_direction]
