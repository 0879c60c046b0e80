# How this policy was made: the demonstrations were recorded in steps with configs/imitation.yaml's settings
# (300 lookahead-driven episodes of the mixture, seeds 5000000+; DAgger round 1, 80 episodes, beta 0.5,
# seeds 5100000+; round 2, 80 episodes, beta 0.3, seeds 5200000+; 110,400 decisions in all) and loaded
# here (imitation.demonstrations); `highway-loop train --config configs/imitation.yaml` records them itself.
# resolved by highway-loop train; re-run with: highway-loop train --config THIS_FILE
algo: maskable_ppo
env_id: HighwayLoop-v0
policy: MlpPolicy
training:
  timesteps: 100000
  n_envs: 2
  vec_env: subproc
  seed: 0
  eval_freq: 50000
  eval_episodes: 9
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
  density_scales:
  - 0.75
  - 1.0
  - 1.25
imitation:
  teacher: lookahead
  teacher_config: null
  episodes: 0
  demonstrations: demonstrations.npz
  dagger_rounds: 0
  dagger_episodes: 100
  dagger_beta: 0.5
  jobs: 2
  epochs: 30
  batch_size: 256
  learning_rate: 0.001
  value_coef: 0.5
  validation_share: 0.1
  change_weight: 10.0
