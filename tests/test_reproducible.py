"""Same command, same results: a single-worker run is deterministic, also when it is stopped and
resumed by another process, and K workers never draw the same tuning parameters."""

import multiprocessing as mp
import time

import pytest

optuna = pytest.importorskip("optuna")
pd = pytest.importorskip("pandas")

from experiments.engine import (Plan, TuneTask, default_storage_url, load_study, open_storage,  # noqa: E402
                                prepare, run_plan, run_worker, sampler_seed)

TIMING = ["ms_per_step", "median_ms"]  # wall-clock measurements, the only columns allowed to differ


def _run(out):
    from experiments.runner import run_study

    _, table = run_study("gym", "smoke", envs=["Pendulum-torch"], methods=["MPPI", "LP-MPPI"], out=str(out),
                         overrides=dict(tune_trials=4, startup_trials=2, tune_num_samples=8, tune_steps=15,
                                        horizons=[5], num_samples=[6], eval_seeds=2, episode_steps=15),
                         progress=False)
    return table, pd.read_csv(out / "tuning.csv")


def test_two_single_worker_runs_into_fresh_folders_give_identical_results(tmp_path):
    """Tuning (2 random, then 2 TPE trials per method) and evaluation of the same command into two
    fresh folders: the same parameters, returns and smoothness, row for row."""
    table_a, tuning_a = _run(tmp_path / "a")
    table_b, tuning_b = _run(tmp_path / "b")
    assert len(table_a) == 4 and table_a["return"].notna().all()
    pd.testing.assert_frame_equal(table_a.drop(columns=TIMING), table_b.drop(columns=TIMING))
    pd.testing.assert_frame_equal(tuning_a.drop(columns=["study_name"]), tuning_b.drop(columns=["study_name"]))
    assert (tuning_a.study_name == tuning_b.study_name).all()


def _objective(params):
    return -(params["x"] - 0.3) ** 2 - 0.1 * (params["y"] - 2) ** 2, {}


def plan():
    """The plan of the tests below (importable: the engine builds it in every worker process)."""
    from optuna.distributions import FloatDistribution, IntDistribution

    space = {"x": FloatDistribution(0.0, 1.0), "y": IntDistribution(0, 5)}
    return Plan([TuneTask("tune", 6, space, _objective, sampler_seed=7, startup_trials=2)], [])


def _drawn(url):
    trials = load_study(open_storage(url, 1, 30), "tune").get_trials(deepcopy=False)
    return [(t.number, t.params["x"], t.params["y"], t.value) for t in trials]


def _one_slice(url):
    """A fresh process running one trial of the plan (a worker stopped by its time budget)."""
    try:
        run_plan("test_reproducible:plan", {}, url, progress=False, time_budget=1e-6)
    except Exception:  # TimeBudgetReached: the usual end of a slice
        pass


@pytest.mark.slow
def test_a_stopped_and_resumed_single_worker_draws_what_an_uninterrupted_one_draws(tmp_path):
    """The cause of two runs of one command drawing different tuning parameters: the sampler was
    seeded by the process (an id the database handed out in order of arrival) and the trial count,
    so the same trial drew other values once a second process worked on the storage. Seeded by the
    trial's number, three processes taking turns (one trial each, then the rest) draw exactly what
    one uninterrupted process draws."""
    whole = default_storage_url(str(tmp_path / "whole"))
    (tmp_path / "whole").mkdir()
    run_plan("test_reproducible:plan", {}, whole, progress=False)
    (tmp_path / "sliced").mkdir()
    sliced = default_storage_url(str(tmp_path / "sliced"))
    ctx = mp.get_context("spawn")
    for _ in range(2):
        p = ctx.Process(target=_one_slice, args=(sliced,))
        p.start()
        p.join(120)
        assert p.exitcode == 0
    assert len(_drawn(sliced)) == 2  # each process ran exactly its one trial
    run_plan("test_reproducible:plan", {}, sliced, progress=False)  # this process finishes the study
    assert _drawn(sliced) == _drawn(whole)
    assert len({(x, y) for _, x, y, _ in _drawn(whole)}) == 6


def test_sampler_seed_is_a_function_of_the_study_and_the_trial_only():
    seeds = {sampler_seed(0, name, n) for name in ("tune|a", "tune|b") for n in range(50)}
    assert len(seeds) == 100  # no two trials of two studies share a seed
    assert sampler_seed(0, "tune|a", 3) == sampler_seed(0, "tune|a", 3) != sampler_seed(1, "tune|a", 3)


def _machine(url, start, queue):
    storage = open_storage(url, 1, 30)
    queue.put("ready")
    start.wait(120)
    p = plan()
    prepare(p, storage)
    run_worker(p, storage, 0, progress=False)
    queue.put("done")


@pytest.mark.slow
def test_workers_asking_at_once_never_repeat_parameters(tmp_path):
    """Two processes tuning one study at the same moment draw distinct parameters (distinct trial
    numbers, distinct seeds); which of them ran which trial, and what TPE drew after the random
    start-up trials, depends on their timing."""
    url = default_storage_url(str(tmp_path))
    ctx = mp.get_context("spawn")
    queue, start = ctx.Queue(), ctx.Event()
    procs = [ctx.Process(target=_machine, args=(url, start, queue)) for _ in range(2)]
    for p in procs:
        p.start()
    assert [queue.get(timeout=120) for _ in procs] == ["ready"] * 2
    start.set()
    time.sleep(0.01)
    assert [queue.get(timeout=240) for _ in procs] == ["done"] * 2
    for p in procs:
        p.join(60)
    drawn = _drawn(url)
    assert sum(v is not None for *_, v in drawn) == 6
    assert len({(x, y) for _, x, y, _ in drawn}) == len(drawn)
