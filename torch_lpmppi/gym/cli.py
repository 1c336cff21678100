"""``python -m torch_lpmppi.gym ENV``: one episode of a planner in a Gymnasium env, a plot, a video.

Examples::

    python -m torch_lpmppi.gym Swimmer-v5 --planner lpmppi --steps 200 --param cutoff_hz=3
    MUJOCO_GL=egl python -m torch_lpmppi.gym HalfCheetah-v5 --planner mppi --samples 64 --out runs/

Writes ``<out>/<env>_<planner>_seed<seed>.png`` (controls and reward over time) and, where
MuJoCo can render offscreen (``MUJOCO_GL=egl`` or ``osmesa`` without a display), an ``.mp4``
(``.gif`` without ffmpeg) of the episode replayed from its actions.
"""

from __future__ import annotations

import argparse
import ast
import os
import sys
from pathlib import Path

import numpy as np

from .agent import _RENDER_KWARGS

__all__ = ["main", "plot_episode", "render_episode"]


def _param(text: str) -> tuple[str, object]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(
            f"--param takes NAME=VALUE (e.g. cutoff_hz=3), got {text!r}"
        )
    name, value = text.split("=", 1)
    try:
        return name.strip(), ast.literal_eval(value.strip())
    except (ValueError, SyntaxError):
        return name.strip(), value.strip()


def _parser() -> argparse.ArgumentParser:
    from .agent import PLANNERS

    p = argparse.ArgumentParser(
        prog="python -m torch_lpmppi.gym",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "env",
        help="Gymnasium id with an exact model (Ant-v5, HalfCheetah-v5, Hopper-v5, Humanoid-v5, "
        "Swimmer-v5, Walker2d-v5)",
    )
    p.add_argument(
        "--planner", default="lpmppi", choices=sorted(PLANNERS), help="default: %(default)s"
    )
    p.add_argument(
        "--horizon", type=int, default=15, help="planning horizon H (default: %(default)s)"
    )
    p.add_argument(
        "--samples", type=int, default=100, help="samples N per plan (default: %(default)s)"
    )
    p.add_argument(
        "--temperature", type=float, default=0.01, help="MPPI temperature (default: %(default)s)"
    )
    p.add_argument("--steps", type=int, default=200, help="most env steps (default: %(default)s)")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the env and the planner (default: %(default)s)"
    )
    p.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a planner or sampler parameter, repeatable (sigma=0.5, cutoff_hz=3, order=2, ...)",
    )
    p.add_argument("--device", default=None, help="torch device of the planner (default: cpu)")
    p.add_argument(
        "--threads", type=int, default=None, help="MuJoCo rollout threads (default: all CPUs)"
    )
    p.add_argument(
        "--out", default=".", help="folder of the plot and the video (default: %(default)s)"
    )
    p.add_argument("--no-video", action="store_true", help="do not render a video")
    return p


def plot_episode(episode, dt: float, path, title: str = "") -> Path:
    """Plot the controls and the reward of an :class:`~torch_lpmppi.gym.Episode` over time.

    Parameters
    ----------
    episode : Episode
    dt : float
        Seconds per step (the time axis).
    path : str or Path
        PNG to write.
    title : str

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(episode.steps) * dt
    nu = episode.actions.shape[1]
    rows = nu if nu <= 8 else 1  # one panel per control, or all in one for large nu
    fig, axes = plt.subplots(
        rows + 1,
        1,
        figsize=(8, 1.6 + 0.9 * (rows + 1)),
        sharex=True,
        height_ratios=[1] * rows + [1.3],
        squeeze=False,
    )
    axes = axes[:, 0]
    for d in range(nu):
        ax = axes[d if rows > 1 else 0]
        ax.plot(t, episode.actions[:, d], lw=0.9, color=f"C{d % 10}")
        ax.set_ylabel(f"u[{d}]" if rows > 1 else "controls", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[-1].plot(t, episode.rewards, lw=0.9, color="k")
    axes[-1].set_ylabel("reward", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    axes[-1].tick_params(labelsize=7)
    axes[0].set_title(
        f"{title}\nreturn {episode.total_return:.1f} in {episode.steps} steps, "
        f"MSSD {episode.mssd:.3g}, MSGFD {episode.msgfd:.3g}",
        fontsize=9,
    )
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def render_episode(env_id: str, env_kwargs: dict, episode, path, size=(240, 320)) -> Path:
    """Replay an episode's actions in a fresh env, render it offscreen and write a video.

    The MuJoCo physics is deterministic, so the replay from ``env.reset(seed=episode.seed)`` is
    the episode (checked: the replayed rewards must equal the recorded ones).

    Parameters
    ----------
    env_id : str
    env_kwargs : dict
        The env's ``gymnasium.make`` kwargs.
    episode : Episode
    path : str or Path
        ``.mp4`` (needs ``imageio-ffmpeg``; otherwise a ``.gif`` is written next to it).
    size : (height, width)

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    RuntimeError
        If MuJoCo cannot render (no OpenGL context: set ``MUJOCO_GL=egl`` or ``osmesa``), or
        the replay differs from the episode.
    """
    import imageio.v2 as imageio

    from ..models.gym_env import gym_make

    gl = os.environ.get("MUJOCO_GL", "").lower()
    if sys.platform.startswith("linux") and gl in ("", "glfw") and not os.environ.get("DISPLAY"):
        # GLFW without a display aborts the interpreter inside MuJoCo: refuse before trying
        raise RuntimeError(
            f"MuJoCo cannot render here (MUJOCO_GL={gl or 'unset'} needs a display, and there is "
            "none); set MUJOCO_GL=egl or MUJOCO_GL=osmesa before mujoco is imported"
        )
    import mujoco

    kw = {k: v for k, v in env_kwargs.items() if k not in _RENDER_KWARGS}
    env = gym_make(env_id, **kw)
    u = env.unwrapped
    renderer = None
    try:
        try:
            renderer = mujoco.Renderer(u.model, *size)
        except Exception as exc:  # OpenGL contexts fail in many ways (FatalError, RuntimeError)
            raise RuntimeError(
                f"MuJoCo cannot render here (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: {exc}); "
                "set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
            ) from exc
        cam = mujoco.MjvCamera()  # follows the robot's root body, from the side and above
        cam.type, cam.trackbodyid = mujoco.mjtCamera.mjCAMERA_TRACKING, 1
        own = getattr(getattr(u, "mujoco_renderer", None), "default_cam_config", None) or {}
        cam.distance, cam.elevation, cam.azimuth = float(own.get("distance", 4.0)), -20.0, 90.0
        env.reset(seed=episode.seed)

        def frame():
            renderer.update_scene(u.data, camera=cam)
            return renderer.render().copy()

        frames, rewards = [frame()], []
        for a in episode.actions:
            rewards.append(env.step(a)[1])
            frames.append(frame())
    finally:
        if renderer is not None:
            renderer.close()
        env.close()
    if not np.allclose(rewards, episode.rewards, rtol=0, atol=1e-9):
        raise RuntimeError("the replayed episode differs from the recorded one; no video written")
    fps = round(1.0 / float(u.dt))
    path = Path(path)
    try:
        imageio.mimsave(path, frames, fps=fps, macro_block_size=1)
    except Exception:  # no ffmpeg: a GIF instead
        path = path.with_suffix(".gif")
        imageio.mimsave(path, frames, duration=1000.0 / fps, loop=0)
    return path


def main(argv=None) -> int:
    """Run the command line; returns the exit status."""
    args = _parser().parse_args(argv)
    if (
        not args.no_video
        and sys.platform.startswith("linux")
        and not os.environ.get("DISPLAY")
        and "mujoco" not in sys.modules
    ):
        os.environ.setdefault(
            "MUJOCO_GL", "egl"
        )  # offscreen; must be set before mujoco is imported
    import torch_lpmppi as lp
    from ..models.gym_env import gym_make

    try:
        env = gym_make(args.env)
    except Exception as exc:
        print(f"error: cannot make env {args.env!r}: {exc}", file=sys.stderr)
        return 2
    params = dict(args.param)
    params.setdefault("temperature", args.temperature)
    try:
        agent = lp.gym.Agent.from_env(
            env,
            args.planner,
            horizon=args.horizon,
            num_samples=args.samples,
            seed=args.seed,
            device=args.device,
            num_threads=args.threads,
            **params,
        )
    except ValueError as exc:
        env.close()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    dt = float(env.unwrapped.dt)
    try:
        ep = lp.gym.run_episode(
            agent,
            env,
            seed=args.seed,
            max_steps=args.steps,
            progress=True,
            desc=f"{args.env} {args.planner}",
        )
    finally:
        agent.close()
        env.close()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{args.env}_{args.planner}_seed{args.seed}"
    end = "terminated" if ep.terminated else "truncated" if ep.truncated else "step limit"
    print(
        f"{args.env} {args.planner}: return {ep.total_return:.2f} in {ep.steps} steps ({end}), "
        f"MSSD {ep.mssd:.4g}, "
        f"MSGFD {ep.msgfd:.4g}, {np.mean(ep.plan_ms):.1f} ms per plan"
    )
    title = f"{args.env}, {args.planner}, H={args.horizon}, N={args.samples}"
    try:
        print(f"plot: {plot_episode(ep, dt, out / f'{stem}.png', title)}")
    except ImportError:
        print("no plot: matplotlib is not installed (pip install matplotlib)")
    if args.no_video:
        return 0
    try:
        print(f"video: {render_episode(args.env, dict(env.spec.kwargs), ep, out / f'{stem}.mp4')}")
    except ImportError as exc:
        print(
            f"no video: {exc.name or 'imageio'} is not installed "
            "(pip install imageio imageio-ffmpeg)"
        )
    except RuntimeError as exc:
        print(f"no video: {exc}")
    return 0
