"""The Optuna engine: exact trial counts with concurrent workers, no duplicate grid keys, stale
trials redone."""

import json
import time

import pytest

optuna = pytest.importorskip("optuna")
from optuna.trial import TrialState  # noqa: E402

from experiments.engine import (  # noqa: E402
    GridTask,
    Plan,
    TuneTask,
    default_storage_url,
    key_string,
    open_storage,
    prepare,
    run_plan,
    run_worker,
)


def _objective(sleep_s, params):
    time.sleep(sleep_s)
    return -((params["x"] - 0.3) ** 2), {"x_seen": params["x"]}


def _evaluate(sleep_s, key, storage):
    time.sleep(sleep_s)
    return 2.0 * key["i"], {"i": key["i"]}


def toy_plan(n_trials=6, n_keys=8, sleep_s=0.02, name="toy"):
    """Engine factory for the tests: one TPE study (maximise -(x - 0.3)^2) and a grid of
    ``n_keys`` keys."""
    from functools import partial

    from optuna.distributions import FloatDistribution

    tune = TuneTask(
        f"{name}-tune",
        n_trials,
        {"x": FloatDistribution(0.0, 1.0)},
        partial(_objective, sleep_s),
        sampler_seed=1,
        startup_trials=2,
    )
    grid = GridTask(f"{name}-grid", [{"i": i} for i in range(n_keys)], partial(_evaluate, sleep_s))
    return Plan([tune], [grid])


def _states(storage, name):
    st = optuna.load_study(study_name=name, storage=storage)
    return st.get_trials(deepcopy=False)


def _check_exact(storage, n_trials, n_keys, name="toy"):
    tune = _states(storage, f"{name}-tune")
    assert sum(t.state == TrialState.COMPLETE for t in tune) == n_trials
    assert not [t for t in tune if t.state in (TrialState.RUNNING, TrialState.WAITING)]
    for t in tune:
        if t.state == TrialState.COMPLETE:
            assert t.value == pytest.approx(-((t.params["x"] - 0.3) ** 2))
    grid = _states(storage, f"{name}-grid")
    done = [t.user_attrs["key"] for t in grid if t.state == TrialState.COMPLETE]
    assert sorted(done) == sorted(
        key_string({"i": i}) for i in range(n_keys)
    )  # every key once, no duplicate
    for t in grid:
        if t.state == TrialState.COMPLETE:
            assert t.value == 2.0 * json.loads(t.user_attrs["key"])["i"]
    return tune, grid


def _running_tune_trial(storage):
    """A RUNNING toy-tune trial with one heartbeat, as a worker killed mid-trial leaves it."""
    trial = optuna.load_study(study_name="toy-tune", storage=storage).ask()
    trial.suggest_float("x", 0.0, 1.0)
    storage.record_heartbeat(trial._trial_id)
    return trial


@pytest.mark.slow
def test_two_worker_processes_run_exactly_the_requested_trials(tmp_path):
    url = default_storage_url(str(tmp_path))
    args = dict(n_trials=10, n_keys=12, sleep_s=0.05)
    # A generous grace period: on a loaded CI machine a heartbeat can be seconds late.
    run_plan(
        f"{__name__}:toy_plan",
        args,
        url,
        workers=2,
        heartbeat_interval=1,
        grace_period=30,
        progress=False,
    )
    storage = open_storage(url, 1, 30)
    tune, grid = _check_exact(storage, 10, 12)
    # Rerunning a finished study adds nothing.
    n_before = len(tune) + len(grid)
    run_plan(
        f"{__name__}:toy_plan",
        args,
        url,
        workers=1,
        heartbeat_interval=1,
        grace_period=30,
        progress=False,
    )
    assert len(_states(storage, "toy-tune")) + len(_states(storage, "toy-grid")) == n_before


@pytest.mark.slow
def test_stale_running_trials_are_failed_and_redone(tmp_path):
    url = default_storage_url(str(tmp_path))
    storage = open_storage(url, 1, 2)
    plan = toy_plan(n_trials=3, n_keys=3, sleep_s=0.0)
    prepare(plan, storage)
    # A "killed worker": one tuning trial and one grid trial left RUNNING with a heartbeat
    # that stops.
    dead = _running_tune_trial(storage)
    grid_study = optuna.load_study(study_name="toy-grid", storage=storage)
    waiting = grid_study.get_trials(deepcopy=False, states=(TrialState.WAITING,))[0]
    assert storage.set_trial_state_values(waiting._trial_id, TrialState.RUNNING)
    storage.record_heartbeat(waiting._trial_id)
    t0 = time.time()
    run_worker(plan, storage, progress=False, poll_s=0.5)
    assert time.time() - t0 >= 2.0  # it had to wait out the grace period of the dead trials
    assert storage.get_trial(dead._trial_id).state == TrialState.FAIL
    assert storage.get_trial(waiting._trial_id).state == TrialState.FAIL
    _check_exact(storage, 3, 3)


def test_quota_counts_running_trials_of_other_workers(tmp_path):
    url = default_storage_url(str(tmp_path))
    storage = open_storage(url, 1, 2)
    plan = toy_plan(n_trials=2, n_keys=1, sleep_s=0.0)
    prepare(plan, storage)
    st = optuna.load_study(study_name="toy-tune", storage=storage)
    t = st.ask()  # a live trial of "another worker" ...
    t.suggest_float("x", 0.0, 1.0)
    import threading

    def finish_later():
        time.sleep(1.0)
        st.tell(t, -1.0)

    th = threading.Thread(target=finish_later)
    th.start()
    run_worker(plan, storage, progress=False, poll_s=0.2)
    th.join()
    trials = _states(storage, "toy-tune")
    assert len(trials) == 2 and all(
        x.state == TrialState.COMPLETE for x in trials
    )  # the worker ran only 1


def test_storage_settings_are_checked(tmp_path):
    with pytest.raises(ValueError, match="grace_period"):
        open_storage(default_storage_url(str(tmp_path)), 5, 5)
    with pytest.raises(ValueError, match="workers"):
        run_plan(f"{__name__}:toy_plan", {}, default_storage_url(str(tmp_path)), workers=0)


@pytest.mark.slow
def test_fail_running_frees_a_killed_runs_trials_at_once(tmp_path):
    url = default_storage_url(str(tmp_path))
    storage = open_storage(url, 5, 60)
    plan = toy_plan(n_trials=2, n_keys=2, sleep_s=0.0)
    prepare(plan, storage)
    dead = _running_tune_trial(storage)  # fresh heartbeat: not stale for 60 s
    t0 = time.time()
    run_plan(
        f"{__name__}:toy_plan",
        dict(n_trials=2, n_keys=2, sleep_s=0.0),
        url,
        workers=1,
        heartbeat_interval=5,
        grace_period=60,
        progress=False,
        fail_running=True,
    )
    assert time.time() - t0 < 30
    assert storage.get_trial(dead._trial_id).state == TrialState.FAIL
    _check_exact(storage, 2, 2)


def _open_at(url, start_at):
    while time.time() < start_at:  # both processes leave the barrier together
        pass
    try:
        open_storage(url, 1, 2)
        return "ok"
    except Exception as err:  # reported, not raised: the test shows which process failed and why
        return repr(err)


@pytest.mark.slow
def test_processes_opening_a_fresh_database_at_once_all_succeed(tmp_path):
    # Optuna creates the schema without a lock: without the retry in open_storage one of two
    # processes opening a new SQLite file together fails ("table studies already exists" or a
    # UNIQUE constraint on alembic_version) in most rounds of this test.
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(2) as pool:
        pool.starmap(_open_at, [("sqlite://", 0.0)] * 2)  # imports done before the timed rounds
        for k in range(6):
            url = f"sqlite:///{tmp_path / f'fresh{k}.db'}"
            t0 = time.time() + 0.5
            assert pool.starmap(_open_at, [(url, t0), (url, t0 + 0.001 * k)]) == ["ok", "ok"]
            storage = open_storage(url, 1, 2)
            optuna.create_study(study_name="s", storage=storage)  # the schema is whole


def _mixed_objective(params):
    return float(params["n"]) + (1.0 if params["kind"] == "b" else 0.0) - params["x"], dict(params)


def mixed_plan(n_trials=8):
    """One TPE study over a float, an integer and a categorical distribution."""
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    space = {
        "x": FloatDistribution(1e-3, 1.0, log=True),
        "n": IntDistribution(2, 6, step=2),
        "kind": CategoricalDistribution(["a", "b"]),
    }
    return Plan(
        [TuneTask("mixed", n_trials, space, _mixed_objective, sampler_seed=3, startup_trials=3)], []
    )


def test_search_spaces_are_optuna_distributions_asked_as_fixed(tmp_path):
    url = default_storage_url(str(tmp_path))
    run_plan(f"{__name__}:mixed_plan", {"n_trials": 8}, url, workers=1, progress=False)
    storage = open_storage(url)
    trials = [t for t in _states(storage, "mixed") if t.state == TrialState.COMPLETE]
    assert len(trials) == 8
    for t in trials:
        assert (
            set(t.distributions) == {"x", "n", "kind"}
            and t.distributions == mixed_plan().tune[0].space
        )
        assert (
            1e-3 <= t.params["x"] <= 1.0
            and t.params["n"] in (2, 4, 6)
            and t.params["kind"] in ("a", "b")
        )
        assert t.user_attrs["result"] == t.params  # the objective got exactly the drawn values
        assert t.value == pytest.approx(t.params["n"] + (t.params["kind"] == "b") - t.params["x"])


@pytest.mark.slow
def test_trial_that_never_recorded_a_heartbeat_is_failed_after_the_grace_period(tmp_path):
    """Regression: a worker killed between creating a trial and its first heartbeat left it RUNNING
    for good (optuna's fail_stale_trials skips trials without a heartbeat), and every other worker
    waited for it forever (seen in the two-machine PostgreSQL test on a loaded machine)."""
    import time

    import optuna
    from optuna.trial import TrialState

    from experiments.engine import fail_stale_trials, open_storage

    storage = open_storage(f"sqlite:///{tmp_path / 'o.db'}", heartbeat_interval=1, grace_period=2)
    study = optuna.create_study(study_name="s", storage=storage)
    orphan = study.ask()  # RUNNING, no heartbeat: its worker "died" right here
    alive = study.ask()
    time.sleep(2.5)
    storage.record_heartbeat(alive._trial_id)  # this one's worker is alive
    optuna.storages.fail_stale_trials(study)
    assert storage.get_trial(orphan._trial_id).state == TrialState.RUNNING  # optuna alone: stuck
    fail_stale_trials(study)
    assert storage.get_trial(orphan._trial_id).state == TrialState.FAIL
    assert storage.get_trial(alive._trial_id).state == TrialState.RUNNING
    young = study.ask()  # started just now: within the grace period, left alone
    fail_stale_trials(study)
    assert storage.get_trial(young._trial_id).state == TrialState.RUNNING
