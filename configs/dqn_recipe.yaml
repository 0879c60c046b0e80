# SB3's DQN from scratch across the suite, a further RL baseline beside the warm-start recipe
# (configs/imitation.yaml; DQN has no policy network to clone the teacher into): the recipe's
# scenario mixture and override charge, configs/dqn.yaml's hyper-parameters.
# `highway-loop train --config configs/dqn_recipe.yaml`
# Trained (models/dqn_tasks_seed1.zip) before the recipe charged a lane change -0.1: -0.02 here.
algo: dqn
policy: MlpPolicy

training:
  timesteps: 300000       # environment steps (decisions of 1 s)
  n_envs: 2
  vec_env: dummy          # the fastest on 2 cores (configs/maskable_ppo.yaml)
  seed: 0                 # seeds the policy and the training envs; a mixture's episodes draw their own seeds
  eval_freq: 25000        # timesteps between evaluations
  eval_episodes: 14       # one per scenario of the mixture (episode i on scenario i mod 14, seed eval_seed + i)
  eval_seed: 10000        # the validation split: apart from training and from the reports (test, 60000+)
  deterministic_eval: true
  checkpoint_freq: 100000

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
    override: -5.0        # per behaviour the safety filter overrides (the warm-start recipe charges -3; DQN has no
                          # masks and must learn the lanes that exist too: every such request is overridden)
