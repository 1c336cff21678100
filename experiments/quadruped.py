"""One closed-loop quadruped episode from the command line (the ``quadruped`` study's building block).

    python -m experiments.quadruped --robot go2 --method LP-Dial-MPC --steps 100 [--set cutoff_hz=4]
    MUJOCO_GL=egl python -m experiments.quadruped --robot aliengo --frames walk.png   # + a frame strip (or .gif)

The task is :class:`experiments.tasks.quadruped.QuadrupedTask`, the planner the registry's
``Dial-MPC`` / ``Colored Dial-MPC`` / ``LP-Dial-MPC`` (:mod:`experiments.methods`) with the paper's
settings (H = 16, N = 256, 2 diffusion iterations, 10 on the first step, temperature 0.05,
factors 0.9 / 0.5), the loop :func:`experiments.episode.run_episode`.
"""

from __future__ import annotations

import argparse

import numpy as np

__all__ = ["main"]


def main(argv=None) -> int:
    from experiments.methods import DIAL_METHOD_NAMES

    p = argparse.ArgumentParser(prog="python -m experiments.quadruped", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robot", default="go2", choices=["go2", "aliengo"])
    p.add_argument("--method", default="LP-Dial-MPC", choices=list(DIAL_METHOD_NAMES))
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--num-samples", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="MuJoCo rollout threads")
    p.add_argument("--set", dest="params", action="append", default=[], metavar="NAME=VALUE",
                   help="planner parameter, e.g. --set cutoff_hz=4 --set order=3 (see python -m experiments list)")
    p.add_argument("--frames", metavar="PATH", help="render the episode offscreen: a frame strip (.png) or a .gif")
    p.add_argument("--frame-every", type=int, default=10, help="steps between frames (default 10 = 0.2 s)")
    args = p.parse_args(argv)
    params = {}
    for item in args.params:
        k, sep, v = item.partition("=")
        if not sep:
            p.error(f"--set expects NAME=VALUE, got {item!r}")
        params[k] = float(v)

    from experiments.episode import run_episode
    from experiments.studies.base import controller_for
    from experiments.tasks import make_task
    from experiments.tasks.quadruped import render_frames, save_strip

    task = make_task(args.robot, mujoco_threads=args.threads)
    try:
        ctrl = controller_for(task, args.method, params, 16, args.num_samples, args.seed, iterations=2,
                              first_iterations=10, traj_factor=0.5, horizon_factor=0.9)
        ep = run_episode(task, ctrl, args.steps, args.seed, progress=True)
    finally:
        task.close()
    fallen = np.flatnonzero(ep.info["fallen"])
    print(f"{args.robot} {args.method} {params}: mean reward {np.mean(ep.rewards):.4f}, distance "
          f"{ep.info['base'][-1, 0]:.2f} m, first termination {int(fallen[0]) if len(fallen) else None}, "
          f"MSSD {ep.mssd:.4f}, {np.mean(ep.plan_ms):.0f} ms/step")
    if args.frames:
        frames = render_frames(args.robot, ep.actions, args.frame_every)
        save_strip(frames, args.frames, args.frame_every * task.dt,
                   f"{args.robot}, {args.method}: mean reward {np.mean(ep.rewards):.3f}")
        print(f"frames: {args.frames}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
