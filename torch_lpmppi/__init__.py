"""torch-lpmppi: batched MPPI with low-pass (Butterworth) filtered perturbations, in PyTorch.

>>> import torch, torch_lpmppi as lp
>>> pend = lp.models.Pendulum()
>>> ctrl = lp.LPMPPI(pend.dynamics, pend.cost, nu=1, horizon=30, num_samples=256,
...                  sigma=1.0, cutoff_hz=3.0, order=2, dt=pend.dt, u_min=-2, u_max=2, seed=0)
>>> ctrl(torch.tensor([[3.14, 0.0]])).shape
torch.Size([1, 1])
"""

from . import metrics, models
from .controller import MPPI, SMPPI, ColoredMPPI, LPMPPI, PlanResult, SCPMPPI
from .dial import ColoredDialMPC, DialMPC, LPDialMPC, NodeSpline
from .rollout import StepRollout
from .samplers import BoundSampler, Colored, Kernel, LowPass, Sampler, Spline, White
from . import gym  # noqa: E402  (after the controllers it builds on)

__all__ = [
    "MPPI",
    "SMPPI",
    "LPMPPI",
    "ColoredMPPI",
    "SCPMPPI",
    "PlanResult",
    "StepRollout",
    "Sampler",
    "BoundSampler",
    "White",
    "LowPass",
    "Colored",
    "Spline",
    "Kernel",
    "metrics",
    "models",
    "DialMPC",
    "LPDialMPC",
    "ColoredDialMPC",
    "NodeSpline",
    "gym",
]
__version__ = "0.1.0"
