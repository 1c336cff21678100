"""Experiments: closed-loop episodes, studies and reports built on torch_lpmppi."""
