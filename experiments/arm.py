"""7-DoF arm reaching with pytorch-kinematics: B arms, B goals, one batched MPPI / LP-MPPI call.

The arm is the Franka Emika Panda, written as a kinematics-only URDF from Franka's published
DH parameters (``torch_lpmppi/models/assets/panda_arm.urdf``, sources in its header) and loaded
with ``pytorch_kinematics.build_serial_chain_from_urdf`` (the URDF path, since
pytorch-kinematics 0.10 cannot parse MJCF joints written by MuJoCo >= 3.12).

State ``{"q": (B, 7) joint angles, "goal": (B, 3) target position}`` (a pytree: each problem
carries its own goal through the rollout); control ``u: (B, 7)`` joint velocities [rad/s],
bounded by the Panda's velocity limits; ``q' = q + dt u`` with dt = 0.05 s. Running cost
``w_dist * |p_ee(q) - goal| + w_limit * sum(violation of the joint limits)^2 + w_u * |u|^2``;
the terminal cost is ``w_terminal * |p_ee - goal|``.

    python -m experiments.arm --arms 8 --steps 60 --num-samples 64
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

import torch_lpmppi as lp

__all__ = [
    "PANDA_URDF", "PANDA_DH", "PANDA_Q_MIN", "PANDA_Q_MAX", "PANDA_QD_MAX", "PANDA_Q_READY",
    "dh_forward_kinematics", "load_panda_chain", "ArmReach", "ArmConfig", "run_reaching", "main",
]

PANDA_URDF = Path(lp.models.__file__).resolve().parent / "assets" / "panda_arm.urdf"

#: Modified (Craig) DH parameters ``(a, d, alpha)`` of joints 1-7 and the flange (Franka docs).
PANDA_DH = [
    (0.0, 0.333, 0.0), (0.0, 0.0, -math.pi / 2), (0.0, 0.316, math.pi / 2), (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2), (0.0, 0.0, math.pi / 2), (0.088, 0.0, math.pi / 2),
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
            A = np.array([
                [ct, -st, 0.0, a],
                [st * ca, ct * ca, -sa, -d * sa],
                [st * sa, ct * sa, ca, d * ca],
                [0.0, 0.0, 0.0, 1.0],
            ])
            T = T @ A
        out[m] = (T @ np.array([0.0, 0.0, PANDA_FLANGE_D, 1.0]))[:3]
    return out


def load_panda_chain(dtype=torch.float32, device=None):
    """The Panda as a ``pytorch_kinematics.SerialChain`` from ``panda_link0`` to the flange ``panda_link8``."""
    import pytorch_kinematics as pk

    chain = pk.build_serial_chain_from_urdf(PANDA_URDF.read_text(), "panda_link8", "panda_link0")
    return chain.to(dtype=dtype, device=device)


@dataclass
class ArmConfig:
    """Reaching task settings."""

    dt: float = 0.05
    """Control period and integration step [s]."""
    horizon: int = 20
    w_dist: float = 10.0
    """Weight of the end-effector distance [1/m] per step."""
    w_terminal: float = 50.0
    w_limit: float = 1000.0
    """Weight of the squared joint-limit violation [1/rad^2]."""
    w_u: float = 0.01
    """Weight of the squared joint velocity."""

    def __post_init__(self):
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {self.dt!r}")
        if self.horizon < 2:
            raise ValueError(f"horizon must be >= 2, got {self.horizon!r}")


class ArmReach:
    """Dynamics and costs of the batched reaching task (module docstring)."""

    nu = 7

    def __init__(self, config: ArmConfig | None = None, dtype=torch.float32, device=None):
        self.config = ArmConfig() if config is None else config
        self.chain = load_panda_chain(dtype, device)
        kw = dict(dtype=dtype, device=device)
        self.q_min = torch.tensor(PANDA_Q_MIN, **kw)
        self.q_max = torch.tensor(PANDA_Q_MAX, **kw)
        self.qd_max = torch.tensor(PANDA_QD_MAX, **kw)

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
        return c.w_dist * self.distance(x) + c.w_limit * (violation**2).sum(dim=1) + c.w_u * (u**2).sum(dim=1)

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


#: Hand-tuned on 8 arms x 60 steps, N = 64, seed 0 (7-8 settings each; sigma in rad/s).
DEFAULT_ARM_PARAMS = {
    "MPPI": dict(temperature=1.0, sigma=0.2),
    "LP-MPPI": dict(temperature=2.0, sigma=0.2, cutoff_hz=3.0, order=2),
}


def _build(method: str, params: dict, task: ArmReach, num_samples: int, batch_size: int, seed: int) -> lp.MPPI:
    # TEMPORARY: to be replaced by experiments.methods.build_controller.
    c = task.config
    kw = dict(nu=7, horizon=c.horizon, num_samples=num_samples, temperature=params["temperature"],
              u_min=(-task.qd_max).tolist(), u_max=task.qd_max.tolist(), batch_size=batch_size, seed=seed,
              terminal_cost=task.terminal_cost)
    if method == "MPPI":
        return lp.MPPI(task.dynamics, task.running_cost, sampler=lp.White(params["sigma"], dt=c.dt), **kw)
    if method == "LP-MPPI":
        return lp.LPMPPI(task.dynamics, task.running_cost, sigma=params["sigma"], cutoff_hz=params["cutoff_hz"],
                         order=params["order"], dt=c.dt, **kw)
    raise ValueError(f"method must be 'MPPI' or 'LP-MPPI', got {method!r}")


def run_reaching(method: str, params: dict | None = None, *, arms: int = 8, steps: int = 60, num_samples: int = 64,
                 seed: int = 0, config: ArmConfig | None = None, progress: bool = False) -> dict:
    """Reach ``arms`` random goals at once; return per-arm final distances and MSSD of the controls.

    Returns
    -------
    dict
        ``final_distance_m (arms,)``, ``min_distance_m (arms,)``, ``mssd (arms,)`` (of the applied
        joint velocities, per second^2 squared: ``dt`` = control period), ``limit_violation``
        (largest joint-limit violation seen, rad), ``plan_ms`` (median), ``goals (arms, 3)``,
        ``q (steps+1, arms, 7)``, ``controls (steps, arms, 7)`` as numpy.
    """
    if isinstance(steps, bool) or int(steps) != steps or steps < 3:
        raise ValueError(f"steps must be an integer >= 3, got {steps!r}")
    task = ArmReach(config)
    params = DEFAULT_ARM_PARAMS[method] if params is None else params
    ctrl = _build(method, params, task, num_samples, arms, seed)
    goals = task.random_goals(arms, seed + 1)
    q = torch.tensor(PANDA_Q_READY).expand(arms, 7).clone()
    qs, us, dists, plan_s = [q.clone()], [], [], []
    it = range(int(steps))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=method, leave=False)
    for _ in it:
        t0 = time.perf_counter()
        u = ctrl({"q": q, "goal": goals})
        plan_s.append(time.perf_counter() - t0)
        q = task.dynamics({"q": q, "goal": goals}, u)["q"]
        qs.append(q.clone())
        us.append(u.clone())
        dists.append(task.distance({"q": q, "goal": goals}))
    Q = torch.stack(qs).double().numpy()
    U = torch.stack(us).double().numpy()
    D = torch.stack(dists).double().numpy()
    viol = np.maximum(Q - np.asarray(PANDA_Q_MAX), 0) + np.maximum(np.asarray(PANDA_Q_MIN) - Q, 0)
    return dict(
        method=method, final_distance_m=D[-1], min_distance_m=D.min(axis=0),
        mssd=np.array([lp.metrics.mssd(U[:, b], dt=task.config.dt) for b in range(arms)]),
        limit_violation=float(viol.max()), plan_ms=float(np.median(plan_s) * 1e3),
        goals=goals.double().numpy(), q=Q, controls=U,
    )


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description="7-DoF Panda reaching: LP-MPPI vs MPPI (batched over arms)")
    ap.add_argument("--arms", type=int, default=8)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--num-samples", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--methods", nargs="+", default=["MPPI", "LP-MPPI"], choices=["MPPI", "LP-MPPI"])
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    rows = []
    for m in args.methods:
        r = run_reaching(m, arms=args.arms, steps=args.steps, num_samples=args.num_samples, seed=args.seed)
        rows.append(r)
    print(f"Panda reaching: {args.arms} arms x {args.steps} steps (dt = {ArmConfig().dt} s), N = {args.num_samples}")
    print("| method | final distance median [mm] | mean [mm] | max [mm] | MSSD median [rad^2/s^6] | max limit violation [rad] | plan [ms] |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        d = r["final_distance_m"] * 1e3
        print(f"| {r['method']} | {np.median(d):.1f} | {d.mean():.1f} | {d.max():.1f} | {np.median(r['mssd']):.3g} | "
              f"{r['limit_violation']:.3g} | {r['plan_ms']:.1f} |")
    return rows


if __name__ == "__main__":
    main()
