"""Training of the learned viewpoint policies: A2C, imitation, evaluation, checkpoints."""
