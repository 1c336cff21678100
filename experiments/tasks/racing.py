"""The F1TENTH oval time trial (the paper's racing task) with a torch-native car and track
(``"car"``).

The planner uses the dynamic single-track car (:class:`torch_lpmppi.models.SingleTrackCar`)
with dt = 50 ms (five 10 ms Euler sub-steps); the simulated "real" car runs the same model at
~5 ms Euler sub-steps with perturbed tires (model mismatch, :data:`REAL_TIRE_MISMATCH`) and
receives a new control at 30 Hz. The running cost is the paper's

    c = -v_f + 100 log(1 + exp(-100 (T_w/2 - |n|))) + 100 max(|beta| - 0.3, 0) + 2 (psi - theta)^2

with ``v_f`` the speed along the centerline (``ds/dt`` of the Frenet frame), ``n`` the lateral
offset, ``beta`` the body sideslip angle and ``psi - theta`` the heading error to the centerline
(wrapped to [-pi, pi)). The reward of a control step is the distance covered along the
centerline [m], so an episode's return is the distance of the time trial; ``info["off_track"]``
flags the steps that end with the centre of gravity outside the track, ``info["x"]``,
``info["y"]`` and ``info["speed"]`` record the driven line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
import torch
import torch.nn.functional as F

from experiments.config import Config, Positive, Range
from experiments.tasks.base import Task
from torch_lpmppi.models import CarParams, OvalTrack, SingleTrackCar
from torch_lpmppi.models.track import wrap_angle

__all__ = ["RacingConfig", "RacingTask", "REAL_TIRE_MISMATCH"]

#: Model mismatch of the simulated car: friction x0.9, Magic-Formula stiffness x1.15, shape x0.95.
REAL_TIRE_MISMATCH = dict(mu_scale=0.9, b_scale=1.15, c_scale=0.95)

_POSITIVE = Positive


@dataclass
class RacingConfig(Config):
    """Settings of the racing task (defaults: the paper's)."""

    plan_dt: Annotated[float, _POSITIVE] = 0.05
    """Planner step [s]."""
    plan_substeps: Annotated[int, Range(1)] = 5
    """Euler sub-steps per planner step."""
    control_hz: Annotated[float, _POSITIVE] = 30.0
    """Rate at which the simulated car receives a new control [Hz]."""
    sim_substep: Annotated[float, _POSITIVE] = 0.005
    """Largest Euler sub-step of the simulated car [s]."""
    track_length: Annotated[float, _POSITIVE] = 14.2
    """Length of the oval's centerline [m]."""
    track_radius: Annotated[float, _POSITIVE] = 1.5
    """Centerline radius of the two semicircles [m]."""
    track_width: Annotated[float, _POSITIVE] = 1.0
    """Track width [m]."""
    start_jitter_m: Annotated[float, Range(0.0)] = 0.05
    """Runs start at s = 0 with a uniform lateral offset in [-start_jitter_m, start_jitter_m], at
    rest."""
    tire_mismatch: dict = field(default_factory=lambda: dict(REAL_TIRE_MISMATCH))
    """Scales of the simulated car's tires relative to the planner's (``CarParams.with_tires``)."""

    def validate(self):
        if not self.start_jitter_m < self.track_width / 2:
            raise ValueError(
                f"start_jitter_m must lie in [0, track_width/2), got {self.start_jitter_m!r}"
            )


class RacingTask(Task):
    """Planner model, simulated car, track and the paper's running cost.

    Parameters
    ----------
    config : RacingConfig, optional
    dtype : torch.dtype
        Dtype of states and of the planner's model.
    compile : bool
        Plan with ``torch.compile(dynamic=True)``-d dynamics and cost (compiled once per task,
        ~30 s, then ~2-4x faster on CPU).
    """

    name = "car"
    nu = 2

    def __init__(
        self,
        config: RacingConfig | None = None,
        dtype: torch.dtype = torch.float32,
        compile: bool = False,
    ):
        self.config = cfg = RacingConfig() if config is None else config
        self.dtype = dtype
        self.compile = bool(compile)
        self.track = OvalTrack(cfg.track_length, cfg.track_radius, cfg.track_width)
        self.planner_car = SingleTrackCar(CarParams(), dt=cfg.plan_dt, substeps=cfg.plan_substeps)
        self.control_dt = 1.0 / cfg.control_hz
        self.sim_substeps = max(1, math.ceil(self.control_dt / cfg.sim_substep - 1e-9))
        self.real_car = SingleTrackCar(
            CarParams().with_tires(**cfg.tire_mismatch),
            dt=self.control_dt,
            substeps=self.sim_substeps,
        )
        self.dt = float(self.planner_car.dt)
        self.u_min = [float(v) for v in self.planner_car.u_min]
        self.u_max = [float(v) for v in self.planner_car.u_max]
        self._compiled = None
        self._s_prev = None

    def planner_functions(self):
        """``(dynamics, running_cost)`` of the planner (compiled when the task was built with
        ``compile``)."""
        if not self.compile:
            return self.planner_car.dynamics, self.cost
        if self._compiled is None:
            self._compiled = (
                torch.compile(self.planner_car.dynamics, dynamic=True),
                torch.compile(self.cost, dynamic=True),
            )
        return self._compiled

    def controller_kwargs(self):
        dynamics, cost = self.planner_functions()
        return {"dynamics": dynamics, "running_cost": cost}

    def steps_for(self, duration_s: float) -> int:
        """Control steps of a trial of ``duration_s`` seconds."""
        return int(round(duration_s * self.config.control_hz))

    def frenet(self, x: torch.Tensor):
        """``x: (M, 7)`` -> ``s, n, heading error, v_f`` each ``(M,)``."""
        s, n, theta = self.track.to_frenet(x[:, 0], x[:, 1])
        kappa = self.track.curvature(s)
        dpsi = wrap_angle(x[:, 2] - theta)
        v_f = (x[:, 3] * torch.cos(dpsi) - x[:, 4] * torch.sin(dpsi)) / (1.0 - n * kappa)
        return s, n, dpsi, v_f

    def cost(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """The paper's running cost ``(M,)`` of the state ``x: (M, 7)`` (``u: (M, 2)`` unused)."""
        _, n, dpsi, v_f = self.frenet(x)
        half_w = self.track.width / 2
        off_track = 100.0 * F.softplus(-100.0 * (half_w - n.abs()))
        slip = 100.0 * torch.relu(self.planner_car.sideslip(x).abs() - 0.3)
        return -v_f + off_track + slip + 2.0 * dpsi**2

    def initial_state(self, runs: int, seed: int) -> torch.Tensor:
        """Start states ``(runs, 7)``: at rest on the start line, heading along the track."""
        g = torch.Generator().manual_seed(int(seed) + 7919)
        n0 = (
            torch.rand(runs, generator=g, dtype=torch.float64) * 2 - 1
        ) * self.config.start_jitter_m
        s0 = torch.zeros(runs, dtype=torch.float64)
        x, y = self.track.to_cartesian(s0, n0)
        _, _, theta, _ = self.track.centerline(s0)
        state = torch.zeros(runs, 7, dtype=torch.float64)
        state[:, 0], state[:, 1], state[:, 2] = x, y, theta
        return state.to(self.dtype)

    def reset(self, batch: int, seed: int) -> torch.Tensor:
        x = self.initial_state(self.check_batch(batch), seed)
        self._s_prev = self.track.to_frenet(x[:, 0], x[:, 1])[0]
        return x

    def step(self, state, u):
        if self._s_prev is None:
            raise RuntimeError("call reset() before step()")
        x = self.real_car.dynamics(state, u)
        s, n, _ = self.track.to_frenet(x[:, 0], x[:, 1])
        progress = self.track.progress(self._s_prev, s).double().numpy()
        self._s_prev = s
        off = (n.abs() > self.track.width / 2).numpy()
        xd = x.detach().double()
        info = {
            "off_track": off,
            "x": xd[:, 0].numpy(),
            "y": xd[:, 1].numpy(),
            "speed": torch.hypot(xd[:, 3], xd[:, 4]).numpy(),
        }
        return x, progress, np.zeros(len(progress), dtype=bool), info
