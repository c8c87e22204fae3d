# TD3 on the task reward, HumanoidZeroContacts (contact forces and contact cost zero, as the paper's
# mujoco-py 2 environments had them): the expert (`liayn expert --env HumanoidZeroContacts`). Its best policy,
# exported to experts/HumanoidZeroContacts/, is what `liayn demos --env HumanoidZeroContacts` rolls out into bags/.
#
# The paper's experts were PPO runs of ~20M steps; ours are TD3 runs, which reach the expert
# returns in a fraction of that on one CPU core. Choices (not the paper's, which has no TD3
# expert): the TD3 paper's settings (Fujimoto et al. 2018): 1 worker, batch 100,
# 1-step targets, learning rates 1e-3, Gaussian action noise 0.1, no parameter noise,
# uniform random actions for the first steps, failure terminations without absorbing
# states. One gradient step per env step (rollout 2, 2 training steps), as TD3.
#
#   liayn-train --run-dir runs/td3_expert_humanoidzerocontacts --ros-args --params-file params/td3_expert_humanoidzerocontacts.yaml
liayn_train:
  ros__parameters:
    env: HumanoidZeroContacts
    mode: task_reward
    seed: 0
    workers: 1
    total_env_steps: 1000000
    wall_clock_hours: 0.0
    batch_size: 100
    n_step: 1
    warmup_steps: 25000
    replay_capacity: 1000000
    absorbing: false
    actor: {lr: 0.001}
    critic: {lr: 0.001}
    noise: {param: false, action: gaussian, action_std: 0.1}
    eval: {every: 2500, episodes: 10}
    checkpoint: {every_env_steps: 20000, keep: 2}
