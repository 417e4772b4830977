"""Pretraining and adaptation jobs: job files, training data, the training loop."""
