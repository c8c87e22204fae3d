# SAM learning the Panda's reach online, in real time (issue 35 on a URDF robot; docs/robots.md):
#   export EXAMPLE_ROBOT_DATA=$(.venv/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/cmeel.prefix/share/example-robot-data
#   launch_scripts/robot.sh params/sam_online_panda.yaml
# The demonstrations: bags/panda_reach, 21 episodes of launch_scripts/scripted_arm.py recorded
# against `liayn sim` and converted under tasks/robots/panda.yaml (docs/results/robots/panda_delta).
# At 50 Hz, 60k env steps are 20 minutes of the robot's time.
liayn_train:
  ros__parameters:
    env: tasks/robots/panda.yaml
    mode: imitation
    seed: 0
    workers: 1
    threads: 1
    total_env_steps: 60000
    wall_clock_hours: 0.4
    eval: {every: 1000, episodes: 10}
    checkpoint: {every_env_steps: 20000}
    penalty: {kind: wgan_gp, k: 1.0, lambda: 10.0}
    demos: {source: bag, path: bags/panda_reach, topic: /w0/step, num: 20, subsample: 1}
