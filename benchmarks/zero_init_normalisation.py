"""Zero-init low-pass noise: normalise the mean per-step *std* or the mean per-step *variance* to
sigma?

``LowPass(init="zero")`` starts the Butterworth filter at rest, so the per-step std grows over the
horizon; one scalar gain sets its overall level. This script measures, side by side with the same
seeds, the two choices of that gain on two problems, and the per-step variance each one gives:

* ``std``: ``mean_t std_t = sigma`` (mean per-step variance ``>= sigma**2``);
* ``variance``: ``mean_t var_t = sigma**2``.

Problems: the torch pendulum swing-up (cost per step over 100 steps from hanging down, H=30,
bounds +-2) and a 2-D double integrator driven to the origin (cost per step over 60 steps, H=20).

Usage::

    python benchmarks/zero_init_normalisation.py [--seeds 8]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import torch

import torch_lpmppi as lp


def variance_factor(sampler: lp.LowPass, horizon: int) -> float:
    """Mean per-step variance (unit sigma) of the sampler as implemented."""
    return float(np.mean(sampler.variance(horizon)))


def make_sampler(
    norm: str, sigma: float, cutoff_hz: float, order: int, dt: float, horizon: int
) -> lp.LowPass:
    """A zero-init low-pass sampler whose level follows ``norm`` ("std" or "variance")."""
    base = lp.LowPass(1.0, cutoff_hz, order, dt, init="zero")
    std = np.mean(np.sqrt(base.variance(horizon)))  # per-step std's mean under the implemented gain
    var = np.mean(base.variance(horizon))
    scale = 1.0 / std if norm == "std" else 1.0 / math.sqrt(var)
    return lp.LowPass(sigma * scale, cutoff_hz, order, dt, init="zero")


def pendulum(norm, n, cutoff_hz, order, seed, steps=100):
    pend = lp.models.Pendulum()
    s = make_sampler(norm, 1.0, cutoff_hz, order, pend.dt, 30)
    ctrl = lp.MPPI(
        pend.dynamics,
        pend.cost,
        sampler=s,
        nu=1,
        horizon=30,
        num_samples=n,
        u_min=-2.0,
        u_max=2.0,
        seed=seed,
    )
    x = torch.tensor([[math.pi, 0.0]])
    total = 0.0
    for _ in range(steps):
        u = ctrl(x)
        total += float(pend.cost(x, u))
        x = pend.dynamics(x, u)
    return total / steps


def double_integrator(norm, n, cutoff_hz, order, seed, steps=60, dt=0.1):
    def f(x, u):
        return torch.cat([x[:, :2] + dt * x[:, 2:], x[:, 2:] + dt * u], dim=1)

    def c(x, u):
        return (x[:, :2] ** 2).sum(1) + 0.1 * (x[:, 2:] ** 2).sum(1) + 0.01 * (u**2).sum(1)

    s = make_sampler(norm, 1.0, cutoff_hz, order, dt, 20)
    ctrl = lp.MPPI(
        f,
        c,
        sampler=s,
        nu=2,
        horizon=20,
        num_samples=n,
        temperature=0.1,
        u_min=-2.0,
        u_max=2.0,
        seed=seed,
    )
    x = torch.tensor([[2.0, -1.5, 0.0, 0.0]])
    total = 0.0
    for _ in range(steps):
        u = ctrl(x)
        total += float(c(x, u))
        x = f(x, u)
    return total / steps


def main(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--seeds", type=int, default=8)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    print(
        "| problem | N | cutoff, order | mean var / sigma^2 under 'std' | cost, 'std' "
        "| cost, 'variance' |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    rows = []
    for name, fn, dt, h in (
        ("pendulum swing-up", pendulum, 0.05, 30),
        ("2-D double integrator", double_integrator, 0.1, 20),
    ):
        for n in (32, 256):
            for fc, order in ((0.3, 2), (1.0, 2), (3.0, 2), (0.5, 4)):
                s = make_sampler("std", 1.0, fc, order, dt, h)
                ratio = float(np.mean(s.variance(h)) * float(s.sigma) ** 2)
                res = {
                    norm: [fn(norm, n, fc, order, seed) for seed in range(args.seeds)]
                    for norm in ("std", "variance")
                }
                m = {k: (np.mean(v), np.std(v) / math.sqrt(len(v))) for k, v in res.items()}
                print(
                    f"| {name} | {n} | {fc:g} Hz, {order} | {ratio:.3f} | "
                    f"{m['std'][0]:.3f} +- {m['std'][1]:.3f} | "
                    f"{m['variance'][0]:.3f} +- {m['variance'][1]:.3f} |",
                    flush=True,
                )
                rows.append(
                    dict(
                        problem=name,
                        N=n,
                        cutoff_hz=fc,
                        order=order,
                        var_ratio=ratio,
                        **{k: v[0] for k, v in m.items()},
                    )
                )
    return rows


if __name__ == "__main__":
    main()
