"""Compatibility layers: the public APIs of other MPPI libraries on top of the torch_lpmppi core.

* :mod:`torch_lpmppi.compat.pytorch_mppi`: UM-ARM-Lab's ``pytorch_mppi`` 0.9 (``MPPI``, ``SMPPI``,
  ``KMPPI``, ``MPPI_Batched``); change ``from pytorch_mppi import MPPI`` to
  ``from torch_lpmppi.compat.pytorch_mppi import MPPI``.
"""
