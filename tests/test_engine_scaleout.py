"""Several processes on one storage, as several machines would run them: per-trial sampler seeds
(no repeated tuning parameters) and a start-up lock (no duplicate WAITING grid trials); on SQLite
and on a real PostgreSQL server (tests/_postgres.py)."""

import multiprocessing as mp
import time
from collections import Counter

import pytest

optuna = pytest.importorskip("optuna")
from optuna.trial import TrialState  # noqa: E402

from _postgres import postgres_server, postgres_url  # noqa: E402,F401  (fixtures)
from experiments.engine import (  # noqa: E402
    GridTask,
    Plan,
    TuneTask,
    default_storage_url,
    key_string,
    load_study,
    open_storage,
    prepare,
    run_worker,
)


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request, tmp_path):
    return (
        default_storage_url(str(tmp_path))
        if request.param == "sqlite"
        else request.getfixturevalue("postgres_url")
    )


def _objective(params):
    time.sleep(0.15)  # both processes are mid-trial at once
    return -((params["x"] - 0.3) ** 2), {}


def _evaluate(key, storage):
    return float(key["i"]), {}


def _plan(n_trials=8, n_keys=0):
    from optuna.distributions import FloatDistribution

    tune = (
        [
            TuneTask(
                "tune",
                n_trials,
                {"x": FloatDistribution(0.0, 1.0)},
                _objective,
                sampler_seed=0,
                startup_trials=n_trials,
            )
        ]
        if n_trials
        else []
    )  # random phase: identical seeds = identical draws
    grid = [GridTask("grid", [{"i": i} for i in range(n_keys)], _evaluate)] if n_keys else []
    return Plan(tune, grid)


def _machine(url, start, n_trials, n_keys, what, queue):
    """One 'machine': a process with local worker index 0; all start together when ``start``
    is set."""
    storage = open_storage(url, 1, 30)
    queue.put("ready")
    start.wait(120)
    if what == "prepare":
        prepare(_plan(0, n_keys), storage)
    else:  # what every worker does: prepare (idempotent), then work
        plan = _plan(n_trials, 0)
        prepare(plan, storage)
        run_worker(plan, storage, 0, progress=False)
    queue.put("done")


def _run_machines(url, k, what, n_trials=8, n_keys=0):
    ctx = mp.get_context("spawn")
    queue, start = ctx.Queue(), ctx.Event()
    procs = [
        ctx.Process(target=_machine, args=(url, start, n_trials, n_keys, what, queue))
        for _ in range(k)
    ]
    for p in procs:
        p.start()
    assert [queue.get(timeout=120) for _ in range(k)] == [
        "ready"
    ] * k  # every process imported and connected
    start.set()
    results = [queue.get(timeout=240) for _ in range(k)]
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    return [r for r in results if r != "done"]


@pytest.mark.slow
def test_two_machines_tuning_at_once_never_repeat_parameters(url):
    """Both processes have local worker index 0 and ask at the same moment: a seed of (sampler seed,
    local index, trial count) gave both the same draw; the trial's number, which the database hands
    out once, does not."""
    _run_machines(url, 2, "tune", n_trials=8)
    trials = load_study(open_storage(url, 1, 30), "tune").get_trials(deepcopy=False)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert len(complete) == 8
    xs = [t.params["x"] for t in trials if "x" in t.params]
    assert len(set(xs)) == len(xs), f"repeated parameters: {sorted(xs)}"
    workers = {t.user_attrs["worker"] for t in complete}
    assert len(workers) == 2  # both processes did tuning work


@pytest.mark.slow
def test_concurrent_start_up_enqueues_each_grid_key_once(url):
    _run_machines(url, 4, "prepare", n_keys=30)
    trials = load_study(open_storage(url, 1, 30), "grid").get_trials(deepcopy=False)
    counts = Counter(t.user_attrs["key"] for t in trials)
    assert sorted(counts) == sorted(key_string({"i": i}) for i in range(30))
    assert set(counts.values()) == {1} and all(t.state == TrialState.WAITING for t in trials)
