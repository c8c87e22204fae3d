# SAM + PURPLE with tau = 6 on InvertedDoublePendulum: the paper's "Towards fulfilling the premise"
# (figure "purplepsi"): the rewards the critic sees are r~ = kappa r with
# kappa = max(kappa_min, exp(-alpha max(0, G - tau)^2 / sigma_on)), G the Frobenius norm of
# the Jacobian of the forward model f_psi at each (s, a), one kappa per pair (the paper).
# On top of SAM with the WGAN-GP gradient penalty (k = 1, lambda = 10), every other value the
# paper's default (`liayn-train --print-params` lists them): 16 workers of batch 64
# (effective 1024), 10 demonstrations subsampled with u = 20, absorbing states, 12 h.
# Expected (paper): the return of SAM, lower G and H (metrics.csv: eval_g_*, eval_h_*,
# kappa_*), a tighter spread across seeds; compare with params/sam_wgangp_idp.yaml.
#
# f_psi: 100-100 ReLU (the paper gives no size; the reference's size), next state from the raw
# (s, a), Adam at the actor's lr, one regression step per agent step on the agent's replay
# batch.
# Cost: per-pair kappa needs the full Jacobian at every (s, a) of every 10-step window,
# about 2.8x the time of a SAM iteration on this machine (Hopper sizes; see
# nodes/liayn_train/src/config.rs). The authors' reference implementation differs (docs/method.md);
# its PURPLE, ~1.15x SAM, is
#   purple: {kappa: per_batch}, diagnostics: {jacobian: sum_proxy},
#   forward_model: {preset: reference, normalize_input: true}
# and its other departures: discriminator: {spectral_norm: hidden, input_clip: 5.0},
#   penalty: {separate_u: true}, gamma: 0.995 (its Hopper configs).
#
# Demonstrations: the first 10 episodes of the shipped bag of the TD3 expert (experts/, bags/).
#
#   liayn-train --run-dir runs/purple_tau6_idp --ros-args --params-file params/purple_tau6_idp.yaml
liayn_train:
  ros__parameters:
    env: InvertedDoublePendulum
    mode: imitation
    seed: 0
    penalty: {kind: wgan_gp, k: 1.0, lambda: 10.0}
    forward_model: {enabled: true, preset: paper, hidden: [100, 100], target: next_state, normalize_input: false}
    diagnostics: {jacobian: frobenius}
    purple: {enabled: true, tau: 6.0, alpha: 1.0, kappa_min: 0.7, kappa: per_pair}
    demos: {source: bag, path: bags/idp_expert, topic: /w0/step, num: 10, subsample: 20}
