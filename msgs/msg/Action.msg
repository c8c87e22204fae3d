# An action for the simulator node, published on `action`.
#
# In lock-step mode an action answers exactly one liayn_msgs/EnvStep: the simulator
# applies it only if (episode, step) are those of the step it is waiting on, and drops it
# with a warning otherwise (a stale or duplicated answer).

std_msgs/Header header      # stamp: when the policy produced it
uint32 episode              # the episode of the EnvStep this action answers
uint32 step                 # the step of the EnvStep this action answers
float64[] data              # a_k: act_dim finite values within the environment's bounds
