"""Planner overhead on the torch pendulum, every method measured side by side in one process.

For each (N, H) case this times, round-robin in a shuffled order per repetition, so that machine
load and cache effects hit all alike (the table gives the ratio of medians to MPPI and the median
of the per-repetition ratios, "paired"):
  * ``forward()`` of MPPI, LP-MPPI (default stationary and zero init), ColoredMPPI, SCP-MPPI and SMPPI;
  * the bare eager dynamics: the same H calls of ``cost`` and ``dynamics`` on M = N rows that a
    rollout makes, with nothing else (the user's own floor);
  * LP-MPPI with the compiled rollout (``compile=True``);
  * ``pytorch_mppi.MPPI.command()`` (UM-ARM-Lab) on the same dynamics, N, H and dtype, if installed.

Usage::

    python benchmarks/overhead.py [--reps 200] [--threads 1] [--cases 1000x30 10x30] [--decompose] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import random
import statistics
import time

import torch

import torch_lpmppi as lp


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def make_methods(pend, n, h, compile_lp):
    common = dict(nu=1, horizon=h, num_samples=n, temperature=1.0, u_min=-2.0, u_max=2.0, seed=0)
    methods = {
        "MPPI": lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), **common),
        "LP-MPPI": lp.MPPI(pend.dynamics, pend.cost, sampler=lp.LowPass(1.0, 3.0, 2, pend.dt), **common),
        "LP-MPPI (zero init)": lp.MPPI(pend.dynamics, pend.cost, sampler=lp.LowPass(1.0, 3.0, 2, pend.dt, init="zero"), **common),
        "ColoredMPPI": lp.MPPI(pend.dynamics, pend.cost, sampler=lp.Colored(1.0, 1.0), **common),
        "SCP-MPPI": lp.MPPI(pend.dynamics, pend.cost, sampler=lp.Spline(1.0, 6), **common),
        "SMPPI": lp.SMPPI(pend.dynamics, pend.cost, dt=pend.dt, sampler=lp.White(20.0), **common),
    }
    if compile_lp:
        methods["LP-MPPI compiled"] = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.LowPass(1.0, 3.0, 2, pend.dt), compile=True, **common)
    return methods


def decomposition(pend, n, h):
    """Diagnostic entries that split LP-MPPI's extra time over MPPI (``--decompose``).

    * ``draw: white`` / ``draw: low-pass``: the perturbation draw alone (``randn``; plus the
      filter GEMM for low-pass);
    * ``MPPI + identity GEMM``: MPPI whose white noise goes through an (H, H) identity GEMM, i.e.
      LP-MPPI's code path with white-noise values;
    * ``MPPI, precomputed low-pass noise``: MPPI fed low-pass draws made beforehand (a copy per
      call, no ``randn``, no GEMM), i.e. LP-MPPI's noise values without its code path.
    """
    common = dict(nu=1, horizon=h, num_samples=n, temperature=1.0, u_min=-2.0, u_max=2.0, seed=0)
    white = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), **common)
    low = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.LowPass(1.0, 3.0, 2, pend.dt), **common)
    eye = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), **common)
    eye.noise.mix = torch.eye(h)  # the bound sampler's mixing matrix (None for white noise)
    pre = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), **common)
    pool = [low._perturbations() for _ in range(8)]
    calls = iter(range(1 << 62))
    pre._perturbations = lambda: pool[next(calls) % len(pool)].clone()
    x = torch.tensor([[math.pi, 0.0]])
    return {"draw: white": white._perturbations, "draw: low-pass": low._perturbations,
            "MPPI + identity GEMM": lambda: eye(x), "MPPI, precomputed low-pass noise": lambda: pre(x)}


def bare_dynamics(pend, n, h):
    """The H cost + dynamics calls of one rollout over M = N rows, nothing else."""
    x0 = torch.tensor([[math.pi, 0.0]]).expand(n, 2).contiguous()
    us = torch.randn(h, n, 1).unbind(0)

    def run():
        x = x0
        total = None
        for u in us:
            c = pend.cost(x, u)
            total = c if total is None else total + c
            x = pend.dynamics(x, u)
        return total

    return run


def pytorch_mppi_command(pend, n, h):
    try:
        import pytorch_mppi
    except ImportError:
        return None
    ctrl = pytorch_mppi.MPPI(
        pend.dynamics, pend.cost, nx=2, noise_sigma=torch.eye(1), num_samples=n, horizon=h, lambda_=1.0,
        u_min=torch.tensor([-2.0]), u_max=torch.tensor([2.0]), device="cpu",
    )
    state = torch.tensor([math.pi, 0.0])
    return lambda: ctrl.command(state)


def time_round_robin(funcs: dict, reps: int, warmup: int) -> dict:
    for f in funcs.values():
        for _ in range(warmup):
            f()
    samples = {k: [] for k in funcs}
    order = list(funcs)
    rng = random.Random(0)
    for _ in range(reps):
        rng.shuffle(order)  # no method always runs right after the same other one
        for k in order:
            t0 = time.perf_counter()
            funcs[k]()
            samples[k].append(time.perf_counter() - t0)
    return samples


def main(argv=None):
    class _Help(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
        pass

    p = argparse.ArgumentParser(prog="python -m benchmarks.overhead", description=__doc__, formatter_class=_Help)
    p.add_argument("--reps", type=int, default=200, help="timed calls per entry (median reported)")
    p.add_argument("--warmup", type=int, default=10, help="untimed calls per entry first")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--cases", nargs="+", default=["1000x30", "10x30"], help="NxH cases")
    p.add_argument("--no-compile", action="store_true", help="skip the compiled rollout")
    p.add_argument("--decompose", action="store_true", help="add the entries that split LP-MPPI's extra time (see decomposition())")
    p.add_argument("--json", help="write the measured table to this file")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    pend = lp.models.Pendulum()
    rows = []
    machine = dict(torch=torch.__version__, cpu=_cpu_name(), capability=torch.backends.cpu.get_cpu_capability(),
                   MKL_ENABLE_INSTRUCTIONS=os.environ.get("MKL_ENABLE_INSTRUCTIONS", "(default)"))
    print("machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()))
    for case in args.cases:
        n, h = (int(v) for v in case.lower().split("x"))
        methods = make_methods(pend, n, h, not args.no_compile)
        x = torch.tensor([[math.pi, 0.0]])
        funcs = {name: (lambda c=c: c(x)) for name, c in methods.items()}
        funcs["bare dynamics"] = bare_dynamics(pend, n, h)
        if args.decompose:
            funcs.update(decomposition(pend, n, h))
        peer = pytorch_mppi_command(pend, n, h)
        if peer is not None:
            funcs["pytorch-mppi command()"] = peer
        t0 = time.perf_counter()
        samples = time_round_robin(funcs, args.reps, args.warmup)
        ms = {k: statistics.median(v) * 1e3 for k, v in samples.items()}
        # Paired: the median over repetitions of (this entry / MPPI in the same repetition), which
        # cancels load that drifts over the run.
        paired = {k: statistics.median(a / b for a, b in zip(v, samples["MPPI"])) for k, v in samples.items()}
        base, floor = ms["MPPI"], ms["bare dynamics"]
        print(f"\n## Pendulum, N={n}, H={h}, float32, {args.threads} thread(s), median of {args.reps} "
              f"(measured in {time.perf_counter() - t0:.0f} s)\n")
        print("| method | ms per call | vs MPPI | vs MPPI (paired) | vs bare dynamics |")
        print("|---|---:|---:|---:|---:|")
        for name, v in ms.items():
            print(f"| {name} | {v:.3f} | {v / base:.3f}x | {paired[name]:.3f}x | {v / floor:.2f}x |")
            rows.append(dict(N=n, H=h, method=name, ms=v, vs_mppi=v / base, vs_mppi_paired=paired[name], vs_bare=v / floor))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(threads=args.threads, reps=args.reps, machine=machine, rows=rows), fh, indent=1)


if __name__ == "__main__":
    main()
