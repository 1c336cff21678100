"""Cost of one planning step of a study episode per env, to size a study's budget.

For each env and sample count N (horizon H), one LP-MPPI controller (the registry's default
parameters) plans a short closed-loop episode exactly as a gym-study worker does
(``experiments.episode.run_episode`` on ``make_task(env, mujoco_threads=1)``, one torch
thread). Envs and N are measured interleaved, repetition by repetition, so load from other
processes hits them alike. Reported per planning step: median wall time and mean CPU time of
this process (on a machine shared with other jobs the CPU time is the budget a worker needs; the
wall time is what it took now), and each cell's ratio to the first env at the same N.

    python -m benchmarks.plan_step [--envs HalfCheetah-v5 Ant-v5 Humanoid-v5] [--num-samples 30 100]
                                   [--horizon 15] [--steps 10] [--reps 3] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def measure(envs, num_samples, horizon: int, steps: int, reps: int) -> list[dict]:
    """Rows ``{env, N, H, wall_ms, cpu_ms, steps}`` (median wall / mean CPU ms per planning
    step)."""
    import torch

    from experiments.episode import run_episode
    from experiments.methods import Context, resolve_params
    from experiments.studies.base import controller_for
    from experiments.tasks import make_task

    torch.set_num_threads(1)
    tasks = {e: make_task(e, mujoco_threads=1) for e in envs}
    wall = {(e, n): [] for e in envs for n in num_samples}
    cpu = {(e, n): [] for e in envs for n in num_samples}
    try:
        for rep in range(reps):
            for n in num_samples:
                for e in envs:
                    task = tasks[e]
                    params = resolve_params("LP-MPPI", {}, Context(task.dt, horizon))
                    ctrl = controller_for(task, "LP-MPPI", params, horizon, n, seed=rep)
                    c0 = time.process_time()
                    res = run_episode(task, ctrl, steps, seed=rep)
                    cpu[(e, n)].append((time.process_time() - c0) * 1e3 / max(res.steps, 1))
                    wall[(e, n)].extend(res.plan_ms.tolist())
    finally:
        for t in tasks.values():
            t.close()
    return [
        dict(
            env=e,
            N=n,
            H=horizon,
            wall_ms=float(np.median(wall[(e, n)])),
            cpu_ms=float(np.mean(cpu[(e, n)])),
            steps=len(wall[(e, n)]),
        )
        for n in num_samples
        for e in envs
    ]


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.plan_step",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--envs",
        nargs="+",
        default=["HalfCheetah-v5", "Ant-v5", "Humanoid-v5"],
        help="tasks; ratios are relative to the first",
    )
    p.add_argument("--num-samples", nargs="+", type=int, default=[30, 100], help="sample counts N")
    p.add_argument("--horizon", type=int, default=15, help="planning horizon H")
    p.add_argument("--steps", type=int, default=10, help="control steps per repetition")
    p.add_argument("--reps", type=int, default=3, help="repetitions (episodes) per env and N")
    p.add_argument("--json", default=None, help="also write the rows to this file")
    a = p.parse_args(argv)
    for name in ("horizon", "steps", "reps"):
        if getattr(a, name) < 1:
            p.error(f"--{name} must be >= 1, got {getattr(a, name)}")
    rows = measure(a.envs, a.num_samples, a.horizon, a.steps, a.reps)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"LP-MPPI planning step, H={a.horizon}, 1 MuJoCo thread, 1 torch thread, "
        f"{a.reps} x {a.steps} steps per cell, {os.cpu_count()} CPUs, load average at the end "
        f"{load:.1f}"
    )
    print(f"{'env':<16}{'N':>5}{'wall ms':>10}{'CPU ms':>10}{'CPU / ' + a.envs[0]:>24}")
    first = {r["N"]: r for r in rows if r["env"] == a.envs[0]}
    for r in rows:
        r["cpu_ratio"] = r["cpu_ms"] / first[r["N"]]["cpu_ms"]
        print(
            f"{r['env']:<16}{r['N']:>5}{r['wall_ms']:>10.1f}{r['cpu_ms']:>10.1f}{r['cpu_ratio']:>24.2f}"
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "load_average": load, "cpus": os.cpu_count()}, f, indent=2)
    return rows


if __name__ == "__main__":
    main()
