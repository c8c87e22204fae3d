# SAM with the WGAN-GP gradient penalty on AntZeroContacts (Ant with the paper-era zero
# contact forces, the env of the shipped Ant expert and bag; docs/decisions/0009): the
# Hopper file's configuration (params/sam_wgangp_hopper.yaml, the paper's main one) with
# 1-step TD targets in place of the paper's 10-step ones. At the card's budget (1 worker)
# the 10-step targets had not learned to walk at 164k env steps; 1-step targets reach
# 90% of the expert at 182k (docs/decisions/0012). `n_step: 10` is the paper's setting.
#
#   liayn-train --run-dir runs/sam_wgangp_ant --ros-args --params-file params/sam_wgangp_ant.yaml
liayn_train:
  ros__parameters:
    env: AntZeroContacts
    mode: imitation
    seed: 0
    n_step: 1
    penalty: {kind: wgan_gp, k: 1.0, lambda: 10.0}
    demos: {source: bag, path: bags/ant_expert, topic: /w0/step, num: 10, subsample: 20}
