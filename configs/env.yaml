# Defaults of HighwayLoop-v0. gymnasium.make("HighwayLoop-v0", config={...}) merges a nested
# dict over these; unknown keys and badly typed values raise ValueError naming the key.
# SI units everywhere except where a key says mph.

map: default              # "default" (the project's generated loop) or a Udacity-format waypoint file
road:
  lanes: 3
  lane_width: 4.0         # m; lane k has its centre at d = (k + 0.5) * lane_width
  speed_limit_mph: 50.0
  reference_step: 1.0     # m between arc-length samples of the quintic reference line

dt: 0.02                  # s, simulator tick
laps: 1                   # episode ends (terminated) when the ego has driven this many loops
time_limit: 600.0         # s of simulated time before truncation
decision_period: 1.0      # s between agent decisions (50 ticks)
latency_ticks: 10         # ticks of the previous path the world executes while the planner thinks
safety_filter: true
record_trace: false

traffic: medium           # a preset of configs/traffic.yaml (light, medium, heavy) or a dict
vehicles_count: null      # overrides the preset's density when set

ego:
  length: 4.8             # m
  width: 1.9              # m
  initial_lane: 1
  initial_s: 124.8        # m, where the Udacity simulator starts the car
  initial_speed: 0.0      # m/s
  clear_zone_behind: 120.0  # m kept free of traffic behind the ego at reset
  clear_zone_ahead: 30.0

limits:
  road_d_min: 0.8         # m, the car's centre stays inside (d_min, d_max)
  road_d_max: 11.2
  straddle_time: 3.0      # s, longest allowed time across a lane line
  max_accel: 10.0         # m/s^2, total Cartesian acceleration, per tick
  max_jerk: 50.0          # m/s^3, per tick
  smoothed_accel: 10.0    # m/s^2, the simulator's 0.2 s smoothed acceleration
  smoothed_jerk: 10.0     # m/s^3, from 1 s averages of that
