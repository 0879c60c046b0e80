# resolved by highway-loop train; re-run with: highway-loop train --config THIS_FILE
algo: dqn
env_id: HighwayLoop-v0
policy: MlpPolicy
training:
  timesteps: 300000
  n_envs: 2
  vec_env: dummy
  seed: 1
  eval_freq: 25000
  eval_episodes: 14
  eval_seed: 10000
  deterministic_eval: true
  checkpoint_freq: 100000
hyperparameters:
  learning_rate: 0.0005
  buffer_size: 100000
  learning_starts: 5000
  batch_size: 64
  tau: 1.0
  target_update_interval: 2000
  gamma: 0.99
  train_freq: 4
  gradient_steps: 1
  exploration_fraction: 0.2
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  max_grad_norm: 10.0
  policy_kwargs:
    net_arch:
    - 128
    - 128
    activation_fn: relu
env:
  laps: 5
  time_limit: 240.0
  reward:
    exit_taken: 100.0
    missed_exit: -20.0
    override: -5.0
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
