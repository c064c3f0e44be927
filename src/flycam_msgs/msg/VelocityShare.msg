# One velocity share of the distributed formation rule (SPEC 4), sent by agent `agent_id`
# for control step `step` to its ring neighbours.
#   kind PREDICTED: v'_i(k), the vision-based prediction of Eq. 4 (round 1),
#                   topic /fc<i>/velocity/predicted
#   kind CONSENSUS: v_i(k), the neighbour mean of Eq. 5 (round 2),
#                   topic /fc<i>/velocity/consensus
uint8 PREDICTED=0
uint8 CONSENSUS=1

# stamp: sim time of step k (k * 0.04 s); frame_id: "enu" (the axes are ENU, no origin is implied)
std_msgs/Header header
uint32 agent_id
uint32 step
uint8 kind
# velocity [m/s], ENU axes
geometry_msgs/Vector3 velocity
