liayn_train:
  ros__parameters:
    env: "tasks/robots/go2_trot_randomized.yaml"
    mode: "imitation"
    seed: 0
    workers: 1
    total_env_steps: 60000
    wall_clock_hours: 12.0
    rollout_len: 2
    train_steps: 2
    d_steps: 1
    agent_steps: 1
    batch_size: 64
    warmup_steps: 0
    gamma: 0.99
    n_step: 10
    replay_capacity: 100000
    absorbing: false
    absorbing_zero_action: true
    absorbing_bootstrap: true
    normalize_obs: true
    actor:
      hidden: [300, 200]
      lr: 2.5e-5
      clip_norm: 40.0
      update_delay: 2
      composite_gradient: false
      init: "runs/go2_bc_term/bc_noabs_s0"
      bc_weight: 4000.0
      warmup_env_steps: 10000
    critic:
      hidden: [400, 300]
      lr: 0.00025
      weight_decay: 0.0
      huber: true
      huber_delta: 1.0
      clip_norm: 0.0
      clipped_double_q: true
      target_smoothing: true
      target_noise: 0.02
      target_noise_clip: 0.05
    tau: 0.005
    targets_every_step: false
    discriminator:
      hidden: [100, 100]
      lr: 0.0005
      leaky_slope: 0.1
      spectral_norm: "hidden"
      label_smoothing: false
      smoothing_range: [0.7, 1.2]
      entropy_coef: 0.001
      positive_unlabeled: false
      pu_eta: 0.25
      input_batch_norm: false
      input_clip: 5.0
    reward:
      form: "minimax"
    penalty:
      kind: "wgan_gp"
      k: 1.0
      lambda: 10.0
      one_sided: true
      separate_u: false
      noise_variance: 10.0
      on_logit: true
    noise:
      param: false
      param_std: 0.2
      param_target_distance: 0.2
      param_coefficient: 1.01
      param_adapt_every: 50
      action: "gaussian"
      action_std: 0.02
      relative: false
      ou_theta: 0.15
      ou_dt: 0.01
    demos:
      source: "bag"
      path: "runs/example_go2/demos"
      topic: "/w0/step"
      num: 20
      subsample: 1
      seed: 0
      timeout_s: 300.0
    bc:
      lr: 0.001
      batch_size: 256
      max_steps: 20000
      validate_every: 500
      patience: 5
      holdout: 1
    ppo:
      rollout: 2048
      epochs: 10
      minibatch: 64
      lr: 0.0003
      clip: 0.2
      gae_lambda: 0.95
      hidden: [64, 64]
      log_std_init: -0.5
      entropy_coef: 0.0
      max_grad_norm: 0.5
    gail:
      d_steps: 8
      d_batch: 256
    eval:
      every: 1000
      episodes: 5
    forward_model:
      enabled: true
      preset: "paper"
      hidden: [100, 100]
      lr: 0.00025
      normalize_input: false
      target: "next_state"
    diagnostics:
      jacobian: "frobenius"
      skip_constant_dims: false
    purple:
      enabled: false
      tau: 6.0
      alpha: 1.0
      kappa_min: 0.7
      kappa: "per_pair"
      window: 10
    checkpoint:
      every_env_steps: 100000
      keep: 2
    threads: 1
    weights:
      every: 10
      lag: 1
