"""World-model study: MPPI and LP-MPPI planned through a learned ensemble vs the exact MuJoCo model.

The pipeline (``python -m experiments.world_model run``):

1. **Data**: ``random_episodes`` episodes of uniform random actions and ``exact_episodes``
   episodes per method planned through the exact model (the states a good planner visits, which
   random actions never reach on HalfCheetah), then, PETS-style, ``rounds`` rounds of
   ``round_episodes`` episodes per method planned through the current learned model, the model
   retrained on all data after each round. Both methods contribute equally to every planned part,
   so neither method's state distribution is favoured. Every data episode has its own seed,
   disjoint from the evaluation seeds.
2. **Model**: a :class:`~torch_lpmppi.models.ensemble.DynamicsEnsemble` on observations made
   with ``exclude_current_positions_from_observation=False`` (the reward needs ``x``; the networks
   ignore it: ``ignore_state_dims=[0]``, and see the body pitch ``qpos[2]`` as its sine and cosine,
   as PETS's preprocessing did), planned with TS-1
   (:class:`~torch_lpmppi.models.ensemble.TrajectorySampling`) and the telescoped Gymnasium reward
   (:class:`~torch_lpmppi.models.obs_costs.ForwardProgressCost`).
3. **Evaluation**: ``eval_seeds`` closed-loop episodes per method through (i) the learned model and
   (ii) the exact model (:class:`~torch_lpmppi.models.mujoco.MujocoModel`) at equal budgets (same
   N, H, iterations, temperature, sampler parameters); seed ``s`` fixes the env's start state and
   the controller's noise for all four arms, so the arms are paired by seed.

Every finished episode is appended to ``episodes.csv`` in the results folder and skipped on a
rerun (the data and models of each round are cached in ``--work``), so a killed run resumes.
``report`` turns the raw ``episodes.csv`` into ``summary.csv``, ``world_model.md`` and
``world_model.png``: return and smoothness (:func:`torch_lpmppi.metrics.mssd`, ``msgfd``) per arm,
the distance travelled and the control cost paid (the return's two parts),
and the relative drop ``1 - mean(learned) / mean(exact)`` of each method's return with a paired
bootstrap CI over seeds, and the difference of the drops (MPPI minus LP-MPPI: positive means
LP-MPPI lost less to model error).

Run: ``nice -n 19 python -m experiments.world_model run --preset full --out DIR``
(then ``report`` runs automatically; ``python -m experiments.world_model report DIR`` redoes it).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime as _dt
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

__all__ = ["WorldModelConfig", "PRESETS", "run_study", "report", "relative_drops", "main"]

METHODS = ("MPPI", "LP-MPPI")
#: Settings that change no round's data or model (the work cache is shared across them).
_NOT_IN_CACHE = ("rounds", "eval_seeds", "eval_steps", "mujoco_threads")
MODELS = ("exact", "learned")
EPISODE_FIELDS = (
    "model",
    "method",
    "seed",
    "steps",
    "return",
    "distance",
    "ctrl_cost",
    "mssd",
    "msgfd",
    "ms_per_step",
    "platform",
)


@dataclass
class WorldModelConfig:
    """Every setting of the study (``study.json`` records it; ``run --config FILE`` replays it).

    The planner's parameters default to the gym study's tuned HalfCheetah-v5 values
    (``docs/results/gym/tuning.csv``: MPPI sigma 9.47; LP-MPPI sigma 9.43, cutoff 4.08 Hz, order 7;
    temperature 0.01) at the budget they were tuned for: N = 30 samples, H = 15, one iteration.
    """

    env_id: str = "HalfCheetah-v5"
    # data
    random_episodes: int = 10
    exact_episodes: int = 2
    rounds: int = 1
    round_episodes: int = 1
    data_steps: int = 200
    # ensemble
    members: int = 5
    hidden: int = 200
    depth: int = 3
    epochs: int = 40
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-5
    holdout: float = 0.1
    ts_mode: str = "ts1"
    ts_sample: bool = True
    # planning (both methods, both models)
    num_samples: int = 30
    horizon: int = 15
    iterations: int = 1
    temperature: float = 0.01
    mppi_sigma: float = 9.471633410001566
    lp_sigma: float = 9.426770465525674
    lp_cutoff_hz: float = 4.079474824930595
    lp_order: int = 7
    # evaluation
    eval_seeds: int = 5
    eval_steps: int = 200
    data_seed: int = 1000
    mujoco_threads: int = 1

    def validate(self) -> "WorldModelConfig":
        for name in (
            "members",
            "hidden",
            "depth",
            "epochs",
            "batch_size",
            "num_samples",
            "horizon",
            "iterations",
            "eval_seeds",
            "eval_steps",
            "data_steps",
            "lp_order",
            "mujoco_threads",
        ):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {getattr(self, name)!r}")
        for name in ("random_episodes", "exact_episodes", "rounds", "round_episodes"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be an int >= 0, got {getattr(self, name)!r}")
        if self.random_episodes + self.exact_episodes == 0:
            raise ValueError(
                "random_episodes + exact_episodes must be >= 1: the first model needs data"
            )
        if self.ts_mode not in ("ts1", "tsinf"):
            raise ValueError(f"ts_mode must be 'ts1' or 'tsinf', got {self.ts_mode!r}")
        if self.horizon < 2:
            raise ValueError(f"horizon must be >= 2, got {self.horizon}")
        for name in ("temperature", "mppi_sigma", "lp_sigma", "lp_cutoff_hz", "lr"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        return self


PRESETS = {
    "full": {},
    "smoke": dict(
        random_episodes=2,
        exact_episodes=1,
        rounds=1,
        round_episodes=1,
        data_steps=30,
        members=2,
        hidden=16,
        depth=2,
        epochs=2,
        num_samples=8,
        horizon=5,
        eval_seeds=2,
        eval_steps=15,
    ),
}


# -- pieces ----------------------------------------------------------------------------------
def _make_env(cfg: WorldModelConfig):
    from torch_lpmppi.models.mujoco import gym_make

    return gym_make(cfg.env_id, exclude_current_positions_from_observation=False)


def _sampler(cfg: WorldModelConfig, method: str, dt: float):
    import torch_lpmppi as lp

    if method == "MPPI":
        return lp.White(cfg.mppi_sigma)
    if method == "LP-MPPI":
        return lp.LowPass(cfg.lp_sigma, cfg.lp_cutoff_hz, cfg.lp_order, dt)
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")


def _controller(
    cfg: WorldModelConfig, method: str, seed: int, env, exact=None, ensemble=None, device="cpu"
):
    """The controller of one arm: through ``exact`` (a MujocoModel) or ``ensemble`` (learned)."""
    import torch_lpmppi as lp
    from torch_lpmppi.models.ensemble import TrajectorySampling
    from torch_lpmppi.models.obs_costs import ForwardProgressCost

    space = env.action_space
    common = dict(
        nu=int(space.shape[0]),
        horizon=cfg.horizon,
        num_samples=cfg.num_samples,
        sampler=_sampler(cfg, method, float(env.unwrapped.dt)),
        temperature=cfg.temperature,
        u_min=space.low.tolist(),
        u_max=space.high.tolist(),
        iterations=cfg.iterations,
        seed=seed,
    )
    if exact is not None:
        return lp.MPPI(model=exact, **common)
    cost = ForwardProgressCost.from_env(env)
    ts = TrajectorySampling(
        ensemble, num_samples=cfg.num_samples, mode=cfg.ts_mode, sample=cfg.ts_sample, seed=seed
    )
    return lp.MPPI(ts, cost.running_cost, terminal_cost=cost.terminal_cost, device=device, **common)


def run_episode(
    cfg: WorldModelConfig,
    seed: int,
    steps: int,
    method: str | None = None,
    exact=None,
    ensemble=None,
    device="cpu",
    progress: bool = False,
    desc: str = "",
) -> dict:
    """One closed-loop episode; ``method=None`` acts uniformly at random.

    Returns
    -------
    dict
        ``obs (T+1, nobs)``, ``actions (T, nu)``, ``rewards (T,)`` (float64 arrays, ``env.step``'s),
        ``plan_ms (T,)``.
    """
    env = _make_env(cfg)
    try:
        obs, _ = env.reset(seed=int(seed))
        rng = np.random.default_rng(seed)
        ctrl = (
            None if method is None else _controller(cfg, method, seed, env, exact, ensemble, device)
        )
        obs_seq, A, R, ms = [obs], [], [], []
        bar = None
        if progress:
            from experiments.progress import progress as tqdm

            bar = tqdm(total=steps, desc=desc, leave=False, unit="step")
        try:
            for _ in range(steps):
                t0 = time.perf_counter()
                if ctrl is None:
                    a = rng.uniform(env.action_space.low, env.action_space.high)
                else:
                    if exact is not None:
                        state = torch.from_numpy(exact.get_state(env))[None]
                    else:
                        state = torch.as_tensor(obs, dtype=torch.float32, device=device)[None]
                    a = ctrl(state)[0].to("cpu", torch.float64).numpy()
                ms.append((time.perf_counter() - t0) * 1e3)
                obs, r, term, trunc, _ = env.step(a)
                obs_seq.append(obs)
                A.append(np.asarray(a, dtype=np.float64))
                R.append(float(r))
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(ret=f"{sum(R):.1f}")
                if term or trunc:
                    break
        finally:
            if bar is not None:
                bar.close()
        return {
            "obs": np.asarray(obs_seq, dtype=np.float64),
            "actions": np.asarray(A),
            "rewards": np.asarray(R),
            "plan_ms": np.asarray(ms),
        }
    finally:
        env.close()


def _new_ensemble(cfg: WorldModelConfig, nx: int, nu: int, seed: int, device="cpu"):
    from torch_lpmppi.models.ensemble import DynamicsEnsemble

    return DynamicsEnsemble(
        nx,
        nu,
        num_members=cfg.members,
        hidden=cfg.hidden,
        depth=cfg.depth,
        ignore_state_dims=[0],
        angle_state_dims=[2],
        seed=seed,
        device=device,
    )


def _transitions(episodes: list[dict]):
    x = np.concatenate([e["obs"][:-1] for e in episodes])
    u = np.concatenate([e["actions"] for e in episodes])
    xn = np.concatenate([e["obs"][1:] for e in episodes])
    return x, u, xn


def _save_episodes(path: Path, episodes: list[dict]) -> None:
    np.savez_compressed(
        path, **{f"{i}_{k}": v for i, e in enumerate(episodes) for k, v in e.items()}
    )


def _load_episodes(path: Path) -> list[dict]:
    with np.load(path) as z:
        out: dict[int, dict] = {}
        for key in z.files:
            i, k = key.split("_", 1)
            out.setdefault(int(i), {})[k] = z[key]
    return [out[i] for i in sorted(out)]


def _read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _append_row(path: Path, fields, row: dict) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fields))
        if new:
            w.writeheader()
        w.writerow(row)


def _smoothness(actions: np.ndarray) -> tuple[float, float]:
    from torch_lpmppi import metrics

    mssd = metrics.mssd(actions, dt=1.0) if len(actions) >= 3 else math.nan
    msgfd = metrics.msgfd(actions) if len(actions) >= 11 else math.nan
    return float(mssd), float(msgfd)


def _train(
    cfg: WorldModelConfig,
    episodes: list[dict],
    round_: int,
    work: Path,
    out: Path,
    device,
    progress: bool,
):
    """The ensemble of ``round_`` (trained on ``episodes``, cached in ``work``); its fit is
    appended to training.csv."""
    x, u, xn = _transitions(episodes)
    model = _new_ensemble(cfg, x.shape[1], u.shape[1], seed=cfg.data_seed + round_, device=device)
    path = work / f"model_round{round_}.pt"
    if path.exists():
        model.load_state_dict(torch.load(path, map_location=device))
        model.eval()
        return model
    fit = model.fit(
        x,
        u,
        xn,
        epochs=cfg.epochs,
        batch_size=cfg.batch_size,
        lr=cfg.lr,
        weight_decay=cfg.weight_decay,
        holdout=cfg.holdout,
        seed=cfg.data_seed + round_,
        progress=progress,
    )
    for epoch, nll in enumerate(fit.train_nll):
        _append_row(
            out / "training.csv",
            ("round", "transitions", "epoch", "train_nll", "holdout_nll", "holdout_mse", "best"),
            {
                "round": round_,
                "transitions": len(x),
                "epoch": epoch,
                "train_nll": nll,
                "holdout_nll": fit.holdout_nll[epoch] if fit.holdout_nll else "",
                "holdout_mse": fit.holdout_mse[epoch] if fit.holdout_mse else "",
                "best": int(epoch == fit.best_epoch),
            },
        )
    torch.save(model.state_dict(), path)
    return model


def run_study(
    cfg: WorldModelConfig,
    out: str | Path,
    work: str | Path,
    device: str = "cpu",
    progress: bool = True,
) -> Path:
    """Run (or resume) the whole study; write raw tables to ``out`` and :func:`report` them.

    Parameters
    ----------
    cfg : WorldModelConfig
    out : path
        Results folder: ``study.json``, ``episodes.csv``, ``training.csv`` (raw) and the report.
    work : path
        Cache of data and models per round (not results; a rerun reuses it).
    device : str
        Where the ensemble and the learned-model controller run.
    progress : bool
        Progress bars.

    Returns
    -------
    Path
        ``out``.
    """
    from experiments.platform import platform_key
    from torch_lpmppi.models.mujoco import MujocoModel

    cfg.validate()
    torch.set_num_threads(1)
    out, work = Path(out), Path(work)
    out.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    conf = {
        "config": dataclasses.asdict(cfg),
        "defaults_differ": {
            k: v for k, v in dataclasses.asdict(cfg).items() if v != getattr(WorldModelConfig(), k)
        },
    }
    cfg_path = out / "study.json"
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())["config"]
        if old != conf["config"]:
            raise ValueError(
                f"{cfg_path} holds another config; use another --out or delete it to restart"
            )
    else:
        conf.update(
            dt=_env_dt(cfg),
            platform=platform_key(),
            cpu=_cpu(),
            torch=torch.__version__,
            started=_now(),
            command="python -m experiments.world_model run",
        )
        cfg_path.write_text(json.dumps(conf, indent=2) + "\n")

    # -- data and models, round by round (cached) -----------------------------------------
    # Round k's data and model depend on every setting but the number of rounds and the
    # evaluation's; a cache made with other such settings is refused, not silently reused.
    cache_key = {k: v for k, v in conf["config"].items() if k not in _NOT_IN_CACHE}
    key_path = work / "cache.json"
    if key_path.exists() and json.loads(key_path.read_text()) != cache_key:
        raise ValueError(f"{work} caches data and models of other settings; use another --work")
    key_path.write_text(json.dumps(cache_key, indent=2) + "\n")
    data_path = work / "data_round0.npz"
    if data_path.exists():
        episodes = _load_episodes(data_path)
    else:
        it = range(cfg.random_episodes)
        if progress:
            from experiments.progress import progress as tqdm

            it = tqdm(it, desc="random data", unit="episode")
        episodes = [run_episode(cfg, cfg.data_seed + i, cfg.data_steps) for i in it]
        if cfg.exact_episodes:
            exact = MujocoModel(cfg.env_id, num_threads=cfg.mujoco_threads)
            try:
                for j in range(cfg.exact_episodes):
                    for mi, method in enumerate(METHODS):
                        episodes.append(
                            run_episode(
                                cfg,
                                cfg.data_seed + 50 + 10 * j + mi,
                                cfg.data_steps,
                                method,
                                exact=exact,
                                progress=progress,
                                desc=f"exact-planner data {method}",
                            )
                        )
            finally:
                exact.close()
        _save_episodes(data_path, episodes)
    model = _train(cfg, episodes, 0, work, out, device, progress)
    for k in range(1, cfg.rounds + 1):
        data_path = work / f"data_round{k}.npz"
        if data_path.exists():
            episodes = _load_episodes(data_path)
        else:
            new = []
            for j in range(cfg.round_episodes):
                for mi, method in enumerate(METHODS):
                    seed = cfg.data_seed + 100 * k + 10 * j + mi
                    new.append(
                        run_episode(
                            cfg,
                            seed,
                            cfg.data_steps,
                            method,
                            ensemble=model,
                            device=device,
                            progress=progress,
                            desc=f"round {k} data {method}",
                        )
                    )
            episodes = episodes + new
            _save_episodes(data_path, episodes)
        model = _train(cfg, episodes, k, work, out, device, progress)

    # -- evaluation: every (model, method, seed), resumable ---------------------------------
    done = {(r["model"], r["method"], int(r["seed"])) for r in _read_rows(out / "episodes.csv")}
    todo = [
        (m, meth, s)
        for s in range(cfg.eval_seeds)
        for m in MODELS
        for meth in METHODS
        if (m, meth, s) not in done
    ]
    from torch_lpmppi.models.mujoco import terms_for

    probe = _make_env(cfg)
    ctrl_weight = terms_for(probe).ctrl_cost_weight  # the control cost of the recorded actions
    probe.close()
    exact = (
        MujocoModel(cfg.env_id, num_threads=cfg.mujoco_threads)
        if any(t[0] == "exact" for t in todo)
        else None
    )
    try:
        it = todo
        if progress:
            from experiments.progress import progress as tqdm

            it = tqdm(todo, desc="evaluation", unit="episode")
        for which, method, seed in it:
            ep = run_episode(
                cfg,
                seed,
                cfg.eval_steps,
                method,
                exact=exact if which == "exact" else None,
                ensemble=model if which == "learned" else None,
                device=device,
                progress=progress,
                desc=f"{which} {method} seed={seed}",
            )
            np.save(work / f"actions_{which}_{method}_{seed}.npy", ep["actions"])
            mssd, msgfd = _smoothness(ep["actions"])
            _append_row(
                out / "episodes.csv",
                EPISODE_FIELDS,
                {
                    "model": which,
                    "method": method,
                    "seed": seed,
                    "steps": len(ep["rewards"]),
                    "return": float(ep["rewards"].sum()),
                    "distance": float(ep["obs"][-1, 0] - ep["obs"][0, 0]),
                    "ctrl_cost": float(ctrl_weight * np.sum(ep["actions"] ** 2)),
                    "mssd": mssd,
                    "msgfd": msgfd,
                    "ms_per_step": float(ep["plan_ms"].mean()),
                    "platform": platform_key(),
                },
            )
    finally:
        if exact is not None:
            exact.close()
    report(out)
    return out


def _env_dt(cfg: WorldModelConfig) -> float:
    env = _make_env(cfg)
    try:
        return float(env.unwrapped.dt)
    finally:
        env.close()


def _cpu() -> str:
    from experiments.platform import cpu_field

    return cpu_field("model name") or "unknown CPU"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


# -- analysis --------------------------------------------------------------------------------
def relative_drops(
    exact: dict[str, np.ndarray],
    learned: dict[str, np.ndarray],
    n_boot: int = 10_000,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict:
    """Relative drop of the mean return from the exact to the learned model, per method, with a
    paired bootstrap over seeds.

    ``drop_m = 1 - mean_s(learned_m[s]) / mean_s(exact_m[s])``; one bootstrap draw resamples the
    seeds (with replacement) once for every arm, so the four arms stay paired. ``difference`` is
    ``drop_MPPI - drop_LP-MPPI`` (positive: LP-MPPI loses less to model error).

    Parameters
    ----------
    exact, learned : dict from method to (S,) arrays
        Returns by seed (the same seeds, in the same order, for every arm).

    Returns
    -------
    dict
        ``{method: (drop, lo, hi)}`` and ``"difference": (value, lo, hi)``.

    Examples
    --------
    >>> import numpy as np
    >>> ex = {"MPPI": np.array([10.0, 12, 11]), "LP-MPPI": np.array([10.0, 12, 11])}
    >>> le = {"MPPI": np.array([5.0, 6, 5.5]), "LP-MPPI": np.array([8.0, 9.6, 8.8])}
    >>> d = relative_drops(ex, le, n_boot=200)
    >>> round(d["MPPI"][0], 3), round(d["LP-MPPI"][0], 3), round(d["difference"][0], 3)
    (0.5, 0.2, 0.3)
    """
    methods = list(exact)
    s = len(exact[methods[0]])
    if any(len(exact[m]) != s or len(learned[m]) != s for m in methods):
        raise ValueError("every arm needs the same seeds")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, s, size=(n_boot, s))
    out, boots = {}, {}
    for m in methods:
        e, le = np.asarray(exact[m], float), np.asarray(learned[m], float)
        value = 1.0 - le.mean() / e.mean()
        boot = 1.0 - le[idx].mean(1) / e[idx].mean(1)
        lo, hi = np.quantile(boot, [(1 - confidence) / 2, (1 + confidence) / 2])
        out[m], boots[m] = (float(value), float(lo), float(hi)), boot
    if len(methods) == 2:
        a, b = methods
        diff = boots[a] - boots[b]
        lo, hi = np.quantile(diff, [(1 - confidence) / 2, (1 + confidence) / 2])
        out["difference"] = (out[a][0] - out[b][0], float(lo), float(hi))
    return out


def _mean_ci(v: np.ndarray, n_boot: int = 10_000, seed: int = 0) -> tuple[float, float, float]:
    v = np.asarray(v, float)
    rng = np.random.default_rng(seed)
    boot = v[rng.integers(0, len(v), size=(n_boot, len(v)))].mean(1)
    lo, hi = np.quantile(boot, [0.025, 0.975])
    return float(v.mean()), float(lo), float(hi)


def report(out: str | Path) -> dict:
    """``summary.csv``, ``world_model.md``, ``world_model.png`` and ``README.md`` of a results
    folder, from its raw ``episodes.csv`` (and ``training.csv``, ``study.json``).

    Returns
    -------
    dict
        The drops (:func:`relative_drops`) and the summary rows.
    """
    out = Path(out)
    rows = _read_rows(out / "episodes.csv")
    conf = json.loads((out / "study.json").read_text())
    if not rows:
        raise ValueError(f"{out / 'episodes.csv'} has no episodes yet")
    seeds = sorted({int(r["seed"]) for r in rows})
    table = {(r["model"], r["method"], int(r["seed"])): r for r in rows}
    complete = [s for s in seeds if all((m, meth, s) in table for m in MODELS for meth in METHODS)]
    if not complete:
        raise ValueError(f"no seed of {out / 'episodes.csv'} has all four arms yet")

    def col(model, method, key):
        return np.array([float(table[(model, method, s)][key]) for s in complete])

    summary = []
    for model in MODELS:
        for method in METHODS:
            ret = _mean_ci(col(model, method, "return"))
            summary.append(
                {
                    "model": model,
                    "method": method,
                    "seeds": len(complete),
                    "return_mean": ret[0],
                    "return_lo": ret[1],
                    "return_hi": ret[2],
                    "return_std": float(col(model, method, "return").std(ddof=1))
                    if len(complete) > 1
                    else math.nan,
                    "distance_mean": float(col(model, method, "distance").mean()),
                    "ctrl_cost_mean": float(col(model, method, "ctrl_cost").mean()),
                    "mssd_mean": float(col(model, method, "mssd").mean()),
                    "msgfd_mean": float(col(model, method, "msgfd").mean()),
                    "ms_per_step": float(col(model, method, "ms_per_step").mean()),
                }
            )
    drops = relative_drops(
        {m: col("exact", m, "return") for m in METHODS},
        {m: col("learned", m, "return") for m in METHODS},
    )
    distance_drops = relative_drops(
        {m: col("exact", m, "distance") for m in METHODS},
        {m: col("learned", m, "distance") for m in METHODS},
    )
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary[0]))
        w.writeheader()
        w.writerows(summary)
    training = _read_rows(out / "training.csv")
    _figure(out, complete, col, training, drops)
    variants = {}
    for sub in sorted(p for p in out.iterdir() if (p / "episodes.csv").exists()):
        variants[sub.name] = {
            **report(sub),
            "config": json.loads((sub / "study.json").read_text()),
        }
    _markdown(out, conf, summary, drops, distance_drops, complete, training, rows, variants)
    return {"drops": drops, "distance_drops": distance_drops, "summary": summary}


def _figure(out: Path, seeds, col, training, drops: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    colors = {"MPPI": "tab:blue", "LP-MPPI": "tab:orange"}
    ax = axes[0]
    for i, method in enumerate(METHODS):
        for j, model in enumerate(MODELS):
            v = col(model, method, "return")
            x = j + (i - 0.5) * 0.3
            ax.bar(
                x,
                v.mean(),
                width=0.28,
                color=colors[method],
                alpha=0.5 if model == "learned" else 0.9,
                label=method if j == 0 else None,
            )
            ax.plot(np.full(len(v), x), v, "k.", ms=4)
    for s in range(len(seeds)):  # paired lines per seed
        for i, method in enumerate(METHODS):
            ax.plot(
                [(i - 0.5) * 0.3, 1 + (i - 0.5) * 0.3],
                [col("exact", method, "return")[s], col("learned", method, "return")[s]],
                color=colors[method],
                lw=0.5,
                alpha=0.6,
            )
    ax.set_xticks([0, 1], ["exact model", "learned ensemble"])
    ax.set_ylabel("episode return")
    ax.set_title(f"return ({len(seeds)} seeds, paired)")
    ax.legend()
    ax = axes[1]
    for i, method in enumerate(METHODS):
        for j, model in enumerate(MODELS):
            v = col(model, method, "mssd")
            x = j + (i - 0.5) * 0.3
            ax.bar(
                x,
                v.mean(),
                width=0.28,
                color=colors[method],
                alpha=0.5 if model == "learned" else 0.9,
            )
            ax.plot(np.full(len(v), x), v, "k.", ms=4)
    ax.set_xticks([0, 1], ["exact model", "learned ensemble"])
    ax.set_ylabel("MSSD of the applied actions (lower: smoother)")
    ax.set_title("smoothness")
    ax = axes[2]
    if training:
        for rnd in sorted({int(r["round"]) for r in training}):
            rr = [r for r in training if int(r["round"]) == rnd and r["holdout_mse"] != ""]
            if rr:
                ax.semilogy(
                    [int(r["epoch"]) for r in rr],
                    [float(r["holdout_mse"]) for r in rr],
                    label=f"round {rnd} ({rr[0]['transitions']} transitions)",
                )
        ax.set_xlabel("epoch")
        ax.set_ylabel("held-out MSE of the next observation")
        ax.set_title("ensemble training")
        ax.legend(fontsize=8)
    ax = axes[3]
    names = [*METHODS, "difference"]
    labels = ["MPPI", "LP-MPPI", "MPPI minus\nLP-MPPI"]
    for i, name in enumerate(names):
        v, lo, hi = drops[name]
        ax.errorbar(
            i, v, yerr=[[v - lo], [hi - v]], fmt="o", capsize=6, color=colors.get(name, "k")
        )
    ax.axhline(0.0, color="gray", lw=0.8)
    ax.set_xticks(range(len(names)), labels)
    ax.set_xlim(-0.5, len(names) - 0.5)
    ax.set_ylabel("relative drop of the return, 1 - learned / exact")
    ax.set_title("loss to model error (95% paired bootstrap CI)")
    fig.tight_layout()
    fig.savefig(out / "world_model.png", dpi=110)
    plt.close(fig)


def _markdown(
    out: Path, conf: dict, summary, drops, distance_drops, seeds, training, rows, variants=None
) -> None:
    c = conf["config"]
    ts = "sampling" if c["ts_sample"] else "means"
    lines = [
        "# Planning through a learned world model: MPPI vs LP-MPPI",
        "",
        f"{c['env_id']}, {len(seeds)} seeds, {c['eval_steps']} steps per episode; both methods at "
        f"equal budgets (N = {c['num_samples']}, H = {c['horizon']}, {c['iterations']} "
        f"iteration(s), temperature {c['temperature']}), each through the exact model "
        f"(`MujocoModel`) and through a learned {c['members']}-member probabilistic ensemble "
        f"({c['depth']} x {c['hidden']} SiLU, TS-1 {ts}), trained on {c['random_episodes']} random "
        f"episodes, {c['exact_episodes']} episode(s) per method planned through the exact model "
        f"and {c['rounds']} round(s) of {c['round_episodes']} episode(s) per method planned "
        f"through the learned model ({c['data_steps']} steps each). MPPI: white noise sigma "
        f"{c['mppi_sigma']:.3g}; LP-MPPI: sigma {c['lp_sigma']:.3g}, cutoff "
        f"{c['lp_cutoff_hz']:.3g} Hz, order {c['lp_order']}. Seed s fixes the start state and the "
        "controller's noise of all four arms.",
        "",
        "| model | method | return (mean, 95% CI) | std | distance (m) | control cost | MSSD | "
        "MSGFD | ms / step |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary:
        ci = f"{r['return_mean']:.1f} [{r['return_lo']:.1f}, {r['return_hi']:.1f}]"
        lines.append(
            f"| {r['model']} | {r['method']} | {ci} | {r['return_std']:.1f} | "
            f"{r['distance_mean']:.2f} | {r['ctrl_cost_mean']:.1f} | {r['mssd_mean']:.3f} | "
            f"{r['msgfd_mean']:.4f} | {r['ms_per_step']:.1f} |"
        )
    d = drops["difference"]
    lines += [
        "",
        "Relative drop of the mean return and of the mean distance travelled from the exact to "
        "the learned model (`1 - learned / exact`; above 1 where the learned mean is negative), "
        "95% paired bootstrap CI over seeds:",
        "",
        "| method | relative drop of the return | relative drop of the distance |",
        "|---|---|---|",
    ]
    for m in METHODS:
        (v, lo, hi), (w, wlo, whi) = drops[m], distance_drops[m]
        lines.append(f"| {m} | {v:.3f} [{lo:.3f}, {hi:.3f}] | {w:.3f} [{wlo:.3f}, {whi:.3f}] |")
    e = distance_drops["difference"]
    lines.append(
        f"| MPPI minus LP-MPPI | {d[0]:+.3f} [{d[1]:+.3f}, {d[2]:+.3f}] | "
        f"{e[0]:+.3f} [{e[1]:+.3f}, {e[2]:+.3f}] |"
    )

    def verdict(diff, what):
        if diff[1] > 0:
            return (
                f"LP-MPPI loses significantly less of its {what} to model error than MPPI (the "
                "CI of the difference of the drops is above 0)."
            )
        if diff[2] < 0:
            return (
                f"LP-MPPI loses significantly more of its {what} to model error than MPPI (the "
                "CI of the difference of the drops is below 0)."
            )
        return (
            f"The data do not show a difference in how much of the {what} the two methods "
            "lose to model error: the CI of the difference of the drops contains 0."
        )

    lines += [
        "",
        f"**Answer.** {verdict(d, 'return')} Distance travelled: {verdict(e, 'distance')}",
        "",
    ]
    arm = {(r["model"], r["method"]): r for r in summary}
    seconds = c["eval_steps"] * float(conf.get("dt", 0.05))  # HalfCheetah's dt where unrecorded
    lo_cost, hi_cost = (f(r["ctrl_cost_mean"] for r in summary) for f in (min, max))
    paid = (
        f"about {lo_cost:.0f}"
        if f"{lo_cost:.0f}" == f"{hi_cost:.0f}"
        else f"{lo_cost:.0f} to {hi_cost:.0f}"
    )
    lines += [
        f"In {seconds:g} s the cheetah travels {arm[('exact', 'MPPI')]['distance_mean']:.1f} m "
        f"(MPPI) and {arm[('exact', 'LP-MPPI')]['distance_mean']:.1f} m (LP-MPPI) planned through "
        f"the exact model, {arm[('learned', 'MPPI')]['distance_mean']:.1f} m and "
        f"{arm[('learned', 'LP-MPPI')]['distance_mean']:.1f} m through the learned one, while "
        f"every arm pays a control cost of {paid}. LP-MPPI's MSSD is "
        f"{arm[('exact', 'LP-MPPI')]['mssd_mean'] / arm[('exact', 'MPPI')]['mssd_mean']:.3f} x "
        f"MPPI's through the exact model and "
        f"{arm[('learned', 'LP-MPPI')]['mssd_mean'] / arm[('learned', 'MPPI')]['mssd_mean']:.3f} x "
        "through the learned one.",
        "",
    ]
    kept = {int(r["round"]): r for r in training if r["best"] == "1"}
    if kept:
        lines += [
            "Ensemble fits (kept epoch: lowest held-out MSE of the next observation):",
            "",
            "| round | transitions | kept epoch | held-out MSE | held-out NLL |",
            "|---|---|---|---|---|",
        ]
        for k in sorted(kept):
            r = kept[k]
            lines.append(
                f"| {k} | {r['transitions']} | {r['epoch']} | {float(r['holdout_mse']):.4g} | "
                f"{float(r['holdout_nll']):.3f} |"
            )
        lines.append("")
    if variants:
        lines += _variants_table(conf, summary, drops, variants)
    platforms = sorted({r["platform"] for r in rows})
    command = conf.get("command", "python -m experiments.world_model run")
    lines += [
        "![returns, smoothness and training](world_model.png)",
        "",
        f"Platform: {conf.get('cpu', '?')} ({', '.join(platforms)}); started "
        f"{conf.get('started', '?')}. Command: `{command}` with the settings of `study.json` "
        "(`defaults_differ`: what differs from the study's defaults). Tables regenerated from "
        "the raw `episodes.csv` and `training.csv` by "
        "`python -m experiments.world_model report DIR`.",
        "",
    ]
    (out / "world_model.md").write_text("\n".join(lines))
    links = "".join(f"- variant [{name}]({name}/world_model.md)\n" for name in variants or {})
    (out / "README.md").write_text(
        "# Report\n\n- [world_model.md](world_model.md)\n- [world_model.png](world_model.png)\n"
        "- raw: [episodes.csv](episodes.csv), [training.csv](training.csv), "
        "[study.json](study.json); derived: [summary.csv](summary.csv)\n" + links
    )


def _variants_table(conf: dict, summary, drops, variants: dict) -> list[str]:
    """Rows comparing this folder's learned model with those of its variant subfolders."""

    def row(name, cfg, summ, dr):
        arm = {(r["model"], r["method"]): r for r in summ}
        diff = dr["difference"]
        changed = (
            ", ".join(f"{k}={v}" for k, v in cfg.get("defaults_differ", {}).items()) or "defaults"
        )
        return (
            f"| {name} | {changed} | {arm[('learned', 'MPPI')]['return_mean']:.1f} | "
            f"{arm[('learned', 'LP-MPPI')]['return_mean']:.1f} | "
            f"{arm[('learned', 'MPPI')]['distance_mean']:.2f} | "
            f"{arm[('learned', 'LP-MPPI')]['distance_mean']:.2f} | "
            f"{diff[0]:+.3f} [{diff[1]:+.3f}, {diff[2]:+.3f}] |"
        )

    lines = [
        "Other learned models (subfolders; the same evaluation seeds and exact-model episodes, "
        "other data): learned-model returns and distances, and the difference of the relative "
        "drops of the return (MPPI minus LP-MPPI, 95% paired bootstrap CI).",
        "",
        "| folder | settings | MPPI return | LP-MPPI return | MPPI distance (m) | "
        "LP-MPPI distance (m) | MPPI minus LP-MPPI |",
        "|---|---|---|---|---|---|---|",
        row("this one", conf, summary, drops),
    ]
    for name, v in variants.items():
        lines.append(row(f"[{name}]({name}/world_model.md)", v["config"], v["summary"], v["drops"]))
    diffs = [drops["difference"]] + [v["drops"]["difference"] for v in variants.values()]
    below = sum(d[2] < 0 for d in diffs)
    above = sum(d[1] > 0 for d in diffs)
    lines += [
        "",
        f"Across these {len(diffs)} learned models the difference of the drops ranges from "
        f"{min(d[0] for d in diffs):+.3f} to {max(d[0] for d in diffs):+.3f}; its CI lies above 0 "
        f"(LP-MPPI more robust) for {above}, below 0 (LP-MPPI less robust) for {below} and "
        f"contains 0 for {len(diffs) - above - below}.",
    ]
    summaries = [summary] + [v["summary"] for v in variants.values()]
    ratios = []
    for summ in summaries:
        arm = {(r["model"], r["method"]): r for r in summ}
        for m in METHODS:
            ratios.append(arm[("learned", m)]["distance_mean"] / arm[("exact", m)]["distance_mean"])
    lines.append(
        f"Planned through any of them, the cheetah covers at most {max(ratios):.1%} of the "
        "distance it covers through the exact model with the same method and budget: the "
        "comparison is made where the model error is large."
    )
    return [*lines, ""]


# -- CLI -------------------------------------------------------------------------------------
def main(argv=None) -> int:
    """``python -m experiments.world_model {run,report}``."""
    p = argparse.ArgumentParser(
        prog="python -m experiments.world_model", description=__doc__.split("\n\n")[0]
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run or resume the study, then write its report")
    r.add_argument("--preset", choices=sorted(PRESETS), default="smoke")
    r.add_argument(
        "--config", help="a study.json to replay (its 'config' entry), instead of --preset"
    )
    r.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="override config fields (JSON values)",
    )
    r.add_argument("--out", required=True, help="results folder")
    r.add_argument(
        "--work",
        default=None,
        help="cache of data and models (default: results/world_model_work/<out name>)",
    )
    r.add_argument("--device", default="cpu")
    r.add_argument("--no-progress", action="store_true")
    rep = sub.add_parser(
        "report", help="write the tables and figure of a results folder from its raw data"
    )
    rep.add_argument("out")
    args = p.parse_args(argv)
    if args.cmd == "report":
        result = report(args.out)
        print(json.dumps(result["drops"], indent=2))
        return 0
    if args.config:
        values = json.loads(Path(args.config).read_text())["config"]
    else:
        values = dict(PRESETS[args.preset])
    names = {f.name for f in dataclasses.fields(WorldModelConfig)}
    for item in args.set:
        key, _, raw = item.partition("=")
        if key not in names:
            raise SystemExit(f"unknown config field {key!r}; known: {sorted(names)}")
        values[key] = json.loads(raw)
    cfg = WorldModelConfig(**values)
    work = args.work or str(Path("results") / "world_model_work" / Path(args.out).name)
    run_study(cfg, args.out, work, device=args.device, progress=not args.no_progress)
    print(json.dumps(report(args.out)["drops"], indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
