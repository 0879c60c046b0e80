# A2C (stable-baselines3) on HighwayLoop-v0: the defaults of `highway-loop train --algo a2c`, an RL baseline
# beside PPO and MaskablePPO (no action masks: a lane change towards no lane runs as ACC).
# Any entry can be overridden from the command line: `--set learning_rate=1e-4 --set n_steps=32`
# (hyper-parameters and `training` keys), `--env-config traffic=heavy` (env keys). Unknown keys and bad
# values stop the run before training starts (TRAINING_SCHEMA and HYPER_SCHEMA in training/train.py).
# Write floats with a dot (7.0e-4): YAML reads `7e-4` as text (the float hyper-parameters take that text too).
algo: a2c
policy: MlpPolicy

training:
  timesteps: 200000       # environment steps (decisions of 1 s) to train for
  n_envs: 2               # parallel envs
  vec_env: dummy          # n_envs > 1: dummy (one after the other in the trainer's process: the fastest on
                          # 2 cores), subproc (a worker process per env) or thread; the same policy
  seed: 0                 # seeds the policy and the training envs (env i starts from seed + i)
  eval_freq: 10000        # timesteps between evaluations of the current policy (0: none)
  eval_episodes: 3        # episodes per evaluation
  eval_seed: 10000        # evaluation episode i uses seed eval_seed + i, held apart from training
  deterministic_eval: true  # evaluate the policy's most likely behaviour
  best_by: speed          # best.zip: fewest incidents, then highest mean speed (or score: the highest mean
                          # benchmark score, docs/benchmark.md; HighwayLoop-v0 only)
  checkpoint_freq: 50000  # timesteps between checkpoints in checkpoints/ (0: none)

hyperparameters:          # keyword arguments of stable_baselines3.A2C
  learning_rate: 7.0e-4
  n_steps: 32             # per env, per update (SB3's 5 would update every 10 decisions: slow in Python)
  gamma: 0.99             # a horizon of about 100 s of driving
  gae_lambda: 0.95
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_rms_prop: true
  rms_prop_eps: 1.0e-5
  normalize_advantage: false
  policy_kwargs:
    net_arch: [128, 128]
    activation_fn: tanh   # tanh, relu, elu or leaky_relu

env:                      # overrides of configs/env.yaml, for the training and evaluation envs
  traffic: medium
  laps: 5                 # 240 s truncated episodes: return proportional to distance (see configs/ppo.yaml)
  time_limit: 240.0
