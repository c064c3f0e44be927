# Goal of drone `agent_id` for step `step` (Eq. 8-10), for the on-board SE(3) controller.
# Topic /fc<i>/goal, published by the agent, taken by the world (or the flight controller bridge).
uint8 CANDIDATE=0        # Eq. 8 kept the candidate x_cg,i (an error exceeded epsilon)
uint8 CIRCLE=1           # Eq. 8 chose p_c, the circle intersection of Eq. 7
uint8 NO_INTERSECTION=2  # the circles of Eq. 7 did not meet: p_c = x_cg,i
uint8 NO_NEIGHBOURS=3    # fewer than two neighbour shares arrived: candidate kept

# stamp: sim time of step k; frame_id: "fc<i>/odom" (origin at take-off, ENU axes)
std_msgs/Header header
uint32 agent_id
uint32 step
# x_g,i [m], odometry frame of drone i
geometry_msgs/Point position
# b1_g,i: desired body x axis, unit vector, horizontal, ENU axes
geometry_msgs/Vector3 heading
# v_i(k) [m/s], ENU axes: feed-forward velocity for the controller
geometry_msgs/Vector3 feedforward_velocity
uint8 branch
