"""Re-run committed episodes of a tuned study (gym, smoothness) from their recorded parameters.

``python -m experiments replay DIR`` rebuilds each selected row of ``DIR/results.csv`` from the
row's own columns (env, method, horizon, num_samples, seed, steps, params), runs the episode with
the current code, checks that it gives the committed return (relative tolerance ``rel``) and, with
``--store-actions``, writes its applied controls to ``DIR/actions/`` under the name the study
itself uses, so a report can draw the controls of a folder that was run without
``store_actions``. A row whose return differs is reported and nothing is written for it: stored
controls always belong to the committed episode.

Episodes reproduce bit for bit only on the platform that ran them (:mod:`experiments.platform`:
CPU kernels and MuJoCo version; each row records its platform, older folders
:data:`~experiments.platform.LEGACY_PLATFORM`). On another platform, ``--update`` re-evaluates
the folder instead: every row is run again with its recorded parameters (the tuning is kept), and
``results.csv``, the stored controls and a ``reevaluated`` record in ``config.json`` are
rewritten from what the platform running the replay measured.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import subprocess
from dataclasses import dataclass

import numpy as np

__all__ = ["Replayed", "replay_folder", "row_platform", "select_rows"]

#: The results.csv columns a row needs to be replayed.
REQUIRED = ("env", "method", "horizon", "num_samples", "seed", "steps", "params", "return")
SELECTIONS = ("lowest-seed", "all")


@dataclass(frozen=True)
class Replayed:
    """One replayed row: its key, the committed and the replayed return, and where its controls
    went."""

    env: str
    method: str
    horizon: int
    num_samples: int
    seed: int
    committed: float
    replayed: float
    steps: int
    matches: bool
    actions_path: str | None
    platform: str
    """The platform the committed row was run on."""
    same_platform: bool
    """Whether that is the platform running the replay (only then must the returns agree bit for
    bit)."""


def _read(results_dir: str):
    import pandas as pd

    from experiments.studies import get_study
    from experiments.studies.gym import TunedStudy

    fp = os.path.join(results_dir, "results.csv")
    if not os.path.isfile(fp):
        raise ValueError(f"results_dir={results_dir!r} holds no results.csv")
    cfg_fp, cfg = os.path.join(results_dir, "config.json"), None
    if os.path.isfile(cfg_fp):
        with open(cfg_fp) as f:
            meta = json.load(f)
        name = meta.get("study")
        study = get_study(name) if name else None
        if study is not None and not isinstance(study, TunedStudy):
            raise ValueError(
                f"results_dir={results_dir!r} is a {name!r} study; replay takes the tuned studies "
                f"(gym, smoothness), whose rows record every parameter of their episode"
            )
        if study is not None and "config" in meta:
            try:
                cfg = study.Config.from_record(meta["config"])
            except ValueError:  # a config of an older code version: the rows' own lengths are used
                cfg = None
    df = pd.read_csv(fp)
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise ValueError(f"{fp} lacks the columns {missing} that a replay needs")
    return df, cfg


def select_rows(df, select: str = "lowest-seed", envs=None, methods=None):
    """The rows to replay: ``lowest-seed`` (one per env, method, H and N: the lowest seed's, the
    episode a smoothness figure shows) or ``all``; optionally only ``envs`` and ``methods``."""
    if select not in SELECTIONS:
        raise ValueError(f"select must be one of {SELECTIONS}, got {select!r}")
    for col, wanted in (("env", envs), ("method", methods)):
        if wanted:
            unknown = sorted(set(wanted) - set(df[col]))
            if unknown:
                raise ValueError(
                    f"{col} {unknown} not in the results (have {sorted(set(df[col]))})"
                )
            df = df[df[col].isin(wanted)]
    if select == "lowest-seed":
        df = (
            df.sort_values("seed")
            .groupby(["env", "method", "horizon", "num_samples"], sort=False)
            .head(1)
        )
    return df.sort_values(["env", "method", "horizon", "num_samples", "seed"], kind="stable")


def row_platform(row) -> str:
    """The platform a results row was run on (:data:`LEGACY_PLATFORM` for rows from before
    episodes recorded it)."""
    from experiments.platform import LEGACY_PLATFORM

    p = row.get("platform") if hasattr(row, "get") else None
    return LEGACY_PLATFORM if not isinstance(p, str) or p in ("", "unrecorded") else p


def replay_folder(
    results_dir: str,
    select: str = "lowest-seed",
    envs=None,
    methods=None,
    store_actions: bool = False,
    rel: float = 1e-9,
    mujoco_threads: int = 1,
    progress: bool = True,
    update: bool = False,
) -> list[Replayed]:
    """Replay the selected rows of ``results_dir/results.csv``.

    Parameters
    ----------
    results_dir : str
        A gym or smoothness results folder (``results.csv``, optionally ``config.json``).
    select : {"lowest-seed", "all"}
        Which rows (see :func:`select_rows`).
    envs, methods : list of str, optional
        Only these.
    store_actions : bool
        Write each matching episode's applied controls, ``(steps, nu)`` float32, to
        ``results_dir/actions/<env>__<method>__H<h>__N<n>__seed<s>.npy``.
    rel : float
        Relative tolerance (> 0) on the return for a row to match.
    mujoco_threads : int
        Rollout threads of a MuJoCo task.
    progress : bool
        A progress line per row.
    update : bool
        Re-evaluate: replay every row (``select="all"``, no filters), store every episode's
        controls, and rewrite ``results.csv`` with the re-run's returns, metrics, timings and
        platform, recording the re-evaluation in ``config.json``.

    Returns
    -------
    list of Replayed
    """
    from experiments.progress import progress as bar

    from experiments.episode import run_episode
    from experiments.methods import METHODS, legacy_settings
    from experiments.studies.base import controller_for
    from experiments.platform import platform_key
    from experiments.studies.gym import actions_file
    from experiments.tasks import make_task

    if not (isinstance(rel, (int, float)) and math.isfinite(rel) and rel > 0):
        raise ValueError(f"rel must be a finite number > 0, got {rel!r}")
    if update and (select != "all" or envs or methods):
        raise ValueError(
            "update=True re-evaluates the whole folder: it takes select='all' and no env or "
            "method filter"
        )
    df, cfg = _read(results_dir)
    rows = select_rows(df, select, envs, methods)
    here = platform_key()
    tasks, out, episodes = {}, [], {}
    try:
        for index, row in bar(
            list(rows.iterrows()), desc="replay", unit="episode", disable=not progress
        ):
            env = str(row.env)
            if env not in tasks:
                tasks[env] = make_task(env, mujoco_threads=mujoco_threads)
            task = tasks[env]
            h, n, seed = int(row.horizon), int(row.num_samples), int(row.seed)
            # The study's planner settings (a folder without a readable config: the legacy ones).
            settings = cfg.planner_settings if cfg is not None else legacy_settings(METHODS)
            ctrl = controller_for(
                task,
                str(row.method),
                json.loads(row["params"]),
                h,
                n,
                seed,
                planner_settings=settings,
            )
            # The study's episode length (a committed episode that terminated early must do so
            # again).
            ep = run_episode(task, ctrl, int(row.steps) if cfg is None else cfg.steps(env), seed)
            committed, got = float(row["return"]), float(ep.total_return)
            ok = ep.steps == int(row.steps) and abs(got - committed) <= rel * max(
                abs(committed), 1e-12
            )
            path = None
            if (ok or update) and store_actions:
                os.makedirs(os.path.join(results_dir, "actions"), exist_ok=True)
                path = os.path.join(
                    results_dir, "actions", actions_file(env, row.method, h, n, seed)
                )
                np.save(path, np.asarray(ep.actions, dtype=np.float32))
            recorded = row_platform(row)
            out.append(
                Replayed(
                    env,
                    str(row.method),
                    h,
                    n,
                    seed,
                    committed,
                    got,
                    int(ep.steps),
                    ok,
                    path,
                    recorded,
                    recorded == here,
                )
            )
            episodes[index] = ep
    finally:
        for task in tasks.values():
            task.close()
    if update:
        _rewrite(results_dir, df, episodes, here)
    return out


def _rewrite(results_dir: str, df, episodes: dict, here: str) -> None:
    """``results.csv`` with the re-evaluated episodes, and the record of it in ``config.json``."""
    from experiments.studies.gym import episode_result

    df = df.copy()
    previous = sorted({str(row_platform(r)) for _, r in df.iterrows()})
    if "platform" not in df.columns:
        df["platform"] = here
    changed = 0
    for i, ep in episodes.items():
        changed += float(df.at[i, "return"]) != float(ep.total_return)
        for col, value in episode_result(ep).items():  # the study's own row fields
            df.at[i, col] = value
    df.to_csv(os.path.join(results_dir, "results.csv"), index=False)
    cfg_fp = os.path.join(results_dir, "config.json")
    meta = {}
    if os.path.isfile(cfg_fp):
        with open(cfg_fp) as f:
            meta = json.load(f)
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=os.path.dirname(os.path.abspath(__file__)),
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    meta.setdefault("reevaluated", []).append(
        {
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "platform": here,
            "previous_platforms": previous,
            "commit": commit,
            "episodes": len(episodes),
            "returns_changed": int(changed),
            "what": "every evaluation episode re-run with its recorded (tuned) parameters on this "
            "platform; the tuning trials are the original run's",
        }
    )
    with open(cfg_fp, "w") as f:
        json.dump(meta, f, indent=2)
