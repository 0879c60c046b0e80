# Traffic: density presets, the spread of driver parameters, and the IDM / MOBIL constants.
# A preset sets how many cars share the loop (vehicles per km per lane over the whole loop);
# `vehicles_count` in the env config overrides the count. The driver block is drawn per car.
# A `traffic` dict in the env config is merged over this file; it may name a `preset` to start
# from or set `density` directly. SI units except where a key says mph. Every key's allowed values:
# TRAFFIC_SCHEMA in envs/sim/traffic_config.py (numbers finite; a [low, high] range has low <= high).

preset: medium            # the preset a traffic dict starts from unless it sets `density` (a name below, or null)
density: null             # vehicles per km per lane; when set it replaces the preset's density

presets:
  light:
    density: 4.0          # vehicles per km per lane
  medium:
    density: 8.0          # vehicles per km per lane
  heavy:
    density: 14.0         # vehicles per km per lane

drivers:
  desired_speed_mph: [40.0, 60.0]   # mph, uniform spread around the 50 mph limit, as in the simulator
  time_headway: [1.0, 1.8]          # s, IDM T
  min_gap: [2.0, 3.0]               # m, IDM s0
  max_accel: [1.0, 2.0]             # m/s^2, IDM a
  comfort_decel: [1.5, 2.5]         # m/s^2, IDM b
  politeness: [0.2, 0.6]            # MOBIL p, in [0, 1]
  length: [4.3, 5.0]                # m
  width: [1.8, 2.0]                 # m
  assertive_share: 0.15             # share of drivers (in [0, 1]) with low politeness and short headway
  assertive:
    politeness: [0.0, 0.05]         # MOBIL p, in [0, 1]
    time_headway: [0.7, 1.0]        # s
  trucks_share: 0.0                 # share of all cars (in [0, 1]) that are trucks: long, slow, kept to the right
  trucks:                           # drawn only when trucks_share > 0 (the other cars' draws stay as they were)
    desired_speed_mph: [28.0, 38.0] # mph
    length: [12.0, 18.0]            # m
    max_accel: [0.4, 0.8]           # m/s^2, IDM a
    time_headway: [1.5, 2.2]        # s, IDM T
    lanes: 2                        # a truck starts in, and never leaves, the rightmost `lanes` lanes (<= the road's)
    keep_right_bias: 0.3            # m/s^2 added to a truck's incentive to move right, taken off one to move left

idm:
  delta: 4.0                        # acceleration exponent (dimensionless, > 0)
  max_decel: 8.0                    # m/s^2, physical braking cap (>= the top of drivers.comfort_decel)

mobil:
  threshold: 0.2                    # m/s^2, incentive threshold
  safe_decel: 3.0                   # m/s^2, the most a new follower may be made to brake
  ego_safe_decel: 2.5               # m/s^2, the most a cut-in may ask of the ego (a careful driver meets it)
  decision_interval: 1.0            # s between a car's lane-change considerations
  cooldown: 6.0                     # s after a lane change before the next one
  duration: [2.5, 3.5]              # s, lateral motion of a lane change (quintic in d)
  max_yaw_deg: 10.0                 # deg, in (0, 45]: a change's lateral rate stays under speed x tan(this)
  min_speed: 3.0                    # m/s, slower cars do not start a change (no sideways creep in a jam)
  max_straddle_time: 3.0            # s, longest a footprint may cross a lane line (env limits.straddle_time)

# Lane closures (a task's work zones, envs/task.py): MOBIL's mandatory incentive, after Treiber's
# treatment of lane ends. A car whose own lane is closed within `lookahead` adds `bias` to the
# incentive of leaving it (and the head of a queue at the taper may start the change below
# mobil.min_speed: it merges like a zipper); nobody moves into a lane closed within `lookahead`. A
# car leaving a closed lane steers round the taper: it no longer brakes for the blocks it leaves.
closure:
  bias: 2.0                         # m/s^2
  lookahead: 250.0                  # m

# The driver the traffic assumes the ego to be when it judges a cut-in in front of it or its
# effect on the ego (MOBIL's politeness term): a standard, careful IDM driver.
ego_model:
  desired_speed_mph: 50.0           # mph
  time_headway: 1.0                 # s
  min_gap: 2.0                      # m
  max_accel: 1.5                    # m/s^2
  comfort_decel: 2.0                # m/s^2

# Where the cars start at reset (the ego's clear zone in its own lane comes from env.yaml).
placement:
  min_gap: 4.0                      # m, least bumper-to-bumper gap between cars at reset
  jitter: 0.5                       # in [0, 1]: each gap's share of the spare room is drawn in [1 - jitter, 1 + jitter]
  adjacent_clear: 20.0              # m ahead of and behind the ego's centre kept free in the other lanes
  start_decel: 1.0                  # m/s^2, the hardest any car need brake at reset (speeds are set to allow it)
