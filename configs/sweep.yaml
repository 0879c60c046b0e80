# A training sweep: `highway-loop sweep --config THIS_FILE [--address ADDR] [--out DIR]` (training/sweep.py).
# Every combination of the `grid` lists is a Ray Tune trial: an ordinary `highway-loop train` run
# (its own run folder), then `highway-loop evaluate --scenario ...` of its model; one summary over
# the seeds (IQM with stratified-bootstrap intervals). A file given with --config is merged over
# this one (a key it leaves out keeps the value here). Every key and value, and every trial's
# training config, is checked before the first trial starts (SWEEP_SCHEMA in training/sweep.py).
name: sweep               # the sweep's name: its default folder is runs/sweep-NAME

grid:                     # one trial per combination of these lists
  algo: [ppo]             # training algorithms (training.train.ALGOS)
  seed: [0, 1, 2]         # training seeds: the summary's IQM is over them
  scenario: [null]        # the training env: a scenario of configs/scenarios.yaml over the algorithm's
                          # env section (null: that env section as it is)
  hyperparameters: {}     # KEY: [values], e.g. learning_rate: [3.0e-4, 1.0e-4]; policy_kwargs: [{net_arch: [64, 64]}]
  env: {}                 # env KEY: [values], dotted for nested keys, e.g. traffic.density: [6.0, 10.0]

training:                 # training keys for every trial, over each algorithm's defaults (configs/ALGO.yaml)
  timesteps: 100000
  n_envs: 1
  eval_freq: 0            # no periodic evaluation: best.zip is the last model (the sweep evaluates it)
  checkpoint_freq: 0
hyperparameters: {}       # hyper-parameters for every trial, over the defaults file's
env: {}                   # env overrides for every trial (after the trial's scenario)

evaluation:               # the evaluation of each trained model (highway-loop evaluate --scenario ...)
  scenarios: [light, medium, heavy]   # scenarios of configs/scenarios.yaml; the IQM's tasks
  agents: [idm]           # drivers evaluated beside the model on the same seeds (lookahead: normalised scores)
  episodes: 5             # episodes per scenario, >= 1
  seed: 1000              # episode i uses seed + i (held apart from the training seeds), >= 0
  model: best             # best (best.zip) or last (model.zip)
  laps: null              # laps per episode (null: the benchmark's, 1)
  env: {}                 # env overrides of every evaluation scenario, e.g. time_limit: 120
  confidence: 0.95        # in (0, 1): the summary's intervals
  bootstrap_reps: 2000    # stratified-bootstrap replicates, >= 1

resources:
  cpus_per_trial: null    # CPUs a trial holds (null: its training.n_envs)
  max_concurrent_trials: null  # null: as many as the cluster's CPUs allow
  max_failures: 1         # times Tune restarts a trial that failed (from scratch), >= 0
