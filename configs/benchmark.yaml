# Defaults of `highway-loop evaluate`: a paired benchmark, every driver on the same seeds.
# Command-line options override these (--agents, --episodes, --seed, --traffic, --jobs, --laps,
# --env-config KEY=VALUE).
agents: [fsm, mobil, idm, random]   # names from agents.available(); ppo=PATH.zip, maskable_ppo=PATH.zip
episodes: 10              # episodes per agent (per model for a learned policy)
seed: 0                   # episode i uses seed + i for every agent: the comparison is paired
traffic: medium           # light, medium or heavy
jobs: null                # episodes run in parallel over this many processes; null: every core
confidence: 0.95          # Student-t intervals of the means, percentile intervals of the IQM
bootstrap_reps: 2000      # stratified-bootstrap replicates for the IQM intervals
bootstrap_seed: 0
time_limit_per_lap: 600.0 # s of simulated time per lap before an episode is truncated
env:                      # overrides of configs/env.yaml (time_limit here wins over the per-lap rule)
  laps: 1
