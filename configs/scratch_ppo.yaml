# PPO without action masks from scratch across the suite with the task scenarios:
# the warm-start recipe's scenario mixture, reward and steps of RL (configs/imitation.yaml),
# with no teacher: what RL alone learns. `highway-loop train --config configs/scratch_ppo.yaml --seed N`.
# A behaviour the mask would forbid is overridden by the safety filter and charged like any override.
# Trained (models/scratch_ppo_seedN.zip) before the recipe charged a lane change -0.1: -0.02 here.
algo: ppo
policy: MlpPolicy

training:
  timesteps: 300000       # environment steps (decisions of 1 s): as many as the recipe fine-tunes for (it
                          # also learns from its teacher's ~60k decisions)
  n_envs: 2
  vec_env: split          # the fastest on 2 cores (configs/maskable_ppo.yaml)
  seed: 0                 # seeds the policy and the training envs; a mixture's episodes draw their own seeds
  eval_freq: 50000        # timesteps between evaluations
  eval_episodes: 14       # one per scenario of the mixture (episode i on scenario i mod 14, seed eval_seed + i)
  eval_seed: 10000        # the validation split: apart from training and from the reports (test, 60000+)
  deterministic_eval: true
  checkpoint_freq: 100000

hyperparameters:          # the default job's (configs/maskable_ppo.yaml): learning from scratch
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
    exit-heavy: 4.0       # the task scenarios: their episodes end at the exit, after a third of a lap's decisions or fewer
    exit-deadline: 4.0
    work-zone: 4.0
    closure-exit: 4.0
    ramp-exit: 4.0
  density_scales: [0.75, 1.0, 1.25]   # times the scenario's traffic density, one drawn per episode

env:                      # merged over every scenario of the mixture
  laps: 5                 # never reached in 240 s: episodes are truncated, so the return is the distance
  time_limit: 240.0
  reward:
    exit_taken: 100.0     # the route's exit taken ends the episode: worth at least what driving on would earn
                          # (1 a period at the limit, discounted by gamma 0.99: under 100); at 10 the tuned
                          # policy missed exit-heavy's exit for another lap of reward
    missed_exit: -20.0
    override: -3.0        # per behaviour the safety filter overrides: three seconds of driving at the limit
                          # (-1 let the fine-tuning drift back to 2-3 overrides a lap)

