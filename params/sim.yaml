# Parameters of the simulator node, in ROS 2 form:
#   liayn sim --ros-args --params-file params/sim.yaml
# `/**/sim` is the node `sim` in any namespace (e.g. /w0/sim with -r __ns:=/w0). Each value
# here is the default; see `liayn_ros::sim_node::declarations` for the documentation.
/**/sim:
  ros__parameters:
    env: Hopper            # one of `liayn envs`, or a task file (docs/task_files.md)
    seed: 0                # reset noise (and policy random)
    policy: none           # none: lock-step with an agent on `action`; random: in-node uniform;
                           # commands: free-running at `rate`, applying the newest `commands`
    episode_pause: 0.0     # policy random or commands: seconds of silence between episodes
    command_joints: []     # policy commands: the joints of the command entries (empty: the actuators)
    max_steps: 0           # stop after this many env steps (0: no limit)
    max_episodes: 0        # stop after this many finished episodes (0: no limit)
    rate: 0.0              # real-time factor (1.0: real time, 0: as fast as possible)
    resend_period: 1.0     # lock-step: re-publish an unanswered step after this many seconds
    progress_period: 2.0   # seconds between progress lines (0: none)
    publish_clock: true    # one simulator per ROS graph should publish /clock
    use_sim_time: false
