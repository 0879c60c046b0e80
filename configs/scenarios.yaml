# The scenario suite of `highway-loop evaluate --suite [NAME]` / `--scenario NAME`, and the
# Gymnasium ids HighwayLoop-<name>-v<version> that `import envs` registers (envs/scenarios.py).
#
# Each scenario is a full description of one task as overrides of configs/env.yaml (`config`:
# map, traffic — a preset of configs/traffic.yaml or a dict of its keys, driver spreads included —
# vehicles_count, latency_ticks, decision_period, laps, time_limit, ...), checked like the env
# config: an unknown key or a bad value stops with the scenario and the key named. A scenario's
# `version` is bumped whenever its meaning changes (its numbers are then not comparable with the
# old ones; the id changes with it); the file's `version` is the suite's, bumped with any of them
# and with any change of the simulator that changes every scenario's outcomes (the ids stay).
# A relative `map` is relative to this folder. SI units except where a key says mph.
#
# Each scenario's `splits` are its seeds, inclusive ranges that never overlap: training draws only
# from `train` (a scenario mixture's episode seeds, the demonstrations' and the training envs' own
# all lie there), the periodic evaluation and any tuning use `validation`, and the reports use
# `test` (`highway-loop evaluate --split test`). A scenario without `splits` takes the file's.
version: 3                # 3: bends v1 (a Udacity-format map's road is drawn to the simulator's lane frame)

splits: &splits
  train: [1000000, 2147483646]
  validation: [10000, 59999]
  test: [60000, 99999]

# Populations of drivers beside the scenarios' own (`train`, what training meets): traffic keys
# merged over every scenario's traffic by `highway-loop evaluate --population NAME`, so that a
# policy that learned one traffic's habits is found out. `test` widens the spreads of headway, gap,
# acceleration and politeness and doubles the assertive drivers (short headways, no politeness);
# the scenarios' desired speeds, which define them, stay.
populations:
  test:
    drivers:
      time_headway: [0.8, 2.2]      # s (traffic.yaml: 1.0-1.8)
      min_gap: [1.5, 3.5]           # m (2.0-3.0)
      max_accel: [0.8, 2.5]         # m/s^2 (1.0-2.0)
      comfort_decel: [1.2, 3.0]     # m/s^2 (1.5-2.5)
      politeness: [0.0, 0.8]        # (0.2-0.6)
      assertive_share: 0.3          # (0.15)

suites:                   # named selections; `--suite` alone (or `--suite all`) runs every scenario
  presets: [light, medium, heavy]
  decisions: [slow, long-vehicles, trucks, cut-ins, latency, bends]
  tasks: [exit-heavy, exit-deadline, work-zone, closure-exit, ramp-exit]

scoring:                  # the normalised scores of `evaluate --suite` (training/evaluation/scores.py)
  min_gap_mph: 1.0        # mph: a scenario enters the suite's IQM only when the reference's gain over idm is
                          # resolved (its 95 % interval above 0) and at least this: a smaller gap makes the ratio noise

scenarios:
  light:
    version: 0
    splits: *splits
    description: today's light preset, 4 vehicles per km per lane, desired speeds 40-60 mph
    config:
      traffic: light
  medium:
    version: 0
    splits: *splits
    description: today's medium preset, 8 vehicles per km per lane (HighwayLoop-v0's default)
    config:
      traffic: medium
  heavy:
    version: 0
    splits: *splits
    description: today's heavy preset, 14 vehicles per km per lane
    config:
      traffic: heavy
  slow:
    version: 0
    splits: *splits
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
    splits: *splits
    description: a wide speed spread with long vehicles (up to 14 m) that seldom change lanes
    config:
      traffic:
        density: 6.0
        drivers:
          desired_speed_mph: [30.0, 60.0]
          length: [4.3, 14.0]
        mobil:
          threshold: 0.6              # m/s^2: slow cars stay in their lane, fast ones overtake seldom
  trucks:
    version: 0
    splits: *splits
    description: medium density, 30 % of the cars trucks (12-18 m, 28-38 mph) that keep to the two right lanes
    config:
      traffic:
        preset: medium
        drivers:
          trucks_share: 0.3           # of all cars (traffic.yaml drivers.trucks: lengths, speeds, lanes)
          trucks:
            keep_right_bias: 0.1      # m/s^2 (traffic.yaml 0.3): more trucks stay in the middle lane (tuned: see the end)
  cut-ins:
    version: 0
    splits: *splits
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
    splits: *splits
    description: the slow scenario with a slow planner, 25 ticks (0.5 s) of latency
    config:
      latency_ticks: 25               # ticks (preset 10) of the old path driven while the planner thinks
      traffic: *slow
  bends:
    version: 1                        # 1: the road drawn so its lane centres read 2/6/10 in the simulator's own frame
    splits: *splits
    description: the slow scenario on a Udacity-format map, a 6.98 km loop with three right-hand bends down to 160 m radius
    config:
      map: maps/bends.txt             # 182 rows 'x y s dx dy', written by envs.maps.write_bends_map
      traffic: *slow

  # --- tasks (envs/task.py): where the decisions decide the outcome ----------------------------
  # The default loop's long straight runs from s = 3690 to 4480 m; every exit here is on it.
  exit-heavy:
    version: 0
    splits: *splits
    description: >-
      take the right exit at s = 4400 m, starting 0.6-1.5 km before it in one of the two left lanes, in heavy
      traffic; hard because the right lanes are the slow, dense ones and a gap to merge into must be found
      in time; a miss costs a lap
    config:
      traffic: heavy
      time_limit: 900.0
      task:
        exits: [{s: 4400.0, side: right, zone: 150.0}]
        start: {distance: [600.0, 1500.0], lanes: [0, 1]}
        max_misses: 2
  exit-deadline:
    version: 0
    splits: *splits
    description: >-
      take the right exit at s = 4400 m, starting 250-700 m before it in the left lane (two lane changes
      to make) at 12 vehicles per km per lane; hard because there is no time to wait for a gap
    config:
      traffic: {preset: heavy, density: 12.0}
      time_limit: 240.0
      task:
        exits: [{s: 4400.0, side: right, zone: 150.0}]
        start: {distance: [250.0, 700.0], lanes: [0]}
        max_misses: 1
  work-zone:
    version: 0
    splits: *splits
    description: >-
      a work zone closes the right lane (s = 2250-2700 m) and then the middle one (2550-3000 m), leaving only
      the left lane for 150 m, then the right exit at 4400 m; start 2.5-3.5 km before the exit in one of the
      two right lanes, medium traffic; hard because the traffic merges left at the zone and the exit asks
      for two changes back to the right after it
    config:
      traffic: medium
      time_limit: 400.0
      task:
        exits: [{s: 4400.0, side: right, zone: 150.0}]
        start: {distance: [2500.0, 3500.0], lanes: [1, 2]}
        max_misses: 1
        closures:
          - {lane: 2, s: [2250.0, 2700.0], taper: 60.0, announce: 800.0}
          - {lane: 1, s: [2550.0, 3000.0], taper: 60.0, announce: 800.0}
  closure-exit:
    version: 0
    splits: *splits
    description: >-
      the right lane is closed at s = 3700-4100 m, just before the right exit at 4400 m (its zone begins 150 m
      after the closure); start 1.2-2.5 km before the exit in one of the two right lanes, 12 vehicles per km
      per lane; hard because the ego must leave the exit lane, pass the zipper merge beside the closure and
      get back into the exit lane within 150 m
    config:
      traffic: {preset: heavy, density: 12.0}
      time_limit: 300.0
      task:
        exits: [{s: 4400.0, side: right, zone: 150.0}]
        start: {distance: [1200.0, 2500.0], lanes: [1, 2]}
        max_misses: 1
        closures:
          - {lane: 2, s: [3700.0, 4100.0], taper: 60.0, announce: 800.0}
  ramp-exit:
    version: 0
    splits: *splits
    description: >-
      two on-ramps merge slow traffic (30 mph, up to 900 vehicles per hour each) into the right lane at
      s = 3750 and 4100 m, fed by an off-ramp at 3300 m that a quarter of the traffic wants to take; the
      ego's exit is on the right at 4400 m, just past the second merge; start 1.0-2.5 km before it in one
      of the two left lanes, 12 vehicles per km per lane; hard because the right lane fills with merging
      and exiting cars where the ego must enter it
    config:
      traffic: {preset: heavy, density: 12.0}
      time_limit: 300.0
      task:
        exits: [{s: 4400.0, side: right, zone: 150.0}]
        start: {distance: [1000.0, 2500.0], lanes: [0, 1]}
        max_misses: 1
        on_ramps:
          - {s: 3750.0, length: 250.0, taper: 40.0, rate: 900.0, speed_mph: 30.0, queue: 6}
          - {s: 4100.0, length: 200.0, taper: 40.0, rate: 900.0, speed_mph: 30.0, queue: 6}
        off_ramps:
          - {s: 3300.0, length: 200.0, share: 0.25, approach: 800.0}

# How the task scenarios were tuned (success rates over seeds 50000-50029; the reported figures use
# other seeds): exit-heavy with a start 1-3 km before the exit, FSM 0.90 and lookahead 1.00 (too
# close), 0.6-1.5 km FSM 0.85 and lookahead 1.00 over 20 seeds (kept); exit-deadline at 10 vehicles
# per km per lane and 300-800 m, FSM 0.83 and lookahead 1.00, at 12 and 250-700 m FSM 0.67 and
# lookahead 0.83 (kept); work-zone FSM 0.97, closure-exit FSM 1.00, lookahead 1.00 on both;
# ramp-exit as written FSM 0.83, lookahead 0.93 (kept), with a start 0.6-1.5 km the same, 0.35-0.9
# km FSM 0.97 and lookahead 1.00, 1.5-3 km both 1.00, at 14 vehicles per km per lane and 1200 per
# hour per ramp FSM 0.93 and lookahead 1.00 (the FSM's misses: a car alongside in the exit lane that
# it does not drop back behind). idm takes no exit in any of them (it keeps its lane).

# How the decision scenarios were tuned (IDM vs the best of FSM and MOBIL, paired mean lap speed,
# 6 laps on seeds 30000-30005; the reported figures use other seeds): slow with the preset's
# threshold 0.2 spread +1.7 mph (too little), at density 6 +3.4, with desired speeds 30-45 mph
# +3.7, 25-50 mph +4.4, with mobil.threshold 0.4 +4.7 (kept: the issue's 30-50 mph at medium
# density). long-vehicles +8.3, cut-ins +4.1 as written here. trucks (4 laps on seeds 100-103):
# share 0.25 with traffic.yaml's keep-right bias 0.3 +1.7, share 0.3 with bias 0.1 +6.6 (kept),
# share 0.35 with no bias +12.0.
