# The privileged search reference (agents/lookahead.py): plans over behaviours on copies of the env.
# agents.make("lookahead", key=value, ...) or LookaheadAgent(config={...}) overrides these; unknown
# keys raise ValueError naming the key. SI units (m, s, m/s).

horizon: 30.0              # s: every plan is driven (on a copy of the env) and scored this far ahead
depth: 6                   # decisions: the plan may change at any of the next `depth` decision points
rollouts_per_decision: 4   # most new rollouts per decision at the deviation points past the next one,
                           # nearest first (the next decision's alternatives are always rolled out)
min_gain: 1.0              # m of score a plan must gain over the current one to replace it
terminal_time: 2.0         # s: a plan's score is its distance plus this times its speed at the horizon
                           # (of two plans level at the horizon, the one still moving is ahead)
confirm: plan              # what a plan change is checked against, the rollout driver driving it on to the end of
                           # the episode: `plan`, it ends the episode with at least the mean speed of the plan it
                           # replaces; `driver`, with at least that of the rollout driver's own episode (a floor,
                           # not a ratchet: the horizon alone judges above it); `off`, the horizon alone judges.
                           # With `plan` or `driver` no episode ends slower than the rollout driver's would
drop_merged: true          # drop a deviation after its first period when the filter overrode it into the plan's own
                           # period (it can then only trail the plan, by the override's penalty): fewer periods
                           # driven, the same decisions (benchmarks/teacher_cost.py)
confirm_screen: 0.0        # horizons (0: off): a candidate that passed the screen is first driven to this many
                           # horizons and refused there unless it still beats the plan by min_gain; only then is it
                           # driven to the end of the episode (most refused candidates fall behind by then)
refusal_memory: 0          # decisions (0: off): once a move deviating at decision k is refused, the same move
                           # deviating at k ... k + refusal_memory is not driven to the end again
                           # (both change decisions, never the guarantee: no change is made unconfirmed)
rollout_driver: fsm        # drives every plan after its last deviation: fsm, mobil or idm (its own
                           # configs/<name>.yaml); its plan is the first one, so the search starts from it
penalties:                 # m off a plan's score
  collision: 1000.0        # the episode would end: no plan with one is ever preferred to one without
  off_road: 1000.0
  no_legal_trajectory: 1000.0
  override: 5.0            # per decision at which the safety filter changed the behaviour
  lane_change: 2.0         # per lane change begun (a change that gains less is not worth making)
  missed_exit: 2000.0      # per exit of the route passed outside its lane (a lap more: worse than any detour)
  closure: 1000.0          # entering a closed lane ends the episode, like a collision
  follower_hard_brake: 1.0 # per tick at which the ego makes its follower brake harder than limits.follower_hard_brake
