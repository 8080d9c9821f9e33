"""Training: viewpoint policies (A2C, imitation, evaluation, checkpoints) and the GPD classifier."""
