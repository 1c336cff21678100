"""Integrations with other libraries; each submodule imports its library only when imported.

* :mod:`torch_lpmppi.integrations.torchrl` -- a torchrl planner and collector policy
  (``pip install torch-lpmppi[torchrl]``).
"""
