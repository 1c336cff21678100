"""How far a results folder's run has got: ``python -m experiments status RESULTS``.

Reads the folder's ``config.json``, rebuilds the study's plan from it (the same plan every worker
builds) and counts, per tuning study and per evaluation grid, the trials on the storage that are
COMPLETE, RUNNING and FAILED, with the mean wall time of the completed ones. What is left is
estimated in worker-hours: each missing grid key costs the mean time of the completed keys *alike*
(equal in every field but ``method`` and ``seed``, in any grid of the run, since one episode's
cost is set by its env, horizon and sample count), else the mean of its own grid, else of every
completed evaluation; each missing tuning trial the mean of its study, else of every completed
tuning trial. Nothing is written: a folder whose storage does not exist yet is reported as not
started.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from typing import Any, Sequence

from experiments.engine import key_string, load_study, open_storage

__all__ = [
    "StageStatus",
    "RunStatus",
    "RunFolder",
    "read_run",
    "run_status",
    "format_status",
    "status_json",
    "COST_FREE_FIELDS",
]

#: Key fields that do not change what an evaluation episode costs (its estimate pools over them).
COST_FREE_FIELDS = ("method", "seed")


@dataclass
class StageStatus:
    """One tuning study or evaluation grid of a run.

    Attributes
    ----------
    stage : {"tuning", "evaluation"}
    study_name, label : str
        The Optuna study and its label (``env method``).
    done, total : int
        Trials COMPLETE (for a grid: distinct keys) and wanted.
    running, failed : int
        Trials RUNNING now (on any worker) and FAILED (killed workers' trials, redone; tuning
        trials over the quota).
    spent_s : float
        Wall-clock seconds of the completed trials, summed (start to completion of each).
    mean_s : float or None
        Mean seconds of a completed trial (None: none completed).
    left_s : float or None
        Estimated seconds of the trials still missing (None: no completed trial to estimate from).
    rough : int
        Missing trials estimated without a completed trial alike (a grid key with no completed
        key alike, a tuning trial of a study with none completed): the mean of a wider pool, which
        may cost quite differently (another env).
    """

    stage: str
    study_name: str
    label: str
    done: int
    total: int
    running: int
    failed: int
    spent_s: float
    mean_s: float | None
    left_s: float | None
    rough: int = 0


@dataclass
class RunStatus:
    """Every stage of one results folder's run."""

    results: str
    study: str
    preset: str
    storage: str
    stages: list[StageStatus]
    missing_file: str | None = None
    """The absolute path of a sqlite storage file that does not exist yet (the run has not
    started)."""

    @property
    def started(self) -> bool:
        """Whether the run's storage exists."""
        return self.missing_file is None

    def totals(self, stage: str) -> tuple[int, int, float, float | None]:
        """``(done, total, spent seconds, estimated seconds left or None)`` of ``stage``."""
        rows = [s for s in self.stages if s.stage == stage]
        left = [s.left_s for s in rows]
        return (
            sum(s.done for s in rows),
            sum(s.total for s in rows),
            sum(s.spent_s for s in rows),
            None if any(x is None for x in left) else sum(left),
        )

    @property
    def finished(self) -> bool:
        return all(s.done == s.total for s in self.stages)


def _seconds(trial) -> float | None:
    if trial.datetime_start is None or trial.datetime_complete is None:
        return None
    return (trial.datetime_complete - trial.datetime_start).total_seconds()


def _mean(values: Sequence[float]) -> float | None:
    return sum(values) / len(values) if values else None


def _alike(key: dict) -> str:
    return key_string({k: v for k, v in key.items() if k not in COST_FREE_FIELDS})


def _sqlite_path(url: str) -> str | None:
    from sqlalchemy.engine import make_url

    parsed = make_url(url)
    return parsed.database if parsed.get_backend_name() == "sqlite" else None


@dataclass
class RunFolder:
    """A results folder's ``config.json`` read back: what a reader of its storage needs."""

    meta: dict
    """The ``config.json`` contents."""
    study: Any
    """The study that wrote the folder."""
    cfg: Any
    """``study.Config`` rebuilt from ``meta["config"]``."""
    url: str
    """The storage URL (``config.json``'s, or the one passed to :func:`read_run`)."""
    missing_file: str | None
    """The absolute path of a sqlite storage file that does not exist yet (the run has not
    started)."""

    def open_storage(self):
        """The run's storage; ValueError if its sqlite file does not exist (opening would create
        it)."""
        if self.missing_file is not None:
            raise ValueError(
                f"the run has not started: its storage {self.missing_file} does not exist"
            )
        return open_storage(self.url, self.cfg.heartbeat_interval, self.cfg.grace_period)


def read_run(results: str, storage: str | None = None) -> RunFolder:
    """Read the results folder ``results`` (its ``config.json``) without touching its storage.

    ``storage`` replaces ``config.json``'s URL (needed when that one's password is hidden).
    Raises ValueError for a folder without ``config.json`` or with a hidden password and no
    ``storage``.
    """
    from experiments.studies import get_study

    meta_path = os.path.join(results, "config.json")
    if not os.path.isfile(meta_path):
        raise ValueError(f"results={results!r} is not a results folder (no config.json in it)")
    with open(meta_path) as f:
        meta = json.load(f)
    study = get_study(meta["study"])
    url = storage or meta["storage"]
    if storage is None and "***" in url:
        raise ValueError(
            f"{meta_path} records the storage with its password hidden ({url}); pass --storage URL"
        )
    path = _sqlite_path(url)
    missing = (
        os.path.abspath(path)
        if path not in (None, "", ":memory:") and not os.path.exists(path)
        else None
    )
    return RunFolder(meta, study, study.Config.from_record(meta["config"]), url, missing)


def run_status(results: str, storage: str | None = None) -> RunStatus:
    """The progress of the run in the results folder ``results``.

    Parameters
    ----------
    results : str
        A results folder written by ``python -m experiments run`` (with ``config.json``).
    storage : str, optional
        The storage URL, replacing ``config.json``'s (needed when that one's password is hidden).

    Returns
    -------
    RunStatus
    """
    from optuna.trial import TrialState

    from experiments.studies import build_plan

    run = read_run(results, storage)
    plan = build_plan(run.study.name, run.meta["config"])
    status = RunStatus(
        results, run.study.name, run.meta.get("preset", "?"), run.url, [], run.missing_file
    )
    trials_of = {}
    if run.missing_file is None:  # opening a missing sqlite file would create an empty database
        st = run.open_storage()
        for name in [t.study_name for t in plan.tune] + [t.study_name for t in plan.grid]:
            try:
                trials_of[name] = load_study(st, name).get_trials(deepcopy=False)
            except KeyError:  # not created yet (the run stopped before preparing it)
                trials_of[name] = []

    # -- tuning ---------------------------------------------------------------------------------
    tune_rows, tune_all = [], []
    for task in plan.tune:
        trials = trials_of.get(task.study_name, [])
        secs = [
            s for t in trials if t.state == TrialState.COMPLETE and (s := _seconds(t)) is not None
        ]
        done = min(sum(t.state == TrialState.COMPLETE for t in trials), task.n_trials)
        tune_all += secs
        tune_rows.append((task, trials, secs, done))
    tune_mean = _mean(tune_all)
    for task, trials, secs, done in tune_rows:
        per = _mean(secs) if secs else tune_mean
        missing = task.n_trials - done
        status.stages.append(
            StageStatus(
                "tuning",
                task.study_name,
                task.label or task.study_name,
                done,
                task.n_trials,
                sum(t.state == TrialState.RUNNING for t in trials),
                sum(t.state == TrialState.FAIL for t in trials),
                float(sum(secs)),
                _mean(secs),
                0.0 if missing == 0 else (None if per is None else missing * per),
                0 if secs else missing,
            )
        )

    # -- evaluation -----------------------------------------------------------------------------
    grid_rows, alike, grid_all = [], {}, []
    for task in plan.grid:
        wanted = {key_string(k) for k in task.keys}
        trials = trials_of.get(task.study_name, [])
        done_keys, secs = set(), []
        for t in trials:
            ks = t.user_attrs.get("key")
            if t.state != TrialState.COMPLETE or ks not in wanted or ks in done_keys:
                continue
            done_keys.add(ks)
            if (s := _seconds(t)) is not None:
                secs.append(s)
                alike.setdefault(_alike(json.loads(ks)), []).append(s)
        grid_all += secs
        grid_rows.append((task, trials, wanted, done_keys, secs))
    grid_mean = _mean(grid_all)
    for task, trials, wanted, done_keys, secs in grid_rows:
        own = _mean(secs) if secs else grid_mean
        left: float | None = 0.0
        rough = 0
        for key in task.keys:
            if key_string(key) in done_keys:
                continue
            per = _mean(alike.get(_alike(key), []))
            if per is None:
                per, rough = own, rough + 1
            left = None if left is None or per is None else left + per
        status.stages.append(
            StageStatus(
                "evaluation",
                task.study_name,
                task.label or task.study_name,
                len(done_keys),
                len(wanted),
                sum(t.state == TrialState.RUNNING for t in trials),
                sum(t.state == TrialState.FAIL for t in trials),
                float(sum(secs)),
                _mean(secs),
                left,
                rough,
            )
        )
    return status


def _hours(seconds: float | None) -> str:
    return "?" if seconds is None else f"{seconds / 3600:.2f}"


def format_status(status: RunStatus, workers: int = 1) -> str:
    """The status as an aligned text table and a summary line per stage.

    ``workers``: the wall time left is the estimated worker time divided by this.
    """
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    head = (
        f"{status.results}: study {status.study} (preset {status.preset}), storage {status.storage}"
        + (
            ""
            if status.started
            else f" (no database file at {status.missing_file}: the run has not started, or "
            "it was started from another folder, as a relative sqlite path names one)"
        )
    )
    cols = ("stage", "study", "done", "running", "failed", "mean s", "left worker-h")
    rows = [
        (
            s.stage,
            s.label,
            f"{s.done}/{s.total}",
            str(s.running),
            str(s.failed),
            "-" if s.mean_s is None else f"{s.mean_s:.1f}",
            _hours(s.left_s) + ("*" if s.rough else ""),
        )
        for s in status.stages
    ]
    widths = [
        max(len(c), *(len(r[i]) for r in rows)) if rows else len(c) for i, c in enumerate(cols)
    ]
    lines = [head, "  ".join(c.ljust(w) for c, w in zip(cols, widths)).rstrip()]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in rows]
    left_all: float | None = 0.0
    for stage, unit in (("tuning", "trials"), ("evaluation", "episodes")):
        done, total, spent, left = status.totals(stage)
        if total == 0:
            continue
        left_all = None if left_all is None or left is None else left_all + left
        lines.append(
            f"{stage}: {done} of {total} {unit} done ({_hours(spent)} worker-hours spent), "
            f"about {_hours(left)} worker-hours left"
        )
    if any(s.rough for s in status.stages):
        lines.append(
            "*: some missing trials have no completed trial alike (e.g. an env not evaluated yet); "
            "estimated at the mean of every completed trial of their grid or stage, which may cost "
            "quite differently"
        )
    if status.finished:
        lines.append("finished: render with  python -m experiments report " + status.results)
    else:
        wall = None if left_all is None else left_all / workers
        lines.append(
            f"left in all: about {_hours(left_all)} worker-hours, {_hours(wall)} h of wall time "
            f"with {workers} worker(s) (estimate: each missing episode at the mean time of the "
            f"completed ones alike, equal but for {' and '.join(COST_FREE_FIELDS)}; each missing "
            f"tuning trial at its study's mean)"
        )
    return "\n".join(lines)


def status_json(status: RunStatus) -> dict[str, Any]:
    """The status as JSON-able data (``--json``)."""
    out = asdict(status)
    out["started"], out["finished"] = status.started, status.finished
    for stage in ("tuning", "evaluation"):
        done, total, spent, left = status.totals(stage)
        out[stage] = {"done": done, "total": total, "spent_s": spent, "left_s": left}
    return out
