# Lockstep acknowledgement: `node` has received everything it needs of step `step`.
# Topic /flycam/step_ack. The recorder sends one per step after it has stored every
# message of that step; the world does not start step k+1 before it has it.

# stamp: sim time of step k
std_msgs/Header header
string node
uint32 step
# messages of this step the sender received (for loss accounting)
uint32 message_count
