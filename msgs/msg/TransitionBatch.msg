# Reward-less transitions from one rollout worker, published on `/transitions` (reliable,
# volatile, keep last 256; a gap in `sequence` means batches were lost).
#
# Rows are what the replay stores: with absorbing-state wrapping on, states carry the
# extra flag (obs_dim = the environment's + 1) and a failure termination is already
# wrapped into its two rows ([s_T, 0], a_T, s_abs) and (s_abs, 0, s_abs).
# Layout, row-major, for rows = len(terminated):
#   obs[i * obs_dim + j]       j-th component of s_i
#   action[i * act_dim + j]    j-th component of a_i
#   next_obs[i * obs_dim + j]  j-th component of s'_i
# so len(obs) == len(next_obs) == rows * obs_dim and len(action) == rows * act_dim.

std_msgs/Header header      # stamp: simulated time of the last row's s'
uint32 worker               # rank of the rollout worker (its namespace /w<rank>)
uint64 incarnation          # drawn at random when the worker starts; a new value under the same
                            # rank means the worker restarted and sequence/env_steps begin again
uint64 sequence             # 0, 1, 2, ... per worker: one more for each batch it publishes
uint64 env_steps            # env steps this worker has taken in total, this batch included
uint64 actor_version        # liayn_msgs/Weights version of the actor that acted (0: none yet)
uint32 obs_dim              # length of one state row
uint32 act_dim              # length of one action row
float32[] obs               # s, rows x obs_dim
float32[] action            # a, rows x act_dim
float32[] next_obs          # s', rows x obs_dim
bool[] terminated           # s'_i is terminal: the TD target does not bootstrap from it
bool[] truncated            # the episode ends after row i though s'_i is not terminal
                            # (a time-out, or the absorbing self-loop (s_abs, 0, s_abs))
bool[] absorbing            # s'_i is the absorbing state s_abs (both rows of a wrapped failure)
float32[] latency           # per row, seconds from s_i's source timestamp (its publisher's stamp)
                            # to a_i's command being sent: what the robot's state had aged by when
                            # the action reached it (`liayn robot`; the absorbing self-loop repeats
                            # its failure's). Empty: not measured (a lock-step simulator's worker)
