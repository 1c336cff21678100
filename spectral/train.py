"""Train an SB3 agent on a Gymnasium MuJoCo env with rl-zoo3's published hyperparameters.

Usage::

    python -m spectral.train --algo sac --env Ant-v5 --steps 200000 --max-minutes 32 \
        --out spectral/policies/Ant-v5

The hyperparameters are read at run time from the installed ``rl_zoo3`` package
(``rl_zoo3/hyperparams/<algo>.yml``); an ``-vN`` env without an entry falls back to the
newest lower version that has one (rl-zoo3 publishes ``-v4`` entries, which serve ``-v5``).

The output folder receives ``<env>.zip`` (SB3 ``model.save``; the replay buffer is not
included), ``vecnormalize.pkl`` when the zoo config normalises observations, ``config.yml``
(the zoo hyperparameters used, in the zoo's own format) and ``<env>.json`` (algorithm, steps
actually done, seed, wall time, evaluation return).

A long run can be split over several invocations, each resuming where the last stopped::

    python -m spectral.train --algo sac --env Ant-v5 --max-minutes 150 --resume \
        --checkpoint-minutes 20 --out spectral/policies/Ant-v5

``--resume`` continues from ``<out>/<env>.zip`` (steps, optimiser state, entropy coefficient,
VecNormalize statistics) towards the same total. The model is saved every
``--checkpoint-minutes``, at the wall-clock cap and on the first SIGINT or SIGTERM (``kill PID``
or Ctrl-C stops cleanly; a second signal stops at once), so only a hard kill loses work, at most
one interval.
Off-policy replay buffers (hundreds of MB; too large to commit) are saved beside a checkpoint
under ``--buffer-dir`` (default ``~/.cache/torch-lpmppi/replay``). When none is found on
resume, the buffer is refilled with ``--refill-steps`` transitions of the loaded policy's own
exploration actions (no gradient steps, not counted as training steps) before training continues,
and ``<env>.json`` records every such refill under ``"resumes"``. (Refilling with uniform random
actions, as at a first start, made a 661k-step Ant SAC agent's training return fall from 1315 to
about 0 within 50k steps: the critic relearnt from data no policy of its own would produce.)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import sys
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from .policies import atomic_write, evaluate, read_evaluations, with_evaluation

ALGOS = ("sac", "td3", "ppo", "tqc")  # tqc: sb3-contrib, the zoo's best on Humanoid

# Keys of the zoo yml that are not constructor arguments of the SB3 algorithm.
_NON_MODEL_KEYS = ("n_timesteps", "normalize", "n_envs", "noise_type", "noise_std", "env_kwargs")
_UNSUPPORTED_KEYS = (
    "env_wrapper",
    "vec_env_wrapper",
    "frame_stack",
    "callback",
    "monitor_kwargs",
    "replay_buffer_class",
    "replay_buffer_kwargs",
)


def zoo_hyperparams_path(algo: str) -> Path:
    """Path of the installed rl-zoo3 ``hyperparams/<algo>.yml`` file."""
    algo = _check_algo(algo)
    import rl_zoo3

    path = Path(rl_zoo3.__file__).resolve().parent / "hyperparams" / f"{algo}.yml"
    if not path.is_file():
        raise FileNotFoundError(f"rl_zoo3 has no hyperparameter file {path}")
    return path


def _check_algo(algo: str) -> str:
    a = str(algo).lower()
    if a not in ALGOS:
        raise ValueError(f"algo={algo!r} is not supported; allowed: {', '.join(ALGOS)}")
    return a


def zoo_hyperparams(algo: str, env_id: str) -> tuple[dict[str, Any], str]:
    """Read rl-zoo3's hyperparameters for ``env_id``.

    Returns ``(hyperparams, key)`` where ``key`` is the yml entry used (``env_id`` itself or the
    newest lower ``-vN`` version of the same env). Raises ValueError when none exists.
    """
    import yaml

    path = zoo_hyperparams_path(algo)
    with open(path) as f:
        table = yaml.safe_load(f)
    m = re.fullmatch(r"(.+)-v(\d+)", env_id)
    candidates = [env_id]
    if m:
        candidates += [f"{m.group(1)}-v{v}" for v in range(int(m.group(2)) - 1, -1, -1)]
    for key in candidates:
        if key in table:
            return dict(table[key]), key
    raise ValueError(f"env={env_id!r}: rl_zoo3 {path.name} has no entry for any of {candidates}")


def _schedule(value: Any):
    """zoo schedule strings 'lin_<x>' -> linear schedule from x to 0; numbers pass through."""
    if isinstance(value, str):
        kind, _, init = value.partition("_")
        if kind != "lin":
            raise ValueError(f"schedule {value!r} is not supported (only 'lin_<value>')")
        init = float(init)
        return lambda progress_remaining: progress_remaining * init
    return value


def build_model_kwargs(
    algo: str, hp: dict[str, Any], nu: int
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Turn a zoo hyperparameter dict into SB3 constructor kwargs.

    Returns ``(model_kwargs, extra)`` where ``extra`` holds ``normalize`` (dict of VecNormalize
    kwargs or None) and ``n_envs``.
    """
    import torch.nn as nn  # noqa: F401  (used by eval of policy_kwargs strings, as in the zoo)

    bad = [k for k in _UNSUPPORTED_KEYS if k in hp]
    if bad:
        raise ValueError(f"zoo hyperparameters use unsupported keys {bad}")
    kw = {k: v for k, v in hp.items() if k not in _NON_MODEL_KEYS}
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in kw:
            kw[key] = _schedule(kw[key])
    if isinstance(kw.get("train_freq"), list):
        kw["train_freq"] = tuple(kw["train_freq"])
    if isinstance(kw.get("policy_kwargs"), str):
        kw["policy_kwargs"] = eval(kw["policy_kwargs"], {"nn": nn, "dict": dict})  # zoo format
    if hp.get("noise_type") is not None:
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        std = float(hp["noise_std"]) * np.ones(nu)
        kind = hp["noise_type"].strip()
        if kind == "normal":
            kw["action_noise"] = NormalActionNoise(np.zeros(nu), std)
        elif kind == "ornstein-uhlenbeck":
            kw["action_noise"] = OrnsteinUhlenbeckActionNoise(np.zeros(nu), std)
        else:
            raise ValueError(f"noise_type={kind!r} is not supported")
    norm = hp.get("normalize", False)
    if isinstance(norm, str):
        norm = eval(norm, {"dict": dict})
    if norm is True:
        norm = {}
    elif norm is False:
        norm = None
    if isinstance(norm, dict) and "gamma" in hp:
        norm = {**norm, "gamma": hp["gamma"]}
    return kw, {"normalize": norm, "n_envs": int(hp.get("n_envs", 1))}


def _make_callbacks(
    total: int,
    max_minutes: float | None,
    progress: bool,
    log_every_s: float,
    checkpoint_minutes: float | None = None,
    checkpoint=None,
    stop_request=None,
):
    """The training callback; ``stop_request()`` returning a signal name stops training at the
    next step (then the caller saves as at the wall-clock cap)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Cap(BaseCallback):
        """Progress bar, periodic steps/sec log, and a clean stop at the wall-clock cap or a
        signal."""

        def __init__(self):
            super().__init__()
            self.t0 = None
            self.last_log = 0.0
            self.bar = None
            self.capped = False
            self.stopped_by: str | None = None
            self.ep_returns: list[float] = []
            self.last_ckpt = 0.0
            self.start_steps = 0

        def _on_training_start(self):
            self.t0 = time.time()
            self.last_log = self.last_ckpt = self.t0
            self.start_steps = self.model.num_timesteps
            if progress:
                from experiments.progress import progress as tqdm

                self.bar = tqdm(
                    total=total,
                    desc="train",
                    unit="step",
                    mininterval=5.0,
                    initial=self.model.num_timesteps,
                )

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    self.ep_returns.append(float(info["episode"]["r"]))
            if self.bar is not None:
                self.bar.update(self.model.num_timesteps - self.bar.n)  # redraws at most every 5 s
            now = time.time()
            if now - self.last_log >= log_every_s:
                self.last_log = now
                el = now - self.t0
                recent = np.mean(self.ep_returns[-10:]) if self.ep_returns else float("nan")
                rate = (self.model.num_timesteps - self.start_steps) / max(el, 1e-9)
                print(
                    f"[train] steps={self.model.num_timesteps} elapsed={el:.0f}s "
                    f"steps/s={rate:.1f} recent_ep_return={recent:.1f}",
                    flush=True,
                )
            if (
                checkpoint is not None
                and checkpoint_minutes is not None
                and now - self.last_ckpt >= 60.0 * checkpoint_minutes
            ):
                self.last_ckpt = now
                checkpoint(self)
            if stop_request is not None and (sig := stop_request()) is not None:
                self.stopped_by = sig
                print(
                    f"[train] {sig} received at {self.model.num_timesteps} steps; "
                    "stopping and saving",
                    flush=True,
                )
                return False
            if max_minutes is not None and now - self.t0 >= 60.0 * max_minutes:
                self.capped = True
                print(
                    f"[train] wall-clock cap of {max_minutes} min reached at "
                    f"{self.model.num_timesteps} steps; stopping",
                    flush=True,
                )
                return False
            return True

        def _on_training_end(self):
            if self.bar is not None:
                self.bar.n = self.model.num_timesteps
                self.bar.close()

    return _Cap()


@contextlib.contextmanager
def _stop_on_signals():
    """While training: the first SIGINT or SIGTERM asks for a clean stop (the model, VecNormalize
    and replay buffer are saved as at the wall-clock cap, so ``--resume`` loses nothing); a second
    one interrupts at once (KeyboardInterrupt, nothing saved since the last checkpoint). Yields a
    function returning the name of the signal received, or None. Outside the main thread (where
    Python cannot set handlers) signals keep their default action."""
    received: list[str] = []

    def handler(signum, _frame):
        if received:
            raise KeyboardInterrupt(
                f"second {signal.Signals(signum).name}: stopping without saving"
            )
        received.append(signal.Signals(signum).name)

    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield lambda: received[0] if received else None
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def refill_replay_buffer(model, n_steps: int) -> int:
    """Add ``n_steps`` transitions of ``model``'s own exploration policy to its replay buffer.

    Actions come from the policy as in training after warm-up (a sample of the stochastic
    actor for SAC/TQC, the deterministic actor plus ``model.action_noise`` for TD3), never
    from the uniform warm-up distribution; no gradient step is taken and ``num_timesteps`` is
    unchanged. Terminal observations and time-limit truncations are stored as SB3 stores them
    in training (``_store_transition``), and the env is left mid-episode for ``learn`` to
    continue.

    Parameters
    ----------
    model : stable_baselines3.common.off_policy_algorithm.OffPolicyAlgorithm
        A loaded off-policy model with its training env set.
    n_steps : int
        Transitions to add (rounded up to a multiple of the number of envs).

    Returns
    -------
    int
        Transitions added.
    """
    if int(n_steps) < 0:
        raise ValueError(f"n_steps={n_steps} must be >= 0")
    env = model.get_env()
    if env is None:
        raise ValueError("refill_replay_buffer: the model has no env (load it with env=...)")
    if model._last_obs is None:
        model._last_obs = env.reset()
        if model._vec_normalize_env is not None:
            model._last_original_obs = model._vec_normalize_env.get_original_obs()
    added = 0
    while added < int(n_steps):
        # learning_starts=0: the policy's action, whatever num_timesteps is
        actions, buffer_actions = model._sample_action(0, model.action_noise, env.num_envs)
        new_obs, rewards, dones, infos = env.step(actions)
        model._store_transition(model.replay_buffer, buffer_actions, new_obs, rewards, dones, infos)
        if (
            model.action_noise is not None
        ):  # a new episode restarts its noise process, as in training
            for i, done in enumerate(dones):
                if done:
                    model.action_noise.reset(**({"indices": [i]} if env.num_envs > 1 else {}))
        added += env.num_envs
    return added


def default_buffer_dir() -> Path:
    """Where replay buffers of resumable runs are kept (outside the repository: they are large)."""
    return (
        Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "torch-lpmppi" / "replay"
    )


def _run_dirs(out: Path, algo: str, env_id: str, layout: str) -> tuple[Path, Path]:
    """``(run_dir, params_dir)``: where the zip/json and the config/VecNormalize files go."""
    if layout == "zoo":
        run_dir = out / algo / f"{env_id}_1"
        return run_dir, run_dir / env_id
    return out, out


def _zoo_args(
    algo: str,
    env_id: str,
    n_timesteps: int,
    seed: int,
    num_threads: int,
    eval_episodes: int,
    log_folder: Path,
    overrides: dict[str, Any] | None,
) -> dict[str, Any]:
    """This run as the argument namespace ``python -m rl_zoo3.train`` saves in ``args.yml``
    (``rl_zoo3.enjoy``, ``record_video`` and ``push_to_hub`` read it; ``env_kwargs`` must be
    there)."""
    return {
        "algo": algo,
        "env": env_id,
        "env_kwargs": None,
        "eval_env_kwargs": None,
        "gym_packages": [],
        "hyperparams": dict(overrides) if overrides else None,
        "n_timesteps": n_timesteps,
        "seed": seed,
        "num_threads": num_threads,
        "device": "cpu",
        "vec_env": "dummy",
        "log_folder": str(log_folder),
        "eval_episodes": eval_episodes,
        "eval_freq": -1,
        "n_eval_envs": 1,
        "save_freq": -1,
        "save_replay_buffer": False,
        "trained_agent": "",
        "tensorboard_log": "",
        "conf_file": None,
        "log_interval": -1,
        "optimize_hyperparameters": False,
        "truncate_last_trajectory": True,
        "uuid": False,
        "track": False,
        "progress": False,
        "verbose": 0,
    }


def train(
    algo: str,
    env_id: str,
    steps: int | None = None,
    seed: int = 0,
    out: str | os.PathLike | None = None,
    max_minutes: float | None = None,
    eval_episodes: int = 5,
    progress: bool = True,
    num_threads: int = 1,
    log_every_s: float = 60.0,
    overrides: dict[str, Any] | None = None,
    layout: str = "plain",
    return_model: bool = False,
    resume: bool = False,
    checkpoint_minutes: float | None = None,
    buffer_dir: str | os.PathLike | None = None,
    refill_steps: int = 100_000,
):
    """Train ``algo`` on ``env_id`` with rl-zoo3 hyperparameters and save the policy.

    Parameters
    ----------
    algo, env_id : str
        SB3 algorithm (one of ``ALGOS``) and Gymnasium env id.
    steps : int, optional
        Total environment steps (default: the zoo's ``n_timesteps``). With ``resume`` this is
        the total over all runs, not the steps of this run.
    seed : int
        Seed of the model and the training envs (a resumed run seeds its envs with
        ``seed + steps done`` so it does not replay the first run's episodes).
    max_minutes : float, optional
        Wall-clock cap of this run; training stops cleanly at the cap and the model is saved.
    overrides : dict, optional
        Hyperparameters replacing zoo values (e.g. ``{"learning_starts": 100}`` in tests).
    layout : {"plain", "zoo"}
        "plain" writes ``out/<env>.zip``; "zoo" writes the rl-zoo3 log-folder layout
        ``out/<algo>/<env>_1/<env>.zip`` with ``<env>/config.yml`` (and ``vecnormalize.pkl``).
    return_model : bool
        Also return the trained SB3 model.
    resume : bool
        Continue from the saved ``<env>.zip`` in ``out`` when there is one (a fresh start
        otherwise). A run already at ``steps`` is evaluated again but not trained further.
    checkpoint_minutes : float, optional
        Save model (and replay buffer) every this many minutes of training.
    buffer_dir : path, optional
        Folder of off-policy replay buffers (default :func:`default_buffer_dir`); used only by
        ``resume`` and ``checkpoint_minutes``.
    refill_steps : int
        On a resume whose replay buffer is missing, transitions of the loaded policy added
        before training continues (:func:`refill_replay_buffer`; capped at ``buffer_size``,
        at least ``learning_starts``). They are extra env steps, not counted in ``steps``.

    Returns
    -------
    dict
        The metadata also written to ``<env>.json`` (``(meta, model)`` with ``return_model``).
    """
    algo = _check_algo(algo)
    if steps is not None and int(steps) < 1:
        raise ValueError(f"steps={steps} must be >= 1")
    if max_minutes is not None and not max_minutes > 0:
        raise ValueError(f"max_minutes={max_minutes} must be > 0")
    if checkpoint_minutes is not None and not checkpoint_minutes > 0:
        raise ValueError(f"checkpoint_minutes={checkpoint_minutes} must be > 0")
    if eval_episodes < 0:
        raise ValueError(f"eval_episodes={eval_episodes} must be >= 0")
    if int(refill_steps) < 0:
        raise ValueError(f"refill_steps={refill_steps} must be >= 0")
    if layout not in ("plain", "zoo"):
        raise ValueError(f"layout={layout!r}; allowed: 'plain', 'zoo'")
    import torch

    torch.set_num_threads(num_threads)
    import gymnasium as gym
    import stable_baselines3 as sb3
    import yaml
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from torch_lpmppi.models.gym_env import gym_make

    from .policies import _algo_class

    hp, key = zoo_hyperparams(algo, env_id)
    hp_used = dict(hp)
    if overrides:
        hp_used.update(overrides)
    total = int(steps) if steps is not None else int(float(hp_used["n_timesteps"]))
    probe = gym_make(env_id)
    nu = int(np.prod(probe.action_space.shape))
    probe.close()
    kw, extra = build_model_kwargs(algo, hp_used, nu)
    cls = _algo_class(algo)
    off_policy = algo in ("sac", "td3", "tqc")

    out = Path(out) if out is not None else Path("spectral/policies") / env_id
    run_dir, params_dir = _run_dirs(out, algo, env_id, layout)
    zip_path = run_dir / f"{env_id}.zip"
    json_path = run_dir / f"{env_id}.json"
    vn_path = params_dir / "vecnormalize.pkl"
    buffer_path = Path(buffer_dir or default_buffer_dir()) / f"{env_id}-{algo}-seed{seed}.pkl"

    prev: dict[str, Any] = {}
    resuming = resume and zip_path.is_file()
    if resuming and json_path.is_file():
        prev = json.loads(json_path.read_text())
        if prev.get("algo", algo) != algo or int(prev.get("seed", seed)) != seed:
            raise ValueError(
                f"resume: {json_path} holds algo={prev.get('algo')!r} seed={prev.get('seed')}, "
                f"not algo={algo!r} seed={seed}; pick another --out or drop --resume"
            )
    if resuming:
        steps_done = int(prev.get("steps", 0))
        venv = make_vec_env(env_id, n_envs=extra["n_envs"], seed=seed + steps_done)
        if extra["normalize"] is not None:
            if vn_path.is_file():
                venv = VecNormalize.load(str(vn_path), venv)
                venv.training = True
            else:
                venv = VecNormalize(venv, **extra["normalize"])
        model = cls.load(zip_path, env=venv, device="cpu")
        resume_note = {
            "at_steps": int(model.num_timesteps),
            "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "replay_buffer": None,
        }
        if off_policy:
            if buffer_path.is_file():
                model.load_replay_buffer(buffer_path)
                resume_note["replay_buffer"] = f"loaded ({model.replay_buffer.size()} transitions)"
            else:  # refill with the policy's own actions before training again
                n_refill = min(
                    max(int(refill_steps), int(hp_used.get("learning_starts", 100))),
                    int(model.replay_buffer.buffer_size),
                )
                t_refill = time.time()
                added = refill_replay_buffer(model, n_refill)
                resume_note["replay_buffer"] = (
                    f"missing; refilled with {added} transitions of the policy "
                    f"(not counted in steps) in {time.time() - t_refill:.0f} s"
                )
                resume_note["refill_env_steps"] = added
        print(
            f"[train] resuming {zip_path} at {model.num_timesteps} steps; replay buffer: "
            f"{resume_note['replay_buffer']}",
            flush=True,
        )
    else:
        venv = make_vec_env(env_id, n_envs=extra["n_envs"], seed=seed)
        if extra["normalize"] is not None:
            venv = VecNormalize(venv, **extra["normalize"])
        policy = kw.pop("policy", "MlpPolicy")
        model = cls(policy, venv, seed=seed, verbose=0, device="cpu", **kw)
        resume_note = None
    wall_before = float(prev.get("wall_time_s", 0.0)) if resuming else 0.0
    resumes = list(prev.get("resumes", [])) + ([resume_note] if resume_note else [])

    run_dir.mkdir(parents=True, exist_ok=True)
    params_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.time()

    def save(cb, final: bool) -> dict[str, Any]:
        """Write zip, VecNormalize, config and json (and the replay buffer when resumable)."""
        atomic_write(zip_path, model.save)  # replay buffer excluded by SB3's save
        if extra["normalize"] is not None:
            atomic_write(vn_path, lambda tmp: model.get_vec_normalize_env().save(str(tmp)))
        if off_policy and (resume or checkpoint_minutes is not None):
            buffer_path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(buffer_path, model.save_replay_buffer)
        # config.yml / args.yml as the zoo writes them (yaml.dump of an OrderedDict, sorted keys)
        with open(params_dir / "config.yml", "w") as f:
            yaml.dump(OrderedDict((k, hp_used[k]) for k in sorted(hp_used)), f)
        if layout == "zoo":
            with open(params_dir / "args.yml", "w") as f:
                yaml.dump(
                    OrderedDict(
                        sorted(
                            _zoo_args(
                                algo,
                                env_id,
                                total,
                                seed,
                                num_threads,
                                eval_episodes,
                                out,
                                overrides,
                            ).items()
                        )
                    ),
                    f,
                )
        wall = time.time() - t0
        steps_run = int(model.num_timesteps) - (resume_note["at_steps"] if resume_note else 0)
        recent = cb.ep_returns[-10:] if cb.ep_returns else []
        meta: dict[str, Any] = {
            "algo": algo,
            "env_id": env_id,
            "zoo_hyperparams_key": key,
            "steps": int(model.num_timesteps),
            "steps_requested": total,
            "finished": int(model.num_timesteps) >= total,
            "stopped_by_wall_clock_cap": bool(cb.capped),
            "stopped_by_signal": cb.stopped_by,
            "max_minutes": max_minutes,
            "seed": seed,
            "wall_time_s": round(wall_before + wall, 1),
            "steps_per_s": round(steps_run / max(wall, 1e-9), 2),
            "train_recent_ep_return": (
                float(np.mean(recent)) if recent else prev.get("train_recent_ep_return")
            ),
            "hyperparams": {
                k: (v if isinstance(v, (int, float, str, bool, type(None))) else str(v))
                for k, v in hp_used.items()
            },
            "versions": {
                "stable_baselines3": sb3.__version__,
                "gymnasium": gym.__version__,
                "torch": torch.__version__,
            },
            "zip_bytes": zip_path.stat().st_size,
            "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }
        if resumes:
            meta["resumes"] = resumes
        # evaluations recorded for this run's earlier steps (read again: `spectral.policies evaluate
        # --record` may have added one while it trained); a fresh start begins a new record
        evaluations = read_evaluations(json_path) if resuming else []
        if evaluations:
            meta["evaluations"] = evaluations
        if not final:
            meta["checkpoint"] = True
        atomic_write(json_path, lambda tmp: tmp.write_text(json.dumps(meta, indent=2)))
        if not final:
            print(f"[train] checkpoint at {model.num_timesteps} steps -> {zip_path}", flush=True)
        return meta

    remaining = total - int(model.num_timesteps)
    with _stop_on_signals() as stop_request:
        cb = _make_callbacks(
            total,
            max_minutes,
            progress,
            log_every_s,
            checkpoint_minutes,
            checkpoint=lambda c: save(c, final=False),
            stop_request=stop_request,
        )
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=cb, reset_num_timesteps=not resuming)
        else:
            print(
                f"[train] {zip_path} already has {model.num_timesteps} >= {total} steps", flush=True
            )
        meta = save(cb, final=True)
    if cb.stopped_by is not None:
        print(
            f"[train] saved {zip_path} at {model.num_timesteps} steps after {cb.stopped_by}; "
            "evaluation skipped (python -m spectral.policies evaluate, or --resume to continue)",
            flush=True,
        )
    elif eval_episodes > 0:
        vn = None
        if extra["normalize"] is not None:
            vn = model.get_vec_normalize_env()
            vn.training = False
            vn.norm_reward = False
        t1 = time.time()
        result = evaluate(model, env_id, eval_episodes, seed, vecnormalize=vn, progress=progress)
        meta.update(result)
        meta["eval_wall_time_s"] = round(time.time() - t1, 1)
        meta["evaluations"] = with_evaluation(
            meta.get("evaluations", []), result, int(model.num_timesteps), seed, by="spectral.train"
        )
        atomic_write(json_path, lambda tmp: tmp.write_text(json.dumps(meta, indent=2)))
    venv.close()
    return (meta, model) if return_model else meta


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m spectral.train", description=__doc__.split("\n")[0])
    p.add_argument(
        "--algo", required=True, choices=ALGOS, help="SB3 algorithm (tqc needs sb3-contrib)"
    )
    p.add_argument("--env", required=True, help="Gymnasium env id, e.g. Ant-v5")
    p.add_argument(
        "--steps", type=int, default=None, help="total env steps (default: zoo n_timesteps)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="output folder (default spectral/policies/<env>)")
    p.add_argument(
        "--max-minutes", type=float, default=None, help="wall-clock cap; saves at the cap"
    )
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--layout", choices=("plain", "zoo"), default="plain")
    p.add_argument(
        "--log-every", type=float, default=60.0, help="seconds between steps/sec log lines"
    )
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from <out>/<env>.zip towards the same total (fresh start if absent)",
    )
    p.add_argument(
        "--checkpoint-minutes",
        type=float,
        default=None,
        help="save model and replay buffer every this many minutes (default: only at the end)",
    )
    p.add_argument(
        "--buffer-dir",
        default=None,
        help="replay buffer folder for --resume/--checkpoint-minutes "
        f"(default {default_buffer_dir()})",
    )
    p.add_argument(
        "--refill-steps",
        type=int,
        default=100_000,
        help="on --resume without a replay buffer: transitions of the loaded policy to refill it "
        "with before training (not counted in --steps; default 100000)",
    )
    a = p.parse_args(argv)
    meta = train(
        a.algo,
        a.env,
        steps=a.steps,
        seed=a.seed,
        out=a.out,
        max_minutes=a.max_minutes,
        eval_episodes=a.eval_episodes,
        progress=not a.no_progress,
        num_threads=a.threads,
        log_every_s=a.log_every,
        layout=a.layout,
        resume=a.resume,
        checkpoint_minutes=a.checkpoint_minutes,
        buffer_dir=a.buffer_dir,
        refill_steps=a.refill_steps,
    )
    print(
        json.dumps(
            {k: v for k, v in meta.items() if k not in ("hyperparams", "eval_returns")}, indent=2
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
