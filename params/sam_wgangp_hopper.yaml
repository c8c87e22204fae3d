# SAM with the WGAN-GP gradient penalty (k = 1, lambda = 10) on Hopper: the paper's main
# configuration (appendix "Hyper-parameters"); every value left out is the default
# (`liayn-train --print-params` lists them). 16 workers of batch 64 (effective 1024),
# 10 demonstrations subsampled with u = 20, absorbing states, 12 h of wall-clock.
#
# Demonstrations: the first 10 episodes of the shipped bag of the TD3 expert (experts/, bags/).
# The discriminator is the authors' reference one (docs/decisions/0005): the penalty on the
# logit's gradient, one-sided, spectral norm on the hidden layers, inputs clipped to [-5, 5];
# the paper's literal text is `penalty: {on_logit: false, one_sided: false}`,
# `discriminator: {spectral_norm: all, input_clip: 0.0}`. Other reference settings, off here:
# penalty: {separate_u: true}, gamma: 0.995 (its Hopper configs).
#
#   liayn-train --run-dir runs/sam_wgangp_hopper --ros-args --params-file params/sam_wgangp_hopper.yaml
liayn_train:
  ros__parameters:
    env: Hopper
    mode: imitation
    seed: 0
    penalty: {kind: wgan_gp, k: 1.0, lambda: 10.0}
    demos: {source: bag, path: bags/hopper_expert, topic: /w0/step, num: 10, subsample: 20}
