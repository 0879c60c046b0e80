# The warm-start recipe of configs/imitation.yaml with SB3's PPO (no action masks) as the learner:
# the same teacher, demonstrations, cloning, hyper-parameters and override charge.
# `highway-loop train --config configs/imitation_ppo.yaml`
# (`--set imitation.demonstrations=RUN/demonstrations.npz --set imitation.episodes=0
#  --set imitation.dagger_rounds=0` reuses a recording alone).
algo: ppo
policy: MlpPolicy

training:
  timesteps: 300000       # environment steps (decisions of 1 s) of fine-tuning after the warm start (about 2.5 min):
                          # with the task scenarios it takes the exits the cloned policy misses (docs/training.md)
  n_envs: 2
  vec_env: split          # the fastest on 2 cores (configs/maskable_ppo.yaml)
  seed: 0                 # seeds the policy and the training envs; a mixture's episodes draw their own seeds
                          # in [1e6, 2^31) from it (envs.mixture.EPISODE_SEEDS), apart from every evaluation's
  eval_freq: 25000        # timesteps between evaluations (the first, at 0, is the cloned policy's)
  eval_episodes: 14       # one per scenario of the mixture (episode i on scenario i mod 14, seed eval_seed + i)
  eval_seed: 10000        # the validation split: apart from training and from the reports (test, 60000+)
  deterministic_eval: true
  best_by: speed          # best.zip: fewest incidents, then the highest mean speed (picking by the benchmark
                          # score on 70 validation episodes instead did no better on test: docs/training.md)
  checkpoint_freq: 50000

hyperparameters:          # the default job's (configs/maskable_ppo.yaml), gentler: fine-tuning, not learning from scratch
  learning_rate: 1.0e-4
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
    lane_change: -0.1     # per lane change begun (the default -0.02 let the fine-tuning weave: 10 changes an
                          # episode against the cloned policy's 7 and the FSM's 6, at the same speed)

imitation:                # the warm start (training/imitation.py); demonstrations saved as RUN/demonstrations.npz
  teacher: lookahead      # privileged: it searches copies of the env (agents/lookahead.py)
  teacher_config:         # over configs/lookahead.yaml: half its horizon, half the cost, ~85 % of its gain over the fsm
    horizon: 15.0
    confirm_screen: 2     # and its confirmations cut (docs/drivers.md): 3.2x cheaper a decision, the same guarantee
    refusal_memory: 10
  episodes: 300           # teacher-driven episodes of the mixture (up to 240 decisions each)
  refusal_weight: 10.0    # the student is taught what the filter refused at every recorded decision
  dagger_rounds: 3        # rounds in which the student drives (the teacher's choice with probability dagger_beta);
  dagger_episodes: 120    # with 660 episodes in all instead of 460 the cloned student matches 66-68 % of the
  dagger_beta: 0.5        # teacher's held-out lane changes instead of 59 % (round 1; then 0.25, 0.125)
  dagger_beta_decay: 0.5
  jobs: 2
  epochs: 30
  batch_size: 256
  learning_rate: 1.0e-3
  change_weight: 10.0     # a lane change the teacher makes weighs as much as 10 decisions to keep the lane
