# Ask the simulator node to end the current episode and start a new one (topic `reset`).
#
# The episode in progress is dropped without a terminal EnvStep; the next EnvStep is
# step 0 of the next episode.

std_msgs/Header header      # stamp: when the reset was requested
bool reseed                 # true: reseed the environment's random generator with `seed` first
uint64 seed                 # the new seed; ignored unless `reseed` is true
