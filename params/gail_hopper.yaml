# On-policy GAIL on Hopper (issue 37; the paper's figure "resplotsgail"): PPO on the reward of
# SAM's discriminator (the same sizes, spectral norm on its hidden layers, minimax reward,
# input clip), with the WGAN-GP penalty (k = 1, lambda = 10); the paper's ablation without it is
#   -p penalty.kind:=none
# From the same 10 demonstrations as SAM, subsampled with u = 20 (the shipped bag of the TD3
# expert). PPO's settings are Schulman et al. (2017)'s MuJoCo ones (the paper gives none;
# `liayn train --print-params` lists them under ppo. and gail.). One env, an evaluation of 10
# episodes every 10 rollouts (20480 env steps), as the card's protocol evaluates SAM.
#
#   liayn train --run-dir runs/gail_hopper --ros-args --params-file params/gail_hopper.yaml
liayn_train:
  ros__parameters:
    env: Hopper
    mode: gail
    seed: 0
    workers: 1
    total_env_steps: 2000000
    penalty: {kind: wgan_gp, k: 1.0, lambda: 10.0}
    demos: {source: bag, path: bags/hopper_expert, topic: /w0/step, num: 10, subsample: 20}
    eval: {every: 10, episodes: 10}
