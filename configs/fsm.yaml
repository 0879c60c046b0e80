# The TTC/TIV finite-state machine (agents/fsm.py), after seed/path-planning-design.md §4 and §6.
# agents.make("fsm", key=value, ...) or FsmAgent(config={...}) overrides these; unknown keys raise
# ValueError naming the key. SI units (m, s, m/s).

# --- the design's quantities -----------------------------------------------------------------
desired_speed: null        # m/s, V_des; null = the road's speed limit (info["speed_limit"])
relative_speed_limit: null # m/s, V_Limit of the condition V_b - V_a < V_Limit; null = the speed limit
ttc_min: 1.0               # s, TTC to a faster car behind in the target lane must exceed this (cases 1.3/2.3)
tiv_min: 0.5               # s, TIV of that car behind must exceed this
end_tiv_min: 0.5           # s, TIV to the new leader at the end of the manoeuvre (case 2.1)
manoeuvre_time: 3.0        # s, T: the lane change is predicted to its end over this time
predict_to_reuse_time: true  # §6 step 1: move every car to when the new trajectory can start

# --- additions to the design (documented in agents/fsm.py) ------------------------------------
gap_margin: 2.0            # m taken off every gap before TTC/TIV are computed (0 = the design's formulas;
                           # 2 m is the executor's standstill gap, so fewer changes are refused)
end_check_follower: true   # also keep TIV > tiv_min from the new follower at the end of the manoeuvre
check_during: true         # the end-of-manoeuvre TIV tests hold at every moment of the manoeuvre
plain_speed_tolerance: 1.0 # m/s: a "normal" (non-accelerating) change only when V_E >= V_des - this;
                           # a slower ego takes the accelerating change to V_des instead (design, slower 1.2)

# When a change is worth it at all. Each lane gets a *prospect*: the mean speed the ego could keep
# over `horizon` seconds behind the cars the scene reports ahead in it (vehicle A / B alone, or the
# lane's whole flow summary).
prospect:
  use_flow: true           # judge a lane by all its flow cars (true) or by its nearest leader only
  horizon: 15.0            # s
  headway: 1.2             # s, the time gap the ego would keep behind a car ...
  min_gap: 5.0             # m ... plus this standstill gap
constraint:
  lookahead_distance: 60.0 # m, vehicle A is a constraint only within this distance ...
  lookahead_time: 4.0      # s ... plus this time gap at the ego's speed
  margin: 1.0              # m/s, ... and when the own lane's prospect is this far below V_des
min_gain: 1.0              # m/s, the target lane's prospect must beat the own lane's by this
right_gain_over_left: 2.0  # m/s, a right change is preferred to a possible left one only when its
                           # prospect is this much better (left has priority, §1.1)
leader_relevance_distance: 60.0  # m (+ leader_relevance_time x V_E): a target-lane car ahead nearer
leader_relevance_time: 2.0       # than this is "vehicle B ahead" and sets the case and target speed
keep_left:                 # with no constraint ahead, drift one lane left when that lane is as good
  enabled: true            # (lane 0 is the inner lane of the default counter-clockwise loop: the
  tolerance: 0.0           # shortest lap); m/s the left lane's prospect may fall short of the own lane's

# --- the task layer (agents/fsm.py TASK_ROWS): a route's exit and lane closures -------------
route:                     # the changes towards the exit lane begin base_distance + lanes x (lane_distance
  base_distance: 200.0     # + lane_time x V_E) before the exit's zone (m, m, s): e.g. 2 lanes at 22 m/s,
  lane_distance: 250.0     # 1,140 m; the FSM then holds the exit lane
  lane_time: 10.0
closure:
  leave_distance: 200.0    # m (+ leave_time x V_E): the own lane closed within this ahead must be left
  leave_time: 8.0          # s
  avoid_distance: 600.0    # m: no change into a lane closed within this ahead (or alongside)
