"""The training loop, its config and presets, run folders, and the logger's ground truth."""
