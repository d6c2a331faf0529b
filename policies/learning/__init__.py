"""Deep RL for car-following: environment, reward, networks, DDPG/TD3, training, checkpoints."""
