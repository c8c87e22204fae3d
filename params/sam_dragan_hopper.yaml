# Ablation: the DRAGAN penalty (points x_expert + N(0, 10 I)) instead of WGAN-GP on Hopper;
# `penalty: {kind: nagard}` perturbs the agent's pairs instead. Everything else is the
# paper's default. The paper's claim: the soft C-validity indicator sits at 0.1-0.7.
liayn_train:
  ros__parameters:
    env: Hopper
    mode: imitation
    seed: 0
    penalty: {kind: dragan, k: 1.0, lambda: 10.0, noise_variance: 10.0}
    demos: {source: bag, path: bags/hopper_expert, topic: /w0/step, num: 10, subsample: 20}
