# On-policy GAIL on Walker2d (issue 37; the paper's figure "resplotsgail"): PPO on the reward of
# SAM's discriminator (the same sizes, spectral norm on its hidden layers, minimax reward,
# input clip), with the WGAN-GP penalty (k = 1, lambda = 10); the paper's ablation without it is
#   -p penalty.kind:=none
# From the same 10 demonstrations as SAM, subsampled with u = 20 (the shipped bag of the TD3
# expert). PPO's settings are Schulman et al. (2017)'s MuJoCo ones (the paper gives none;
# `liayn train --print-params` lists them under ppo. and gail.). One env, an evaluation of 10
# episodes every 10 rollouts (20480 env steps), as the card's protocol evaluates SAM.
#
#   liayn train --run-dir runs/gail_walker2d --ros-args --params-file params/gail_walker2d.yaml
liayn_train:
  ros__parameters:
    env: Walker2d
    mode: gail
    seed: 0
    workers: 1
    total_env_steps: 2000000
    penalty: {kind: wgan_gp, k: 1.0, lambda: 10.0}
    demos: {source: bag, path: bags/walker2d_expert, topic: /w0/step, num: 10, subsample: 20}
    eval: {every: 10, episodes: 10}
