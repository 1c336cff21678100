"""Scratch tensors reused from call to call.

A planning round writes several ``(H, B, N, nu)`` tensors (normals, perturbations, candidates).
Allocated afresh each round, each is new memory for the operating system to map (page faults
on every round); reused, an elementwise pass over it runs in place at a fraction of the time
(docs/design.md, "Scratch memory").
"""

from __future__ import annotations

import torch

__all__ = ["Workspace"]


class Workspace:
    """Named scratch tensors, reallocated only when the requested shape, dtype or device changes.

    Not part of any ``state_dict``: the contents are meaningless between calls. A tensor handed
    out by :meth:`get` is overwritten by the next call that asks for the same name.
    """

    def __init__(self) -> None:
        self._tensors: dict[str, torch.Tensor] = {}

    def get(
        self, name: str, shape: tuple[int, ...], dtype: torch.dtype, device: torch.device
    ) -> torch.Tensor:
        """An uninitialised tensor of this shape, dtype and device, the same memory as last time if
        possible."""
        t = self._tensors.get(name)
        if t is None or t.shape != shape or t.dtype != dtype or t.device != device:
            t = self._tensors[name] = torch.empty(shape, dtype=dtype, device=device)
        return t
