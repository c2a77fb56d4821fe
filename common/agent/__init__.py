"""The agent as the services use it: acting from weights messages (Policy), learning from rollouts into weights (Trainer)."""
