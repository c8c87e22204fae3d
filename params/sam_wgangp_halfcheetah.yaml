# SAM with the WGAN-GP gradient penalty on HalfCheetah: the Hopper file's configuration
# (params/sam_wgangp_hopper.yaml, the paper's main one) with 1-step TD targets in place of
# the paper's 10-step ones. At the card's budget (1 worker, 500k env steps) the 10-step
# targets hold HalfCheetah at about 0.5 of the expert; 1-step targets reach 90% of it
# (docs/decisions/0011). `n_step: 10` is the paper's setting.
#
#   liayn-train --run-dir runs/sam_wgangp_halfcheetah --ros-args --params-file params/sam_wgangp_halfcheetah.yaml
liayn_train:
  ros__parameters:
    env: HalfCheetah
    mode: imitation
    seed: 0
    n_step: 1
    penalty: {kind: wgan_gp, k: 1.0, lambda: 10.0}
    demos: {source: bag, path: bags/halfcheetah_expert, topic: /w0/step, num: 10, subsample: 20}
