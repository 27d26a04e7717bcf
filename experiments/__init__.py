"""Sweeps (one compile for a whole grid of traced hyperparameters) and the paper's experiments."""
