"""Learning over the environment, apart from the network: the model, rollouts, the A2C loss and held-out evaluation."""
