"""Which initial state of the Butterworth filter plans better: ``"zero"`` or ``"stationary"``?

``init="zero"`` (the paper's code) starts the filter at rest and rescales by one scalar, so the
first steps of every perturbation explore less than the last; ``init="stationary"`` samples the
filter as if it had run forever (every step has std sigma). This script runs both, side by side
with the same seeds, on the torch pendulum swing-up (cost per step, lower is better) and on
HalfCheetah-v5 with the env as the model (return, higher is better), and prints a table.

Usage::

    python -m experiments.lowpass_init [--pendulum-seeds 8] [--cheetah-seeds 3]
                                       [--cheetah-steps 200]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np
import torch
from experiments.progress import progress as tqdm

import torch_lpmppi as lp
from experiments.config import Config, Range, add_config_arguments, cli_overrides
from experiments.episode import run_episode
from experiments.tasks.pendulum import PendulumTask


def pendulum_cost(
    init: str, num_samples: int, cutoff_hz: float, seed: int, steps: int = 100
) -> float:
    """Mean cost per step of a ``steps``-step swing-up from hanging down (H=30, sigma=1, order 2).

    Parameters
    ----------
    init : {"zero", "stationary"}
        The low-pass filter's initial state.
    num_samples : int
        N.
    cutoff_hz : float
        Butterworth cutoff.
    seed : int
        Controller seed.
    steps : int
        Control steps.
    """
    task = PendulumTask(start=(math.pi, 0.0))
    ctrl = lp.LPMPPI(
        **task.controller_kwargs(),
        sigma=1.0,
        cutoff_hz=cutoff_hz,
        order=2,
        dt=task.dt,
        init=init,
        nu=1,
        horizon=30,
        num_samples=num_samples,
        u_min=task.u_min,
        u_max=task.u_max,
        seed=seed,
    )
    return -run_episode(task, ctrl, steps, seed).total_return / steps


def cheetah_return(init: str | None, cutoff_hz: float, seed: int, steps: int, task) -> float:
    """Return of one HalfCheetah-v5 episode (N=50, H=20, temperature 0.3, sigma 0.8, order 2).

    Parameters
    ----------
    init : {"zero", "stationary"} or None
        The low-pass filter's initial state; None: MPPI (white noise).
    cutoff_hz : float
        Butterworth cutoff (unused for MPPI).
    seed : int
        Episode and controller seed.
    steps : int
        Control steps.
    task : experiments.tasks.mujoco.MujocoTask
        The HalfCheetah-v5 task.
    """
    sampler = lp.White(0.8) if init is None else lp.LowPass(0.8, cutoff_hz, 2, task.dt, init=init)
    ctrl = lp.MPPI(
        **task.controller_kwargs(),
        sampler=sampler,
        nu=task.nu,
        horizon=20,
        num_samples=50,
        temperature=0.3,
        u_min=task.u_min,
        u_max=task.u_max,
        seed=seed,
    )
    return run_episode(task, ctrl, steps, seed).total_return


@dataclass
class LowpassInitConfig(Config):
    """Budget of the comparison; its fields are the command line."""

    pendulum_seeds: Annotated[int, Range(1)] = 8
    """Controller seeds per pendulum setting."""
    cheetah_seeds: Annotated[int, Range(0)] = 3
    """HalfCheetah-v5 episodes per setting (0: skip HalfCheetah)."""
    cheetah_steps: Annotated[int, Range(1)] = 200
    """Steps per HalfCheetah-v5 episode."""


def main(argv=None):
    """Print the comparison table (see the module docstring)."""
    p = argparse.ArgumentParser(
        prog="python -m experiments.lowpass_init",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--no-progress", action="store_true", help="hide the progress bars (default: shown)"
    )
    add_config_arguments(p, LowpassInitConfig)
    parsed = p.parse_args(argv)
    args = LowpassInitConfig(**cli_overrides(parsed, LowpassInitConfig))
    torch.set_num_threads(1)
    print("| problem | setting | zero | stationary |\n|---|---|---:|---:|")
    for n in (8, 32):
        for fc in (1.0, 3.0):
            res = {
                init: [pendulum_cost(init, n, fc, s) for s in range(args.pendulum_seeds)]
                for init in ("zero", "stationary")
            }
            print(
                f"| pendulum, cost/step (lower is better), {args.pendulum_seeds} seeds | "
                f"N={n}, cutoff {fc:g} Hz | "
                f"{np.mean(res['zero']):.3f} | {np.mean(res['stationary']):.3f} |",
                flush=True,
            )
    if args.cheetah_seeds > 0:
        from experiments.tasks import make_task

        task = make_task("HalfCheetah-v5", mujoco_threads=1)
        seeds = range(args.cheetah_seeds)
        mppi = [
            cheetah_return(None, 0.0, s, args.cheetah_steps, task)
            for s in tqdm(seeds, desc="MPPI", disable=parsed.no_progress)
        ]
        for fc in (3.0, 5.0):
            res = {
                init: [
                    cheetah_return(init, fc, s, args.cheetah_steps, task)
                    for s in tqdm(seeds, desc=f"{init} {fc:g} Hz", disable=parsed.no_progress)
                ]
                for init in ("zero", "stationary")
            }
            print(
                f"| HalfCheetah-v5 return (higher is better), {args.cheetah_seeds} seeds x "
                f"{args.cheetah_steps} steps "
                f"(MPPI: {np.mean(mppi):.1f} +- {np.std(mppi):.1f}) | cutoff {fc:g} Hz | "
                f"{np.mean(res['zero']):.1f} +- {np.std(res['zero']):.1f} | "
                f"{np.mean(res['stationary']):.1f} +- {np.std(res['stationary']):.1f} |",
                flush=True,
            )
        task.close()


if __name__ == "__main__":
    main()
