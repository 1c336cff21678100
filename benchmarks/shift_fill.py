"""Which ``shift_fill`` default plans better: ``"repeat"`` (the last control again) or ``"zero"``?

Side by side with the same seeds, MPPI and LP-MPPI on three problems (cost per step, lower is
better, mean +- s.e. over seeds):

* pendulum swing-up (torch Pendulum-v1, bounds +-2, H=30, 100 steps from hanging down);
* 2-D goal reaching with an *unbounded* single integrator ``x += dt u`` (goal (1, 1); cost
  ``|x - goal|^2 + 1e-3 |u|^2``, H=20, 60 steps), where a repeated last control can drift;
* 2-D double integrator to the origin (bounds +-2, H=20, 60 steps).

Usage::

    python benchmarks/shift_fill.py [--seeds 8]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import torch

import torch_lpmppi as lp


def episode(problem: str, sampler_name: str, fill: str, seed: int) -> float:
    if problem == "pendulum swing-up":
        pend = lp.models.Pendulum()
        f, c, dt, nu, h, steps, bounds, temp = (
            pend.dynamics,
            pend.cost,
            pend.dt,
            1,
            30,
            100,
            2.0,
            1.0,
        )
        x = torch.tensor([[math.pi, 0.0]])
    elif problem == "2-D goal reaching (unbounded)":
        dt, nu, h, steps, bounds, temp = 0.1, 2, 20, 60, None, 0.1
        goal = torch.tensor([1.0, 1.0])

        def f(x, u):
            return x + dt * u

        def c(x, u):
            return ((x - goal) ** 2).sum(1) + 1e-3 * (u**2).sum(1)

        x = torch.zeros(1, 2)
    else:
        dt, nu, h, steps, bounds, temp = 0.1, 2, 20, 60, 2.0, 0.1

        def f(x, u):
            return torch.cat([x[:, :2] + dt * x[:, 2:], x[:, 2:] + dt * u], dim=1)

        def c(x, u):
            return (x[:, :2] ** 2).sum(1) + 0.1 * (x[:, 2:] ** 2).sum(1) + 0.01 * (u**2).sum(1)

        x = torch.tensor([[2.0, -1.5, 0.0, 0.0]])
    sampler = lp.White(1.0) if sampler_name == "MPPI" else lp.LowPass(1.0, 2.0, 2, dt)
    lo, hi = (None, None) if bounds is None else (-bounds, bounds)
    ctrl = lp.MPPI(
        f,
        c,
        sampler=sampler,
        nu=nu,
        horizon=h,
        num_samples=128,
        temperature=temp,
        u_min=lo,
        u_max=hi,
        shift_fill=fill,
        seed=seed,
    )
    total = 0.0
    for _ in range(steps):
        u = ctrl(x)
        total += float(c(x, u))
        x = f(x, u)
    return total / steps


PROBLEMS = ("pendulum swing-up", "2-D goal reaching (unbounded)", "2-D double integrator")


def main(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--seeds", type=int, default=8)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    print("| problem | method | shift_fill='repeat' | shift_fill='zero' |\n|---|---|---:|---:|")
    rows = []
    for problem in PROBLEMS:
        for method in ("MPPI", "LP-MPPI"):
            res = {
                fill: [episode(problem, method, fill, s) for s in range(args.seeds)]
                for fill in ("repeat", "zero")
            }
            m = {
                k: (float(np.mean(v)), float(np.std(v) / math.sqrt(len(v)))) for k, v in res.items()
            }
            print(
                f"| {problem} | {method} | {m['repeat'][0]:.3f} +- {m['repeat'][1]:.3f} | "
                f"{m['zero'][0]:.3f} +- {m['zero'][1]:.3f} |",
                flush=True,
            )
            rows.append(
                dict(problem=problem, method=method, repeat=m["repeat"][0], zero=m["zero"][0])
            )
    return rows


if __name__ == "__main__":
    main()
