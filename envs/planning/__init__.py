"""The planner: behaviours, jerk-minimising trajectories (JMT), the executor and its safety filter."""
