# PPO (stable-baselines3) on highway-env: the defaults of `highway-loop train --env highway-fast-v0`
# (and --env highway-v0). The policy sees highway-env's own observation (its default normalised
# Kinematics rows) and picks its meta-actions directly. The hyper-parameters follow highway-env's
# example script for PPO on highway-fast-v0; that script spreads each rollout of 768 decisions over
# 6 processes (128 each), here over the 2 cores (384 each). Overrides as for configs/ppo.yaml:
# `--set learning_rate=1.0e-4`, `--env-config duration=40` (highway-env config keys, checked against
# its defaults: a value of its default's kind, ints and floats alike). Write floats with a dot
# (5.0e-4): YAML reads `5e-4` as text (the float hyper-parameters take that text too).
algo: ppo
env_id: highway-fast-v0   # or highway-v0; --env on the command line picks one
policy: MlpPolicy

training:
  timesteps: 20000        # decisions (1 s each at highway-env's policy_frequency 1); the example script's budget
  n_envs: 2               # parallel envs
  vec_env: subproc        # n_envs > 1: subproc (a worker process per env) or dummy (one after the other
                          # in the trainer's process); same policy either way, subproc the faster here
  seed: 0                 # seeds the policy and the training envs (env i starts from seed + i)
  eval_freq: 2000         # timesteps between evaluations of the current policy (0: none)
  eval_episodes: 5        # episodes per evaluation
  eval_seed: 10000        # evaluation episode i uses seed eval_seed + i, held apart from training
  deterministic_eval: true
  best_by: speed          # best.zip: fewest collisions, then highest mean speed (the score is HighwayLoop-v0's)
  checkpoint_freq: 10000  # timesteps between checkpoints in checkpoints/ (0: none)

hyperparameters:          # keyword arguments of stable_baselines3.PPO (unset ones: SB3's defaults)
  learning_rate: 5.0e-4
  n_steps: 384            # per env, per update: 768 decisions with 2 envs, as in the example script
  batch_size: 64
  n_epochs: 10
  gamma: 0.8              # a short horizon (about 5 decisions), as in the example script
  policy_kwargs:
    net_arch: {pi: [256, 256], vf: [256, 256]}

env: {}                   # overrides of highway-env's config (its defaults for the env id when empty)
