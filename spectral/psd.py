"""Action spectra: deterministic policy roll-outs and Welch power spectral densities."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np


def welch_psd(x: np.ndarray, dt: float, nperseg: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Welch PSD of each column of ``x``.

    Args:
        x: ``(T,)`` or ``(T, nu)`` signal sampled every ``dt`` seconds.
        dt: sample period in seconds (> 0); ``fs = 1 / dt``.
        nperseg: Welch segment length (Hann window, 50% overlap, constant detrend: the
            ``scipy.signal.welch`` defaults), ``2 <= nperseg <= T``.
    Returns:
        ``freqs (F,)`` in Hz and ``psd (F,)`` or ``(F, nu)`` one-sided, ``unit**2/Hz``;
        ``F = nperseg // 2 + 1``.
    """
    import scipy.signal

    x = np.asarray(x, dtype=np.float64)
    if x.ndim not in (1, 2):
        raise ValueError(f"x must have shape (T,) or (T, nu), got {x.shape}")
    if not dt > 0:
        raise ValueError(f"dt={dt} must be > 0")
    nperseg = int(nperseg)
    if not 2 <= nperseg <= x.shape[0]:
        raise ValueError(f"nperseg={nperseg} must lie in [2, T={x.shape[0]}]")
    f, p = scipy.signal.welch(x, fs=1.0 / dt, nperseg=nperseg, axis=0)
    return f, p


@dataclass
class PolicySpectrum:
    """Welch spectrum of a policy's actions.

    Attributes:
        env_id: Gymnasium id.
        dt: control period (``env.dt``) in seconds.
        freqs: ``(F,)`` Hz.
        psd: ``(F,)`` mean over joints and episodes.
        psd_joint: ``(F, nu)`` mean over episodes, per action dimension.
        seeds: the reset seeds whose episodes entered the mean.
        lengths: ``(len(seeds),)`` episode lengths used.
        skipped_seeds: seeds whose episode was shorter than ``nperseg`` (not used).
        returns: ``(len(seeds),)`` episode returns.
        lengths_all, returns_all: length and return of every episode rolled out (skipped ones too).
        psd_episodes: ``(len(seeds), F)`` each used episode's PSD, mean over joints; ``psd`` is
            its mean over episodes (what a bootstrap over episodes resamples).
    """

    env_id: str
    dt: float
    freqs: np.ndarray
    psd: np.ndarray
    psd_joint: np.ndarray
    seeds: list[int]
    lengths: np.ndarray
    returns: np.ndarray
    nperseg: int
    skipped_seeds: list[int] = field(default_factory=list)
    lengths_all: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    returns_all: np.ndarray = field(default_factory=lambda: np.zeros(0))
    psd_episodes: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))


def rollout_actions(
    policy,
    env_id: str,
    seeds: Sequence[int],
    max_steps: int | None = None,
    progress: bool = False,
    env_kwargs: dict | None = None,
) -> tuple[list[np.ndarray], np.ndarray, float]:
    """Roll the policy out deterministically, one episode per reset seed.

    All episodes step in lock-step so the policy is evaluated on a ``(B, obs_dim)`` batch.

    Args:
        policy: an object with ``predict(obs (B, obs_dim)) -> (B, nu)``
            (e.g. :class:`spectral.policies.Policy`).
        seeds: reset seeds, one episode each.
        max_steps: cap on the episode length (default: the env's own time limit).
    Returns:
        ``(actions, returns, dt)``: list of ``(T_i, nu)`` arrays of the actions sent to the env,
        ``(len(seeds),)`` episode returns, and ``env.dt``.
    """
    from torch_lpmppi.models.gym_env import gym_make

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must not be empty")
    if max_steps is not None and int(max_steps) < 1:
        raise ValueError(f"max_steps={max_steps} must be >= 1")
    envs = [gym_make(env_id, **(env_kwargs or {})) for _ in seeds]
    model = getattr(policy, "model", None)
    if model is not None and model.observation_space.shape != envs[0].observation_space.shape:
        for e in envs:
            e.close()
        raise ValueError(
            f"env_id={env_id!r} has observations of shape {envs[0].observation_space.shape} "
            f"but the policy expects {model.observation_space.shape}; pass the env the policy "
            "was trained on"
        )
    dt = getattr(envs[0].unwrapped, "dt", None)
    if dt is None:
        for e in envs:
            e.close()
        raise ValueError(
            f"env_id={env_id!r} has no 'dt' attribute; the spectrum needs the control period"
        )
    dt = float(dt)
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, seeds)]
    acts: list[list[np.ndarray]] = [[] for _ in seeds]
    rets = np.zeros(len(seeds))
    alive = np.ones(len(seeds), dtype=bool)
    limit = max_steps if max_steps is not None else (envs[0].spec.max_episode_steps or 1000)
    bar = None
    if progress:
        from experiments.progress import progress as tqdm

        bar = tqdm(
            total=int(limit), desc=f"rollout {env_id} x{len(seeds)}", unit="step", mininterval=2.0
        )
    t = 0
    while alive.any() and t < limit:
        idx = np.flatnonzero(alive)
        a = np.asarray(policy.predict(np.stack([obs[i] for i in idx])), dtype=np.float64).reshape(
            len(idx), -1
        )
        for j, i in enumerate(idx):
            o, r, term, trunc, _ = envs[i].step(a[j])
            acts[i].append(a[j])
            rets[i] += float(r)
            obs[i] = o
            if term or trunc:
                alive[i] = False
        t += 1
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    for e in envs:
        e.close()
    return [np.asarray(x) for x in acts], rets, dt


def auto_nperseg(
    lengths: Sequence[int], max_nperseg: int = 256, min_nperseg: int = 16, coverage: float = 0.75
) -> int:
    """Largest power of two in ``[min_nperseg, max_nperseg]`` that at least ``coverage`` of the
    episodes reach (``min_nperseg`` if none does). Episodes that terminate early would otherwise
    be dropped from a long-segment Welch average, biasing it towards the successful ones."""
    if not 0 < coverage <= 1:
        raise ValueError(f"coverage={coverage} must lie in (0, 1]")
    if not 2 <= min_nperseg <= max_nperseg:
        raise ValueError(f"need 2 <= min_nperseg={min_nperseg} <= max_nperseg={max_nperseg}")
    lengths = np.asarray(lengths)
    n = 1 << int(np.floor(np.log2(max_nperseg)))
    while n > min_nperseg and np.mean(lengths >= n) < coverage:
        n //= 2
    return max(n, int(min_nperseg))


def policy_spectrum(
    policy,
    env_id: str | None = None,
    seeds: int | Sequence[int] = 100,
    max_steps: int | None = None,
    nperseg: int | str = 256,
    progress: bool = False,
    max_nperseg: int = 256,
) -> PolicySpectrum:
    """Welch PSD (``fs = 1/env.dt``) of each joint's action, averaged over joints and seeds.

    Args:
        seeds: number of episodes (seeds ``0..n-1``) or an explicit list of reset seeds.
        nperseg: Welch segment length, or "auto" (:func:`auto_nperseg` of the episode lengths,
            at most ``max_nperseg``). Episodes shorter than it are skipped (listed in
            ``skipped_seeds``); raises ValueError if all are.
    """
    env_id = env_id or policy.env_id
    if isinstance(seeds, (int, np.integer)):
        if seeds < 1:
            raise ValueError(f"seeds={seeds} must be >= 1")
        seeds = list(range(int(seeds)))
    if not (nperseg == "auto" or (isinstance(nperseg, (int, np.integer)) and nperseg >= 2)):
        raise ValueError(f"nperseg={nperseg!r} must be an integer >= 2 or 'auto'")
    acts, rets, dt = rollout_actions(policy, env_id, seeds, max_steps=max_steps, progress=progress)
    if nperseg == "auto":
        nperseg = auto_nperseg([len(a) for a in acts], max_nperseg=max_nperseg)
    used, per, lengths, used_rets, skipped = [], [], [], [], []
    freqs = None
    for s, a, r in zip(seeds, acts, rets):
        if a.shape[0] < nperseg:
            skipped.append(int(s))
            continue
        freqs, p = welch_psd(a, dt, nperseg)
        per.append(p)
        used.append(int(s))
        lengths.append(a.shape[0])
        used_rets.append(r)
    if not per:
        raise ValueError(
            f"nperseg={nperseg}: every episode is shorter (lengths {[len(a) for a in acts]})"
        )
    pj = np.mean(per, axis=0)
    return PolicySpectrum(
        env_id=env_id,
        dt=dt,
        freqs=freqs,
        psd=pj.mean(axis=1),
        psd_joint=pj,
        seeds=used,
        lengths=np.asarray(lengths),
        returns=np.asarray(used_rets),
        nperseg=nperseg,
        skipped_seeds=skipped,
        lengths_all=np.array([len(a) for a in acts]),
        returns_all=rets,
        psd_episodes=np.asarray(per).mean(axis=2),
    )
