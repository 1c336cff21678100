"""Run one study end to end: config (validated before any work), results folder, engine, tables."""

from __future__ import annotations

import datetime
import json
import os
from typing import Any, Sequence

from experiments.engine import default_storage_url, open_storage, run_plan

__all__ = ["make_config", "run_study"]

FACTORIES = {"gym": "experiments.studies.gym:build_plan", "smoothness": "experiments.studies.smoothness:build_plan",
             "quadruped": "experiments.studies.quadruped:build_plan"}


def make_config(study: str, preset: str = "smoke", envs: Sequence[str] | None = None,
                methods: Sequence[str] | None = None, overrides: dict[str, Any] | None = None):
    """The validated config of ``study`` for ``preset`` with envs, methods and field overrides."""
    from experiments.studies import STUDIES

    if study not in STUDIES:
        raise ValueError(f"unknown study {study!r}; known: {list(STUDIES)}")
    cls = STUDIES[study]
    if preset not in cls.PRESETS:
        raise ValueError(f"unknown preset {preset!r} for study {study!r}; known: {list(cls.PRESETS)}")
    values = {**cls.PRESETS[preset], **(overrides or {})}
    if envs:
        values = cls.with_envs(values, list(envs))
    if methods:
        values["methods"] = list(methods)
    return _build(cls, values)


def _build(cls, values):
    import dataclasses

    names = {f.name for f in dataclasses.fields(cls)}
    bad = set(values) - names
    if bad:
        raise ValueError(f"unknown config field(s) {sorted(bad)} for study {cls.study!r}; known: {sorted(names)}")
    return cls(**values)


def _hide_password(url: str) -> str:
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url


def run_study(study: str, preset: str = "smoke", *, envs=None, methods=None, overrides=None, storage: str | None = None,
              workers: int = 1, out: str | None = None, progress: bool = True, fail_running: bool = False):
    """Run (or resume) ``study``; returns ``(out_dir, table)``.

    ``fail_running``: fail the RUNNING trials left by a killed run at once rather than after
    their heartbeat's grace period (only when no other worker uses the storage).

    Writes ``config.json`` (study, preset, config, storage, budget) next to the results; an
    existing ``config.json`` with a different config is an error (use another ``out``).
    """
    cfg = make_config(study, preset, envs, methods, overrides)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if study == "overhead" and workers != 1:
        raise ValueError(f"the overhead study times all methods side by side in one process; workers must be 1, got {workers}")
    out = os.path.abspath(out or os.path.join("results", f"{study}-{preset}"))
    os.makedirs(out, exist_ok=True)
    meta_path = os.path.join(out, "config.json")
    if os.path.exists(meta_path):
        with open(meta_path) as f:
            old = json.load(f)
        old_cfg = type(cfg).from_dict(old["config"])
        if old.get("study") != study or old_cfg.identity() != cfg.identity():
            raise ValueError(f"{out} holds results of a different config ({old.get('study')}, preset {old.get('preset')}); "
                             "pass another --out to start a new study, or the same settings to resume")
    url = storage or (default_storage_url(out) if study in FACTORIES else None)
    meta = {"study": study, "preset": preset, "config": cfg.to_dict(), "budget": cfg.budget(),
            "storage": None if url is None else _hide_password(url),
            "written": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    with open(meta_path, "w") as f:
        json.dump(meta, f, indent=2)

    if study == "overhead":
        from experiments.studies.overhead import run_overhead

        _, summary = run_overhead(cfg, out, progress)
        return out, summary
    run_plan(FACTORIES[study], {"config": cfg.to_dict()}, url, workers=workers, heartbeat_interval=cfg.heartbeat_interval,
             grace_period=cfg.grace_period, progress=progress, fail_running=fail_running)
    if study == "quadruped":
        from experiments.studies.quadruped import collect
    else:
        from experiments.studies.gym import collect

    table = collect(cfg, open_storage(url, cfg.heartbeat_interval, cfg.grace_period), out)
    return out, table
