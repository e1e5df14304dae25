"""Synthetic data with ground truth: rendering, scenes, the paper's simulation."""
