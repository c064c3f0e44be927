# Ground truth of the simulated world at step `step`, for the judge only.
# Topic /flycam/ground_truth. No agent may subscribe to it.

# stamp: sim time of step k; frame_id: "world" (ENU, origin at the target's start)
std_msgs/Header header
uint32 step
# centre of the target [m] and its velocity [m/s], world frame
geometry_msgs/Point target_position
geometry_msgs/Vector3 target_velocity
# one entry per drone, same order in every array
uint32[] agent_ids
# body pose [m; quaternion x,y,z,w body to world], world frame
geometry_msgs/Pose[] drone_poses
# body velocity [m/s], world frame
geometry_msgs/Vector3[] drone_velocities
# camera orientation: optical frame (x right, y down, z forward) to world, quaternion x,y,z,w
geometry_msgs/Quaternion[] camera_orientations
# world position [m] of each drone's odometry origin (its take-off point)
geometry_msgs/Point[] odom_origins
# pinhole intrinsics shared by all cameras
float64 focal_length_px
uint32 image_width
uint32 image_height
