"""Training the neural predictors: data batches, losses, the loop, checkpoints."""
