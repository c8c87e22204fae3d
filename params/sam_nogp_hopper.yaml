# Ablation NoGP on Hopper: SAM without any gradient penalty (spectral norm stays on, as the
# paper's "NoGP"; add `discriminator: {spectral_norm: off}` for "NoGP-SN" and
# `discriminator: {label_smoothing: true}` for "NoGP-SN-LS"). Everything else is the
# paper's default. The paper's claim: the soft C-validity indicator (CSV column
# eval_c_validity) collapses to near 0 and the return with it.
liayn_train:
  ros__parameters:
    env: Hopper
    mode: imitation
    seed: 0
    penalty: {kind: none}
    demos: {source: bag, path: bags/hopper_expert, topic: /w0/step, num: 10, subsample: 20}
