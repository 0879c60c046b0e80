# resolved by highway-loop train; re-run with: highway-loop train --config THIS_FILE
algo: maskable_ppo
env_id: HighwayLoop-v0
policy: MlpPolicy
training:
  timesteps: 300000
  n_envs: 2
  vec_env: split
  seed: 4
  eval_freq: 25000
  eval_episodes: 14
  eval_seed: 10000
  deterministic_eval: true
  checkpoint_freq: 50000
hyperparameters:
  learning_rate: 0.0001
  n_steps: 1024
  batch_size: 128
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.001
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
    - 128
    - 128
    activation_fn: tanh
env:
  laps: 5
  time_limit: 240.0
  reward:
    exit_taken: 100.0
    missed_exit: -20.0
    override: -3.0
    lane_change: -0.1
mixture:
  scenarios:
    light: 1.0
    medium: 1.0
    heavy: 2.0
    slow: 1.0
    long-vehicles: 1.0
    trucks: 1.0
    cut-ins: 2.0
    latency: 1.0
    bends: 1.0
    exit-heavy: 4.0
    exit-deadline: 4.0
    work-zone: 4.0
    closure-exit: 4.0
    ramp-exit: 4.0
  density_scales:
  - 0.75
  - 1.0
  - 1.25
imitation:
  teacher: lookahead
  teacher_config:
    horizon: 15.0
    confirm_screen: 2
    refusal_memory: 10
  episodes: 300
  demonstrations: null
  dagger_rounds: 3
  dagger_episodes: 120
  dagger_beta: 0.5
  dagger_beta_decay: 0.5
  jobs: 2
  epochs: 30
  batch_size: 256
  learning_rate: 0.001
  value_coef: 0.5
  validation_share: 0.1
  change_weight: 10.0
  refusal_weight: 10.0
