# Proximity sensor of drone `agent_id` at step `step`: where its ring neighbours are,
# relative to itself. No absolute position is ever carried.
# Topic /fc<i>/neighbours, published by the world (or the drone's own sensor driver).

# stamp: sim time of step k; frame_id: "fc<i>/base_link_enu" (drone position, ENU axes)
std_msgs/Header header
uint32 agent_id
uint32 step
# ids of the neighbours, same order as relative_positions
uint32[] neighbour_ids
# r_ij [m]: vector from drone i to neighbour j, ENU axes
geometry_msgs/Vector3[] relative_positions
