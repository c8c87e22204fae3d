# One step of a liayn environment, published by the simulator node on `step`.
#
# The first message of an episode has step == 0: `observation` is the state right after
# the reset, `action` is empty and `reward` is 0. A message with step == k > 0 carries
# s_k together with a_{k-1}, the action that led to it, and r_{k-1}, the task reward of
# that transition, so one message is one transition (s_{k-1} is in the previous message).
#
# In lock-step mode the simulator waits for a liayn_msgs/Action with the same (episode,
# step) before it steps again. A message with `terminated` or `truncated` set ends the
# episode and is not answered: the next message is step 0 of the next episode.

std_msgs/Header header      # stamp: simulated time of `observation`; frame_id: empty
uint32 episode              # 0-based index of the episode since the node started
uint32 step                 # steps taken so far in this episode
float64[] observation       # s_k, the task's observation vector (obs_dim values)
float64[] action            # a_{k-1} as sent (MuJoCo clamps it to ctrlrange); empty at step 0
float64 reward              # r_{k-1}, the task reward of the transition (0 at step 0)
float64 episode_return      # sum of the task rewards of this episode up to this step
bool terminated             # s_k is terminal under the task's termination rule
bool truncated              # the episode reached the horizon; s_k is not terminal
string[] reward_term_names  # names of the terms the task reward is made of
float64[] reward_terms      # their values for this transition, in the same order
