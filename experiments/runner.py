"""Run one study end to end: config (validated before anything is written), results folder,
engine, tables. The same code for every study (see :mod:`experiments.studies`)."""

from __future__ import annotations

import datetime
import json
import os
from typing import Annotated, Any, Mapping, Sequence

from experiments.config import Range, check_value
from experiments.engine import default_storage_url, open_storage, run_plan, storage_url
from experiments.studies import get_study

__all__ = ["make_config", "run_study", "hide_password"]

PLAN_FACTORY = "experiments.studies:build_plan"


def make_config(
    study: str,
    preset: str = "smoke",
    envs: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    overrides: Mapping[str, Any] | None = None,
):
    """The validated config of ``study`` for ``preset`` with tasks, methods and field overrides."""
    return get_study(study).config(preset, overrides, envs, methods)


def hide_password(url: str) -> str:
    """``url`` with its password masked (for ``config.json``)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url


def run_study(
    study: str,
    preset: str = "smoke",
    *,
    envs=None,
    methods=None,
    overrides=None,
    storage: str | None = None,
    workers: int = 1,
    out: str | None = None,
    progress: bool = True,
    fail_running: bool = False,
    time_budget: float | None = None,
):
    """Run (or resume) ``study``; returns ``(out_dir, table)``.

    Parameters
    ----------
    study, preset : str
        A registered study and one of its presets.
    envs, methods : list of str, optional
        Replace the preset's tasks / methods.
    overrides : dict, optional
        Config field values.
    storage : str, optional
        SQLAlchemy URL of the Optuna storage (default ``sqlite:///<out>/optuna.db``).
    workers : int
        Local worker processes (at most the study's ``max_workers``).
    out : str, optional
        Results folder (default ``results/<study>-<preset>``).
    progress : bool
        Progress bars.
    fail_running : bool
        Fail the RUNNING trials left by a killed run at once rather than after their heartbeat's
        grace period (only when no other worker uses the storage).
    time_budget : float, optional
        Wall-clock seconds after which no worker starts another trial (those in flight finish);
        if the study is not finished then, :class:`experiments.engine.TimeBudgetReached` is
        raised (no tables are written; the same call continues the study).

    Writes ``config.json`` (study, preset, config, storage, budget) next to the results, after
    every check passed; an existing ``config.json`` with a different config is an error.
    """
    s = get_study(study)
    cfg = s.config(preset, overrides, envs, methods)
    workers = check_value("workers", workers, Annotated[int, Range(1)])
    if s.max_workers is not None and workers > s.max_workers:
        raise ValueError(
            f"the {study} study times all methods side by side in one process; "
            f"workers must be <= {s.max_workers}, got {workers}"
        )
    if storage is not None:
        storage = storage_url(storage)  # a missing driver is an error before anything is written
    out = os.path.abspath(out or os.path.join("results", f"{study}-{preset}"))
    meta_path = os.path.join(out, "config.json")
    if os.path.exists(meta_path):
        with open(meta_path) as f:
            old = json.load(f)
        same, differ = old.get("study") == study, []
        if same:
            try:
                recorded = s.Config.from_record(old["config"]).identity()
            except ValueError:
                same = False
            else:
                mine = cfg.identity()
                differ = sorted(
                    k for k in set(recorded) | set(mine) if recorded.get(k) != mine.get(k)
                )
                same = not differ
        if not same:
            fields = f"; fields that differ: {', '.join(differ)}" if differ else ""
            raise ValueError(
                f"{out} holds results of a different config ({old.get('study')}, "
                f"preset {old.get('preset')}{fields}); pass another --out to start a new study, "
                "or the settings of its config.json to resume"
            )
    url = storage or default_storage_url(out)
    if (
        storage is not None
    ):  # a server that cannot be reached is a StorageError before anything is written
        open_storage(url, cfg.heartbeat_interval, cfg.grace_period)
    os.makedirs(out, exist_ok=True)
    meta = {
        "study": study,
        "preset": preset,
        "config": cfg.to_dict(),
        "budget": cfg.budget(),
        "storage": hide_password(url),
        "written": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    with open(meta_path, "w") as f:
        json.dump(meta, f, indent=2)
    run_plan(
        PLAN_FACTORY,
        {"study": study, "config": cfg.to_dict()},
        url,
        workers=workers,
        heartbeat_interval=cfg.heartbeat_interval,
        grace_period=cfg.grace_period,
        progress=progress,
        fail_running=fail_running,
        time_budget=time_budget,
    )
    table = s.collect(cfg, open_storage(url, cfg.heartbeat_interval, cfg.grace_period), out)
    return out, table
