# flycam scenario: the paper's setting (Sec. VI) on trajectory LT.
# Shared by every node of a run (world, agents, recorder) and by flycam-sim.
# Units: m, s, rad; alpha in m/s per step; tau_a in steps; sigma_m in px^2.
# Every key is documented in flycam_agent/scenario.py (class Scenario) and docs/SCENARIOS.md.
/**:
  ros__parameters:
    n_cameras: 6            # N (the paper: 6, 8, 10, 12)
    trajectory: LT
    formation_radius: 15.0  # L [m], Eq. 11
    altitude: 10.0          # A [m], Eq. 11
    start_speed: 2.0        # v_i(0) = (2, 0, 0) m/s
    alpha: 0.05             # Eq. 4 [m/s per step]
    tau_a: 4                # Eq. 3 [steps]
    epsilon: 0.1            # Eq. 8 [m]
    sigma_m: 50.0           # Eq. 1, Sigma_m = diag(50, 50) [px^2]
    noise_pn: 0.0           # detection noise sigma = p_n * W [px]
    miss_pm: 0.0            # missed-detection probability per frame
    seed: 0
    camera_mode: rendered   # rendered | projection
    heading_mode: goal      # goal (Eq. 10) | velocity | hold
    camera_mount: locked    # locked (stabilised gimbal, the paper) | follow | rigid
    image_size: 100         # W = H [px]
    angle_of_view: 0.6283185307179586  # phi = pi/5 [rad]
    control_period: 0.04    # dk [s]
    physics_substeps: 10    # SE(3) controller + physics at 250 Hz
    neighbours: 2
    steps: 0                # 0 = the whole trajectory
    lockstep: true
