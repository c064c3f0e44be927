# Where agent `agent_id` saw the target in its image at step `step`, as used by its
# thrust control (Eq. 1-4), i.e. after the noise and missed-detection model.
# Topic /fc<i>/detection, published by the agent.
uint8 DETECTED=0      # target found; (u, v) valid
uint8 NOT_VISIBLE=1   # no target pixels in the image
uint8 DROPPED=2       # target was found but dropped by the missed-detection model (p_m)

# stamp: stamp of the image it came from; frame_id: "fc<i>/camera_optical"
std_msgs/Header header
uint32 agent_id
uint32 step
uint8 status
# centred image coordinates x~ [px] of the target centroid: u to the right, v down,
# origin at the image centre; NaN unless status == DETECTED
float64 u
float64 v
# target pixels found before the noise model (0 when NOT_VISIBLE)
uint32 pixel_count
