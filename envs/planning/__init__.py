"""The planner layer: behaviours, jerk-minimising trajectories (JMT), the candidate set and its
cost, the safety filter, the pure planner (a planning state in, a plan out) and the executor that
drives a World with it one decision period at a time.

Where to look: ``behaviour`` (the action space, goals, the manoeuvre), ``jmt`` (polynomials and
the Cartesian limit check), ``candidates`` (perturbed goals and the Werling cost), ``safety``
(every safety rule, the traffic snapshot and its prediction), ``planner`` (``Planner``,
``PlanningState``, ``Plan``, ``Decision``: the fallback chain), ``pipeline`` (one goal's plan
compiled), ``executor`` (``Executor``, ``run_period``, ``PeriodResult``) and ``period`` (the
executor's compiled parts: a first try with its commit, a period's ticks and replans).
"""
