# PPO (stable-baselines3) on HighwayLoop-v0: the defaults of `highway-loop train --algo ppo`.
# Any entry can be overridden from the command line: `--set learning_rate=1e-4 --set n_steps=512`
# (hyper-parameters and `training` keys), `--env-config traffic=heavy` (env keys, dotted for nested
# ones: `--env-config observation.type=kinematics`). Unknown keys and bad values stop the run
# before training starts (TRAINING_SCHEMA and HYPER_SCHEMA in training/train.py; the env section
# against configs/env.yaml). Write floats with a dot (3.0e-4): YAML reads `3e-4` as text (the
# float hyper-parameters take that text too).
algo: ppo
policy: MlpPolicy

training:
  timesteps: 200000       # environment steps (decisions of 1 s) to train for
  n_envs: 2               # parallel envs
  vec_env: split          # n_envs > 1: split (this process steps half the envs while one worker process
                          # steps the others, through shared memory: the fastest on 2 cores whose
                          # cores are the training's), dummy (one after the other in this process: for
                          # trials sharing the cores), subproc (a worker process per env) or thread
                          # (threads of this process); the same policy whichever runs them
                          # (benchmarks/train_steps.py --vec-envs split dummy subproc thread)
  seed: 0                 # seeds the policy and the training envs (env i starts from seed + i)
  eval_freq: 10000        # timesteps between evaluations of the current policy (0: none)
  eval_episodes: 3        # episodes per evaluation
  eval_seed: 10000        # evaluation episode i uses seed eval_seed + i, held apart from training
  deterministic_eval: true  # evaluate the policy's most likely behaviour
  best_by: speed          # best.zip: fewest incidents, then highest mean speed (or score: the highest mean
                          # benchmark score, docs/benchmark.md; HighwayLoop-v0 only)
  checkpoint_freq: 50000  # timesteps between checkpoints in checkpoints/ (0: none)

hyperparameters:          # keyword arguments of stable_baselines3.PPO
  learning_rate: 3.0e-4
  n_steps: 1024           # per env, per update: 2048 decisions with 2 envs (about six laps)
  batch_size: 128
  n_epochs: 10
  gamma: 0.99             # a horizon of about 100 s of driving
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [128, 128]
    activation_fn: tanh   # tanh, relu, elu or leaky_relu

env:                      # overrides of configs/env.yaml, for the training and evaluation envs
  traffic: medium
  # Time-limited episodes: with lap-limited ones every finisher earns the same return (a lap's
  # length), so only the discount would reward speed; 240 s truncated makes return ∝ distance.
  laps: 5
  time_limit: 240.0
