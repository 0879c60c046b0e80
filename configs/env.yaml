# Defaults of HighwayLoop-v0. gymnasium.make("HighwayLoop-v0", config={...}) merges a nested
# dict over these; unknown keys and bad values raise ValueError naming the key and what it allows
# (every key's allowed values: ENV_SCHEMA in envs/config.py). Numbers must be finite.
# SI units everywhere except where a key says mph.

map: default              # "default" (the project's generated loop) or a Udacity-format waypoint file (str or Path)
road:
  lanes: 3                # >= 2
  lane_width: 4.0         # m; lane k has its centre at d = (k + 0.5) * lane_width
  speed_limit_mph: 50.0   # mph, in (0, 100]
  reference_step: 1.0     # m between arc-length samples of the quintic reference line, in [0.1, 10]

dt: 0.02                  # s, simulator tick
laps: 1                   # the episode ends (terminated) when the ego has driven this many loops
time_limit: 600.0         # s of simulated time before truncation; left unset, laps x 600 s
decision_period: 1.0      # s between agent decisions (50 ticks); a multiple of dt
latency_ticks: 10         # ticks of the previous path the world executes while the planner thinks (< a period)
safety_filter: true
record_trace: false

task: null                # a route (exits), lane closures and ramps (envs/task.py); null = none. Keys:
                          #   exits: [{s: m, side: right|left, zone: 150 m}], max_misses: 2,
                          #   start: {distance: [low, high] m before exits[0], lanes: [..] or null},
                          #   closures: [{lane, s: [start, end] m, taper: 40 m, announce: 600 m}],
                          #   on_ramps: [{s: m, length: 250 m, taper: 40 m, rate: 600 veh/h, speed_mph: 30,
                          #               queue: 4 cars}], off_ramps: [{s: m, length: 200 m, share: 0.25,
                          #               approach: 800 m}] (right edge; see envs/task.py),
                          #   block_length: 12 m, block_clearance: 0.4 m (each side of a block)

traffic: medium           # a preset of configs/traffic.yaml (light, medium, heavy) or a dict
vehicles_count: null      # cars; overrides the preset's density when set

ego:
  length: 4.8             # m
  width: 1.9              # m
  initial_lane: 1         # lane index, 0 = the inner lane
  initial_s: 124.8        # m along the loop (wrapped), where the Udacity simulator starts the car
  initial_speed: 0.0      # m/s, at most the speed limit less executor.speed_margin
  clear_zone_behind: 120.0  # m kept free of traffic behind the ego at reset
  clear_zone_ahead: 30.0  # m

limits:
  road_d_min: 0.8         # m, the car's centre stays inside (d_min, d_max)
  road_d_max: 11.2        # m; left unset, moves with the road's width (lanes x lane_width - 0.8)
  straddle_time: 3.0      # s, longest allowed time across a lane line
  max_accel: 10.0         # m/s^2, total Cartesian acceleration, per tick (>= what a start from rest needs)
  max_jerk: 50.0          # m/s^3, per tick
  smoothed_accel: 10.0    # m/s^2, the simulator's 0.2 s smoothed acceleration
  smoothed_jerk: 10.0     # m/s^3, from 1 s averages of that
  follower_hard_brake: 4.0  # m/s^2: a follower braking harder because of the ego is counted (not a limit)

executor:                 # the JMT trajectory executor shared by every agent
  replan_period: 0.5      # s between replans inside a decision period (to keep following the leader); a multiple of dt, <= decision_period
  watch_range: 60.0       # m: a car this near that cuts into the ego's lane, or brakes hard ahead, triggers a replan at once
  brake_trigger: 2.0      # m/s^2: a car ahead in the watched lane braking harder than this triggers a replan
  conflict_range: 150.0   # m along the road within which the ego's leader and follower count for min_ttc / min_tiv
  horizon: 4.0            # s of trajectory checked (and committed) per plan
  keep_times: [1.0, 2.0]                 # s, lateral manoeuvre times back to the lane centre (ACC)
  change_times: [2.5, 3.0, 3.5]          # s, lateral manoeuvre times of a lane change
  longitudinal_times: [1.5, 2.5, 3.5, 5.0]  # s, manoeuvre times of s(t); the shortest <= time_limit
  speed_offsets: [0.0, -0.5, -1.5, -3.0, -6.0]  # m/s around the target speed (velocity keeping)
  speed_margin: 0.25      # m/s kept under the Cartesian speed limit
  speed_cap_samples: 24   # points along the road ahead at which the curvature caps the speed along the road
  speed_cap_min_speed: 5.0  # m/s: the capped stretch is max(speed, this) * horizon + speed_cap_extra long
  speed_cap_extra: 10.0   # m
  accel_speed_margin: 0.0 # m/s an accelerating lane change may add to the target lane's leader speed
  accel_leader_gap: 60.0  # m: an accelerating lane change aims at the target lane leader's speed when that
  accel_leader_headway: 2.0  # s   leader is nearer than accel_leader_gap + accel_leader_headway * ego speed
  follow_headway: 1.2     # s, the time gap ACC aims for behind its leader
  follow_min_gap: 5.0     # m, standstill gap behind the leader
  smoothed_margin: 0.5    # m/s² (m/s³) kept under the simulator's smoothed limits
  straddle_margin: 0.5    # s kept under the 3 s lane-line limit
  lane_done: 0.15         # m from the target lane centre at which a lane change is complete ...
  lane_done_rate: 0.2     # m/s ... with the lateral speed under this
  vet_batch: 8            # candidates vetted (and then checked) at a time, cheapest first
  weights:                # Werling-style cost
    jerk: 0.05            # per (m/s^3)^2 s, of the jerk integral
    time: 0.5             # per s of manoeuvre time
    speed: 1.0            # per (m/s)^2 of end-speed deviation
    proximity: 0.2        # per m^2 of shortfall under the wanted gap, summed over the vetting samples
  emergency_times: [3.0, 3.5, 4.0, 5.0, 6.0]  # s over which an emergency stop brings the car to rest
  last_resort_times: [30.0, 20.0, 12.0, 8.0, 6.0, 4.0, 3.0]  # s: after the committed points the last resort stops
                          # over the longest of these (the gentlest) that passes the limit checks

safety:
  margin_s: 1.0           # m added to the boxes along the road
  margin_d: 0.3           # m added across the road
  tiv_min: 0.5            # s, least time gap to a leader and from a new follower (the design's 0.5 s)
  ttc_min: 1.0            # s, least time to collision from a new follower when a lane change begins
  min_gap: 2.0            # m, at standstill
  sample_period: 0.1      # s between the times at which candidates are vetted
  range: 120.0            # m along the road within which cars are considered
  own_lane_margin: 0.3    # m of lateral slack within which a car behind the ego shares its lane (its gap is its business)

observation:
  type: scene             # "scene": the compact vector of what the FSM sees; "kinematics": nearest cars, highway-env style
  sensor_range: 150.0     # m along the road, like the simulator's sensor fusion
  flow_cars: 3            # cars ahead per lane summarised (leader + the next ones); at most as many as fit in sensor_range
  kinematics_vehicles: 10 # rows of the kinematics observation (ego first); at most 1 + the cars that fit within ±sensor_range
  max_ttc: 10.0           # s, TTC/TIV above this (or no conflict) read as this
  max_tiv: 5.0            # s
  max_lateral_speed: 2.0  # m/s, a car's lateral speed that reads as +-1 in the kinematics observation
  task_features: true     # the scene vector ends with the task's 10 entries (the next exit, closures per lane;
                          # "none" where a scenario has no task); false: the 45 entries of a model trained before them
  neighbour_offsets: false  # true: 6 entries follow (scene and task first): the lateral offset of each lane's
                          # leader and follower from its lane's centre, a lane change under way (docs/environment.md)
  exit_range: 3000.0      # m: an exit this far or farther reads as +1
  closure_range: 1000.0   # m: a closure's start or end this far or farther reads as +1

reward:                   # per decision step; finite numbers whose episode return fits a float32 (ENV_SCHEMA)
  progress: 1.0           # per decision period at the speed limit
  collision: -10.0        # once, on the step of a collision
  off_road: -10.0         # once, on the step the ego leaves the road
  override: -0.05         # the safety filter had to change the behaviour
  lane_change: -0.02      # per lane change begun
  exit_taken: 10.0        # once, on the step the route's exit is taken (the episode ends a success)
  missed_exit: -5.0       # per exit of the route passed outside its lane
  closure: -10.0          # once, on the step the ego enters a closed lane (the episode ends)
