"""Training runs: a learner from ``policies.learning`` driven in the harness's env."""
