"""7-DoF arm reaching with pytorch-kinematics (``"arm"``): B arms, B goals, one batched planner
call.

The arm is the Franka Emika Panda, written as a kinematics-only URDF from Franka's published
DH parameters (``torch_lpmppi/models/assets/panda_arm.urdf``, sources in its header) and loaded
with ``pytorch_kinematics.build_serial_chain_from_urdf`` (the URDF path, since
pytorch-kinematics 0.10 cannot parse MJCF joints written by MuJoCo >= 3.12).

State ``{"q": (B, 7) joint angles, "goal": (B, 3) target position}`` (a pytree: each problem
carries its own goal through the rollout); control ``u: (B, 7)`` joint velocities [rad/s],
bounded by the Panda's velocity limits; ``q' = q + dt u`` with dt = 0.05 s. Running cost
``w_dist * |p_ee(q) - goal| + w_limit * sum(violation of the joint limits)^2 + w_u * |u|^2``;
the terminal cost is ``w_terminal * |p_ee - goal|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch

import torch_lpmppi as lp
from experiments.config import Config, Positive, Range
from experiments.tasks.base import Task

__all__ = [
    "PANDA_URDF",
    "PANDA_DH",
    "PANDA_Q_MIN",
    "PANDA_Q_MAX",
    "PANDA_QD_MAX",
    "PANDA_Q_READY",
    "dh_forward_kinematics",
    "load_panda_chain",
    "ArmReach",
    "ArmConfig",
]

PANDA_URDF = Path(lp.models.__file__).resolve().parent / "assets" / "panda_arm.urdf"

#: Modified (Craig) DH parameters ``(a, d, alpha)`` of joints 1-7 and the flange (Franka docs).
PANDA_DH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
]
PANDA_FLANGE_D = 0.107
PANDA_Q_MIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
PANDA_Q_MAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
PANDA_QD_MAX = [2.1750, 2.1750, 2.1750, 2.1750, 2.61, 2.61, 2.61]
#: A comfortable start configuration (Franka's "ready" pose).
PANDA_Q_READY = [0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4]


def dh_forward_kinematics(q: np.ndarray) -> np.ndarray:
    """Flange positions ``(M, 3)`` of joint angles ``q: (M, 7)`` by the modified-DH product (numpy).

    ``T = prod_i Rx(alpha_i) Tx(a_i) Rz(q_i) Tz(d_i)``, then ``Tz(0.107)`` for the flange: an
    independent reference for the URDF chain.
    """
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    out = np.empty((q.shape[0], 3))
    for m in range(q.shape[0]):
        T = np.eye(4)
        for (a, d, alpha), th in zip(PANDA_DH, q[m]):
            ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(th), math.sin(th)
            A = np.array(
                [
                    [ct, -st, 0.0, a],
                    [st * ca, ct * ca, -sa, -d * sa],
                    [st * sa, ct * sa, ca, d * ca],
                    [0.0, 0.0, 0.0, 1.0],
                ]
            )
            T = T @ A
        out[m] = (T @ np.array([0.0, 0.0, PANDA_FLANGE_D, 1.0]))[:3]
    return out


def load_panda_chain(dtype=torch.float32, device=None):
    """The Panda as a ``pytorch_kinematics.SerialChain`` from ``panda_link0`` to the flange
    ``panda_link8``."""
    import pytorch_kinematics as pk

    chain = pk.build_serial_chain_from_urdf(PANDA_URDF.read_text(), "panda_link8", "panda_link0")
    return chain.to(dtype=dtype, device=device)


@dataclass
class ArmConfig(Config):
    """Reaching task settings."""

    dt: Annotated[float, Positive] = 0.05
    """Control period and integration step [s]."""
    w_dist: Annotated[float, Range(0.0)] = 10.0
    """Weight of the end-effector distance [1/m] per step."""
    w_terminal: Annotated[float, Range(0.0)] = 50.0
    """Weight of the final end-effector distance [1/m]."""
    w_limit: Annotated[float, Range(0.0)] = 1000.0
    """Weight of the squared joint-limit violation [1/rad^2]."""
    w_u: Annotated[float, Range(0.0)] = 0.01
    """Weight of the squared joint velocity."""


class ArmReach(Task):
    """Dynamics and costs of the batched reaching task (module docstring).

    Parameters
    ----------
    config : ArmConfig, optional
    dtype : torch.dtype
    device : torch.device, optional
    """

    name = "arm"
    nu = 7

    def __init__(self, config: ArmConfig | None = None, dtype=torch.float32, device=None):
        self.config = ArmConfig() if config is None else config
        self.chain = load_panda_chain(dtype, device)
        kw = dict(dtype=dtype, device=device)
        self.q_min = torch.tensor(PANDA_Q_MIN, **kw)
        self.q_max = torch.tensor(PANDA_Q_MAX, **kw)
        self.qd_max = torch.tensor(PANDA_QD_MAX, **kw)
        self.dt = float(self.config.dt)
        self.u_min = (-self.qd_max).tolist()
        self.u_max = self.qd_max.tolist()

    def controller_kwargs(self):
        return {
            "dynamics": self.dynamics,
            "running_cost": self.running_cost,
            "terminal_cost": self.terminal_cost,
        }

    def reset(self, batch: int, seed: int) -> dict:
        """``batch`` arms at the ready pose with goals drawn from ``seed + 1``
        (:meth:`random_goals`)."""
        batch = self.check_batch(batch)
        goals = self.random_goals(batch, int(seed) + 1)
        q = (
            torch.tensor(PANDA_Q_READY, dtype=self.q_min.dtype, device=self.q_min.device)
            .expand(batch, 7)
            .clone()
        )
        return {"q": q, "goal": goals}

    def step(self, state, u):
        """Integrate ``q``; reward = minus the end-effector distance after the step [m];
        ``info``: ``distance`` [m] and ``limit_violation`` (largest joint-limit violation, rad)."""
        nxt = self.dynamics(state, u)
        q = nxt["q"]
        dist = self.distance(nxt).detach().double().cpu().numpy()
        viol = (
            (torch.relu(q - self.q_max) + torch.relu(self.q_min - q))
            .amax(dim=1)
            .detach()
            .double()
            .cpu()
            .numpy()
        )
        return (
            nxt,
            -dist,
            np.zeros(len(dist), dtype=bool),
            {"distance": dist, "limit_violation": viol},
        )

    def ee_position(self, q: torch.Tensor) -> torch.Tensor:
        """Flange position ``(M, 3)`` of ``q: (M, 7)``."""
        return self.chain.forward_kinematics(q).get_matrix()[:, :3, 3]

    def dynamics(self, x: dict, u: torch.Tensor) -> dict:
        """``{"q": (M, 7), "goal": (M, 3)}, u: (M, 7) -> same structure`` (``q + dt u``)."""
        return {"q": x["q"] + self.config.dt * u, "goal": x["goal"]}

    def distance(self, x: dict) -> torch.Tensor:
        """End-effector distance to the goal ``(M,)``."""
        return (self.ee_position(x["q"]) - x["goal"]).norm(dim=1)

    def running_cost(self, x: dict, u: torch.Tensor) -> torch.Tensor:
        """``(M,)``: distance, joint-limit violation and control effort."""
        c = self.config
        q = x["q"]
        violation = torch.relu(q - self.q_max) + torch.relu(self.q_min - q)
        return (
            c.w_dist * self.distance(x)
            + c.w_limit * (violation**2).sum(dim=1)
            + c.w_u * (u**2).sum(dim=1)
        )

    def terminal_cost(self, x: dict) -> torch.Tensor:
        """``(M,)``: weighted final distance."""
        return self.config.w_terminal * self.distance(x)

    def random_goals(self, num: int, seed: int) -> torch.Tensor:
        """Reachable goals ``(num, 3)``: flange positions of random configurations inside the limits
        (within 0.35 rad of the ready pose, so that goals lie in front of the robot)."""
        g = torch.Generator().manual_seed(int(seed))
        ready = torch.tensor(PANDA_Q_READY, dtype=torch.float64)
        q = ready + (torch.rand(num, 7, generator=g, dtype=torch.float64) * 2 - 1) * 0.7
        q = torch.minimum(torch.maximum(q, self.q_min.double()), self.q_max.double())
        return self.ee_position(q.to(self.q_min.dtype))
