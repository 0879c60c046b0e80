# Defaults of `highway-loop evaluate`: a paired benchmark, every driver on the same seeds.
# Command-line options override these (--agents, --episodes, --seed, --traffic, --jobs, --laps,
# --env-config KEY=VALUE). Every key and value is checked (BENCHMARK_SCHEMA in
# training/evaluation/evaluate.py): an unknown key or a bad value stops before any episode runs.
agents: [fsm, mobil, idm, random]   # names from agents.available(); ppo=PATH.zip, maskable_ppo=PATH.zip
episodes: 10              # episodes per agent (per model for a learned policy), >= 1
seed: 0                   # >= 0; episode i uses seed + i for every agent: the comparison is paired
traffic: medium           # light, medium or heavy; null: the env section's, else configs/env.yaml's
jobs: null                # episodes run in parallel over this many processes (>= 1); null: every core
confidence: 0.95          # in (0, 1): Student-t intervals of the means, percentile intervals of the IQM
bootstrap_reps: 2000      # stratified-bootstrap replicates for the IQM intervals, >= 1
bootstrap_seed: 0         # seed of the bootstrap's resampling, >= 0
time_limit_per_lap: 600.0 # s of simulated time per lap before an episode is truncated, > 0
env:                      # overrides of configs/env.yaml (time_limit here wins over the per-lap rule);
                          # a benchmark file's env section replaces this one whole
  laps: 1
