# The MOBIL baseline (agents/mobil.py): the executor's ACC plus lane changes by MOBIL's criterion,
# judged with IDM accelerations computed from the scene. agents.make("mobil", key=value, ...)
# overrides these; unknown keys raise ValueError naming the key. SI units.

idm:                       # the car-following model MOBIL evaluates (the ego and, by assumption, the others)
  desired_speed: null      # m/s, v0 of the ego; null = the road's speed limit
  time_headway: 1.2        # s, T (the executor's ACC headway)
  min_gap: 2.0             # m, s0
  max_accel: 1.5           # m/s^2, a
  comfort_decel: 2.0       # m/s^2, b
  delta: 4.0               # acceleration exponent
  max_decel: 8.0           # m/s^2, braking cap (the traffic's physical one, traffic.idm.max_decel): no
                           # car brakes harder, so MOBIL weighs a blocked lane as this, not as worse;
                           # must exceed safe_decel

politeness: 0.3            # p: weight of the followers' acceleration changes
threshold: 0.2             # m/s^2, a_th: least net gain worth a lane change
left_bias: 0.0             # m/s^2 added to the incentive of a change to the left (0: symmetric rules)
safe_decel: 3.0            # m/s^2, b_safe: the most the new follower (and the ego) may be made to brake
accelerating: true         # take the accelerating lane change (true) or the constant-speed one
predict_to_reuse_time: true  # judge the scene where it will be when the new trajectory starts

task:                      # the standard mandatory-lane-change bias of a task (a route's exit, closures)
  route_bias: 1.0          # m/s^2 added to a change towards the exit lane (taken off one away from it) ...
  route_distance: 700.0    # m ... once the exit's zone is within this per lane to cross
  closure_bias: 2.0        # m/s^2 added to leaving a lane closed within closure_distance ...
  closure_distance: 400.0  # m (and no change into a lane closed within it)
