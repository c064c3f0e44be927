# Beyond the paper (d): message loss with tracking: robust, the cases of loss_shares and loss_images
# (docs/RELIABILITY.md: LT and T1, N = 6, projection, 0-20 % lost, three seeds); the paper's runs are those sweeps'.
name: robust_loss
scenario: lt
set:
  camera_mode: projection
  tracking: robust
grid:
  - trajectory: [LT, T1]
    share_loss: [0.0, 0.05, 0.1, 0.2]
    seed: [0, 1, 2]
  - trajectory: [LT, T1]
    image_loss: [0.05, 0.1, 0.2]
    seed: [0, 1, 2]
