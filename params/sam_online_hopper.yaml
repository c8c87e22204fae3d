# SAM on a robot in real time (`launch_scripts/robot.sh`, docs/robot_learning.md): the
# configuration of params/sam_wgangp_hopper.yaml (the paper's WGAN-GP penalty, the shipped
# expert's bag) with one worker, the robot, and the benchmark card's protocol (eval every
# 1000 iterations, 10 episodes), on a budget of 20 minutes of the robot's time: 150k env
# steps at Hopper's 125 Hz, or 0.34 h of wall clock, whichever comes first.
#
#   launch_scripts/robot.sh params/sam_online_hopper.yaml
liayn_train:
  ros__parameters:
    env: Hopper
    mode: imitation
    seed: 0
    workers: 1
    threads: 1
    total_env_steps: 150000
    wall_clock_hours: 0.34
    eval: {every: 1000, episodes: 10}
    checkpoint: {every_env_steps: 20000}
    penalty: {kind: wgan_gp, k: 1.0, lambda: 10.0}
    demos: {source: bag, path: bags/hopper_expert, topic: /w0/step, num: 10, subsample: 20}
