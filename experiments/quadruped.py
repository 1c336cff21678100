"""The quadruped task of the ``quadruped`` study: Dial-MPC and its LP / colored variants walking a
simulated Unitree Go2 (or the Aliengo, the MAB Silver Badger's stand-in) in closed loop.

The planner rolls out :class:`torch_lpmppi.models.quadruped.QuadrupedModel`; the "real" robot is a
separate :class:`~torch_lpmppi.models.quadruped.QuadrupedEnv` (the same physics, so the model is
exact). Episodes run their full length as in the public Dial-MPC loop, which never stops at a
termination; the steps on which the env flags one are counted (``terminated_steps``) and the
first is reported (``first_termination``).

``python -m experiments.quadruped --robot go2 --method LP-Dial-MPC --steps 100 [--frames strip.png]``
runs one episode (and renders it: ``MUJOCO_GL=egl`` gives an offscreen context with Mesa here).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import torch

import torch_lpmppi as lp
from torch_lpmppi.models.quadruped import QuadrupedEnv, QuadrupedModel, get_task

__all__ = ["METHODS", "SEARCH_SPACES", "DEFAULTS", "QuadEpisode", "build_planner", "run_episode", "render_frames",
           "save_strip", "main"]

METHODS = ("Dial-MPC", "Colored Dial-MPC", "LP-Dial-MPC")
#: Optuna search spaces ``{name: (kind, low, high, log)}`` of the tuned methods.
SEARCH_SPACES = {
    "Dial-MPC": {"sigma": ("float", 0.1, 3.0, True), "num_nodes": ("int", 3, 9, False)},
    "Colored Dial-MPC": {"sigma": ("float", 0.1, 3.0, True), "beta": ("float", 0.0, 4.0, False)},
}
#: Parameters when not tuned (Dial-MPC: the public code's; LP: sigma 1 as Dial-MPC's default).
DEFAULTS = {
    "Dial-MPC": {"sigma": 1.0, "num_nodes": 5},
    "Colored Dial-MPC": {"sigma": 1.0, "beta": 1.0},
    "LP-Dial-MPC": {"sigma": 1.0, "cutoff_hz": 3.0, "order": 2},
}


def build_planner(method: str, params: Mapping[str, Any], model: QuadrupedModel, *, horizon: int = 16,
                  num_samples: int = 256, iterations: int = 2, first_iterations: int = 10, temperature: float = 0.05,
                  traj_factor: float = 0.5, horizon_factor: float = 0.9, seed: int = 0) -> lp.DialMPC:
    """The planner ``method`` with ``params`` (missing ones from :data:`DEFAULTS`) on ``model``."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    p = {**DEFAULTS[method], **dict(params)}
    unknown = set(p) - set(DEFAULTS[method])
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)} for {method}; known: {sorted(DEFAULTS[method])}")
    dt = model.dt
    if method == "Dial-MPC":
        sampler = lp.NodeSpline(p["sigma"], num_nodes=int(p["num_nodes"]), degree=2, dt=dt)
    elif method == "Colored Dial-MPC":
        sampler = lp.Colored(p["sigma"], p["beta"], dt=dt)
    else:
        sampler = lp.LowPass(p["sigma"], p["cutoff_hz"], int(p["order"]), dt)
    return lp.DialMPC(model=model, sampler=sampler, nu=model.nu, horizon=horizon, num_samples=num_samples,
                      iterations=iterations, first_iterations=first_iterations, temperature=temperature,
                      traj_factor=traj_factor, horizon_factor=horizon_factor, u_min=-1.0, u_max=1.0, seed=seed)


@dataclass
class QuadEpisode:
    """One closed-loop episode.

    Attributes
    ----------
    rewards : (T,)
    actions : (T, 12)
        Applied actions in [-1, 1].
    feet_z, feet_target : (T, 4)
        Foot heights after each step and the trot schedule's targets (FL, FR, RL, RR).
    base : (T, 3)
        Base position after each step.
    plan_ms : (T,)
        Wall time of each planning call.
    first_termination : int or None
        First step whose state the env flags as terminated.
    terminated_steps : int
        Number of such steps.
    """

    rewards: np.ndarray
    actions: np.ndarray
    feet_z: np.ndarray
    feet_target: np.ndarray
    base: np.ndarray
    plan_ms: np.ndarray
    first_termination: int | None
    terminated_steps: int

    @property
    def mean_reward(self) -> float:
        return float(np.mean(self.rewards))

    @property
    def mssd(self) -> float:
        return lp.metrics.mssd(self.actions, dt=1.0) if len(self.actions) >= 3 else float("nan")

    @property
    def msgfd(self) -> float:
        return lp.metrics.msgfd(self.actions) if len(self.actions) >= 11 else float("nan")


def run_episode(env: QuadrupedEnv, controller: lp.DialMPC, steps: int, seed: int, progress: bool = False) -> QuadEpisode:
    """Reset env and controller (``seed``), then plan and act for ``steps`` steps."""
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    env.reset(seed=seed)
    controller.reset(seed)
    out = {k: [] for k in ("rewards", "actions", "feet_z", "feet_target", "base", "plan_ms")}
    first, count = None, 0
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=steps, desc=f"{env.task.name} seed={seed}", leave=False)
    try:
        for k in range(steps):
            state = torch.from_numpy(env.get_state()[None])
            t0 = time.perf_counter()
            a = controller(state)[0].detach().to(torch.float64).numpy().copy()
            out["plan_ms"].append((time.perf_counter() - t0) * 1e3)
            obs, r, term, _, info = env.step(a)
            for name, v in (("rewards", r), ("actions", a), ("feet_z", info["feet_z"]),
                            ("feet_target", info["feet_target"]), ("base", obs[:3])):
                out[name].append(v)
            if term:
                count += 1
                first = k if first is None else first
            if bar is not None:
                bar.update(1)
                bar.set_postfix(r=f"{np.mean(out['rewards']):.3f}", x=f"{obs[0]:.2f}", ms=f"{out['plan_ms'][-1]:.0f}")
    finally:
        if bar is not None:
            bar.close()
    arr = {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}
    return QuadEpisode(first_termination=first, terminated_steps=count, **arr)


def render_frames(task, actions: np.ndarray, every: int = 10, size=(240, 320)) -> list[np.ndarray]:
    """Replay ``actions (T, 12)`` in a fresh env (the physics is deterministic) and render every
    ``every``-th step from the side, the camera following the base. Needs an OpenGL context:
    ``MUJOCO_GL=egl`` works with Debian's Mesa (software) here."""
    import mujoco

    env = QuadrupedEnv(task)
    env.reset()
    renderer = mujoco.Renderer(env.model, *size)
    cam = mujoco.MjvCamera()
    cam.distance, cam.azimuth, cam.elevation = 1.2, 90.0, -12.0
    frames = []
    try:
        for k, a in enumerate(actions):
            env.step(a)
            if k % every == every - 1:
                cam.lookat[:] = (env.data.qpos[0], env.data.qpos[1], 0.2)
                renderer.update_scene(env.data, camera=cam)
                frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return frames


def save_strip(frames: list[np.ndarray], path: str, dt_frame: float, title: str = "") -> None:
    """A row of frames as one PNG (and, for a ``.gif`` path, an animation instead)."""
    if path.endswith(".gif"):
        from PIL import Image

        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(1000 * dt_frame), loop=0)
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(frames), figsize=(1.6 * len(frames), 1.5), squeeze=False)
    for i, (ax, f) in enumerate(zip(axes[0], frames)):
        ax.imshow(f)
        ax.set_axis_off()
        ax.set_title(f"{(i + 1) * dt_frame:.1f} s", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.quadruped", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robot", default="go2", choices=["go2", "aliengo"])
    p.add_argument("--method", default="LP-Dial-MPC", choices=list(METHODS))
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--num-samples", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="MuJoCo rollout threads")
    p.add_argument("--set", dest="params", action="append", default=[], metavar="NAME=VALUE",
                   help="planner parameter, e.g. --set cutoff_hz=4 --set order=3")
    p.add_argument("--frames", metavar="PATH", help="also render the episode: a frame strip (.png) or an animation (.gif)")
    p.add_argument("--frame-every", type=int, default=10, help="steps between frames (default 10 = 0.2 s)")
    args = p.parse_args(argv)
    params = {}
    for item in args.params:
        k, _, v = item.partition("=")
        params[k] = float(v)
    task = get_task(args.robot)
    model = QuadrupedModel(task, num_threads=args.threads)
    ctrl = build_planner(args.method, params, model, num_samples=args.num_samples, seed=args.seed)
    ep = run_episode(QuadrupedEnv(task, max_steps=args.steps), ctrl, args.steps, args.seed, progress=True)
    print(f"{args.robot} {args.method} {params}: mean reward {ep.mean_reward:.4f}, distance {ep.base[-1, 0]:.2f} m, "
          f"first termination {ep.first_termination}, MSSD {ep.mssd:.4f}, {np.mean(ep.plan_ms):.0f} ms/step")
    model.close()
    if args.frames:
        frames = render_frames(task, ep.actions, args.frame_every)
        save_strip(frames, args.frames, args.frame_every * task.dt,
                   f"{args.robot}, {args.method} {params or ''}: mean reward {ep.mean_reward:.3f}")
        print(f"frames: {args.frames}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
