"""The studies end to end on the torch pendulum (smoke presets), workers, resume and config
checks."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
optuna = pytest.importorskip("optuna")
from optuna.trial import TrialState  # noqa: E402

import torch_lpmppi as lp  # noqa: E402
from experiments.engine import open_storage  # noqa: E402
from experiments.methods import METHOD_NAMES, Context, build_controller, resolve_params  # noqa: E402
from experiments.episode import run_episode  # noqa: E402
from experiments.runner import make_config, run_study  # noqa: E402
from experiments.studies import STUDIES  # noqa: E402
from experiments.studies.gym import GymConfig, eval_study_name, tune_study_name  # noqa: E402
from experiments.studies.overhead import OverheadConfig  # noqa: E402
from experiments.studies.smoothness import SmoothnessConfig  # noqa: E402
from experiments.tasks.pendulum import PendulumTask  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PEND = ["Pendulum-torch"]


def _counts(storage, name):
    trials = optuna.load_study(study_name=name, storage=storage).get_trials(deepcopy=False)
    return {s: sum(t.state == s for t in trials) for s in TrialState}, trials


def _check_gym_study(out, cfg):
    """Every tuning study has exactly tune_trials COMPLETE trials; every grid key completed once."""
    storage = open_storage(
        "sqlite:///" + os.path.join(out, "optuna.db"), cfg.heartbeat_interval, cfg.grace_period
    )
    for m in cfg.methods:
        counts, _ = _counts(storage, tune_study_name(cfg, "Pendulum-torch", m))
        assert counts[TrialState.COMPLETE] == cfg.tune_trials
        assert counts[TrialState.RUNNING] == counts[TrialState.WAITING] == 0
    keys = []
    for m in cfg.methods:
        counts, trials = _counts(storage, eval_study_name(cfg, "gym", "Pendulum-torch", m))
        keys += [t.user_attrs["key"] for t in trials if t.state == TrialState.COMPLETE]
        assert counts[TrialState.RUNNING] == counts[TrialState.WAITING] == 0
    assert len(keys) == len(set(keys)) == len(cfg.grid_keys())
    df = pd.read_csv(os.path.join(out, "results.csv"))
    assert len(df) == len(cfg.grid_keys())
    assert not df.duplicated(["env", "method", "horizon", "num_samples", "seed"]).any()
    return storage, df


def test_gym_smoke_end_to_end(tmp_path):
    out, df = run_study("gym", "smoke", envs=PEND, out=str(tmp_path), progress=False)
    cfg = make_config("gym", "smoke", PEND)
    _, table = _check_gym_study(out, cfg)
    assert set(df.method) == set(METHOD_NAMES)
    assert sorted(df.horizon.unique()) == [5, 10] and sorted(df.num_samples.unique()) == [5, 10]
    assert (
        np.isfinite(df["return"]).all() and (df["return"] < 0).all()
    )  # pendulum rewards are -cost <= 0
    assert (df.steps == cfg.episode_steps).all() and (df.ms_per_step > 0).all()
    meta = json.load(open(os.path.join(out, "config.json")))
    assert (
        meta["study"] == "gym"
        and meta["preset"] == "smoke"
        and meta["budget"]["evaluation_episodes"] == len(df)
    )
    tuning = pd.read_csv(os.path.join(out, "tuning.csv"))
    assert (tuning.trials == cfg.tune_trials).all()
    # Independent check of one row: rebuild the controller from the recorded parameters and
    # replay the episode; the return must be the same.
    row = df[(df.method == "LP-MPPI") & (df.horizon == 10)].iloc[0]
    params = json.loads(row.params)
    resolve_params("LP-MPPI", params, Context(0.05, 10))  # the recorded parameters are in range
    pend = lp.models.Pendulum()
    ctrl = build_controller(
        "LP-MPPI",
        params,
        dynamics=pend.dynamics,
        running_cost=pend.cost,
        nu=1,
        horizon=10,
        num_samples=int(row.num_samples),
        dt=pend.dt,
        u_min=-2.0,
        u_max=2.0,
        seed=int(row.seed),
    )
    res = run_episode(PendulumTask(), ctrl, int(row.steps), int(row.seed))
    assert res.total_return == pytest.approx(row["return"], rel=1e-9)
    assert res.mssd == pytest.approx(row.mssd, rel=1e-9)
    # The tuned LP-MPPI parameters are the best tuning trial's.
    best = json.loads(tuning[tuning.method == "LP-MPPI"].params.iloc[0])
    assert {k: params[k] for k in best} == best


@pytest.mark.slow
def test_smoothness_smoke_end_to_end(tmp_path):
    out, df = run_study("smoothness", "smoke", envs=PEND, out=str(tmp_path), progress=False)
    assert list(df.method) == list(METHOD_NAMES) and (df.horizon == 10).all()
    for _, row in df.iterrows():
        a = np.load(
            os.path.join(out, "actions", f"Pendulum-torch__{row.method}__H10__N10__seed0.npy")
        )
        assert a.shape == (30, 1) and np.all(np.abs(a) <= 2.0 + 1e-6)
        assert lp.metrics.mssd(a) == pytest.approx(row.mssd, rel=1e-6)
        assert lp.metrics.msgfd(a) == pytest.approx(row.msgfd, rel=1e-6)


def test_overhead_smoke_end_to_end(tmp_path):
    out, summary = run_study("overhead", "smoke", envs=PEND, out=str(tmp_path), progress=False)
    raw = pd.read_csv(os.path.join(out, "overhead.csv"))
    cfg = make_config("overhead", "smoke", PEND)
    assert len(raw) == len(METHOD_NAMES) * cfg.rounds * cfg.steps
    s = summary.set_index("method")
    assert s.loc["MPPI", "relative_pct"] == 0.0
    for m in METHOD_NAMES:
        med = raw[raw.method == m].plan_ms.median()
        assert s.loc[m, "median_ms"] == pytest.approx(med)
        assert s.loc[m, "relative_pct"] == pytest.approx(
            100 * (med / raw[raw.method == "MPPI"].plan_ms.median() - 1)
        )
    with pytest.raises(ValueError, match="one process"):
        run_study("overhead", "smoke", envs=PEND, out=str(tmp_path / "x"), workers=2)


@pytest.mark.slow
def test_two_workers_share_one_sqlite_study(tmp_path):
    overrides = dict(tune_trials=4, eval_seeds=1, heartbeat_interval=1, grace_period=30)
    out, df = run_study(
        "gym", "smoke", envs=PEND, overrides=overrides, out=str(tmp_path), workers=2, progress=False
    )
    _check_gym_study(out, make_config("gym", "smoke", PEND, overrides=overrides))


KILL_TUNE_TRIALS = 12  # enough work that a fast machine cannot finish before the kill


def _cli(out, *extra):
    return [
        sys.executable,
        "-m",
        "experiments",
        "run",
        "gym",
        "--preset",
        "smoke",
        "--env",
        "Pendulum-torch",
        "--out",
        str(out),
        "--no-progress",
        "--set",
        "heartbeat_interval=1",
        "--set",
        "grace_period=2",
        "--set",
        f"tune_trials={KILL_TUNE_TRIALS}",
        "--set",
        "eval_seeds=1",
        "--set",
        "horizons=[10]",
        "--set",
        "num_samples=[10]",
        "--set",
        "episode_steps=60",
        "--set",
        "tune_num_samples=100",
        *extra,
    ]


def _complete_trials(db, names):
    """COMPLETE trials of the named studies, read through a read-only SQLite connection: the
    observer must not write to (or create the schema of) the database the run is using."""
    import sqlite3

    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    try:
        marks = ",".join("?" * len(names))
        return con.execute(
            f"SELECT COUNT(*) FROM trials JOIN studies ON trials.study_id = studies.study_id "
            f"WHERE studies.study_name IN ({marks}) AND trials.state = 'COMPLETE'",
            names,
        ).fetchone()[0]
    finally:
        con.close()


@pytest.mark.slow
def test_killed_run_resumes_without_losing_or_redoing_trials(tmp_path):
    env = {**os.environ, "PYTHONPATH": ROOT}
    log = open(tmp_path / "stderr.txt", "w+")
    proc = subprocess.Popen(
        _cli(tmp_path), cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=log
    )
    db = tmp_path / "optuna.db"
    cfg = make_config(
        "gym",
        "smoke",
        PEND,
        overrides=dict(
            heartbeat_interval=1,
            grace_period=2,
            tune_trials=KILL_TUNE_TRIALS,
            eval_seeds=1,
            horizons=[10],
            num_samples=[10],
            episode_steps=60,
            tune_num_samples=100,
        ),
    )
    names = [tune_study_name(cfg, "Pendulum-torch", m) for m in cfg.methods]
    deadline = time.time() + 120
    try:
        while time.time() < deadline and proc.poll() is None:
            time.sleep(0.3)
            if not db.exists():
                continue
            try:
                done = _complete_trials(db, names)
            except Exception:  # tables not created yet
                continue
            if done >= 5:  # mid-run: past the first tuning study
                proc.send_signal(signal.SIGKILL)
                break
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        log.seek(0)
        stderr = log.read()
        log.close()
    assert proc.returncode == -signal.SIGKILL, (
        f"the run ended (exit {proc.returncode}) before it was killed:\n{stderr[-3000:]}"
    )
    storage = open_storage(f"sqlite:///{db}", 1, 2)
    before = {
        t._trial_id: t.value
        for n in names
        for t in _counts(storage, n)[1]
        if t.state == TrialState.COMPLETE
    }
    orphans = [
        t._trial_id for n in names for t in _counts(storage, n)[1] if t.state == TrialState.RUNNING
    ]
    assert 5 <= len(before) < KILL_TUNE_TRIALS * len(names)
    assert not (tmp_path / "results.csv").exists()

    res = subprocess.run(
        _cli(tmp_path), cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr[-3000:]
    storage, df = _check_gym_study(str(tmp_path), cfg)
    for tid, value in before.items():  # finished trials were kept, not redone
        t = storage.get_trial(tid)
        assert t.state == TrialState.COMPLETE and t.value == value
    for (
        tid
    ) in orphans:  # the killed process's RUNNING trial was failed (stale heartbeat) and redone
        assert storage.get_trial(tid).state == TrialState.FAIL


@pytest.mark.parametrize(
    "study, kwargs, match",
    [
        ("gym", dict(envs=["CartPole-v1"]), "unknown env 'CartPole-v1'"),
        ("gym", dict(methods=["CEM"]), "unknown method 'CEM'"),
        ("gym", dict(overrides=dict(num_samples=[0, 10])), "num_samples must be integers >= 1"),
        (
            "gym",
            dict(overrides=dict(tune_num_samples=0)),
            "tune_num_samples must be an integer >= 1",
        ),
        (
            "gym",
            dict(overrides=dict(fixed_params={"LP-MPPI": {"cutoff_hz": 10.0}})),
            "cutoff_hz must lie in",
        ),
        (
            "gym",
            dict(overrides=dict(search_space={"LP-MPPI": {"cutoff_hz": [1.0, 11.0]}})),
            "exceeds its limit",
        ),
        ("gym", dict(overrides=dict(horizons=[3, 10])), "H=3 is too short for SCP-MPPI"),
        ("gym", dict(overrides=dict(tune_trials=0)), "tune_trials"),
        ("gym", dict(overrides=dict(bogus=1)), "unknown config field"),
        ("smoothness", dict(envs=["Ant-v4"]), "unknown env"),
        (
            "overhead",
            dict(overrides=dict(cases=[["Pendulum-torch", 10, 0]])),
            "num_samples must be an integer >= 1",
        ),
        ("overhead", dict(methods=["LP-MPPI"]), "must include 'MPPI'"),
        (
            "overhead",
            dict(envs=PEND, overrides=dict(fixed_params={"LP-MPPI": {"cutoff_hz": 9.9}})),
            "cutoff_hz",
        ),
        ("nope", {}, "unknown study"),
    ],
)
def test_bad_config_is_a_value_error_before_any_work(tmp_path, study, kwargs, match):
    out = tmp_path / "out"
    with pytest.raises(ValueError, match=match):
        run_study(study, "smoke", out=str(out), progress=False, **kwargs)
    assert not out.exists()  # nothing was started or written


def test_bad_preset_and_cli_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown preset"):
        make_config("gym", "huge")
    from experiments.cli import main

    assert main(["run", "gym", "--env", "Nope", "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_changed_config_in_the_same_folder_is_refused(tmp_path):
    run_study(
        "overhead",
        "smoke",
        envs=PEND,
        out=str(tmp_path),
        overrides=dict(steps=3, rounds=1, warmup_rounds=0),
        progress=False,
    )
    with pytest.raises(ValueError, match="different config"):
        run_study(
            "overhead",
            "smoke",
            envs=PEND,
            out=str(tmp_path),
            overrides=dict(steps=4, rounds=1, warmup_rounds=0),
        )


def test_presets_round_trip_and_paper_budget():
    for name, study in STUDIES.items():
        for preset in ("smoke", "paper"):
            cfg = study.Config.preset(preset)
            assert study.Config.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    paper = GymConfig.preset("paper")
    assert (
        paper.envs == ("Ant-v5", "HalfCheetah-v5", "Hopper-v5", "Humanoid-v5")
        and paper.tune_trials == 100
    )
    assert paper.horizons == (5, 10, 15, 30) and paper.num_samples == (10, 30, 100)
    assert paper.budget()["evaluation_episodes"] == 4 * 5 * 12 * 100
    sm = SmoothnessConfig.preset("paper")
    assert sm.envs == ("Ant-v5",) and sm.horizons == (15,) and sm.num_samples == (100,)
    # Same tuning settings: gym and smoothness share their tuning studies on one storage.
    assert tune_study_name(sm, "Ant-v5", "LP-MPPI") == tune_study_name(paper, "Ant-v5", "LP-MPPI")
    oh = OverheadConfig.preset("paper")
    assert oh.cases == (("Ant-v5", 15, 100), ("car", 30, 10))
    assert STUDIES["overhead"].with_envs(
        OverheadConfig.PRESETS["paper"], ["car", "Pendulum-torch"]
    )["cases"] == [("car", 30, 10), ("Pendulum-torch", 15, 100)]


# -- MuJoCo path: needs mujoco, experiments.episode and models.mujoco (skips without them) --
def _need_mujoco():
    pytest.importorskip("experiments.episode")
    pytest.importorskip("torch_lpmppi.models.mujoco")
    pytest.importorskip("mujoco")


@pytest.mark.slow
def test_gym_smoke_on_mujoco(tmp_path):
    _need_mujoco()
    out, df = run_study("gym", "smoke", out=str(tmp_path), progress=False)
    cfg = make_config("gym", "smoke")
    assert len(df) == len(cfg.grid_keys()) and set(df.env) == {"HalfCheetah-v5"}
    assert np.isfinite(df["return"]).all() and (df.steps == cfg.episode_steps).all()


@pytest.mark.slow
def test_smoothness_and_overhead_smoke_on_mujoco(tmp_path):
    _need_mujoco()
    out, df = run_study("smoothness", "smoke", out=str(tmp_path / "s"), progress=False)
    a = np.load(os.path.join(out, "actions", "HalfCheetah-v5__LP-MPPI__H10__N10__seed0.npy"))
    assert a.shape == (30, 6) and np.all(np.abs(a) <= 1.0 + 1e-6)
    _, summary = run_study("overhead", "smoke", out=str(tmp_path / "o"), progress=False)
    assert set(summary.env) == {"Ant-v5", "car"} and (summary.median_ms > 0).all()


@pytest.mark.slow
def test_a_larger_grid_on_the_same_storage_reuses_finished_work(tmp_path):
    url = "sqlite:///" + str(tmp_path / "shared.db")
    small = dict(tune_trials=2, eval_seeds=1, horizons=[10], num_samples=[5], episode_steps=15)
    _, df1 = run_study(
        "gym",
        "smoke",
        envs=PEND,
        overrides=small,
        storage=url,
        out=str(tmp_path / "a"),
        progress=False,
    )
    _, df2 = run_study(
        "gym",
        "smoke",
        envs=PEND,
        overrides={**small, "eval_seeds": 2},
        storage=url,
        out=str(tmp_path / "b"),
        progress=False,
    )
    assert len(df2) == 2 * len(df1)
    old = df2[df2.seed == 0].set_index("method")
    new = df1.set_index("method")
    assert (old.trial == new.trial).all() and (
        old["return"] == new["return"]
    ).all()  # same trials, not redone
    storage = open_storage(url, 5, 15)
    cfg = make_config("gym", "smoke", PEND, overrides=small)
    for m in cfg.methods:  # tuning was not repeated either
        assert (
            _counts(storage, tune_study_name(cfg, "Pendulum-torch", m))[0][TrialState.COMPLETE] == 2
        )


@pytest.mark.slow
def test_car_task_drives_the_racing_simulation(tmp_path):
    """The ``car`` task is the racing simulation: the planner plans on the nominal car, the
    mismatched car at 30 Hz is driven, and the reward is the distance along the centerline."""
    import torch

    from experiments.tasks import make_task
    from experiments.tasks.racing import RacingTask

    torch.set_num_threads(1)
    task = make_task("car")
    assert isinstance(task, RacingTask) and task.nu == 2 and task.dt == pytest.approx(0.05)
    ctrl = build_controller(
        "LP-MPPI",
        {"sigma": [0.1, 2.0], "cutoff_hz": 3.0, "temperature": 0.5},
        nu=2,
        horizon=30,
        num_samples=10,
        dt=task.dt,
        u_min=task.u_min,
        u_max=task.u_max,
        seed=4,
        **task.controller_kwargs(),
    )
    res = run_episode(task, ctrl, 25, seed=4)
    assert res.actions.shape == (25, 2) and res.plan_ms.shape == (25,)
    # Replay the applied controls on an independent simulated car: the rewards are the distance
    # covered along the centerline at each 30 Hz step.
    ref = RacingTask()
    x = ref.initial_state(1, 4)
    s_prev = ref.track.to_frenet(x[:, 0], x[:, 1])[0]
    progress = []
    for u in torch.as_tensor(res.actions, dtype=torch.float32):
        x = ref.real_car.dynamics(x, u[None])
        s = ref.track.to_frenet(x[:, 0], x[:, 1])[0]
        progress.append(float(ref.track.progress(s_prev, s)[0]))
        s_prev = s
    np.testing.assert_allclose(res.rewards, progress, rtol=1e-6, atol=1e-7)
    assert res.total_return == pytest.approx(sum(progress), rel=1e-6)
    assert (
        res.total_return > 0.1 and not res.info["off_track"].any()
    )  # it drives forward, on the track
    # The overhead study runs on it (one short round per method).
    _, summary = run_study(
        "overhead",
        "smoke",
        envs=["car"],
        out=str(tmp_path),
        progress=False,
        overrides=dict(steps=4, rounds=1, warmup_rounds=0),
    )
    assert (
        list(summary.env.unique()) == ["car"]
        and (summary.horizon == 30).all()
        and (summary.num_samples == 10).all()
    )
    assert len(summary) == len(METHOD_NAMES) and (summary.median_ms > 0).all()


@pytest.mark.slow
def test_time_budget_stops_between_trials_and_the_same_call_continues(tmp_path):
    # A budget shorter than any trial: each call runs exactly one trial (a worker's first is always
    # run) and stops; the same call continues, so the study takes one call per trial and nothing is
    # lost or redone.
    from experiments.engine import TimeBudgetReached

    overrides = dict(tune_trials=2, eval_seeds=1, horizons=[10], num_samples=[5], episode_steps=10)
    cfg = make_config("gym", "smoke", PEND, overrides=overrides)
    n_trials = len(cfg.methods) * cfg.tune_trials + len(cfg.grid_keys())
    calls, seen = 0, {}
    while True:
        calls += 1
        try:
            out, df = run_study(
                "gym",
                "smoke",
                envs=PEND,
                overrides=overrides,
                out=str(tmp_path),
                progress=False,
                time_budget=1e-3,
            )
            break
        except TimeBudgetReached:
            assert not (tmp_path / "results.csv").exists()
        storage = open_storage(
            "sqlite:///" + str(tmp_path / "optuna.db"), cfg.heartbeat_interval, cfg.grace_period
        )
        done = 0
        for m in cfg.methods:  # finished trials keep their values from call to call
            for name in (
                tune_study_name(cfg, "Pendulum-torch", m),
                eval_study_name(cfg, "gym", "Pendulum-torch", m),
            ):
                for t in _counts(storage, name)[1]:
                    if t.state == TrialState.COMPLETE:
                        assert seen.setdefault(t._trial_id, t.value) == t.value
                        done += 1
        assert done == calls
        assert calls < n_trials
    assert calls == n_trials
    storage, _ = _check_gym_study(out, cfg)
    for m in cfg.methods:  # nothing was redone: no failed trial at all
        assert _counts(storage, tune_study_name(cfg, "Pendulum-torch", m))[0][TrialState.FAIL] == 0
        assert (
            _counts(storage, eval_study_name(cfg, "gym", "Pendulum-torch", m))[0][TrialState.FAIL]
            == 0
        )


@pytest.mark.slow
def test_time_budget_cli_exit_status_and_bad_value(tmp_path):
    from experiments.cli import main

    args = [
        "run",
        "gym",
        "--preset",
        "smoke",
        "--env",
        "Pendulum-torch",
        "--out",
        str(tmp_path),
        "--no-progress",
        "--set",
        "tune_trials=3",
        "--set",
        "eval_seeds=1",
    ]
    assert main(args + ["--time-budget", "0.01"]) == 3 and not (tmp_path / "results.csv").exists()
    assert main(args + ["--time-budget", "-1", "--out", str(tmp_path / "b")]) == 2


@pytest.mark.slow
def test_humanoid_in_the_gym_and_smoothness_studies(tmp_path):
    _need_mujoco()
    tiny = dict(
        horizons=[5],
        num_samples=[4],
        eval_seeds=1,
        episode_steps=3,
        tune_trials=2,
        tune_num_samples=4,
        tune_horizon=5,
        startup_trials=1,
    )
    out, df = run_study(
        "gym",
        "smoke",
        envs=["Humanoid-v5"],
        overrides=tiny,
        out=str(tmp_path / "g"),
        progress=False,
    )
    assert set(df.env) == {"Humanoid-v5"} and set(df.method) == set(METHOD_NAMES)
    assert np.isfinite(df["return"]).all() and (df.steps == 3).all()
    out, df = run_study(
        "smoothness",
        "smoke",
        envs=["Humanoid-v5"],
        overrides=tiny,
        out=str(tmp_path / "s"),
        progress=False,
    )
    a = np.load(os.path.join(out, "actions", "Humanoid-v5__LP-MPPI__H5__N4__seed0.npy"))
    assert a.shape == (3, 17) and np.all(np.abs(a) <= 0.4 + 1e-6)  # Humanoid's control box is +-0.4
