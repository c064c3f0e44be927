# Reliability: share loss by fault injection (share_loss), LT and T1, N = 6, the paper's setting (goal, locked),
# projection camera; the fraction of lost shares 0, 5, 10, 20 %, three seeds.
name: loss_shares
scenario: lt
set:
  camera_mode: projection
grid:
  trajectory: [LT, T1]
  share_loss: [0.0, 0.05, 0.1, 0.2]
  seed: [0, 1, 2]
