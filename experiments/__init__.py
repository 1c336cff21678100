"""Experiment studies built on torch_lpmppi (racing, arm reaching, ...)."""
