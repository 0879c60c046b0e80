# The benchmark score of an episode (training/evaluation/benchmark_score.py; the definition and the
# reasons: docs/benchmark.md). A change of any value here is a new score: bump `version`, and never
# compare scores of two versions. Every key is checked: weights >= 0 that sum to 1, thresholds in range.
version: 2                # 2: the suite IQM over runs x scenarios of mean scores (docs/benchmark.md)

weights:                  # of the weighted mean of the terms, each in [0, 1]; they sum to 1
  progress: 0.35          # mean speed over the speed limit (capped at 1)
  task: 0.25              # the task done (a route: its exit on the first pass); left out without a task
  ttc: 0.20               # the share of decisions with a TTC to the leader of at least the bound
  comfort: 0.10           # the share of ticks within the comfort bounds of acceleration and jerk
  courtesy: 0.10          # the follower's hardest braking, from none at `courtesy.full` to all at `courtesy.none`

courtesy:
  full: 3.0               # m/s^2, MOBIL's safe deceleration (traffic.yaml mobil.safe_decel): at most this earns 1
  none: 8.0               # m/s^2, the traffic's braking cap (traffic.yaml idm.max_decel): this or more earns 0
