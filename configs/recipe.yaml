# The earlier RL recipe from scratch: MaskablePPO across the nine lap scenarios, with a reward that
# charges every behaviour the safety filter must override. `highway-loop train --config configs/recipe.yaml`
# (the run folder holds the resolved copy). Every key is checked like configs/maskable_ppo.yaml's
# (TRAINING_SCHEMA, HYPER_SCHEMA in training/train.py; the mixture by envs.mixture.MIXTURE_SCHEMA;
# the env section against configs/env.yaml, merged over each scenario of configs/scenarios.yaml).
algo: maskable_ppo
policy: MlpPolicy

training:
  timesteps: 1000000      # environment steps (decisions of 1 s): about 70 min on 2 shared cores at ~240 steps/s
  n_envs: 2
  vec_env: split          # the fastest on 2 cores (configs/maskable_ppo.yaml)
  seed: 0                 # seeds the policy and the training envs; a mixture's episodes draw their own seeds
                          # in [1e6, 2^31) from it (envs.mixture.EPISODE_SEEDS), apart from every evaluation's
  eval_freq: 50000        # timesteps between evaluations
  eval_episodes: 9        # one per scenario of the mixture (episode i on scenario i mod 9, seed eval_seed + i)
  eval_seed: 10000        # held apart from training and from the reports' seeds (30000+)
  deterministic_eval: true
  checkpoint_freq: 100000

hyperparameters:          # the default job's (configs/maskable_ppo.yaml)
  learning_rate: 3.0e-4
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
    net_arch: [128, 128]
    activation_fn: tanh

mixture:                  # a scenario (and a density scale) drawn per training episode, seeded by the env's reset
  scenarios:              # name -> weight (configs/scenarios.yaml); the decision scenarios and heavy traffic weigh more
    light: 1.0
    medium: 1.0
    heavy: 2.0
    slow: 1.0
    long-vehicles: 1.0
    trucks: 1.0
    cut-ins: 2.0
    latency: 1.0
    bends: 1.0
  density_scales: [0.75, 1.0, 1.25]   # times the scenario's traffic density, one drawn per episode

env:                      # merged over every scenario of the mixture
  laps: 5                 # never reached in 240 s: episodes are truncated, so the return is the distance
  time_limit: 240.0
  reward:
    override: -1.0        # per behaviour the safety filter overrides: one second of driving at the limit
                          # (the default -0.05 is 0.3 % of a lap's progress at 20 overrides a lap)
