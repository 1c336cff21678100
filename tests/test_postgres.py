"""Optuna storage on PostgreSQL: URL and driver checks before anything is written, and a real
server (``tests/_postgres.py``) shared by worker processes."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from _postgres import postgres_server, postgres_url  # noqa: F401  (fixtures)

pytest.importorskip("optuna")

ROOT = Path(__file__).resolve().parents[1]


def _cli(args, *, hide_drivers=False, cwd=ROOT):
    code = (
        "import sys\n"
        + ("sys.modules['psycopg'] = sys.modules['psycopg2'] = None\n" if hide_drivers else "")
        + "from experiments.cli import main\nsys.exit(main(sys.argv[1:]))"
    )
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def test_postgres_url_without_driver_fails_before_anything_is_written(tmp_path):
    out = tmp_path / "res"
    r = _cli(
        [
            "run",
            "gym",
            "--env",
            "Pendulum-torch",
            "--out",
            str(out),
            "--storage",
            "postgresql://me:secret@127.0.0.1/db",
        ],
        hide_drivers=True,
    )
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert (
        last.startswith("error: storage='postgresql://me:***@127.0.0.1/db'")
        and "torch-lpmppi[postgres]" in last
    )
    assert "Traceback" not in r.stderr and "secret" not in r.stderr and not out.exists()


def test_unreachable_server_fails_before_config_json(tmp_path):
    pytest.importorskip("psycopg")
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "res"
    r = _cli(
        [
            "run",
            "gym",
            "--env",
            "Pendulum-torch",
            "--out",
            str(out),
            "--storage",
            f"postgresql://me:secret@127.0.0.1:{port}/db",
        ]
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "error: cannot open the storage postgresql+psycopg://me:***@127.0.0.1" in r.stderr
    assert not out.exists()


def test_storage_url_forms():
    import importlib.util

    from experiments.engine import storage_url

    assert storage_url("sqlite:////tmp/x.db") == "sqlite:////tmp/x.db"
    if importlib.util.find_spec("psycopg") and not importlib.util.find_spec("psycopg2"):
        assert storage_url("postgresql://u:p@h:5/db") == "postgresql+psycopg://u:p@h:5/db"
    assert storage_url("postgresql+psycopg://u@h/db") == "postgresql+psycopg://u@h/db"
    with pytest.raises(ValueError, match="not a database URL"):
        storage_url("results/optuna.db")
    with pytest.raises(ValueError, match="unknown database dialect"):
        storage_url("nosuchdb://h/x")


# -- a smoke study shared by two 'machines' on a real server, one killed and rerun ----------------
PEND = ["Pendulum-torch"]
SETTINGS = dict(
    heartbeat_interval=1,
    grace_period=3,
    tune_trials=6,
    eval_seeds=2,
    horizons=[10],
    num_samples=[10],
    episode_steps=100,
    tune_num_samples=200,
)


def _machine_cmd(out, url):
    sets = [a for k, v in SETTINGS.items() for a in ("--set", f"{k}={v}".replace(" ", ""))]
    return [
        sys.executable,
        "-m",
        "experiments",
        "run",
        "gym",
        "--preset",
        "smoke",
        "--env",
        *PEND,
        "--method",
        "MPPI",
        "LP-MPPI",
        "--storage",
        url,
        "--out",
        str(out),
        "--no-progress",
        *sets,
    ]


def _complete_tuning_trials(admin_url, db):
    import psycopg

    with psycopg.connect(admin_url.rsplit("/", 1)[0] + "/" + db, autocommit=True) as conn:
        return conn.execute(
            "SELECT COUNT(*) FROM trials JOIN studies USING (study_id) "
            "WHERE studies.study_name LIKE 'tune|%%' AND trials.state = 'COMPLETE'"
        ).fetchone()[0]


@pytest.mark.slow
def test_two_machines_one_killed_on_postgresql(postgres_server, postgres_url, tmp_path):  # noqa: F811
    """Two processes run one study on PostgreSQL; one is killed mid-run and rerun. Every grid key
    completes once, no tuning parameters repeat, and the results equal a single-process run with
    the tuned parameters fixed."""
    import os
    import signal
    import time

    import pandas as pd
    from optuna.trial import TrialState

    from experiments.engine import open_storage
    from experiments.runner import run_study

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    db = postgres_url.rsplit("/", 1)[1]
    logs = [open(tmp_path / f"{m}.log", "w+") for m in ("a", "b")]
    a, b = (
        subprocess.Popen(
            _machine_cmd(tmp_path / m, postgres_url),
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=log,
        )
        for m, log in zip(("a", "b"), logs)
    )
    try:
        deadline = time.time() + 240
        while time.time() < deadline and b.poll() is None:
            time.sleep(0.2)
            try:
                if _complete_tuning_trials(postgres_server[1], db) >= 3:
                    b.send_signal(signal.SIGKILL)
                    break
            except Exception:  # the schema is not there yet
                continue
        b.wait(60)
        assert b.returncode == -signal.SIGKILL, "machine b finished before it was killed"
        rerun = subprocess.run(
            _machine_cmd(tmp_path / "b", postgres_url),
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert rerun.returncode == 0, rerun.stderr[-3000:]
        assert a.wait(600) == 0
    finally:
        for p in (a, b):
            if p.poll() is None:
                p.kill()
        for log in logs:
            log.seek(0)
            text = log.read()
            log.close()
            assert "Traceback" not in text, text[-3000:]

    storage = open_storage(postgres_url, 1, 3)
    import optuna

    names = optuna.get_all_study_names(storage)
    tune = [n for n in names if n.startswith("tune|")]
    grid = [n for n in names if "|eval|" in n]
    assert len(tune) == 2 and len(grid) == 2
    for name in tune:
        trials = optuna.load_study(study_name=name, storage=storage).get_trials(deepcopy=False)
        assert sum(t.state == TrialState.COMPLETE for t in trials) == SETTINGS["tune_trials"]
        drawn = [tuple(sorted(t.params.items())) for t in trials if t.params]
        assert len(set(drawn)) == len(drawn), f"{name}: repeated tuning parameters"
    for name in grid:
        trials = optuna.load_study(study_name=name, storage=storage).get_trials(deepcopy=False)
        done = [t.user_attrs["key"] for t in trials if t.state == TrialState.COMPLETE]
        assert len(done) == len(set(done)) == SETTINGS["eval_seeds"]  # every key once
        assert not [t for t in trials if t.state in (TrialState.WAITING, TrialState.RUNNING)]

    shared = pd.read_csv(tmp_path / "a" / "results.csv")
    pd.testing.assert_frame_equal(shared, pd.read_csv(tmp_path / "b" / "results.csv"))
    fixed = {
        m: {k: v for k, v in json.loads(g.params.iloc[0]).items() if k != "temperature"}
        for m, g in shared.groupby("method")
    }
    _, single = run_study(
        "gym",
        "smoke",
        envs=PEND,
        methods=["MPPI", "LP-MPPI"],
        out=str(tmp_path / "single"),
        overrides={**SETTINGS, "fixed_params": fixed},
        progress=False,
    )
    cols = ["method", "horizon", "num_samples", "seed", "return", "mssd", "msgfd"]
    key = ["method", "horizon", "num_samples", "seed"]
    pd.testing.assert_frame_equal(
        shared[cols].sort_values(key).reset_index(drop=True),
        pd.DataFrame(single)[cols].sort_values(key).reset_index(drop=True),
    )
