# SAM with the WGAN-GP gradient penalty on HumanoidZeroContacts (Humanoid with the paper-era
# zero contact forces, the env of the shipped Humanoid expert and bag; docs/decisions/0009):
# the Hopper file's configuration (params/sam_wgangp_hopper.yaml, the paper's main one) with
# 1-step TD targets in place of the paper's 10-step ones. At the card's budget (1 worker)
# the 10-step targets were at 0.15 of the expert at 326k env steps (one seed); 1-step targets
# reach 90% of it at 184k-204k and end at 0.98-1.01 of it (three seeds, docs/decisions/0013).
# `n_step: 10` is the paper's setting.
#
#   liayn-train --run-dir runs/sam_wgangp_humanoid --ros-args --params-file params/sam_wgangp_humanoid.yaml
liayn_train:
  ros__parameters:
    env: HumanoidZeroContacts
    mode: imitation
    seed: 0
    n_step: 1
    penalty: {kind: wgan_gp, k: 1.0, lambda: 10.0}
    demos: {source: bag, path: bags/humanoid_expert, topic: /w0/step, num: 10, subsample: 20}
