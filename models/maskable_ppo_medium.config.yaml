# resolved by highway-loop train; re-run with: highway-loop train --config THIS_FILE
algo: maskable_ppo
policy: MlpPolicy
training:
  timesteps: 300000
  n_envs: 2
  seed: 0
  eval_freq: 10000
  eval_episodes: 3
  eval_seed: 10000
  deterministic_eval: true
  checkpoint_freq: 50000
hyperparameters:
  learning_rate: 0.0003
  n_steps: 1024
  batch_size: 128
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
    - 128
    - 128
    activation_fn: tanh
env:
  map: default
  road:
    lanes: 3
    lane_width: 4.0
    speed_limit_mph: 50.0
    reference_step: 1.0
  dt: 0.02
  laps: 5
  time_limit: 240.0
  decision_period: 1.0
  latency_ticks: 10
  safety_filter: true
  record_trace: false
  traffic: medium
  vehicles_count: null
  ego:
    length: 4.8
    width: 1.9
    initial_lane: 1
    initial_s: 124.8
    initial_speed: 0.0
    clear_zone_behind: 120.0
    clear_zone_ahead: 30.0
  limits:
    road_d_min: 0.8
    road_d_max: 11.2
    straddle_time: 3.0
    max_accel: 10.0
    max_jerk: 50.0
    smoothed_accel: 10.0
    smoothed_jerk: 10.0
    follower_hard_brake: 4.0
  executor:
    replan_period: 0.5
    watch_range: 60.0
    horizon: 4.0
    keep_times:
    - 1.0
    - 2.0
    change_times:
    - 2.5
    - 3.0
    - 3.5
    longitudinal_times:
    - 1.5
    - 2.5
    - 3.5
    - 5.0
    speed_offsets:
    - 0.0
    - -0.5
    - -1.5
    - -3.0
    - -6.0
    speed_margin: 0.25
    accel_speed_margin: 0.0
    follow_headway: 1.2
    follow_min_gap: 5.0
    smoothed_margin: 0.5
    straddle_margin: 0.5
    lane_done: 0.15
    weights:
      jerk: 0.05
      time: 0.5
      speed: 1.0
      proximity: 0.2
    emergency_times:
    - 3.0
    - 3.5
    - 4.0
    - 5.0
    - 6.0
  safety:
    margin_s: 1.0
    margin_d: 0.3
    tiv_min: 0.5
    min_gap: 2.0
    sample_period: 0.1
    range: 120.0
  observation:
    type: scene
    sensor_range: 150.0
    flow_cars: 3
    kinematics_vehicles: 10
    max_ttc: 10.0
    max_tiv: 5.0
  reward:
    progress: 1.0
    collision: -10.0
    off_road: -10.0
    override: -0.05
    lane_change: -0.02
