"""``python -m experiments status``: trial counts against the storage read with plain SQL, and
the worker-hours estimate against the hand-computed means of a storage with known durations."""

import datetime
import json
import os
import sqlite3

import pytest

optuna = pytest.importorskip("optuna")
from optuna.trial import TrialState, create_trial  # noqa: E402

from experiments.cli import main  # noqa: E402
from experiments.engine import key_string, open_storage, prepare  # noqa: E402
from experiments.runner import make_config  # noqa: E402
from experiments.status import format_status, run_status, status_json  # noqa: E402
from experiments.studies import build_plan  # noqa: E402
from experiments.studies.gym import eval_study_name, tune_study_name  # noqa: E402

PEND = ["Pendulum-torch"]
T0 = datetime.datetime(2026, 1, 1, 12, 0, 0)


def _sql(db, query):
    with sqlite3.connect(db) as con:
        return con.execute(query).fetchall()


@pytest.mark.slow
def test_counts_and_spent_time_match_the_storage_during_and_after_a_run(tmp_path, capsys):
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
        "tune_trials=2",
        "--set",
        "eval_seeds=1",
        "--set",
        "episode_steps=5",
    ]
    assert main(args + ["--time-budget", "0.01"]) == 3  # one trial, then the budget stops the run
    cfg = make_config(
        "gym", "smoke", PEND, overrides=dict(tune_trials=2, eval_seeds=1, episode_steps=5)
    )
    db = str(tmp_path / "optuna.db")
    st = run_status(str(tmp_path))
    (done_sql,) = _sql(
        db,
        "select count(*) from trials t join studies s using(study_id) "
        "where t.state='COMPLETE' and s.study_name like 'tune|%'",
    )[0]
    assert done_sql == 1
    assert st.totals("tuning")[:2] == (1, len(cfg.methods) * 2)
    assert st.totals("evaluation")[:2] == (0, len(cfg.grid_keys()))
    assert not st.finished and st.started
    text = format_status(st)
    assert "1 of 10 trials done" in text and f"0 of {len(cfg.grid_keys())} episodes done" in text

    assert main(args) == 0  # the same command finishes it
    capsys.readouterr()
    st = run_status(str(tmp_path))
    assert st.finished and all(
        s.left_s == 0 and s.running == 0 and s.failed == 0 for s in st.stages
    )
    spent = {}
    for name, start, end in _sql(
        db,
        "select s.study_name, t.datetime_start, t.datetime_complete from trials t "
        "join studies s using(study_id) where t.state='COMPLETE'",
    ):
        parse = datetime.datetime.fromisoformat
        spent[name] = spent.get(name, 0.0) + (parse(end) - parse(start)).total_seconds()
    for s in st.stages:
        assert s.spent_s == pytest.approx(spent[s.study_name], abs=1e-6)
        assert s.done == s.total
    assert main(["status", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["finished"] and out["evaluation"]["done"] == len(cfg.grid_keys())
    assert main(["status", str(tmp_path)]) == 0
    assert "finished: render with" in capsys.readouterr().out


def _add(storage, study_name, seconds, key=None):
    study = optuna.load_study(study_name=study_name, storage=storage)
    t = create_trial(
        state=TrialState.COMPLETE,
        value=1.0,
        user_attrs={} if key is None else {"key": key_string(key)},
    )
    t.datetime_start, t.datetime_complete = T0, T0 + datetime.timedelta(seconds=seconds)
    study.add_trial(t)


def test_estimate_uses_the_completed_keys_alike_then_the_grid_then_the_stage(tmp_path):
    cfg = make_config("gym", "smoke", PEND)  # H {5, 10} x N {5, 10} x 2 seeds per method
    assert (
        list(cfg.horizons) == [5, 10] and list(cfg.num_samples) == [5, 10] and cfg.eval_seeds == 2
    )
    url = "sqlite:///" + str(tmp_path / "optuna.db")
    with open(tmp_path / "config.json", "w") as f:
        json.dump({"study": "gym", "preset": "smoke", "config": cfg.to_dict(), "storage": url}, f)
    storage = open_storage(url)
    prepare(build_plan("gym", cfg.to_dict()), storage)  # every study created, every key WAITING

    def key(method, h, n, seed):
        return dict(env="Pendulum-torch", method=method, horizon=h, num_samples=n, seed=seed)

    grid = {m: eval_study_name(cfg, "gym", "Pendulum-torch", m) for m in cfg.methods}
    _add(storage, grid["MPPI"], 10, key("MPPI", 5, 5, 0))
    _add(storage, grid["MPPI"], 20, key("MPPI", 5, 5, 1))
    _add(storage, grid["MPPI"], 40, key("MPPI", 10, 10, 0))
    _add(storage, grid["LP-MPPI"], 6, key("LP-MPPI", 5, 10, 0))
    _add(storage, tune_study_name(cfg, "Pendulum-torch", "MPPI"), 3)
    _add(storage, tune_study_name(cfg, "Pendulum-torch", "MPPI"), 5)

    st = run_status(str(tmp_path))
    rows = {(s.stage, s.label): s for s in st.stages}
    # MPPI grid: (5, 10) x 2 at LP-MPPI's 6 s; (10, 5) x 2 with nothing alike: MPPI's own mean
    # (10 + 20 + 40) / 3; (10, 10) seed 1 at 40 s.
    mppi = rows["evaluation", "Pendulum-torch MPPI"]
    assert (mppi.done, mppi.total, mppi.mean_s) == (3, 8, pytest.approx(70 / 3))
    assert mppi.left_s == pytest.approx(2 * 6 + 2 * 70 / 3 + 40) and mppi.rough == 2
    # a grid with nothing completed: (5, 5) at 15 s, (5, 10) at 6, (10, 10) at 40, (10, 5) at the
    # mean of every completed episode (10 + 20 + 40 + 6) / 4 = 19; two seeds each.
    colored = rows["evaluation", "Pendulum-torch ColoredMPPI"]
    assert (colored.done, colored.mean_s) == (0, None)
    assert colored.left_s == pytest.approx(2 * (15 + 6 + 40 + 19)) and colored.rough == 2
    # tuning: MPPI has 2 of tune_trials at 4 s on average; the others have none: the stage's 4 s.
    tune = rows["tuning", "Pendulum-torch MPPI"]
    assert (tune.done, tune.spent_s, tune.rough) == (2, pytest.approx(8), 0)
    assert tune.left_s == pytest.approx((cfg.tune_trials - 2) * 4)
    other = rows["tuning", "Pendulum-torch SMPPI"]
    assert other.left_s == pytest.approx(cfg.tune_trials * 4) and other.rough == cfg.tune_trials
    done, total, spent, left = st.totals("evaluation")
    assert (done, total, spent) == (4, 8 * len(cfg.methods), pytest.approx(76))
    text = format_status(st, workers=2)
    assert f"about {left / 3600:.2f} worker-hours left" in text and "*:" in text
    assert status_json(st)["evaluation"]["left_s"] == pytest.approx(left)


def test_a_run_not_started_is_reported_without_creating_its_storage(tmp_path, capsys):
    cfg = make_config("gym", "smoke", PEND)
    db = tmp_path / "nothing-yet.db"
    with open(tmp_path / "config.json", "w") as f:
        json.dump(
            {
                "study": "gym",
                "preset": "smoke",
                "config": cfg.to_dict(),
                "storage": f"sqlite:///{db}",
            },
            f,
        )
    st = run_status(str(tmp_path))
    assert not st.started and not db.exists()
    assert (
        st.totals("evaluation")[:2] == (0, len(cfg.grid_keys()))
        and st.totals("evaluation")[3] is None
    )
    assert f"no database file at {db}" in format_status(st)


def test_bad_input_exits_2_naming_the_problem(tmp_path, capsys):
    assert main(["status", str(tmp_path / "missing")]) == 2
    assert "no config.json" in capsys.readouterr().err
    cfg = make_config("gym", "smoke", PEND)
    with open(tmp_path / "config.json", "w") as f:
        json.dump(
            {
                "study": "gym",
                "preset": "smoke",
                "config": cfg.to_dict(),
                "storage": "postgresql://user:***@host/db",
            },
            f,
        )
    assert main(["status", str(tmp_path)]) == 2
    assert "--storage" in capsys.readouterr().err
    with pytest.raises(ValueError, match="workers must be an integer >= 1, got 0"):
        format_status(
            run_status(str(tmp_path), storage="sqlite:///" + str(tmp_path / "x.db")), workers=0
        )
    assert not os.path.exists(tmp_path / "x.db")
