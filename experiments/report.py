"""Render a study's results folder (or a folder of them) into figures and Markdown.

Which study wrote a folder is read from its ``config.json``; the rendering is that study's
(:meth:`experiments.studies.base.Study.render`): heatmaps for ``gym``, the smoothness table and
controls figure, the overhead table, the racing box plot, the arm table.
"""

from __future__ import annotations

import json
import os
import sys

from experiments.render import improvement_pct, markdown_table, pooled_returns, reward_grid
from experiments.studies import get_study
from experiments.studies.base import UnfinishedRun

__all__ = [
    "render_report",
    "render_partial",
    "improvement_pct",
    "reward_grid",
    "markdown_table",
    "pooled_returns",
]


def _inside(path: str, folder: str) -> bool:
    """Whether ``path`` is ``folder`` or below it."""
    path, folder = os.path.realpath(path), os.path.realpath(folder)
    return os.path.commonpath([path, folder]) == folder


def _study_dirs(results_dir: str) -> list[str]:
    if os.path.exists(os.path.join(results_dir, "config.json")):
        return [results_dir]
    subs = sorted(
        os.path.join(results_dir, d)
        for d in os.listdir(results_dir)
        if os.path.exists(os.path.join(results_dir, d, "config.json"))
    )
    if not subs:
        raise ValueError(
            f"{results_dir} is neither a study results folder (config.json) nor a folder of them"
        )
    return subs


def _is_storage(name: str) -> bool:
    """The Optuna storage and its companions (``optuna.db``, ``.lock``, ``-journal``, ``-wal``)."""
    return name.startswith("optuna.db")


def copy_run_data(run_dir: str, out: str, skip=()) -> list[str]:
    """Copy a finished run's data into the report folder ``out``: ``config.json``, its tables and
    stored controls (every file and folder of ``run_dir`` but the Optuna storage, a ``report``
    folder and the names in ``skip``, the report's own files), so ``out`` renders again to the
    same report, as the committed folders of ``docs/results`` do. Returns the copied paths."""
    import shutil

    copied = []
    for name in sorted(os.listdir(run_dir)):
        src, dst = os.path.join(run_dir, name), os.path.join(out, name)
        if _is_storage(name) or name == "report" or name in skip:
            continue
        if os.path.isdir(src):
            shutil.copytree(src, dst, dirs_exist_ok=True)
        else:
            shutil.copy2(src, dst)
        copied.append(dst)
    return copied


def render_report(results_dir: str, out: str | None = None) -> list[str]:
    """Render every study under ``results_dir`` into ``out`` (default ``<results_dir>/report``).

    Parameters
    ----------
    results_dir : str
        A results folder (with ``config.json``) or a folder of them.
    out : str, optional
        Report folder; also gets a ``README.md`` linking every file. For one results folder and
        an ``out`` outside it, the run's data come along (:func:`copy_run_data`), so ``out`` is a
        self-contained result that renders again to the same report.

    Returns
    -------
    list of str
        The written files.
    """
    if not os.path.isdir(results_dir):
        raise ValueError(f"results folder {results_dir!r} does not exist")
    dirs = _study_dirs(results_dir)
    copy_data = out is not None and len(dirs) == 1 and not _inside(out, results_dir)
    out = out or os.path.join(results_dir, "report")
    os.makedirs(out, exist_ok=True)
    files = []
    for d in dirs:
        with open(os.path.join(d, "config.json")) as f:
            name = json.load(f)["study"]
        try:
            study = get_study(name)
        except ValueError as err:
            raise ValueError(f"{d}: {err}") from None
        label = os.path.basename(os.path.normpath(d)) if len(dirs) > 1 else name
        try:
            rendered = study.render(d, label, out)  # UnfinishedRun before anything is copied
            files += rendered
            if copy_data:
                copy_run_data(d, out, skip={os.path.basename(f) for f in rendered} | {"README.md"})
        except UnfinishedRun as err:
            if len(dirs) == 1:
                raise
            print(f"skipped: {err}", file=sys.stderr)  # a long run between slices
    with open(os.path.join(out, "README.md"), "w") as f:
        f.write(
            "# Report\n\n"
            + "".join(f"- [{os.path.basename(p)}]({os.path.basename(p)})\n" for p in files)
        )
    return files


def render_partial(results_dir: str, out: str) -> list[str]:
    """Report of the envs of an unfinished gym or smoothness run whose evaluation is complete.

    Reads the run's storage without writing to it (safe while its workers run; a run whose sqlite
    storage does not exist yet is an error, not a new empty file), writes into
    ``out`` the results of those envs (``results.csv``, ``tuning.csv``, a ``config.json`` whose
    ``partial`` names the envs in and out) and renders them as the finished run's report would,
    with a line saying it is partial. ``out`` must not be ``results_dir``: a ``results.csv`` there
    marks the run finished.

    Parameters
    ----------
    results_dir : str
        The run's results folder (``config.json``; a gym or smoothness study).
    out : str
        The folder of the partial results and report.

    Returns
    -------
    list of str
        The written report files.
    """
    import datetime

    from experiments.status import read_run
    from experiments.studies.gym import TunedStudy

    if os.path.abspath(out) == os.path.abspath(results_dir):
        raise ValueError(
            f"out={out!r} is the run's own folder: a results.csv there would mark the run "
            "finished; pass another --out"
        )
    run = read_run(results_dir)
    meta, study, cfg = run.meta, run.study, run.cfg
    if not isinstance(study, TunedStudy):
        raise ValueError(
            f"--partial reports gym and smoothness runs; {results_dir} is a {meta['study']!r} run"
        )
    storage = run.open_storage()
    envs = study.complete_envs(cfg, storage)
    if not envs:
        raise ValueError(
            f"no env of {results_dir} has finished its evaluation yet (envs: {', '.join(cfg.envs)})"
        )
    rest = [e for e in cfg.envs if e not in envs]
    os.makedirs(out, exist_ok=True)
    study.collect(cfg, storage, out, envs=envs)
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    with open(os.path.join(out, "config.json"), "w") as f:
        json.dump(
            {
                **meta,
                "partial": {"of": results_dir, "envs": envs, "unfinished_envs": rest, "date": date},
            },
            f,
            indent=2,
        )
    name = os.path.basename(os.path.normpath(results_dir))
    files = study.render(out, name, out)
    note = (
        f"\n**Partial report** of `{results_dir}` on {date}: {', '.join(envs)} complete"
        + (f"; {', '.join(rest)} still evaluating" if rest else "")
        + " (`python -m experiments report "
        f"{results_dir} --partial --out {out}`).\n"
    )
    for path in files:
        if path.endswith(".md"):
            with open(path) as f:
                title, body = f.read().split("\n", 1)
            with open(path, "w") as f:
                f.write(f"{title}\n{note}{body}")
    return files
