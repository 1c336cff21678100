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
    """

    model: Any
    algo: str
    env_id: str
    vecnormalize: Any = None
    path: Path | None = None
    meta: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        """Apply the agent's observation normalisation, ``(..., obs_dim) -> (..., obs_dim)``."""
        if self.vecnormalize is None:
            return obs
        return self.vecnormalize.normalize_obs(obs)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Action(s) for raw env observation(s): ``(obs_dim,) -> (nu,)`` or ``(B, obs_dim) -> (B, nu)``.

        Actions are clipped to the env's action space (as SB3's ``predict`` does for PPO; SAC/TD3
        actions already lie inside it).
        """
        act, _ = self.model.predict(self.normalize_obs(np.asarray(obs)), deterministic=deterministic)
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


def _latest_run(root: Path, algo: str, env_id: str) -> Path:
    algo_dir = root / algo
    runs = []
    if algo_dir.is_dir():
        for d in algo_dir.iterdir():
            m = re.fullmatch(re.escape(env_id) + r"_(\d+)", d.name)
            if m and d.is_dir():
                runs.append((int(m.group(1)), d))
    if not runs:
        raise FileNotFoundError(f"no rl-zoo3 run '{env_id}_<n>' under {algo_dir}")
    return max(runs)[1]


def resolve_policy_path(path: str | Path, algo: str | None = None, env_id: str | None = None) -> dict[str, Any]:
    """Find the model zip and its companions.

    Returns a dict with keys ``zip, vecnormalize, config, args, meta_json, env_id, algo``
    (paths are Path or None). Raises FileNotFoundError when no model zip is found.
    """
    p = Path(path).expanduser()
    if not p.exists():
        raise FileNotFoundError(f"policy path {str(p)!r} does not exist")
    if p.is_dir() and algo is not None and env_id is not None and (p / algo).is_dir():
        p = _latest_run(p, algo, env_id)  # log root
    if p.is_dir():
        zips = sorted(p.glob("*.zip"))
        if env_id is not None and (p / f"{env_id}.zip").is_file():
            zips = [p / f"{env_id}.zip"]
        if len(zips) != 1:
            raise FileNotFoundError(
                f"expected exactly one model zip in {p} (found {[z.name for z in zips]}); pass the zip itself"
            )
        z = zips[0]
    else:
        if p.suffix != ".zip":
            raise ValueError(f"path={str(p)!r}: expected an SB3 model .zip or a folder")
        z = p
    stem = z.stem
    env = env_id or stem
    run_dir = z.parent
    # zoo layout keeps stats/config in <run>/<env>/, plain layout beside the zip
    cand_dirs = [run_dir / env, run_dir]

    def first(name: str) -> Path | None:
        for d in cand_dirs:
            if (d / name).is_file():
                return d / name
        return None

    meta_json = run_dir / f"{stem}.json"
    algo_guess = algo
    if algo_guess is None and meta_json.is_file():
        algo_guess = json.loads(meta_json.read_text()).get("algo")
    args = first("args.yml")
    if algo_guess is None and args is not None:
        algo_guess = _yaml_load(args).get("algo")
    if algo_guess is None and run_dir.parent.name.lower() in ALGOS and re.fullmatch(
        re.escape(env) + r"_\d+", run_dir.name
    ):
        algo_guess = run_dir.parent.name.lower()
    if algo_guess is None:
        algo_guess = algo_from_zip(z)
    if algo_guess is None:
        raise ValueError(f"cannot infer the algorithm of {z}; pass algo= one of {ALGOS}")
    return {"zip": z, "vecnormalize": first("vecnormalize.pkl"), "config": first("config.yml"), "args": args,
            "meta_json": meta_json if meta_json.is_file() else None, "env_id": env, "algo": str(algo_guess).lower()}


def _algo_class(algo: str):
    import stable_baselines3 as sb3

    table = {"sac": sb3.SAC, "td3": sb3.TD3, "ppo": sb3.PPO, "a2c": sb3.A2C, "ddpg": sb3.DDPG}
    if algo in table:
        return table[algo]
    if algo in ("tqc", "trpo"):
        try:
            import sb3_contrib
        except ImportError as e:  # pragma: no cover - depends on optional package
            raise ImportError(f"algo={algo!r} needs the sb3-contrib package (pip install sb3-contrib)") from e
        return {"tqc": sb3_contrib.TQC, "trpo": sb3_contrib.TRPO}[algo]
    raise ValueError(f"algo={algo!r} is not supported; allowed: {ALGOS}")


def load_policy(path: str | Path, algo: str | None = None, env_id: str | None = None, device: str = "cpu") -> Policy:
    """Load an agent from a model zip, a folder holding one, or an rl-zoo3 log folder.

    Args:
        path: ``model.zip``; a folder with one zip; a zoo run folder ``<root>/<algo>/<env>_<n>``;
            or a zoo log root (then ``algo`` and ``env_id`` pick the latest run).
        algo: override the inferred algorithm.
        env_id: override the env id (default: the zip's file name, as the zoo names it).
    """
    info = resolve_policy_path(path, algo=algo, env_id=env_id)
    cls = _algo_class(info["algo"])
    # custom_objects: schedules/noise pickled in the zip are irrelevant for prediction
    model = cls.load(str(info["zip"]), device=device,
                     custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0})
    vn = None
    if info["vecnormalize"] is not None:
        with open(info["vecnormalize"], "rb") as f:
            vn = pickle.load(f)
        vn.training = False
        vn.norm_reward = False
    meta = json.loads(info["meta_json"].read_text()) if info["meta_json"] is not None else {}
    config = _yaml_load(info["config"]) if info["config"] is not None else {}
    env = meta.get("env_id", info["env_id"]) if env_id is None else env_id
    return Policy(model=model, algo=info["algo"], env_id=env, vecnormalize=vn, path=info["zip"], meta=meta,
                  config=config)


def packaged_policy_path(env_id: str) -> Path:
    """Folder of the policy committed with this package for ``env_id`` (``spectral/policies/<env>``)."""
    p = PACKAGE_POLICIES / env_id
    if not (p / f"{env_id}.zip").is_file():
        have = sorted(d.name for d in PACKAGE_POLICIES.iterdir() if (d / f"{d.name}.zip").is_file()) \
            if PACKAGE_POLICIES.is_dir() else []
        raise FileNotFoundError(f"env_id={env_id!r}: no packaged policy; available: {have}. "
                                "Pass --policy PATH (an SB3 zip or rl-zoo3 log folder).")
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


def download_from_hub(algo: str, env_id: str, folder: str | Path, organization: str = "sb3",
                      endpoint: str | None = None, timeout: float = 5.0, exp_id: int = 1) -> Path:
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
        f"Without network access, copy the agent from the rl-baselines3-zoo 'rl-trained-agents' folder "
        f"(or any rl-zoo3 log folder) so that {run / (env_id + '.zip')} exists, with "
        f"{run / env_id / 'config.yml'} and, if the agent has one, {run / env_id / 'vecnormalize.pkl'}; "
        f"then call load_policy({str(run)!r}) (or pass --policy {run} to the CLI)."
    )
    repo = f"{organization}/{algo}-{env_id}"
    if os.environ.get("HF_HUB_OFFLINE", "0") not in ("0", "", "false", "False") or not _reachable(endpoint, timeout):
        raise HubUnavailableError(f"cannot reach the model hub at {endpoint} to download {repo}. {offline_hint}")
    try:
        from huggingface_hub import hf_hub_download
    except ImportError as e:
        raise HubUnavailableError(f"downloading {repo} needs the huggingface_hub package. {offline_hint}") from e
    import shutil

    name = f"{algo}-{env_id}"
    try:
        files = {k: hf_hub_download(repo, k, endpoint=endpoint) for k in (f"{name}.zip", "config.yml")}
        try:
            files["vecnormalize.pkl"] = hf_hub_download(repo, "vec_normalize.pkl", endpoint=endpoint)
        except Exception:  # the agent has no normalisation statistics
            pass
    except Exception as e:
        raise HubUnavailableError(f"downloading {repo} from {endpoint} failed ({type(e).__name__}: {e}). "
                                  f"{offline_hint}") from e
    (run / env_id).mkdir(parents=True, exist_ok=True)
    shutil.copy(files[f"{name}.zip"], run / f"{env_id}.zip")
    shutil.copy(files["config.yml"], run / env_id / "config.yml")
    if "vecnormalize.pkl" in files:
        shutil.copy(files["vecnormalize.pkl"], run / env_id / "vecnormalize.pkl")
    return run


def main(argv: list[str] | None = None) -> int:
    """``python -m spectral.policies download --algo sac --env Ant-v4 --folder rl-trained-agents``
    (the only code path that touches the network) or ``... show PATH`` (print what the loader finds)."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m spectral.policies")
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("download", help="fetch an rl-zoo3 agent from the Hugging Face hub (needs network)")
    d.add_argument("--algo", required=True)
    d.add_argument("--env", required=True)
    d.add_argument("--folder", required=True, help="zoo log folder to write <algo>/<env>_1/ into")
    d.add_argument("--organization", default="sb3")
    s = sub.add_parser("show", help="print the algorithm, env and files the loader resolves for PATH")
    s.add_argument("path")
    a = p.parse_args(argv)
    if a.cmd == "download":
        try:
            run = download_from_hub(a.algo, a.env, a.folder, organization=a.organization)
        except HubUnavailableError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(run)
        return 0
    info = resolve_policy_path(a.path)
    for k, v in info.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
