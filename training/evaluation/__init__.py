"""The evaluation harness: episodes (rollout), the judge of executed traces, statistics, reports."""
