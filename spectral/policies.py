"""Load SB3 / rl-zoo3 agents for deterministic roll-outs.

Two layouts are understood:

* a plain SB3 model zip (``<anything>.zip``), optionally with ``<stem>.json`` (written by
  :mod:`spectral.train`: algorithm, env id), ``vecnormalize.pkl`` and ``config.yml`` beside it;
  a folder holding exactly one such zip is accepted too (the committed policies use this:
  ``spectral/policies/<env>/<env>.zip``);
* an rl-zoo3 log folder, as ``python -m rl_zoo3.train`` and ``rl_zoo3.load_from_hub`` write it:
  ``<root>/<algo>/<env>_<n>/<env>.zip`` with ``<env>_<n>/<env>/config.yml`` (and
  ``vecnormalize.pkl`` when the agent normalises observations). Pass the run folder
  ``<root>/<algo>/<env>_<n>``, or the log root with ``algo=`` and ``env_id=`` (the latest run is
  used).

Nothing is downloaded unless :func:`download_from_hub` is called explicitly.
"""

from __future__ import annotations

import json
import pickle
import re
import socket
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np

from .records import (
    ZOO_PUBLISHED,  # noqa: F401 (re-exported)
    best_evaluations,
    policy_records,
    refilled,
    replace_between,
    zoo_result,
)

ALGOS = ("sac", "td3", "ppo", "a2c", "ddpg", "tqc", "trpo")
_POLICY_MODULE = re.compile(r"stable_baselines3\.(\w+)\.policies|sb3_contrib\.(\w+)\.policies")
PACKAGE_POLICIES = Path(__file__).resolve().parent / "policies"


class HubUnavailableError(RuntimeError):
    """Raised when a hub download was requested but the hub cannot be reached."""


@dataclass
class Policy:
    """A loaded agent.

    Attributes:
        model: the SB3 algorithm object (``model.predict`` works on normalised observations).
        algo: lower-case algorithm name ("sac", "td3", "ppo", ...).
        env_id: Gymnasium id the agent acts in (e.g. "Ant-v5").
        vecnormalize: VecNormalize statistics (or None); applied by :meth:`predict`.
        path: the model zip.
        meta: JSON metadata beside the zip (training record) or {}.
        config: the zoo ``config.yml`` hyperparameters or {}.
        vecnormalize_path: the ``vecnormalize.pkl`` that was loaded, or None.
        zoo_env_id: the env id the agent was trained on (``Ant-v4`` for a hub agent used on
            ``Ant-v5``).
        meta_path: the JSON file ``meta`` was read from, or None.
    """

    model: Any
    algo: str
    env_id: str
    vecnormalize: Any = None
    path: Path | None = None
    meta: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    vecnormalize_path: Path | None = None
    zoo_env_id: str | None = None
    meta_path: Path | None = None

    def describe(self) -> str:
        """One line: model, algorithm, env, and which VecNormalize statistics were loaded."""
        trained = (
            f" (trained on {self.zoo_env_id})"
            if self.zoo_env_id and self.zoo_env_id != self.env_id
            else ""
        )
        stats = (
            f"VecNormalize statistics {self.vecnormalize_path}"
            if self.vecnormalize_path
            else "no VecNormalize"
        )
        return f"{self.algo.upper()} {self.path} for {self.env_id}{trained}; {stats}"

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        """Apply the agent's observation normalisation, ``(..., obs_dim) -> (..., obs_dim)``."""
        if self.vecnormalize is None:
            return obs
        return self.vecnormalize.normalize_obs(obs)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Action(s) for raw env observation(s): ``(obs_dim,) -> (nu,)`` or
        ``(B, obs_dim) -> (B, nu)``.

        Actions are clipped to the env's action space (as SB3's ``predict`` does for PPO; SAC/TD3
        actions already lie inside it).
        """
        act, _ = self.model.predict(
            self.normalize_obs(np.asarray(obs)), deterministic=deterministic
        )
        space = self.model.action_space
        return np.clip(act, space.low, space.high)


def _yaml_load(path: Path) -> Any:
    """Load a zoo yml (which may carry ``!!python/object/apply:collections.OrderedDict``) safely."""
    import yaml

    class _Loader(yaml.SafeLoader):
        pass

    def _odict(loader, node):
        pairs = loader.construct_sequence(node.value[0], deep=True) if node.value else []
        return {k: v for k, v in pairs}

    _Loader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _odict)
    with open(path) as f:
        data = yaml.load(f, Loader=_Loader)
    if isinstance(data, list):  # list of [key, value] pairs
        data = {k: v for k, v in data}
    return data or {}


def algo_from_zip(zip_path: str | Path) -> str | None:
    """Infer the algorithm from the policy class module stored in an SB3 zip's ``data`` file."""
    with zipfile.ZipFile(zip_path) as z:
        data = json.loads(z.read("data"))
    mod = str(data.get("policy_class", {}).get("__module__", ""))
    m = _POLICY_MODULE.search(mod)
    if not m:
        return None
    name = (m.group(1) or m.group(2)).lower()
    if name == "common":  # ActorCriticPolicy: shared by PPO and A2C; PPO stores its clip range
        return "ppo" if "clip_range" in data else "a2c"
    return name


_CHECKPOINT = re.compile(r"rl_model_\d+_steps\.zip")
_RUN = re.compile(r"(.+)_(\d+)")


def env_versions(env_id: str) -> list[str]:
    """``env_id`` and the same env's older versions, newest first:
    ``Ant-v5 -> [Ant-v5, Ant-v4, ..., Ant-v0]``.

    The hub's zoo agents were trained on ``-v3``/``-v4`` ids; our envs are ``-v5``.
    """
    m = re.fullmatch(r"(.+)-v(\d+)", env_id)
    return [env_id] + (
        [f"{m.group(1)}-v{v}" for v in range(int(m.group(2)) - 1, -1, -1)] if m else []
    )


def _latest_run(root: Path, algo: str, env_id: str) -> Path:
    """Latest zoo run ``root/algo/<env>_<n>`` for ``env_id`` or, failing that, its newest older
    version."""
    from rl_zoo3.utils import get_latest_run_id

    for name in env_versions(env_id):
        n = get_latest_run_id(str(root / algo), name)
        if n > 0:
            return root / algo / f"{name}_{n}"
    raise FileNotFoundError(
        f"no rl-zoo3 run '<env>_<n>' for env in {env_versions(env_id)} under {root / algo}"
    )


def _model_zip(run: Path, env_id: str | None, best: bool) -> Path:
    """The model zip of a folder, as ``rl_zoo3.utils.get_model_path`` picks it.

    The final model ``<env>.zip`` (the zoo's default); ``best_model.zip`` with ``best=True`` or
    when it is the only model; checkpoints ``rl_model_<n>_steps.zip`` are never picked.
    """
    if best:
        if not (run / "best_model.zip").is_file():
            raise FileNotFoundError(f"best=True but {run / 'best_model.zip'} does not exist")
        return run / "best_model.zip"
    zips = sorted(
        z
        for z in run.glob("*.zip")
        if z.name != "best_model.zip" and not _CHECKPOINT.fullmatch(z.name)
    )
    for name in env_versions(env_id) if env_id else []:
        if run / f"{name}.zip" in zips:
            return run / f"{name}.zip"
    if not zips and (run / "best_model.zip").is_file():
        return run / "best_model.zip"
    if len(zips) != 1:
        raise FileNotFoundError(
            f"expected exactly one model zip in {run} besides best_model.zip and checkpoints "
            f"(found {[z.name for z in zips]}); pass the zip itself"
        )
    return zips[0]


def resolve_policy_path(
    path: str | Path, algo: str | None = None, env_id: str | None = None, best: bool = False
) -> dict[str, Any]:
    """Find the model zip and its companions the way rl-zoo3 does.

    ``path`` is a zip, a folder with one model zip, a zoo run folder ``<root>/<algo>/<env>_<n>``,
    or a zoo log root (then ``algo`` is required and ``env_id`` picks the latest run of that env or
    of its newest older version, e.g. ``Ant-v4_3`` for ``Ant-v5``). As in ``rl_zoo3.enjoy``, the
    statistics and configs of a run live in ``<run>/<zoo env>/`` where ``<zoo env>`` is the id
    the agent was trained on (the model zip's name), not the id it is used with.

    Returns a dict with keys ``zip, vecnormalize, config, args, meta_json, env_id, zoo_env_id,
    algo`` (paths are Path or None). Raises FileNotFoundError when no model zip is found or when
    the run's config says ``normalize`` but its ``vecnormalize.pkl`` is missing.
    """
    p = Path(path).expanduser()
    if not p.exists():
        raise FileNotFoundError(f"policy path {str(p)!r} does not exist")
    if p.is_dir() and not any(p.glob("*.zip")):  # a zoo log root: <root>/<algo>/<env>_<n>
        algos = sorted(d.name for d in p.iterdir() if d.is_dir() and d.name.lower() in ALGOS)
        if algos:
            if algo is None:
                if len(algos) > 1:
                    raise ValueError(
                        f"{p} is an rl-zoo3 log folder with runs of {algos}: pass algo= (--algo)"
                    )
                algo = algos[0]
            if env_id is None:
                raise ValueError(
                    f"{p} is an rl-zoo3 log folder: pass env_id= (--env) to pick the run"
                )
            p = _latest_run(p, str(algo).lower(), env_id)
    if p.is_dir():
        z = _model_zip(p, env_id, best)
    else:
        if p.suffix != ".zip":
            raise ValueError(f"path={str(p)!r}: expected an SB3 model .zip or a folder")
        z = p
    run_dir = z.parent
    run_name = _RUN.fullmatch(run_dir.name)
    zoo_env = run_name.group(1) if z.name == "best_model.zip" and run_name else z.stem
    env = env_id or zoo_env
    # rl-zoo3: stats_path = <run>/<env name it trained on>; our plain layout keeps them beside
    # the zip
    cand_dirs = [
        d for d in dict.fromkeys([run_dir / zoo_env, run_dir / env, run_dir]) if d.is_dir()
    ]
    stats_dir = next(
        (
            d
            for d in cand_dirs
            if (d / "config.yml").is_file() or (d / "vecnormalize.pkl").is_file()
        ),
        None,
    )

    def in_stats(name: str) -> Path | None:
        return stats_dir / name if stats_dir is not None and (stats_dir / name).is_file() else None

    config, vecnorm = in_stats("config.yml"), in_stats("vecnormalize.pkl")
    if (
        config is not None
        and vecnorm is None
        and str(_yaml_load(config).get("normalize", False)).lower() not in ("false", "none")
    ):
        raise FileNotFoundError(
            f"{config} says normalize: {_yaml_load(config)['normalize']!r} but "
            f"{stats_dir / 'vecnormalize.pkl'} does not exist: the agent would see raw observations"
        )
    meta_json = run_dir / f"{z.stem}.json"
    algo_guess = algo
    if algo_guess is None and meta_json.is_file():
        algo_guess = json.loads(meta_json.read_text()).get("algo")
    args = in_stats("args.yml")
    if algo_guess is None and args is not None:
        algo_guess = _yaml_load(args).get("algo")
    if algo_guess is None and run_dir.parent.name.lower() in ALGOS and run_name:
        algo_guess = run_dir.parent.name.lower()
    if algo_guess is None:
        algo_guess = algo_from_zip(z)
    if algo_guess is None:
        raise ValueError(f"cannot infer the algorithm of {z}; pass algo= one of {ALGOS}")
    return {
        "zip": z,
        "vecnormalize": vecnorm,
        "config": config,
        "args": args,
        "meta_json": meta_json if meta_json.is_file() else None,
        "env_id": env,
        "zoo_env_id": zoo_env,
        "algo": str(algo_guess).lower(),
    }


def _algo_class(algo: str):
    import stable_baselines3 as sb3

    table = {"sac": sb3.SAC, "td3": sb3.TD3, "ppo": sb3.PPO, "a2c": sb3.A2C, "ddpg": sb3.DDPG}
    if algo in table:
        return table[algo]
    if algo in ("tqc", "trpo"):
        try:
            import sb3_contrib
        except ImportError as e:  # pragma: no cover - depends on optional package
            raise ImportError(
                f"algo={algo!r} needs the sb3-contrib package (pip install sb3-contrib)"
            ) from e
        return {"tqc": sb3_contrib.TQC, "trpo": sb3_contrib.TRPO}[algo]
    raise ValueError(f"algo={algo!r} is not supported; allowed: {ALGOS}")


def load_policy(
    path: str | Path,
    algo: str | None = None,
    env_id: str | None = None,
    device: str = "cpu",
    best: bool = False,
) -> Policy:
    """Load an agent from a model zip, a folder holding one, or an rl-zoo3 log folder.

    Args:
        path: ``model.zip``; a folder with one zip; a zoo run folder ``<root>/<algo>/<env>_<n>``;
            or a zoo log root (then ``algo`` and ``env_id`` pick the latest run).
        algo: override the inferred algorithm (needed for a log root with runs of several).
        env_id: the env the agent is used with (default: the zip's file name, as the zoo names it);
            a zoo run of an older version (``Ant-v4``) still finds its statistics in
            ``<run>/Ant-v4/``.
        best: load ``best_model.zip`` instead of the final model (``rl_zoo3.enjoy --load-best``).

    :meth:`Policy.describe` says which VecNormalize statistics were loaded.
    """
    info = resolve_policy_path(path, algo=algo, env_id=env_id, best=best)
    cls = _algo_class(info["algo"])
    # custom_objects: schedules/noise pickled in the zip are irrelevant for prediction
    model = cls.load(
        str(info["zip"]),
        device=device,
        custom_objects={
            "learning_rate": 0.0,
            "lr_schedule": lambda _: 0.0,
            "clip_range": lambda _: 0.0,
        },
    )
    vn = None
    if info["vecnormalize"] is not None:
        with open(info["vecnormalize"], "rb") as f:
            vn = pickle.load(f)
        vn.training = False
        vn.norm_reward = False
    meta = json.loads(info["meta_json"].read_text()) if info["meta_json"] is not None else {}
    config = _yaml_load(info["config"]) if info["config"] is not None else {}
    env = meta.get("env_id", info["env_id"]) if env_id is None else env_id
    return Policy(
        model=model,
        algo=info["algo"],
        env_id=env,
        vecnormalize=vn,
        path=info["zip"],
        meta=meta,
        config=config,
        vecnormalize_path=info["vecnormalize"],
        zoo_env_id=info["zoo_env_id"],
        meta_path=info["meta_json"],
    )


def evaluate(
    model, env_id: str, episodes: int, seed: int, vecnormalize=None, progress: bool = False
) -> dict[str, Any]:
    """Deterministic evaluation: returns mean/std return and mean length over ``episodes``."""
    from torch_lpmppi.models.gym_env import gym_make

    env = gym_make(env_id)
    rets, lens = [], []
    it = range(episodes)
    if progress:
        from experiments.progress import progress as tqdm

        it = tqdm(it, desc="eval", unit="ep")
    for e in it:
        obs, _ = env.reset(seed=seed + 10_000 + e)
        ret, n, done = 0.0, 0, False
        while not done:
            o = vecnormalize.normalize_obs(obs) if vecnormalize is not None else obs
            a, _ = model.predict(o, deterministic=True)
            obs, r, term, trunc, _ = env.step(a)
            ret += float(r)
            n += 1
            done = term or trunc
        rets.append(ret)
        lens.append(n)
    env.close()
    return {
        "eval_episodes": episodes,
        "eval_return_mean": float(np.mean(rets)),
        "eval_return_std": float(np.std(rets)),
        "eval_length_mean": float(np.mean(lens)),
        "eval_returns": [float(r) for r in rets],
    }


def read_evaluations(meta_json: str | Path) -> list[dict[str, Any]]:
    """The ``evaluations`` recorded in a policy's ``<env>.json`` ([] when none or no file)."""
    p = Path(meta_json)
    if not p.is_file():
        return []
    return list(json.loads(p.read_text()).get("evaluations", []))


def atomic_write(path: str | Path, write) -> None:
    """``write(tmp)`` to ``<stem>.partial<suffix>`` beside ``path``, then rename it over ``path``:
    a process killed while saving (a hard stop during a minute-long replay-buffer dump)
    leaves the previous file whole instead of a truncated one that nothing can load."""
    import os

    path = Path(path)
    tmp = path.with_name(f"{path.stem}.partial{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def with_evaluation(
    evaluations: list[dict[str, Any]], result: dict[str, Any], steps: int, seed: int, by: str
) -> list[dict[str, Any]]:
    """``evaluations`` with the :func:`evaluate` ``result`` of the model at ``steps`` added.

    Parameters
    ----------
    evaluations : list of dict
        The entries recorded so far (the ``evaluations`` of a policy's ``<env>.json``).
    result : dict
        What :func:`evaluate` returned.
    steps : int
        Training steps of the evaluated model.
    seed : int
        The training seed whose evaluation seeds were used.
    by : str
        What ran it (``"spectral.train"``, ``"spectral.policies evaluate"``).

    Returns
    -------
    list of dict
        A new list sorted by steps; an earlier entry of the same steps, episodes and seed is
        replaced (the evaluation is deterministic on one platform). Each entry names the
        ``platform`` that ran it (:func:`experiments.platform.platform_key`): on another CPU's
        kernels the episodes differ in their last bits, which MuJoCo's chaotic dynamics amplify.
    """
    import time

    from experiments.platform import platform_key

    entry = {
        "steps": int(steps),
        "episodes": int(result["eval_episodes"]),
        "seed": int(seed),
        "return_mean": float(result["eval_return_mean"]),
        "return_std": float(result["eval_return_std"]),
        "length_mean": float(result["eval_length_mean"]),
        "returns": [float(r) for r in result["eval_returns"]],
        "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "by": by,
        "platform": platform_key(),
    }
    same = (entry["steps"], entry["episodes"], entry["seed"])
    kept = [e for e in evaluations if (e["steps"], e["episodes"], e["seed"]) != same]
    return sorted(kept + [entry], key=lambda e: (e["steps"], e["episodes"]))


def record_evaluation(
    meta_json: str | Path, result: dict[str, Any], steps: int, seed: int, by: str
) -> None:
    """Add an :func:`evaluate` result to the ``evaluations`` of the policy's ``<env>.json`` (the
    file :mod:`spectral.train` writes beside the model zip), replacing the file atomically; see
    :func:`with_evaluation` for the arguments."""
    p = Path(meta_json)
    if not p.is_file():
        raise FileNotFoundError(
            f"meta_json={str(p)!r} does not exist; evaluations are recorded in the <env>.json "
            "that spectral.train writes beside the model zip"
        )
    meta = json.loads(p.read_text())
    meta["evaluations"] = with_evaluation(meta.get("evaluations", []), result, steps, seed, by)
    atomic_write(p, lambda tmp: tmp.write_text(json.dumps(meta, indent=2)))


def policy_rows(root: str | Path) -> list[dict[str, Any]]:
    """One row per policy folder under ``root`` (see :func:`policy_records`).

    Each row: ``policy`` (folder name), ``algo``, ``env_id``, ``steps``, ``steps_requested``,
    ``finished``, ``wall_time_s``, ``resumes``, ``refills`` (resumes whose replay buffer was
    refilled), ``hours_left`` (an unfinished run's steps left at its average rate so far, steps
    over wall time, else None), ``not_trained_further`` (why a record marked so, such as a snapshot,
    stays unfinished, else None), ``evaluation`` (the recorded evaluation at the model's current
    steps with the most episodes, else None) and ``zoo`` (:func:`zoo_result`).
    """
    rows = []
    for d, meta in policy_records(root):
        steps = int(meta["steps"])
        evaluation = best_evaluations(meta).get(steps)
        if evaluation is None and "eval_return_mean" in meta and not meta.get("checkpoint"):
            evaluation = {
                "steps": steps,
                "episodes": meta["eval_episodes"],
                "seed": meta.get("seed", 0),
                "return_mean": meta["eval_return_mean"],
                "return_std": meta["eval_return_std"],
                "length_mean": meta["eval_length_mean"],
                "by": "spectral.train",
            }
        resumes = meta.get("resumes", [])
        wall, requested = float(meta.get("wall_time_s", 0.0)), int(meta["steps_requested"])
        frozen = meta.get("not_trained_further")
        hours_left = (
            (requested - steps) * wall / steps / 3600
            if steps < requested and wall > 0 and steps > 0 and not frozen
            else None
        )
        rows.append(
            {
                "policy": d.name,
                "algo": meta["algo"],
                "env_id": meta["env_id"],
                "steps": steps,
                "steps_requested": requested,
                "finished": steps >= requested,
                "wall_time_s": wall,
                "hours_left": hours_left,
                "not_trained_further": frozen,
                "resumes": len(resumes),
                "refills": sum(refilled(r) for r in resumes),
                "evaluation": evaluation,
                "zoo": zoo_result(meta["algo"], meta["env_id"]),
            }
        )
    return rows


def policy_table(root: str | Path) -> str:
    """:func:`policy_rows` as a Markdown table (what ``python -m spectral.policies table``
    prints)."""
    lines = [
        "| policy | algo | env | training steps (zoo's budget) | wall time | resumes (refilled) | "
        "deterministic return (episodes) | zoo's published return |",
        "|---|---|---|---|---:|---|---|---|",
    ]
    for r in policy_rows(root):
        e, z = r["evaluation"], r["zoo"]
        ev = (
            "not evaluated at these steps"
            if e is None
            else f"{e['return_mean']:.0f} +- {e['return_std']:.0f} ({e['episodes']})"
        )
        zz = (
            "none published"
            if z is None
            else f"{z['mean_reward']:.0f} +- {z['std_reward']:.0f} "
            f"({z['env']}, {z['n_timesteps']:,} steps)"
        )
        if r["finished"]:
            state = ""
        elif r["not_trained_further"]:
            state = f" (unfinished; not trained further: {r['not_trained_further']})"
        else:
            state = (
                " (unfinished"
                + (
                    ""
                    if r["hours_left"] is None
                    else f"; about {r['hours_left']:.1f} h left at its rate so far"
                )
                + ")"
            )
        lines.append(
            f"| `{r['policy']}` | {r['algo'].upper()} | {r['env_id']} | {r['steps']:,} of "
            f"{r['steps_requested']:,}{state} | {r['wall_time_s'] / 3600:.1f} h | {r['resumes']} "
            f"({r['refills']}) | {ev} | {zz} |"
        )
    return "\n".join(lines) + "\n"


README_MARKERS = (
    "<!-- policies table: python -m spectral.policies table spectral/policies "
    "--readme README.md -->",
    "<!-- /policies table -->",
)


def update_readme(readme: str | Path, root: str | Path) -> bool:
    """Replace the policies table between :data:`README_MARKERS` in ``readme``; True if it
    changed."""
    return replace_between(readme, README_MARKERS, policy_table(root))


DEFAULT_POLICIES = {"Humanoid-v5": "Humanoid-v5-tqc"}
"""Env id -> folder of its default committed policy where that is not ``spectral/policies/<env>``:
the best-trained agent (on Humanoid TQC, the zoo's best algorithm there)."""


def packaged_policy_path(env_id: str) -> Path:
    """Folder of the default policy committed with this package for ``env_id``:
    ``spectral/policies/<folder>`` with the folder of :data:`DEFAULT_POLICIES`, else ``<env>``."""
    p = PACKAGE_POLICIES / DEFAULT_POLICIES.get(env_id, env_id)
    if not (p / f"{env_id}.zip").is_file():
        have = (
            sorted(
                {z.stem for d in PACKAGE_POLICIES.iterdir() if d.is_dir() for z in d.glob("*.zip")}
            )
            if PACKAGE_POLICIES.is_dir()
            else []
        )
        raise FileNotFoundError(
            f"env_id={env_id!r}: no packaged policy; envs with one: {have}. "
            "Pass --policy PATH (an SB3 zip or rl-zoo3 log folder)."
        )
    return p


def _reachable(url: str, timeout: float) -> bool:
    u = urlparse(url)
    host = u.hostname
    port = u.port or (443 if u.scheme == "https" else 80)
    if not host:
        return False
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def download_from_hub(
    algo: str,
    env_id: str,
    folder: str | Path,
    organization: str = "sb3",
    endpoint: str | None = None,
    timeout: float = 5.0,
    exp_id: int = 1,
) -> Path:
    """Fetch ``{organization}/{algo}-{env_id}`` from the Hugging Face hub into the zoo layout.

    Only called on explicit request. Returns the run folder ``folder/algo/<env>_<exp_id>`` that
    :func:`load_policy` accepts. Raises :class:`HubUnavailableError` (naming the offline path to
    use instead) when the hub cannot be reached or the download fails.
    """
    import os

    algo = str(algo).lower()
    if algo not in ALGOS:
        raise ValueError(f"algo={algo!r} is not supported; allowed: {ALGOS}")
    endpoint = endpoint or os.environ.get("HF_ENDPOINT", "https://huggingface.co")
    run = Path(folder) / algo / f"{env_id}_{exp_id}"
    offline_hint = (
        f"Without network access, copy the agent from the rl-baselines3-zoo 'rl-trained-agents' "
        f"folder (or any rl-zoo3 log folder) so that {run / (env_id + '.zip')} exists, with "
        f"{run / env_id / 'config.yml'} and, if the agent has one, "
        f"{run / env_id / 'vecnormalize.pkl'}; then call load_policy({str(run)!r}) "
        f"(or pass --policy {run} to the CLI)."
    )
    repo = f"{organization}/{algo}-{env_id}"
    if os.environ.get("HF_HUB_OFFLINE", "0") not in ("0", "", "false", "False") or not _reachable(
        endpoint, timeout
    ):
        raise HubUnavailableError(
            f"cannot reach the model hub at {endpoint} to download {repo}. {offline_hint}"
        )
    try:
        from huggingface_hub import hf_hub_download
    except ImportError as e:
        raise HubUnavailableError(
            f"downloading {repo} needs the huggingface_hub package. {offline_hint}"
        ) from e
    import shutil

    name = f"{algo}-{env_id}"
    try:
        files = {
            k: hf_hub_download(repo, k, endpoint=endpoint) for k in (f"{name}.zip", "config.yml")
        }
        try:
            files["vecnormalize.pkl"] = hf_hub_download(
                repo, "vec_normalize.pkl", endpoint=endpoint
            )
        except Exception:  # the agent has no normalisation statistics
            pass
    except Exception as e:
        raise HubUnavailableError(
            f"downloading {repo} from {endpoint} failed ({type(e).__name__}: {e}). {offline_hint}"
        ) from e
    (run / env_id).mkdir(parents=True, exist_ok=True)
    shutil.copy(files[f"{name}.zip"], run / f"{env_id}.zip")
    shutil.copy(files["config.yml"], run / env_id / "config.yml")
    if "vecnormalize.pkl" in files:
        shutil.copy(files["vecnormalize.pkl"], run / env_id / "vecnormalize.pkl")
    return run


def main(argv: list[str] | None = None) -> int:
    """``python -m spectral.policies download --algo sac --env Ant-v4 --folder rl-trained-agents``
    (the only code path that touches the network), ``... show PATH`` (print what the loader finds),
    ``... evaluate PATH --episodes 10 [--record]`` (deterministic return, on the seeds of the
    evaluation that :mod:`spectral.train` runs at the end of each run, so its first episodes repeat
    that one's; ``--record`` keeps it in the policy's ``<env>.json``) or ``... table [ROOT]
    [--readme FILE]`` (the policies, their recorded evaluations and the zoo's results) or
    ``... curves [ROOT] [--figure PNG] [--readme FILE]`` (each run's evaluations over its
    training, :mod:`spectral.curves`); the documentation's spectral page carries both tables,
    regenerated by ``python docs/generate.py``."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m spectral.policies")
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser(
        "download", help="fetch an rl-zoo3 agent from the Hugging Face hub (needs network)"
    )
    d.add_argument("--algo", required=True, help=f"algorithm, one of {', '.join(ALGOS)}")
    d.add_argument("--env", required=True, help="env id of the hub agent, e.g. Ant-v4")
    d.add_argument("--folder", required=True, help="zoo log folder to write <algo>/<env>_1/ into")
    d.add_argument("--organization", default="sb3", help="hub organisation (default: %(default)s)")
    s = sub.add_parser(
        "show", help="print the algorithm, env and files the loader resolves for PATH"
    )
    s.add_argument(
        "path",
        help="model zip, folder with one, rl-zoo3 run folder, or log root (with --algo, --env)",
    )
    s.add_argument(
        "--algo",
        default=None,
        help="algorithm, for a log root with runs of several (default: inferred)",
    )
    s.add_argument(
        "--env", default=None, help="env the agent is used with (default: the model zip's name)"
    )
    s.add_argument(
        "--best",
        action="store_true",
        help="best_model.zip instead of the final model (default: final)",
    )
    e = sub.add_parser(
        "evaluate",
        help="deterministic return of the agent at PATH (the seeds spectral.train's "
        "final evaluation uses: reset seed SEED + 10000 + episode)",
    )
    e.add_argument(
        "path",
        help="model zip, folder with one, rl-zoo3 run folder, or log root (with --algo, --env)",
    )
    e.add_argument(
        "--episodes", type=int, default=10, help="episodes to roll out (default: %(default)s)"
    )
    e.add_argument(
        "--seed",
        type=int,
        default=None,
        help="the training seed whose evaluation seeds to use (default: the seed of the agent's "
        "<env>.json, else 0)",
    )
    e.add_argument(
        "--algo",
        default=None,
        help="algorithm, for a log root with runs of several (default: inferred)",
    )
    e.add_argument(
        "--env", default=None, help="env the agent is used with (default: the model zip's name)"
    )
    e.add_argument(
        "--best",
        action="store_true",
        help="best_model.zip instead of the final model (default: final)",
    )
    e.add_argument(
        "--json", action="store_true", help="print the result as JSON (with every episode's return)"
    )
    e.add_argument(
        "--record",
        action="store_true",
        help="add the result to the evaluations of the <env>.json beside the model "
        "(what `table` shows)",
    )
    t = sub.add_parser(
        "table",
        help="Markdown table of the policies under ROOT: steps, resumes, the recorded "
        "evaluation at the current steps, the zoo's published return",
    )
    t.add_argument(
        "root",
        nargs="?",
        default=str(PACKAGE_POLICIES),
        help="folder of policy folders (default: %(default)s)",
    )
    t.add_argument(
        "--readme",
        default=None,
        help="write the table between the policies-table markers of this file",
    )
    c = sub.add_parser(
        "curves",
        help="learning curves of the runs under ROOT from their recorded evaluations: "
        "a Markdown history table, a figure, or both",
    )
    c.add_argument(
        "root",
        nargs="?",
        default=str(PACKAGE_POLICIES),
        help="folder of policy folders (default: %(default)s)",
    )
    c.add_argument(
        "--figure", default=None, help="write the curves as a PNG (one panel per run) to this path"
    )
    c.add_argument(
        "--readme",
        default=None,
        help="write the history table between the evaluation-history markers of this file",
    )
    a = p.parse_args(argv)
    if a.cmd == "curves":
        from . import curves

        try:
            if a.figure is not None:
                curves.plot_learning_curves(curves.learning_curves(a.root), a.figure)
                print(f"{a.figure}: written")
            if a.readme is not None:
                print(
                    f"""{a.readme}: {
                        "updated"
                        if curves.update_readme(a.readme, a.root)
                        else "already up to date"
                    }"""
                )
            if a.figure is None and a.readme is None:
                print(curves.history_table(a.root), end="")
        except (FileNotFoundError, ValueError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        return 0
    if a.cmd == "table":
        try:
            if a.readme is not None:
                print(
                    f"{a.readme}: "
                    f"{'updated' if update_readme(a.readme, a.root) else 'already up to date'}"
                )
            else:
                print(policy_table(a.root), end="")
        except (FileNotFoundError, ValueError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        return 0
    if a.cmd == "evaluate" and a.episodes < 1:
        p.error(f"--episodes={a.episodes} must be >= 1")
    if a.cmd == "download":
        try:
            run = download_from_hub(a.algo, a.env, a.folder, organization=a.organization)
        except HubUnavailableError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(run)
        return 0
    if a.cmd == "evaluate":
        try:
            pol = load_policy(a.path, algo=a.algo, env_id=a.env, best=a.best)
        except (FileNotFoundError, ValueError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        seed = (
            int(pol.meta.get("seed", 0)) if a.seed is None else a.seed
        )  # the run's own evaluation seeds
        res = evaluate(pol.model, pol.env_id, a.episodes, seed, vecnormalize=pol.vecnormalize)
        res = {
            "policy": str(pol.path),
            "algo": pol.algo,
            "env_id": pol.env_id,
            "train_steps": int(pol.model.num_timesteps),
            "seed": seed,
            **res,
        }
        if a.record:
            if pol.meta_path is None:
                print(
                    f"error: no <env>.json beside {pol.path} to record the evaluation in",
                    file=sys.stderr,
                )
                return 2
            record_evaluation(
                pol.meta_path, res, res["train_steps"], seed, by="spectral.policies evaluate"
            )
        if a.json:
            print(json.dumps(res, indent=2))
        else:
            print(
                f"{pol.describe()}\n{res['train_steps']} training steps: "
                f"return {res['eval_return_mean']:.1f} +- {res['eval_return_std']:.1f} "
                f"over {a.episodes} episodes (mean length {res['eval_length_mean']:.1f}); "
                f"returns {[round(r, 1) for r in res['eval_returns']]}"
            )
        return 0
    try:
        info = resolve_policy_path(a.path, algo=a.algo, env_id=a.env, best=a.best)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for k, v in info.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
