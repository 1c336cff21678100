"""The one engine behind every tuning and grid evaluation: Optuna studies on a storage URL.

A *plan* is a list of :class:`TuneTask` (an Optuna TPE study that must reach exactly
``n_trials`` COMPLETE trials) and :class:`GridTask` (a fixed list of keys, e.g.
``(env, method, H, N, seed)``, each evaluated exactly once, stored as one Optuna trial whose
user attribute ``key`` identifies it). Any number of workers, in local processes
(:func:`run_plan` with ``workers=K``) or on other machines sharing the storage (any SQLAlchemy
URL), run the same plan:

- tuning: before each trial a worker counts COMPLETE + RUNNING trials and asks for a new one only
  below the quota; after ``ask`` it recounts the trials numbered before its own and, in the rare
  race where the quota was filled meanwhile, fails its trial (user attribute ``surplus``) without
  evaluating it, so exactly ``n_trials`` trials complete;
- grid: missing keys are enqueued as WAITING trials; a worker claims one atomically (WAITING ->
  RUNNING in a storage transaction); if another trial of the same key is COMPLETE, or RUNNING
  with a lower number, the claim is dropped (user attribute ``duplicate_of``), so each key
  completes once; COMPLETE keys are never redone;
- start-up: :func:`prepare` runs under a storage-wide lock (:func:`exclusive`), so workers that
  start together enqueue every grid key once; a tuning trial's random draws are seeded by the
  study's seed, its name and the trial's number (:func:`sampler_seed`), which the database hands
  out once, so two machines never draw the same parameters and a single worker draws the same ones
  however often it is stopped and resumed;
- a killed worker leaves RUNNING trials whose heartbeat stops; after ``grace_period`` seconds any
  worker fails them (``optuna.storages.fail_stale_trials``) and the work is redone (a new tuning
  trial; the grid key is enqueued again). Finished trials are never lost;
- a time budget (``run_plan(time_budget=...)``) stops every worker before its next trial once the
  budget is spent (the trials in flight finish and are stored) and raises
  :class:`TimeBudgetReached`; the same call later continues where it stopped.

Plans are built in every worker process from ``(factory, args)`` where ``factory`` is an
importable ``"module:function"`` returning a :class:`Plan`. The engine knows nothing about
planners or tasks: a search space is a mapping of names to Optuna distributions, an objective
gets the drawn values as a flat ``{name: value}``.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import json
import logging
import math
import os
import socket
import threading
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

__all__ = [
    "TuneTask",
    "GridTask",
    "Plan",
    "open_storage",
    "run_plan",
    "run_worker",
    "prepare",
    "key_string",
    "best_trial",
    "grid_trials",
    "complete_trials",
    "load_study",
    "default_storage_url",
    "storage_url",
    "StorageError",
    "exclusive",
    "sampler_seed",
    "trial_seeded_sampler",
    "TimeBudgetReached",
]


def key_string(key: Mapping[str, Any]) -> str:
    """Canonical JSON of a grid key (sorted fields), the identity of a grid trial."""
    return json.dumps(dict(key), sort_keys=True, separators=(",", ":"))


@dataclass
class TuneTask:
    """Maximise ``objective(params)`` with TPE until ``n_trials`` trials are COMPLETE.

    Attributes
    ----------
    study_name : str
        Name of the Optuna study on the storage.
    n_trials : int
        COMPLETE trials the study must reach, over all workers.
    space : {name: optuna.distributions.BaseDistribution}
        ``FloatDistribution``, ``IntDistribution`` or ``CategoricalDistribution`` per parameter;
        each trial is ``study.ask(fixed_distributions=space)``.
    objective : ``params -> (value, user_attrs)``
        ``params`` is the trial's ``{name: value}``; ``value`` must be finite (maximised).
    sampler_seed : int
        Seed of the TPE sampler (mixed with the study's name and each trial's number:
        :func:`sampler_seed`).
    startup_trials : int
        Random trials before TPE starts modelling.
    label : str
        For progress bars.
    """

    study_name: str
    n_trials: int
    space: dict
    objective: Callable[[dict], tuple[float, dict]]
    sampler_seed: int = 0
    startup_trials: int = 10
    label: str = ""


@dataclass
class GridTask:
    """Evaluate ``evaluate(key, storage) -> (value, user_attrs)`` once for every key.

    Runs after every :class:`TuneTask` of its plan is finished (it may read their best trials).

    Attributes
    ----------
    study_name : str
        Name of the Optuna study holding one trial per key.
    keys : list of dict
        JSON-able work items; each is evaluated once (identity: :func:`key_string`).
    evaluate : ``(key, storage) -> (value, user_attrs)``
        ``user_attrs`` (JSON-able) is stored as the trial's ``result``.
    label : str
        For progress bars.
    """

    study_name: str
    keys: list[dict]
    evaluate: Callable[[dict, Any], tuple[float, dict]]
    label: str = ""


@dataclass
class Plan:
    """Tuning studies (run first) and grid studies of one run."""

    tune: list[TuneTask] = field(default_factory=list)
    grid: list[GridTask] = field(default_factory=list)


def _quiet_optuna() -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)


def default_storage_url(out_dir: str) -> str:
    """``sqlite:///<absolute out_dir>/optuna.db``."""
    return "sqlite:///" + os.path.abspath(os.path.join(out_dir, "optuna.db"))


class StorageError(RuntimeError):
    """The storage database cannot be reached or opened (server down, wrong credentials, no such
    database)."""


def storage_url(url: str) -> str:
    """Check an Optuna storage URL and its database driver before anything is written.

    Forms: ``sqlite:///<path>`` (one machine), ``postgresql://user:password@host:port/db`` (several
    machines; driver psycopg 3 from the ``postgres`` extra, or psycopg2 if that is installed),
    ``postgresql+psycopg://...`` to name the driver; any other SQLAlchemy URL whose driver is
    installed. Returns the URL with the driver made explicit (``postgresql://`` ->
    ``postgresql+psycopg://`` when only psycopg 3 is installed). Raises ValueError naming the
    URL (password hidden) and the package to install.
    """
    import importlib.util

    import sqlalchemy.engine
    import sqlalchemy.exc

    try:
        parsed = sqlalchemy.engine.make_url(url)
    except (sqlalchemy.exc.ArgumentError, ValueError) as err:
        raise ValueError(
            f"storage={url!r} is not a database URL ({err}); e.g. sqlite:///results/optuna.db "
            "or postgresql://user:password@host/db"
        ) from None
    shown = parsed.render_as_string(hide_password=True)
    if parsed.drivername == "postgresql" and importlib.util.find_spec("psycopg2") is None:
        parsed = parsed.set(drivername="postgresql+psycopg")  # SQLAlchemy's default is psycopg2
    try:
        parsed.get_dialect().import_dbapi()
    except ImportError as err:
        hint = (
            "pip install 'torch-lpmppi[postgres]' (psycopg 3)"
            if parsed.get_backend_name() == "postgresql"
            else f"install the {parsed.get_driver_name()} driver"
        )
        raise ValueError(
            f"storage={shown!r}: its database driver is not installed ({err}); {hint}"
        ) from None
    except sqlalchemy.exc.NoSuchModuleError as err:
        raise ValueError(f"storage={shown!r}: unknown database dialect ({err})") from None
    return parsed.render_as_string(hide_password=False)


def fail_stale_trials(study) -> None:
    """Fail the RUNNING trials of ``study`` whose worker died.

    ``optuna.storages.fail_stale_trials`` fails those whose heartbeat is older than the grace
    period, but skips a trial that never recorded one: a worker killed between creating the
    trial (``ask``, or claiming a WAITING grid key) and its first heartbeat would leave it
    RUNNING for good, and every other worker waiting for it. Such a trial is failed here once it
    started longer than the grace period ago (by the local clock).
    """
    import datetime

    import optuna
    from optuna.exceptions import UpdateFinishedTrialError
    from optuna.trial import TrialState

    optuna.storages.fail_stale_trials(study)
    storage = getattr(
        study._storage, "_backend", study._storage
    )  # optuna wraps RDB storages in a cache
    if not isinstance(storage, optuna.storages.RDBStorage) or storage.heartbeat_interval is None:
        return
    from optuna.storages._rdb import models
    from sqlalchemy.orm import selectinload

    grace = storage.grace_period or 2 * storage.heartbeat_interval
    cutoff = datetime.datetime.now() - datetime.timedelta(seconds=grace)
    db = storage.scoped_session()
    try:
        orphans = [
            t.trial_id
            for t in db.query(models.TrialModel)
            .options(selectinload(models.TrialModel.heartbeats))
            .filter(
                models.TrialModel.state == TrialState.RUNNING,
                models.TrialModel.study_id == study._study_id,
            )
            .all()
            if not t.heartbeats and t.datetime_start is not None and t.datetime_start < cutoff
        ]
    finally:
        db.close()
    for trial_id in orphans:
        try:
            storage.set_trial_state_values(trial_id, state=TrialState.FAIL)
        except UpdateFinishedTrialError:
            pass  # finished (or failed by another worker) meanwhile


def open_storage(url: str, heartbeat_interval: int = 30, grace_period: int = 120):
    """An ``optuna.storages.RDBStorage`` with heartbeats (so killed workers' trials can be failed).

    SQLite connections wait up to 120 s for a lock, so several local workers can share a file.
    """

    _quiet_optuna()
    warnings.filterwarnings(
        "ignore", message="Heartbeat of storage is supposed to be used with Study.optimize"
    )
    hb = int(heartbeat_interval)
    gp = int(grace_period)
    if hb < 1 or gp <= hb:
        raise ValueError(
            f"need heartbeat_interval >= 1 and grace_period > heartbeat_interval, got {hb} and {gp}"
        )
    url = storage_url(url)
    sqlite = url.startswith("sqlite")
    # A worker uses at most 2 connections at once (its loop and its heartbeat thread; 3 while it
    # holds the start-up lock): a small pool per process keeps K workers at <= 3 K server
    # connections.
    engine_kwargs = (
        {"connect_args": {"timeout": 120}}
        if sqlite
        else {"pool_size": 2, "max_overflow": 1, "pool_pre_ping": True, "pool_recycle": 1800}
    )
    storage = _create_rdb_storage(url, engine_kwargs, hb, gp)
    if sqlite:
        # WAL journal + synchronous=NORMAL: a commit costs no fsync, readers do not block the
        # writer; a killed process loses nothing that was committed.
        import sqlalchemy

        def _pragmas(dbapi_conn, _record):
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.close()

        sqlalchemy.event.listen(storage.engine, "connect", _pragmas)
        storage.engine.dispose()
    return storage


def _create_rdb_storage(url: str, engine_kwargs: dict, hb: int, gp: int, attempts: int = 8):
    """``RDBStorage(...)``, retried while another process creates the schema of a fresh database.

    Optuna creates the tables and stamps the schema version without a lock, so two processes
    opening a new database at the same moment make one of them fail with "table ... already
    exists" or a UNIQUE constraint on ``alembic_version``. Once the other process is done the
    schema is there and a retry succeeds; any other error, or one that persists, is raised.
    """
    import random

    import optuna
    import sqlalchemy.engine
    import sqlalchemy.exc

    for attempt in range(attempts):
        try:
            return optuna.storages.RDBStorage(
                url, engine_kwargs=engine_kwargs, heartbeat_interval=hb, grace_period=gp
            )
        except (
            sqlalchemy.exc.OperationalError,
            sqlalchemy.exc.IntegrityError,
            sqlalchemy.exc.ProgrammingError,
        ) as err:
            # SQLite: "table ... already exists", "UNIQUE constraint failed: alembic_version...",
            # "database is locked"; PostgreSQL: "relation ... already exists", "duplicate key".
            text = str(err)
            racing = any(
                w in text for w in ("already exists", "alembic_version", "locked", "duplicate key")
            )
            if (
                isinstance(err, sqlalchemy.exc.OperationalError) and not racing
            ):  # server down, bad credentials
                shown = sqlalchemy.engine.make_url(url).render_as_string(hide_password=True)
                raise StorageError(
                    f"cannot open the storage {shown}: {getattr(err, 'orig', err)}".strip()
                ) from err
            if not racing or attempt == attempts - 1:
                raise
            time.sleep(0.05 * (attempt + 1) * (1 + random.random()))


class _Heartbeat:
    """Records the trial's heartbeat now and every ``interval`` seconds in a thread."""

    def __init__(self, storage, trial_id: int):
        self.storage, self.trial_id = storage, trial_id
        self.interval = storage.get_heartbeat_interval() or 30
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self):
        while not self._stop.wait(self.interval):
            try:
                self.storage.record_heartbeat(self.trial_id)
            except Exception:  # a transient storage error must not kill the evaluation
                pass

    def __enter__(self):
        self.storage.record_heartbeat(self.trial_id)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def _worker_tag() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def load_study(storage, name: str, sampler=None):
    """``optuna.load_study`` of ``name`` on ``storage``."""
    import optuna

    return optuna.load_study(study_name=name, storage=storage, sampler=sampler)


def complete_trials(storage, study_name: str) -> list:
    """The COMPLETE trials of ``study_name``."""
    from optuna.trial import TrialState

    return load_study(storage, study_name).get_trials(deepcopy=False, states=(TrialState.COMPLETE,))


def prepare(plan: Plan, storage, fail_running: bool = False) -> None:
    """Create every study (idempotent), fail stale RUNNING trials and enqueue missing grid keys.

    ``fail_running``: fail *every* RUNNING trial now instead of waiting for its heartbeat to go
    stale; only when no other worker is alive on this storage.
    """
    import optuna
    from optuna.exceptions import UpdateFinishedTrialError
    from optuna.trial import TrialState

    # Workers starting at the same moment (on one machine or many) take turns here: each one
    # enqueues only the keys the ones before it did not, so no key is ever WAITING twice.
    with exclusive(storage, "prepare"):
        for task in [*plan.tune, *plan.grid]:
            st = optuna.create_study(
                study_name=task.study_name,
                storage=storage,
                direction="maximize",
                load_if_exists=True,
            )
            fail_stale_trials(st)
            if fail_running:
                for t in st.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
                    try:
                        storage.set_trial_state_values(t._trial_id, state=TrialState.FAIL)
                    except UpdateFinishedTrialError:
                        pass
            if isinstance(task, GridTask):
                _enqueue_missing(st, task)


@contextlib.contextmanager
def exclusive(storage, name: str):
    """Hold the lock ``name`` against every other process using ``storage``, on any machine.

    PostgreSQL: a connection-level advisory lock (``pg_advisory_lock``) on a connection of its
    own, released by the server if the process dies; MySQL/MariaDB: ``GET_LOCK``; SQLite (one
    machine by nature): an ``flock`` on ``<database>.lock``. Other backends get no lock (a
    duplicate grid trial is still dropped when claimed, see :func:`run_worker`).
    """
    import sqlalchemy

    url = storage.engine.url
    backend = url.get_backend_name()
    if backend == "sqlite":
        if not url.database or url.database == ":memory:":
            yield
            return
        import fcntl

        with open(url.database + ".lock", "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)
        return
    sql = {
        "postgresql": ("SELECT pg_advisory_lock(:k)", "SELECT pg_advisory_unlock(:k)"),
        "mysql": ("SELECT GET_LOCK(:n, -1)", "SELECT RELEASE_LOCK(:n)"),
        "mariadb": ("SELECT GET_LOCK(:n, -1)", "SELECT RELEASE_LOCK(:n)"),
    }.get(backend)
    if sql is None:
        yield
        return
    full = f"torch-lpmppi:{name}"
    args = {"k": _hash63(full) - 2**62, "n": full[:64]}  # advisory keys are signed 64-bit
    with storage.engine.connect() as conn:
        conn.execute(sqlalchemy.text(sql[0]), args)
        conn.commit()
        try:
            yield
        finally:
            conn.execute(sqlalchemy.text(sql[1]), args)
            conn.commit()


def _hash63(text: str) -> int:
    """A stable 63-bit hash (Python's ``hash`` of a str differs between processes)."""
    import hashlib

    return int.from_bytes(hashlib.blake2b(text.encode(), digest_size=8).digest(), "big") >> 1


def sampler_seed(task_seed: int, study_name: str, trial_number: int) -> int:
    """Seed of the draws of one tuning trial: the study's seed, its name and the trial's number
    mixed.

    The trial number is handed out by the database once per study, so the seed is unique over
    every worker and machine, and the same trial of the same study draws with the same seed
    whichever process asks for it, in whatever order processes came and went.
    """
    return _hash63(f"{int(task_seed)}|{study_name}|{int(trial_number)}") % (2**32)


def trial_seeded_sampler(make: Callable[[int], Any], task_seed: int, study_name: str):
    """An Optuna sampler that draws each trial with a fresh ``make(seed)`` (a ``TPESampler``),
    seeded by :func:`sampler_seed` of the trial's number.

    TPE's draws then depend only on that seed and the study's finished (and, with
    ``constant_liar``, running) trials: one worker reproduces them exactly, also across a stop and
    resume; K workers draw distinct parameters.
    """
    return _trial_seeded_class()(make, task_seed, study_name)


@functools.lru_cache(maxsize=1)
def _trial_seeded_class():
    import optuna

    class TrialSeeded(optuna.samplers.BaseSampler):
        def __init__(self, make, task_seed, study_name):
            self.make, self.task_seed, self.study_name = make, task_seed, study_name
            self.current = make(sampler_seed(task_seed, study_name, 0))

        def before_trial(self, study, trial):
            self.current = self.make(sampler_seed(self.task_seed, self.study_name, trial.number))
            self.current.before_trial(study, trial)

        def infer_relative_search_space(self, study, trial):
            return self.current.infer_relative_search_space(study, trial)

        def sample_relative(self, study, trial, search_space):
            return self.current.sample_relative(study, trial, search_space)

        def sample_independent(self, study, trial, param_name, param_distribution):
            return self.current.sample_independent(study, trial, param_name, param_distribution)

        def after_trial(self, study, trial, state, values):
            self.current.after_trial(study, trial, state, values)

        def reseed_rng(self):
            self.current.reseed_rng()

    return TrialSeeded


def _enqueue_missing(study, task: GridTask) -> int:
    from optuna.trial import TrialState

    live = {
        t.user_attrs.get("key")
        for t in study.get_trials(
            deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING, TrialState.WAITING)
        )
    }
    n = 0
    for key in task.keys:
        ks = key_string(key)
        if ks not in live:
            study.enqueue_trial({}, user_attrs={"key": ks})
            n += 1
    return n


def best_trial(storage, study_name: str):
    """The COMPLETE trial with the largest value (lowest number on ties)."""
    from optuna.trial import TrialState

    trials = load_study(storage, study_name).get_trials(
        deepcopy=False, states=(TrialState.COMPLETE,)
    )
    if not trials:
        raise ValueError(f"study {study_name!r} has no COMPLETE trial")
    return max(trials, key=lambda t: (t.value, -t.number))


def grid_trials(storage, study_name: str) -> dict[str, Any]:
    """``{key string: COMPLETE trial}``, the lowest-numbered COMPLETE trial of each key."""
    from optuna.trial import TrialState

    out = {}
    for t in load_study(storage, study_name).get_trials(
        deepcopy=False, states=(TrialState.COMPLETE,)
    ):
        out.setdefault(t.user_attrs["key"], t)
    return out


# -- the worker ---------------------------------------------------------------------------------
class _Orphaned(Exception):
    pass


class TimeBudgetReached(RuntimeError):
    """:func:`run_plan` stopped at its time budget before the plan finished (nothing is lost:
    every finished trial is stored; the same call continues)."""


#: Exit status of a local worker process that stopped at the time budget.
_EXIT_BUDGET = 75


def _past(deadline: float | None) -> bool:
    return deadline is not None and time.time() >= deadline


def _check_parent(parent_pid: int | None) -> None:
    if parent_pid is not None and os.getppid() != parent_pid:
        raise _Orphaned()


def _tune_counts(study) -> tuple[int, int]:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING))
    done = sum(t.state == TrialState.COMPLETE for t in trials)
    return done, len(trials) - done


def _run_tune_trial(task: TuneTask, storage) -> bool:
    """Run one trial of ``task`` if its quota allows; True if a trial was evaluated."""
    import optuna
    from optuna.exceptions import UpdateFinishedTrialError
    from optuna.trial import TrialState

    # Seeded by the trial's number (unique over all workers), not by the process: a single worker's
    # draws are the same however often it is stopped and resumed; two machines never repeat them.
    sampler = trial_seeded_sampler(
        lambda seed: optuna.samplers.TPESampler(
            seed=seed, n_startup_trials=task.startup_trials, constant_liar=True
        ),
        task.sampler_seed,
        task.study_name,
    )
    study = load_study(storage, task.study_name, sampler=sampler)
    trial = study.ask(fixed_distributions=dict(task.space))
    with _Heartbeat(storage, trial._trial_id):
        trial.set_user_attr("worker", _worker_tag())
        ahead = [
            t
            for t in study.get_trials(
                deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING)
            )
            if t.number < trial.number
        ]
        if len(ahead) >= task.n_trials:
            trial.set_user_attr("surplus", True)
            study.tell(trial, state=TrialState.FAIL)
            return False
        params = dict(trial.params)
        try:
            value, attrs = task.objective(params)
            if not math.isfinite(value):
                raise ValueError(f"objective returned {value!r}")
        except BaseException as err:
            trial.set_user_attr("error", repr(err)[:2000])
            study.tell(trial, state=TrialState.FAIL)
            raise
        try:
            trial.set_user_attr("result", attrs)
            study.tell(trial, value)
        except UpdateFinishedTrialError:
            return False  # failed as stale by another worker meanwhile: the quota has it redone
    return True


def _claim(study, storage, trial) -> bool:
    from optuna.exceptions import UpdateFinishedTrialError
    from optuna.trial import TrialState

    try:
        if not storage.set_trial_state_values(trial._trial_id, state=TrialState.RUNNING):
            return False
    except UpdateFinishedTrialError:
        return False
    storage.record_heartbeat(trial._trial_id)
    storage.set_trial_user_attr(trial._trial_id, "worker", _worker_tag())
    ks = trial.user_attrs.get("key")
    for other in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING)):
        if (
            other.number != trial.number
            and other.user_attrs.get("key") == ks
            and (other.state == TrialState.COMPLETE or other.number < trial.number)
        ):
            storage.set_trial_user_attr(trial._trial_id, "duplicate_of", other.number)
            storage.set_trial_state_values(trial._trial_id, state=TrialState.FAIL)
            return False
    return True


def _run_grid_trial(task: GridTask, study, storage, trial) -> None:
    import optuna
    from optuna.exceptions import UpdateFinishedTrialError
    from optuna.trial import TrialState

    key = json.loads(trial.user_attrs["key"])
    with _Heartbeat(storage, trial._trial_id):
        try:
            value, attrs = task.evaluate(key, storage)
            if not math.isfinite(value):
                raise ValueError(f"evaluation of {key} returned {value!r}")
        except BaseException as err:
            storage.set_trial_user_attr(trial._trial_id, "error", repr(err)[:2000])
            storage.set_trial_state_values(trial._trial_id, state=TrialState.FAIL)
            raise
        try:
            storage.set_trial_user_attr(trial._trial_id, "result", attrs)
            storage.set_trial_state_values(
                trial._trial_id, state=TrialState.COMPLETE, values=[float(value)]
            )
        except UpdateFinishedTrialError:
            # Another worker failed this trial as stale (our heartbeat was late on a loaded
            # machine). Keep the finished work: record it as a new COMPLETE trial, unless the key
            # got completed elsewhere meanwhile.
            done = {
                t.user_attrs.get("key")
                for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            }
            if trial.user_attrs["key"] not in done:
                study.add_trial(
                    optuna.trial.create_trial(
                        value=float(value),
                        user_attrs={
                            "key": trial.user_attrs["key"],
                            "result": attrs,
                            "worker": _worker_tag(),
                            "recovered_from": trial.number,
                        },
                    )
                )


def run_worker(
    plan: Plan,
    storage,
    worker_index: int = 0,
    *,
    poll_s: float | None = None,
    progress: bool = True,
    parent_pid: int | None = None,
    deadline: float | None = None,
) -> bool:
    """Work on ``plan`` until every tuning study has its trials and every grid key is COMPLETE.

    Safe to run concurrently in any number of processes on one storage. ``parent_pid``: stop when
    that process is gone (local workers of a killed ``run``). ``deadline`` (``time.time()``
    seconds): start no trial after it but the worker's first (so every call makes progress).
    Returns True when the plan is finished, False when the deadline stopped the worker first.
    """
    import torch
    from optuna.trial import TrialState
    from experiments.progress import progress as tqdm

    torch.set_num_threads(1)
    _quiet_optuna()
    poll = float(poll_s if poll_s is not None else max(1.0, storage.get_heartbeat_interval() / 2))
    ran = False  # the deadline applies from the second trial on

    # -- tuning --------------------------------------------------------------------------------
    total = sum(t.n_trials for t in plan.tune)
    with tqdm(
        total=total,
        desc=f"tuning [w{worker_index}]",
        disable=not progress or not plan.tune,
        position=worker_index,
        leave=False,
    ) as bar:
        while True:
            _check_parent(parent_pid)
            open_task, finished, done_total = None, True, 0
            for task in plan.tune:
                st = load_study(storage, task.study_name)
                done, running = _tune_counts(st)
                done_total += min(done, task.n_trials)
                if done < task.n_trials:
                    finished = False
                    if open_task is None and done + running < task.n_trials:
                        open_task = task
            bar.n = done_total
            bar.refresh()
            if finished:
                break
            if ran and _past(deadline):
                return False
            if open_task is not None:
                bar.set_postfix_str(open_task.label or open_task.study_name)
                _run_tune_trial(open_task, storage)
                ran = True
            else:  # others are running the last trials; fail them if their worker died
                time.sleep(poll)
                for task in plan.tune:
                    fail_stale_trials(load_study(storage, task.study_name))

    # -- grid ----------------------------------------------------------------------------------
    # All grid tasks at once: a worker takes the first claimable key of the first unfinished
    # task and only waits when every unfinished key is RUNNING elsewhere.
    studies = {task.study_name: load_study(storage, task.study_name) for task in plan.grid}
    wanted = {task.study_name: {key_string(k) for k in task.keys} for task in plan.grid}
    finished: set[str] = set()
    with tqdm(
        total=sum(len(w) for w in wanted.values()),
        desc=f"evaluation [w{worker_index}]",
        disable=not progress or not plan.grid,
        position=worker_index,
        leave=False,
    ) as bar:
        while True:
            _check_parent(parent_pid)
            progressed, n_done = False, 0
            for task in plan.grid:
                name, study = task.study_name, studies[task.study_name]
                if name in finished:
                    n_done += len(wanted[name])
                    continue
                trials = study.get_trials(deepcopy=False)
                done = {
                    t.user_attrs.get("key") for t in trials if t.state == TrialState.COMPLETE
                } & wanted[name]
                n_done += len(done)
                if len(done) == len(wanted[name]):
                    finished.add(name)
                    continue
                todo = wanted[name] - done
                if ran and _past(deadline):
                    return False
                claimed = next(
                    (
                        t
                        for t in trials
                        if t.state == TrialState.WAITING
                        and t.user_attrs.get("key") in todo
                        and _claim(study, storage, t)
                    ),
                    None,
                )
                if claimed is not None:
                    bar.set_postfix_str(task.label or name)
                    _run_grid_trial(task, study, storage, claimed)
                    progressed = ran = True
                    break
                live = {
                    t.user_attrs.get("key")
                    for t in trials
                    if t.state in (TrialState.RUNNING, TrialState.WAITING)
                }
                if todo - live:
                    _enqueue_missing(study, task)  # keys whose trial failed (a dead worker's)
                    progressed = True
                    break
            bar.n = n_done
            bar.refresh()
            if len(finished) == len(plan.grid):
                break
            if not progressed:
                time.sleep(poll)
                for name in set(studies) - finished:
                    fail_stale_trials(studies[name])
    return True


def build_plan(factory: str, args: Mapping[str, Any]) -> Plan:
    """Import ``"module:function"`` and call it with ``**args``."""
    mod, _, fn = factory.partition(":")
    return getattr(importlib.import_module(mod), fn)(**args)


def _worker_main(
    factory: str,
    args: dict,
    storage_url: str,
    hb: int,
    grace: int,
    index: int,
    parent_pid: int,
    progress: bool,
    deadline: float | None = None,
) -> None:
    storage = open_storage(storage_url, hb, grace)
    try:
        if not run_worker(
            build_plan(factory, args),
            storage,
            index,
            progress=progress,
            parent_pid=parent_pid,
            deadline=deadline,
        ):
            raise SystemExit(_EXIT_BUDGET)
    except _Orphaned:
        logging.getLogger(__name__).warning(
            "worker %d: parent %d is gone, stopping", index, parent_pid
        )
        raise SystemExit(3)


def run_plan(
    factory: str,
    args: Mapping[str, Any],
    storage_url: str,
    *,
    workers: int = 1,
    heartbeat_interval: int = 30,
    grace_period: int = 120,
    progress: bool = True,
    fail_running: bool = False,
    time_budget: float | None = None,
) -> Plan:
    """Prepare the studies, then run ``workers`` workers (in this process when 1) to completion.

    ``fail_running``: see :func:`prepare`. ``time_budget``: seconds after which no worker starts
    another trial (those in flight finish, so a run takes up to one trial longer; each worker runs
    at least one); if the plan is not finished then, :class:`TimeBudgetReached` is raised.

    Returns the plan (as built in this process) for collecting results.
    """
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if time_budget is not None and not (isinstance(time_budget, (int, float)) and time_budget > 0):
        raise ValueError(f"time_budget must be a number of seconds > 0, got {time_budget!r}")
    deadline = None if time_budget is None else time.time() + float(time_budget)
    unfinished = (
        TimeBudgetReached(
            f"time budget of {time_budget:g} s spent before the plan finished; every finished "
            "trial is stored; run the same command again to continue"
        )
        if deadline
        else None
    )
    storage = open_storage(storage_url, heartbeat_interval, grace_period)
    plan = build_plan(factory, args)
    prepare(plan, storage, fail_running)
    if workers == 1:
        if not run_worker(plan, storage, 0, progress=progress, deadline=deadline):
            raise unfinished
        return plan
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    procs = [
        ctx.Process(
            target=_worker_main,
            args=(
                factory,
                dict(args),
                storage_url,
                heartbeat_interval,
                grace_period,
                i,
                os.getpid(),
                progress,
                deadline,
            ),
        )
        for i in range(workers)
    ]
    for p in procs:
        p.start()
    try:
        for p in procs:
            p.join()
    except BaseException:
        for p in procs:
            p.terminate()
        raise
    bad = [(i, p.exitcode) for i, p in enumerate(procs) if p.exitcode not in (0, _EXIT_BUDGET)]
    if bad:
        raise RuntimeError(
            f"worker(s) failed (index, exit code): {bad}; rerun the same command to resume"
        )
    if any(p.exitcode == _EXIT_BUDGET for p in procs):
        raise unfinished
    return plan
