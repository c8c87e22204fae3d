# The result of one evaluation of the clean actor (no exploration noise) on the task
# reward, published on `/eval` (reliable, volatile, keep last 10).

std_msgs/Header header      # stamp: when the evaluation ended
string env                  # the environment, e.g. "Hopper"
uint64 env_steps            # training env steps (all workers) when the actor was taken
uint64 iteration            # the training iteration at which the evaluation ran
uint64 actor_version        # liayn_msgs/Weights version of the evaluated actor
uint32 episodes             # N, the number of episodes
float64 return_mean         # mean of `returns`
float64 return_std          # population standard deviation of `returns` (divides by N)
float64 length_mean         # mean of `lengths`
float64 length_std          # population standard deviation of `lengths`
float64[] returns           # the task return of each episode, in the order they ran
uint32[] lengths            # the length (env steps) of each episode, same order
