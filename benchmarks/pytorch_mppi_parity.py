"""Pendulum swing-up: pytorch_mppi vs torch_lpmppi.compat.pytorch_mppi vs the native controller,
with and without MPPI's control-cost term, over several seeds (same problem, same budget).

Every run starts hanging down (``x = (pi, 0)``), plans with N samples over H steps (sigma 1,
temperature 1, bounds +-2) and executes ``--steps`` controls; the score is the *executed*
trajectory's cost ``sum_t c(x_t, u_t)`` of ``Pendulum.cost`` (lower is better), the same measure
for every row whatever the planner's own cost timing. Rows:

* ``pytorch_mppi.MPPI``: the real package (always adds the control-cost term; running cost on
  the state after the step; torch's global RNG, seeded per run);
* ``compat.MPPI``: ``torch_lpmppi.compat.pytorch_mppi.MPPI`` with the same arguments;
* ``native``: ``torch_lpmppi.MPPI`` with ``control_cost`` off/on and ``cost_timing`` before/after;
* LP-MPPI (cutoff 3 Hz, order 2) through the compat layer (one added ``sampler=``) and natively.

Usage::

    python -m benchmarks.pytorch_mppi_parity [--seeds 8] [--num-samples 1000] [--horizon 30]
        [--steps 100] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import torch
from tqdm.auto import tqdm

import torch_lpmppi as lp
from torch_lpmppi.compat import pytorch_mppi as compat

PEND = lp.models.Pendulum()


def episode(make, steps: int) -> float:
    ctrl, act = make()
    x = torch.tensor([[math.pi, 0.0]])
    total = 0.0
    for _ in range(steps):
        u = act(ctrl, x)
        total += float(PEND.cost(x, u))
        x = PEND.dynamics(x, u)
    return total


def makers(n: int, h: int, seed: int, rconds=(1e-2,)) -> dict:
    def peer(module, **extra):
        def make():
            torch.manual_seed(seed)
            ctrl = module.MPPI(
                PEND.dynamics,
                PEND.cost,
                nx=2,
                noise_sigma=torch.eye(1),
                num_samples=n,
                horizon=h,
                lambda_=1.0,
                u_min=torch.tensor([-2.0]),
                u_max=torch.tensor([2.0]),
                **extra,
            )
            return ctrl, lambda c, x: c.command(x[0]).reshape(1, 1)

        return make

    def native(control_cost, timing, sampler=None, rcond=1e-2):
        def make():
            ctrl = lp.MPPI(
                PEND.dynamics,
                PEND.cost,
                nu=1,
                horizon=h,
                num_samples=n,
                sampler=sampler or lp.White(1.0),
                temperature=1.0,
                u_min=-2.0,
                u_max=2.0,
                control_cost=control_cost,
                control_cost_rcond=rcond,
                cost_timing=timing,
                seed=seed,
            )
            return ctrl, lambda c, x: c(x)

        return make

    out = {}
    try:
        import pytorch_mppi

        out["pytorch_mppi.MPPI (control cost on, cost after the step)"] = peer(pytorch_mppi)
    except ImportError:
        pass
    out["compat.MPPI (the same arguments)"] = peer(compat)
    out["native, control cost off, cost before the step (default)"] = native(None, "before")
    out["native, control cost on, cost before the step"] = native("quadratic", "before")
    out["native, control cost off, cost after the step"] = native(None, "after")
    out["native, control cost on, cost after the step"] = native("quadratic", "after")
    lowpass = lp.LowPass(1.0, cutoff_hz=3.0, order=2, dt=PEND.dt)
    out["compat.MPPI + sampler=lp.LowPass(3 Hz) (LP-MPPI, control cost on)"] = peer(
        compat, sampler=lowpass
    )
    out["native LP-MPPI (3 Hz), control cost off, cost before the step"] = native(
        None, "before", lowpass
    )
    for rcond in rconds:
        out[f"native LP-MPPI (3 Hz), control cost on (rcond {rcond:g}), cost before the step"] = (
            native("quadratic", "before", lowpass, rcond)
        )
    return out


def main(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--num-samples", type=int, default=1000)
    p.add_argument("--horizon", type=int, default=30)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument(
        "--rcond",
        type=float,
        nargs="+",
        default=[1e-2, 1e-4, 1e-1],
        help="control_cost_rcond values for the LP-MPPI rows with the control cost",
    )
    p.add_argument("--json", help="write the rows (with every seed's score) to this file")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    names = list(makers(args.num_samples, args.horizon, 0, args.rcond))
    scores = {k: [] for k in names}
    for seed in tqdm(range(args.seeds), desc="seeds", disable=args.no_progress):
        for name, make in makers(args.num_samples, args.horizon, seed, args.rcond).items():
            scores[name].append(episode(make, args.steps))
    print(
        f"\n## Pendulum swing-up, N={args.num_samples}, H={args.horizon}, {args.steps} steps, "
        f"{args.seeds} seeds: executed cost (mean +- s.e., lower is better)\n"
    )
    print("| planner | cost |\n|---|---:|")
    rows = []
    for name in names:
        v = np.array(scores[name])
        se = v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else float("nan")
        print(f"| {name} | {v.mean():.1f} +- {se:.1f} |")
        rows.append(dict(planner=name, mean=float(v.mean()), se=float(se), scores=v.tolist()))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                dict(
                    num_samples=args.num_samples, horizon=args.horizon, steps=args.steps, rows=rows
                ),
                fh,
                indent=1,
            )
    return rows


if __name__ == "__main__":
    main()
