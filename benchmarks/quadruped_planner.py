"""Planning-step time of Dial-MPC / LP-Dial-MPC on the Go2 against the bare threaded rollout of
the same controls.

For each planner (N = 256, H = 16, 2 iterations, B = 1 by default):

* ``planner``: median wall time of one ``controller(state)`` call (2 annealed draws, clipping, 2
  threaded rollouts with the rewards recomputed from states and sensors, weights, updates, shift);
* ``bare``: the same number of ``mujoco.rollout`` calls on the same thread pool over the very
  joint targets the planner just rolled out, from the same state, computing nothing else: the
  physics floor.

Both are measured interleaved, repetition by repetition, in one run, so load from other processes
hits them alike; the table reports medians, the ratio planner / bare and the control rate
``1000 / planner ms`` [Hz] the planner reaches on the machine it runs on (the header names its
CPU model and the date).

    python -m benchmarks.quadruped_planner [--robot go2] [--reps 7] [--threads 2] \
        [--num-samples 256]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from benchmarks.mujoco_rollout import platform_line


class _Recorder:
    """Trajectory model that remembers every control batch it evaluated in the last plan."""

    def __init__(self, model):
        self.model = model
        self.dt, self.nu = model.dt, model.nu
        self.batches = []

    def rollout(self, state, U):
        self.batches.append(U.detach().double().numpy().copy())
        return self.model.rollout(state, U)


def _bare(model, state: np.ndarray, U: np.ndarray, outputs) -> None:
    """The floor: one threaded ``mujoco.rollout`` of ``U (1, N, H, 12)`` mapped to joint targets
    (:meth:`QuadrupedModel.simulate`, into preallocated ``outputs``)."""
    model.simulate(state, U, out=outputs)


def main(argv=None) -> list[dict]:
    from experiments.studies.quadruped import QuadrupedConfig

    cfg = QuadrupedConfig()  # the quadruped planners' settings live in the study's config
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.quadruped_planner",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--robot", default="go2")
    p.add_argument("--methods", nargs="+", default=["Dial-MPC", "LP-Dial-MPC"])
    p.add_argument("--num-samples", type=int, default=cfg.num_samples)
    p.add_argument("--horizon", type=int, default=cfg.horizon)
    p.add_argument("--iterations", type=int, default=cfg.iterations)
    p.add_argument("--reps", type=int, default=7)
    p.add_argument(
        "--warmup",
        type=int,
        default=2,
        help="planning steps walked before timing (from the home pose)",
    )
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    from experiments.methods import build_controller
    from torch_lpmppi.models.quadruped import QuadrupedEnv, QuadrupedModel

    model = QuadrupedModel(args.robot, num_threads=args.threads)
    rec = _Recorder(model)
    env = QuadrupedEnv(args.robot)
    ctrls = {
        m: build_controller(
            m,
            {"temperature": cfg.temperature},
            model=rec,
            nu=12,
            horizon=args.horizon,
            num_samples=args.num_samples,
            dt=model.dt,
            u_min=-1.0,
            u_max=1.0,
            seed=0,
            iterations=args.iterations,
            first_iterations=args.iterations,
            traj_factor=cfg.traj_factor,
            horizon_factor=cfg.horizon_factor,
        )
        for m in args.methods
    }
    rows_h = args.horizon * model.task.substeps
    outputs = (
        np.empty((args.num_samples, rows_h, model.nstate)),
        np.empty((args.num_samples, rows_h, model.mj_model.nsensordata)),
    )
    times = {m: {"planner": [], "bare": []} for m in args.methods}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    env.reset()
    for _ in range(args.warmup):  # a state a few steps into the walk
        a = ctrls[args.methods[0]](torch.from_numpy(env.get_state()[None]))[0].double().numpy()
        env.step(a)
    state = env.get_state()[None]
    for _ in range(args.reps):
        for m in args.methods:
            rec.batches.clear()
            t0 = time.perf_counter()
            ctrls[m](torch.from_numpy(state))
            times[m]["planner"].append(time.perf_counter() - t0)
            batches = list(rec.batches)
            t0 = time.perf_counter()
            for U in batches:
                _bare(model, state, U, outputs)
            times[m]["bare"].append(time.perf_counter() - t0)
    rows = []
    print(
        f"{args.robot}: N={args.num_samples}, H={args.horizon}, {args.iterations} iterations, B=1, "
        f"{args.threads} MuJoCo "
        f"threads, {platform_line()}, load average at start {load:.1f} "
        "(absolute times vary with the load, ratios less)"
    )
    print(f"{'planner':<14}{'planner ms':>12}{'bare ms':>10}{'ratio':>8}{'rate Hz':>9}")
    for m in args.methods:
        pl, bare = 1e3 * np.median(times[m]["planner"]), 1e3 * np.median(times[m]["bare"])
        paired = float(np.median(np.asarray(times[m]["planner"]) / np.asarray(times[m]["bare"])))
        rows.append(
            dict(
                method=m,
                planner_ms=pl,
                bare_ms=bare,
                ratio=pl / bare,
                paired_ratio=paired,
                rate_hz=1e3 / pl,
            )
        )
        print(
            f"{m:<14}{pl:>12.1f}{bare:>10.1f}{pl / bare:>8.3f}{1e3 / pl:>9.2f}"
            f"   (paired ratio {paired:.3f})"
        )
    model.close()
    return rows


if __name__ == "__main__":
    main()
