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
import time

import numpy as np
import torch

import torch_lpmppi as lp
from experiments.tasks.arm import (PANDA_DH, PANDA_Q_MAX, PANDA_Q_MIN, PANDA_QD_MAX, PANDA_Q_READY, PANDA_URDF,
                                   ArmConfig, ArmReach, dh_forward_kinematics, load_panda_chain)

__all__ = [
    "PANDA_URDF", "PANDA_DH", "PANDA_Q_MIN", "PANDA_Q_MAX", "PANDA_QD_MAX", "PANDA_Q_READY",
    "dh_forward_kinematics", "load_panda_chain", "ArmReach", "ArmConfig", "run_reaching", "main",
]

#: Hand-tuned on 8 arms x 60 steps, N = 64, seed 0 (7-8 settings each; sigma in rad/s).
DEFAULT_ARM_PARAMS = {
    "MPPI": dict(temperature=1.0, sigma=0.2),
    "LP-MPPI": dict(temperature=2.0, sigma=0.2, cutoff_hz=3.0, order=2),
}


def _build(method: str, params: dict, task: ArmReach, num_samples: int, batch_size: int, seed: int,
           horizon: int) -> lp.MPPI:
    c = task.config
    kw = dict(nu=7, horizon=horizon, num_samples=num_samples, temperature=params["temperature"],
              u_min=(-task.qd_max).tolist(), u_max=task.qd_max.tolist(), batch_size=batch_size, seed=seed,
              terminal_cost=task.terminal_cost)
    if method == "MPPI":
        return lp.MPPI(task.dynamics, task.running_cost, sampler=lp.White(params["sigma"], dt=c.dt), **kw)
    if method == "LP-MPPI":
        return lp.LPMPPI(task.dynamics, task.running_cost, sigma=params["sigma"], cutoff_hz=params["cutoff_hz"],
                         order=params["order"], dt=c.dt, **kw)
    raise ValueError(f"method must be 'MPPI' or 'LP-MPPI', got {method!r}")


def run_reaching(method: str, params: dict | None = None, *, arms: int = 8, steps: int = 60, num_samples: int = 64,
                 seed: int = 0, config: ArmConfig | None = None, horizon: int = 20, progress: bool = False) -> dict:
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
    ctrl = _build(method, params, task, num_samples, arms, seed, horizon)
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
