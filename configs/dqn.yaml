# DQN (stable-baselines3) on HighwayLoop-v0: the defaults of `highway-loop train --algo dqn`, an RL baseline
# beside PPO and MaskablePPO. DQN has no action masks: a lane change towards no lane runs as ACC.
# Any entry can be overridden from the command line: `--set learning_rate=1e-4 --set buffer_size=50000`
# (hyper-parameters and `training` keys), `--env-config traffic=heavy` (env keys). Unknown keys and bad
# values stop the run before training starts (TRAINING_SCHEMA and HYPER_SCHEMA in training/train.py).
# Write floats with a dot (1.0e-4): YAML reads `1e-4` as text (the float hyper-parameters take that text too).
algo: dqn
policy: MlpPolicy

training:
  timesteps: 200000       # environment steps (decisions of 1 s) to train for
  n_envs: 2               # parallel envs (each env step adds n_envs transitions to the buffer)
  vec_env: dummy          # n_envs > 1: dummy (one after the other in the trainer's process: the fastest on
                          # 2 cores), subproc (a worker process per env) or thread; the same policy
  seed: 0                 # seeds the policy and the training envs (env i starts from seed + i)
  eval_freq: 10000        # timesteps between evaluations of the current policy (0: none)
  eval_episodes: 3        # episodes per evaluation
  eval_seed: 10000        # evaluation episode i uses seed eval_seed + i, held apart from training
  deterministic_eval: true  # evaluate the greedy behaviour
  best_by: speed          # best.zip: fewest incidents, then highest mean speed (or score: the highest mean
                          # benchmark score, docs/benchmark.md; HighwayLoop-v0 only)
  checkpoint_freq: 50000  # timesteps between checkpoints in checkpoints/ (0: none)

hyperparameters:          # keyword arguments of stable_baselines3.DQN
  learning_rate: 5.0e-4
  buffer_size: 100000     # transitions (about 70 laps)
  learning_starts: 5000   # transitions collected before the first update
  batch_size: 64
  tau: 1.0                # hard target updates ...
  target_update_interval: 2000  # ... every this many env steps (counted over all envs)
  gamma: 0.99             # a horizon of about 100 s of driving
  train_freq: 4           # env steps per env between updates
  gradient_steps: 1
  exploration_fraction: 0.2     # share of the run over which epsilon falls ...
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05   # ... to this
  max_grad_norm: 10.0
  policy_kwargs:
    net_arch: [128, 128]
    activation_fn: relu   # tanh, relu, elu or leaky_relu

env:                      # overrides of configs/env.yaml, for the training and evaluation envs
  traffic: medium
  laps: 5                 # 240 s truncated episodes: return proportional to distance (see configs/ppo.yaml)
  time_limit: 240.0
