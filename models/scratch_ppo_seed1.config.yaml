# resolved by highway-loop train; re-run with: highway-loop train --config THIS_FILE
algo: ppo
env_id: HighwayLoop-v0
policy: MlpPolicy
training:
  timesteps: 300000
  n_envs: 2
  vec_env: split
  seed: 1
  eval_freq: 50000
  eval_episodes: 14
  eval_seed: 10000
  deterministic_eval: true
  checkpoint_freq: 100000
hyperparameters:
  learning_rate: 0.0003
  n_steps: 1024
  batch_size: 128
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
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
imitation: null
