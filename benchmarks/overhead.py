"""Planner overhead on the torch pendulum: every method, eager and compiled, side by side in one
process.

For each case (N samples, horizon H, B problems) this times, round-robin in a shuffled order per
repetition so that machine load and cache effects hit all alike:
  * ``forward()`` of MPPI, LP-MPPI (default stationary and zero init, and a steep order-4 1 Hz
    filter whose draws take fewer normals than H), ColoredMPPI, SCP-MPPI and SMPPI, eager;
  * MPPI and LP-MPPI with ``compile=True`` (the whole optimisation round is one compiled graph);
  * the bare eager dynamics: the same H calls of ``cost`` and ``dynamics`` on M = B * N rows that a
    rollout makes, with nothing else (the user's own floor);
  * ``pytorch_mppi.MPPI.command()`` (UM-ARM-Lab) on the same dynamics, N, H and dtype, if installed
    and B = 1.

Every ratio is *paired*: the median over repetitions of (entry / reference in the same
repetition), which cancels load that drifts over the run. The reference for "vs MPPI" is MPPI in
the same mode (eager entries against eager MPPI, compiled against compiled MPPI).

Every planner call starts from the same nominal (``reset()`` then ``forward()``), so all methods
roll out comparable controls. This matters compiled: inductor leaves the pendulum's step a
scalar loop (its ``(M, 2)`` state is interleaved) whose speed depends on the values it is fed, and
a closed loop at a fixed state drives MPPI's and LP-MPPI's plans to different controls (measured
at N=10000: the compiled round took 5.90 vs 6.42 ms in a closed loop, 5.32 vs 5.30 ms from the
same nominal). ``--closed-loop`` keeps the plan from call to call instead.

Usage::

    python benchmarks/overhead.py [--reps 300] [--cases 1000x30 10x30 10000x30] [--threads 1]
                                  [--no-compile] [--clock wall|cpu] [--decompose] [--json out.json]
    # where LP-MPPI's extra time goes
    python -m benchmarks.overhead --profile 200 --cases 10000x30
    # LP-MPPI's draw made other ways
    python -m benchmarks.overhead --draws --cases 10x30 1000x30 10000x30
    # NxH or NxHxB
    python benchmarks/overhead.py --device cuda --cases 10000x30 100000x30 100000x30x64

On CUDA every call is timed between two ``torch.cuda.synchronize()``; the dtype is float32 in both.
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


def cpu_field(name: str) -> str | None:
    """A field of the first CPU in ``/proc/cpuinfo`` (``"model name"``), or None."""
    try:
        with open("/proc/cpuinfo") as f:
            return next(
                (line.split(":", 1)[1].strip() for line in f if line.startswith(name)), None
            )
    except OSError:
        return None


#: entries measured against compiled MPPI (all others: against eager MPPI)
COMPILED = (
    "MPPI compiled",
    "LP-MPPI compiled",
    "LP-MPPI recursion compiled",
    "LP-MPPI filter in graph compiled",
    "LP-MPPI sigma folded compiled",
    "LP-MPPI matrix in graph compiled",
    "MPPI normals in graph compiled",
    "LP-MPPI normals in graph compiled",
)


class FilterInGraph(lp.MPPI):
    """LP-MPPI whose round draws only the white normals (``J + H`` per sample, from the planner's
    generator, outside a compiled round) and runs the low-pass recursion (``draw="recursion"``)
    inside :meth:`candidates`, so that with ``compile=True`` the filter, the sigma scale, the
    addition of the plan and the clamp are one compiled graph. The same distribution as LP-MPPI."""

    def sample_perturbations(self):
        shape = (self.noise.num_normals, self.batch_size, self.num_samples, self.nu)
        z = self._workspace.get("normals", shape, self.nominal.dtype, self.nominal.device)
        return z.normal_(generator=self.get_generator()).movedim(0, -2)

    def candidates(self, z):
        k, shape = (
            self.noise.num_normals,
            (self.horizon, self.batch_size, self.num_samples, self.nu),
        )
        eps = (
            self.noise.filter_normals(z.movedim(-2, 0).reshape(k, -1)).reshape(shape)
            * self.noise.scale
        )
        return super().candidates(eps.movedim(0, -2))


class MatrixInGraph(FilterInGraph):
    """LP-MPPI whose round draws only the normals (outside a compiled round, from the planner's
    generator) and makes the matrix draw ``scale * (F @ z)`` inside :meth:`candidates`: with
    ``compile=True`` the product is part of the compiled graph instead of an eager call before it.
    The same numbers as LP-MPPI up to the last bits of the product."""

    def candidates(self, z):
        n = self.noise
        k, shape = n.num_normals, (self.horizon, self.batch_size, self.num_samples, self.nu)
        eps = (n._draw_mix @ z.movedim(-2, 0).reshape(k, -1)).reshape(shape) * n.scale
        return lp.MPPI.candidates(self, eps.movedim(0, -2))


class SigmaFolded(lp.MPPI):
    """LP-MPPI with the per-dimension scale folded into the draw factor: one ``(H, K) @ (K, M)``
    product and no multiply (the same distribution; other last bits than ``sigma * (F @ z)``)."""

    def sample_perturbations(self):
        n = self.noise
        if getattr(self, "_folded", None) is None:
            self._folded = n._draw_mix * n.scale[0]
        k, m = n.num_normals, self.batch_size * self.num_samples * self.nu
        z = self._workspace.get("normals", (k, m), self.nominal.dtype, self.nominal.device)
        eps = self._workspace.get(
            "eps",
            (self.horizon, self.batch_size, self.num_samples, self.nu),
            self.nominal.dtype,
            self.nominal.device,
        )
        torch.mm(
            self._folded, z.normal_(generator=self.get_generator()), out=eps.view(self.horizon, m)
        )
        return eps.movedim(0, -2)


class NormalsInGraph(lp.MPPI):
    """MPPI or LP-MPPI that draws its normals inside the compiled round (``torch.randn`` there:
    inductor's own random stream, not the planner's generator; a measurement of that avenue
    only)."""

    def sample_perturbations(self):
        shape = (self.batch_size, self.num_samples, self.horizon, self.nu)
        return self._workspace.get("unused", shape, self.nominal.dtype, self.nominal.device)

    def candidates(self, eps):
        n, m = self.noise, self.batch_size * self.num_samples * self.nu
        z = torch.randn(n.num_normals, m, dtype=eps.dtype, device=eps.device)
        x = z if n.mix is None else n._draw_mix @ z
        x = (x * n.scale[0]).reshape(self.horizon, self.batch_size, self.num_samples, self.nu)
        return super().candidates(x.movedim(0, -2))


def draw_avenues(pend, n, h, b, device, compiled):
    """The entries of ``--draws``: LP-MPPI's draw made other ways (all exact in distribution but
    the normals-in-graph ones, which leave the planner's generator)."""
    common = dict(
        nu=1,
        horizon=h,
        num_samples=n,
        batch_size=b,
        temperature=1.0,
        u_min=-2.0,
        u_max=2.0,
        seed=0,
        device=device,
    )
    rec = lp.LowPass(1.0, 3.0, 2, pend.dt, draw="recursion")
    low = lp.LowPass(1.0, 3.0, 2, pend.dt)
    out = {
        "LP-MPPI recursion": lp.MPPI(pend.dynamics, pend.cost, sampler=rec, **common),
        "LP-MPPI filter in graph": FilterInGraph(pend.dynamics, pend.cost, sampler=rec, **common),
        "LP-MPPI sigma folded": SigmaFolded(pend.dynamics, pend.cost, sampler=low, **common),
        "LP-MPPI matrix in graph": MatrixInGraph(pend.dynamics, pend.cost, sampler=low, **common),
    }
    if compiled:
        out["LP-MPPI recursion compiled"] = lp.MPPI(
            pend.dynamics, pend.cost, sampler=rec, compile=True, **common
        )
        out["LP-MPPI filter in graph compiled"] = FilterInGraph(
            pend.dynamics, pend.cost, sampler=rec, compile=True, **common
        )
        out["LP-MPPI sigma folded compiled"] = SigmaFolded(
            pend.dynamics, pend.cost, sampler=low, compile=True, **common
        )
        out["LP-MPPI matrix in graph compiled"] = MatrixInGraph(
            pend.dynamics, pend.cost, sampler=low, compile=True, **common
        )
        out["MPPI normals in graph compiled"] = NormalsInGraph(
            pend.dynamics, pend.cost, sampler=lp.White(1.0), compile=True, **common
        )
        out["LP-MPPI normals in graph compiled"] = NormalsInGraph(
            pend.dynamics, pend.cost, sampler=low, compile=True, **common
        )
    return out


def _cpu_name() -> str:
    return cpu_field("model name") or platform.processor() or "unknown"


def parse_case(case: str) -> tuple[int, int, int]:
    """``"NxH"`` or ``"NxHxB"`` -> (N, H, B)."""
    parts = case.lower().split("x")
    if len(parts) not in (2, 3) or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise ValueError(
            f"a case is NxH or NxHxB with positive integers, e.g. 1000x30 or 1000x30x8; "
            f"got {case!r}"
        )
    n, h, b = (int(p) for p in parts + ["1"] * (3 - len(parts)))
    if h < 2:
        raise ValueError(f"in a case NxH or NxHxB the horizon H must be >= 2, got {case!r}")
    return n, h, b


def make_methods(pend, n, h, b, device, compiled):
    common = dict(
        nu=1,
        horizon=h,
        num_samples=n,
        batch_size=b,
        temperature=1.0,
        u_min=-2.0,
        u_max=2.0,
        seed=0,
        device=device,
    )
    low = lambda **kw: lp.LowPass(1.0, 3.0, 2, pend.dt, **kw)  # noqa: E731
    methods = {
        "MPPI": lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), **common),
        "LP-MPPI": lp.MPPI(pend.dynamics, pend.cost, sampler=low(), **common),
        "LP-MPPI (zero init)": lp.MPPI(
            pend.dynamics, pend.cost, sampler=low(init="zero"), **common
        ),
        # a steep filter drawn through its truncated factor: fewer normals than H
        # (BoundSampler.num_normals)
        "LP-MPPI (order 4, 1 Hz, truncate)": lp.MPPI(
            pend.dynamics,
            pend.cost,
            sampler=lp.LowPass(1.0, 1.0, 4, pend.dt, truncate=True),
            **common,
        ),
        "ColoredMPPI": lp.MPPI(pend.dynamics, pend.cost, sampler=lp.Colored(1.0, 1.0), **common),
        "SCP-MPPI": lp.MPPI(pend.dynamics, pend.cost, sampler=lp.Spline(1.0, 6), **common),
        "SMPPI": lp.SMPPI(pend.dynamics, pend.cost, dt=pend.dt, sampler=lp.White(20.0), **common),
    }
    if compiled:
        methods["MPPI compiled"] = lp.MPPI(
            pend.dynamics, pend.cost, sampler=lp.White(1.0), compile=True, **common
        )
        methods["LP-MPPI compiled"] = lp.MPPI(
            pend.dynamics, pend.cost, sampler=low(), compile=True, **common
        )
    return methods


def decomposition(pend, n, h, b, device):
    """Diagnostic entries that split LP-MPPI's extra time over MPPI (``--decompose``).

    * ``draw: white`` / ``draw: low-pass``: the perturbation draw alone, as a round makes it
      (into reused memory; ``randn``, plus the filter GEMM for low-pass);
    * ``MPPI + identity GEMM``: MPPI whose white noise goes through an (H, H) identity GEMM, i.e.
      LP-MPPI's code path with white-noise values;
    * ``MPPI, precomputed low-pass noise``: MPPI fed low-pass draws made beforehand (copied into
      its draw memory, no ``randn``, no GEMM), i.e. LP-MPPI's noise values without its code path.
    """
    common = dict(
        nu=1,
        horizon=h,
        num_samples=n,
        batch_size=b,
        temperature=1.0,
        u_min=-2.0,
        u_max=2.0,
        seed=0,
        device=device,
    )
    white = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), **common)
    low = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.LowPass(1.0, 3.0, 2, pend.dt), **common)
    eye = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), **common)
    eye.noise.mix = eye.noise._draw_mix = torch.eye(
        h, device=device
    )  # what the draw multiplies by (None: white)
    pre = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), **common)
    pool = [low.noise.sample((b, n), low.generator) for _ in range(8)]
    calls = iter(range(1 << 62))

    def precomputed():
        eps = pre.noise.sample_reused((b, n), pre.generator)
        return eps.copy_(pool[next(calls) % len(pool)])

    pre.sample_perturbations = precomputed
    x = initial_state(b, device)
    return {
        "draw: white": white.sample_perturbations,
        "draw: low-pass": low.sample_perturbations,
        "MPPI + identity GEMM": lambda: (eye.reset(), eye(x)),
        "MPPI, precomputed low-pass noise": lambda: (pre.reset(), pre(x)),
    }


def profile(pend, n, h, b, device, rounds: int, compiled: bool, top: int = 12) -> list[dict]:
    """Per-operator self CPU time per call of MPPI vs LP-MPPI (``--profile``), from
    ``torch.profiler``.

    Both planners (eager, or both ``compile=True`` with inductor's per-kernel profile marks on)
    make ``rounds`` calls each, alternating, under one profiler; the table lists the operators
    (and compiled kernels) with the largest difference in self time per call, so the extra time
    of LP-MPPI is attributed to the operators that spend it rather than guessed.
    """
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile
    from torch.profiler import record_function

    if compiled:
        import torch._inductor.config as inductor_config

        inductor_config.cpp.enable_kernel_profile = True  # a profiler mark per generated C++ kernel
    common = dict(
        nu=1,
        horizon=h,
        num_samples=n,
        batch_size=b,
        temperature=1.0,
        u_min=-2.0,
        u_max=2.0,
        seed=0,
        device=device,
        compile=compiled,
    )
    plans = {
        "MPPI": lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), **common),
        "LP-MPPI": lp.MPPI(
            pend.dynamics, pend.cost, sampler=lp.LowPass(1.0, 3.0, 2, pend.dt), **common
        ),
    }
    x = initial_state(b, device)
    for c in plans.values():
        for _ in range(5):
            c.reset(), c(x)
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.type == "cuda" else [])
    with torch_profile(activities=activities) as prof:
        for _ in range(rounds):
            for name, c in plans.items():
                with record_function(f"call:{name}"):
                    c.reset(), c(x)
    # attribute each event to the call it ran in (its enclosing "call:*" range); per operator, the
    # median over calls of its self time in a call (robust to a call that the OS interrupted)
    import bisect

    events = prof.events()
    calls = sorted(
        (e.time_range.start, e.time_range.end, e.name[5:])
        for e in events
        if e.name.startswith("call:")
    )
    starts = [c[0] for c in calls]
    per_call = [{} for _ in calls]
    for e in events:
        if e.name.startswith("call:"):
            continue
        i = bisect.bisect_right(starts, e.time_range.start) - 1
        if i < 0 or e.time_range.end > calls[i][1]:
            continue
        per_call[i][e.name] = per_call[i].get(e.name, 0.0) + e.self_cpu_time_total
    which = [c[2] for c in calls]
    names = set().union(*per_call)
    med = {
        m: {
            op: statistics.median(d.get(op, 0.0) for d, w in zip(per_call, which) if w == m)
            for op in names
        }
        for m in plans
    }
    total = {
        m: statistics.median(sum(d.values()) for d, w in zip(per_call, which) if w == m)
        for m in plans
    }
    rows = [dict(op=op, mppi_us=med["MPPI"][op], lp_us=med["LP-MPPI"][op]) for op in names]
    for r in rows:
        r["diff_us"] = r["lp_us"] - r["mppi_us"]
    rows.sort(key=lambda r: -abs(r["diff_us"]))
    mode = "compiled" if compiled else "eager"
    print(
        f"\n#### Profile, {mode}: N={n}, H={h}, B={b}, {rounds} calls each "
        "(self CPU time per call, median over calls, us)\n"
    )
    print(
        f"all operators (median call): MPPI {total['MPPI']:.1f} us, "
        f"LP-MPPI {total['LP-MPPI']:.1f} us, "
        f"difference {total['LP-MPPI'] - total['MPPI']:+.1f} us\n"
    )
    print("| operator | MPPI | LP-MPPI | LP-MPPI - MPPI |")
    print("|---|---:|---:|---:|")
    for r in rows[:top]:
        print(f"| `{r['op']}` | {r['mppi_us']:.1f} | {r['lp_us']:.1f} | {r['diff_us']:+.1f} |")
    return [dict(r, mode=mode, N=n, H=h, B=b) for r in rows[:top]]


def initial_state(b, device):
    return torch.tensor([[math.pi, 0.0]], device=device).expand(b, 2).contiguous()


def bare_dynamics(pend, n, h, b, device):
    """The H cost + dynamics calls of one rollout over M = B * N rows, nothing else."""
    x0 = initial_state(b * n, device)
    us = torch.randn(h, b * n, 1, device=device).unbind(0)

    def run():
        x = x0
        total = None
        for u in us:
            c = pend.cost(x, u)
            total = c if total is None else total + c
            x = pend.dynamics(x, u)
        return total

    return run


def pytorch_mppi_command(pend, n, h, b, device):
    if b != 1:
        return None
    try:
        import pytorch_mppi
    except ImportError:
        return None
    ctrl = pytorch_mppi.MPPI(
        pend.dynamics,
        pend.cost,
        nx=2,
        noise_sigma=torch.eye(1, device=device),
        num_samples=n,
        horizon=h,
        lambda_=1.0,
        u_min=torch.tensor([-2.0], device=device),
        u_max=torch.tensor([2.0], device=device),
        device=device,
    )
    state = torch.tensor([math.pi, 0.0], device=device)
    return lambda: ctrl.command(state)


def time_round_robin(
    funcs: dict, reps: int, warmup: int, sync=None, clock=time.perf_counter
) -> dict:
    sync = sync or (lambda: None)
    for f in funcs.values():
        for _ in range(warmup):
            f()
    samples = {k: [] for k in funcs}
    order = list(funcs)
    rng = random.Random(0)
    for _ in range(reps):
        rng.shuffle(order)  # no method always runs right after the same other one
        for k in order:
            sync()
            t0 = clock()
            funcs[k]()
            sync()
            samples[k].append(clock() - t0)
    return samples


def paired(samples: dict, name: str, ref: str | None) -> float | None:
    """Median over repetitions of ``samples[name][i] / samples[ref][i]`` (None without a
    reference)."""
    if ref not in samples:
        return None
    return statistics.median(a / r for a, r in zip(samples[name], samples[ref]))


def _fmt(v: float | None, digits: int = 3) -> str:
    return "" if v is None else f"{v:.{digits}f}x"


def main(argv=None):
    class _Help(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
        pass

    p = argparse.ArgumentParser(
        prog="python -m benchmarks.overhead", description=__doc__, formatter_class=_Help
    )
    p.add_argument("--reps", type=int, default=300, help="timed calls per entry (median reported)")
    p.add_argument("--warmup", type=int, default=10, help="untimed calls per entry first")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument(
        "--cases", nargs="+", default=["1000x30", "10x30", "10000x30"], help="NxH or NxHxB cases"
    )
    p.add_argument("--device", default="cpu", help="cpu or cuda[:i]")
    p.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="wall: elapsed time; cpu: this thread's CPU time, which leaves out the time the OS "
        "gave to other jobs (for a shared machine; CPU device and one thread only)",
    )
    p.add_argument(
        "--closed-loop",
        action="store_true",
        help="keep each planner's plan between calls (default: reset() before each call)",
    )
    p.add_argument("--no-compile", action="store_true", help="skip the compiled entries")
    p.add_argument(
        "--decompose",
        action="store_true",
        help="add the entries that split LP-MPPI's extra time (see decomposition())",
    )
    p.add_argument(
        "--draws",
        action="store_true",
        help="add LP-MPPI drawn other ways: draw='recursion', the filter inside the compiled "
        "round, sigma folded into the factor, normals drawn inside the compiled round "
        "(see draw_avenues())",
    )
    p.add_argument(
        "--profile",
        type=int,
        default=0,
        metavar="CALLS",
        help="instead of the tables: torch.profiler over CALLS calls of MPPI and LP-MPPI each "
        "(eager, and compiled unless --no-compile), operators ranked by LP-MPPI's extra self time",
    )
    p.add_argument(
        "--only",
        nargs="+",
        metavar="ENTRY",
        help="time only these entries (and the references: MPPI, MPPI compiled, bare dynamics)",
    )
    p.add_argument("--json", help="write the measured tables to this file")
    args = p.parse_args(argv)
    if args.profile < 0:
        p.error(f"--profile takes a number of calls >= 1 (0: no profile), got {args.profile}")
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch sees no CUDA device here")
    if args.clock == "cpu" and (device.type != "cpu" or args.threads != 1):
        raise SystemExit(
            "--clock cpu measures one thread's CPU time: use it with --device cpu --threads 1"
        )
    clock = time.thread_time if args.clock == "cpu" else time.perf_counter
    cases = [parse_case(c) for c in args.cases]
    torch.set_num_threads(args.threads)
    # every compiled planner compiles the same method (MPPI._iterate), once per entry and case:
    # above dynamo's default limit of 8 graphs per function the later ones would silently run eager
    torch._dynamo.config.recompile_limit = max(
        torch._dynamo.config.recompile_limit, 8 * len(cases) * len(COMPILED)
    )
    sync = torch.cuda.synchronize if device.type == "cuda" else None
    pend = lp.models.Pendulum()
    machine = dict(
        torch=torch.__version__,
        cpu=_cpu_name(),
        capability=torch.backends.cpu.get_cpu_capability(),
        MKL_ENABLE_INSTRUCTIONS=os.environ.get("MKL_ENABLE_INSTRUCTIONS", "(default)"),
        device=torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
    )
    print("machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()))
    rows = []
    if args.profile:
        for n, h, b in cases:
            for compiled in (False,) if args.no_compile else (False, True):
                rows += profile(pend, n, h, b, device, args.profile, compiled)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(
                    dict(threads=args.threads, device=device.type, machine=machine, profile=rows),
                    fh,
                    indent=1,
                )
        return rows
    for n, h, b in cases:
        methods = make_methods(pend, n, h, b, device, not args.no_compile)
        if args.draws:
            methods.update(draw_avenues(pend, n, h, b, device, not args.no_compile))
        if args.only:
            unknown = set(args.only) - set(methods)
            if unknown:
                raise SystemExit(
                    f"--only: no entries {sorted(unknown)}; the entries are {sorted(methods)}"
                )
            methods = {
                k: v for k, v in methods.items() if k in args.only or k in ("MPPI", "MPPI compiled")
            }
        x = initial_state(b, device)
        t0 = time.perf_counter()
        for name in COMPILED:
            if name in methods:
                methods[name](x)  # compile outside the timed loop
        compile_s = time.perf_counter() - t0
        if args.closed_loop:
            funcs = {name: (lambda c=c: c(x)) for name, c in methods.items()}
        else:
            funcs = {name: (lambda c=c: (c.reset(), c(x))) for name, c in methods.items()}
        funcs["bare dynamics"] = bare_dynamics(pend, n, h, b, device)
        if args.decompose:
            funcs.update(decomposition(pend, n, h, b, device))
        peer = pytorch_mppi_command(pend, n, h, b, device)
        if peer is not None:
            funcs["pytorch-mppi command()"] = peer
        t0 = time.perf_counter()
        samples = time_round_robin(funcs, args.reps, args.warmup, sync, clock)
        ms = {k: statistics.median(v) * 1e3 for k, v in samples.items()}
        print(
            f"\n#### Pendulum, N={n}, H={h}, B={b}, float32, {device.type}, "
            f"{args.threads} thread(s), {args.clock} clock, "
            f"{'closed loop' if args.closed_loop else 'each call from the reset plan'}, "
            f"median of {args.reps} (measured in {time.perf_counter() - t0:.0f} s"
            + (f"; compiling took {compile_s:.0f} s" if not args.no_compile else "")
            + ")\n"
        )
        print(
            "| method | ms per call | vs MPPI, same mode (paired) "
            "| vs bare eager dynamics (paired) | vs pytorch-mppi command() (paired) |"
        )
        print("|---|---:|---:|---:|---:|")
        for name, v in ms.items():
            ref = "MPPI compiled" if name in COMPILED else "MPPI"
            row = dict(
                N=n,
                H=h,
                B=b,
                device=device.type,
                method=name,
                ms=v,
                reference=ref if name in methods else None,
                vs_mppi=paired(samples, name, ref) if name in methods else None,
                vs_bare=paired(samples, name, "bare dynamics"),
                vs_peer=paired(samples, name, "pytorch-mppi command()"),
            )
            rows.append(row)
            print(
                f"| {name} | {v:.3f} | {_fmt(row['vs_mppi'])} | {_fmt(row['vs_bare'], 2)} | "
                f"{_fmt(row['vs_peer'])} |"
            )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                dict(
                    threads=args.threads,
                    reps=args.reps,
                    device=device.type,
                    clock=args.clock,
                    closed_loop=args.closed_loop,
                    machine=machine,
                    rows=rows,
                ),
                fh,
                indent=1,
            )
    return rows


if __name__ == "__main__":
    main()
