# The scenario suite of `highway-loop evaluate --suite [NAME]` / `--scenario NAME`, and the
# Gymnasium ids HighwayLoop-<name>-v<version> that `import envs` registers (envs/scenarios.py).
#
# Each scenario is a full description of one task as overrides of configs/env.yaml (`config`:
# map, traffic — a preset of configs/traffic.yaml or a dict of its keys, driver spreads included —
# vehicles_count, latency_ticks, decision_period, laps, time_limit, ...), checked like the env
# config: an unknown key or a bad value stops with the scenario and the key named. A scenario's
# `version` is bumped whenever its meaning changes (its numbers are then not comparable with the
# old ones; the id changes with it); the file's `version` is the suite's, bumped with any of them.
# A relative `map` is relative to this folder. SI units except where a key says mph.
version: 0

suites:                   # named selections; `--suite` alone (or `--suite all`) runs every scenario
  presets: [light, medium, heavy]
  decisions: [slow, long-vehicles, cut-ins, latency, bends]

scoring:                  # the normalised scores of `evaluate --suite` (training/evaluation/scores.py)
  min_gap_mph: 1.0        # mph: a scenario enters the suite's IQM only when the reference's gain over idm is
                          # resolved (its 95 % interval above 0) and at least this: a smaller gap makes the ratio noise

scenarios:
  light:
    version: 0
    description: today's light preset, 4 vehicles per km per lane, desired speeds 40-60 mph
    config:
      traffic: light
  medium:
    version: 0
    description: today's medium preset, 8 vehicles per km per lane (HighwayLoop-v0's default)
    config:
      traffic: medium
  heavy:
    version: 0
    description: today's heavy preset, 14 vehicles per km per lane
    config:
      traffic: heavy
  slow:
    version: 0
    description: slow traffic, desired speeds 30-50 mph, medium density, traffic that changes lanes only for a clear gain
    config:
      traffic: &slow
        preset: medium
        drivers:
          desired_speed_mph: [30.0, 50.0]
        mobil:
          threshold: 0.4              # m/s^2 (preset 0.2): slow cars hold their lanes longer (tuned: see the end)
  long-vehicles:
    version: 0
    description: a wide speed spread with long vehicles (up to 14 m) that seldom change lanes
    config:
      traffic:
        density: 6.0
        drivers:
          desired_speed_mph: [30.0, 60.0]
          length: [4.3, 14.0]
        mobil:
          threshold: 0.6              # m/s^2: slow cars stay in their lane, fast ones overtake seldom
  cut-ins:
    version: 0
    description: an aggressive mix, most drivers assertive, many cut-ins
    config:
      traffic:
        preset: medium
        drivers:
          desired_speed_mph: [30.0, 55.0]
          politeness: [0.0, 0.2]
          assertive_share: 0.6
          assertive:
            politeness: [0.0, 0.02]
            time_headway: [0.6, 0.9]
        mobil:
          threshold: 0.05
          cooldown: 3.0
  latency:
    version: 0
    description: the slow scenario with a slow planner, 25 ticks (0.5 s) of latency
    config:
      latency_ticks: 25               # ticks (preset 10) of the old path driven while the planner thinks
      traffic: *slow
  bends:
    version: 0
    description: the slow scenario on a Udacity-format map, a 6.98 km loop with three right-hand bends down to 160 m radius
    config:
      map: maps/bends.txt             # 182 rows 'x y s dx dy', written by envs.scenarios.write_bends_map
      traffic: *slow

# How the decision scenarios were tuned (IDM vs the best of FSM and MOBIL, paired mean lap speed,
# 6 laps on seeds 30000-30005; the reported figures use other seeds): slow with the preset's
# threshold 0.2 spread +1.7 mph (too little), at density 6 +3.4, with desired speeds 30-45 mph
# +3.7, 25-50 mph +4.4, with mobil.threshold 0.4 +4.7 (kept: the issue's 30-50 mph at medium
# density). long-vehicles +8.3, cut-ins +4.1 as written here.
