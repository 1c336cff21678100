"""Optuna storage on PostgreSQL: URL and driver checks before anything is written, and a real
server (``tests/_postgres.py``) shared by worker processes."""

import subprocess
import sys
from pathlib import Path

import pytest

from _postgres import postgres_server, postgres_url  # noqa: F401  (fixtures)

pytest.importorskip("optuna")

ROOT = Path(__file__).resolve().parents[1]


def _cli(args, *, hide_drivers=False, cwd=ROOT):
    code = ("import sys\n" + ("sys.modules['psycopg'] = sys.modules['psycopg2'] = None\n" if hide_drivers else "")
            + "from experiments.cli import main\nsys.exit(main(sys.argv[1:]))")
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_postgres_url_without_driver_fails_before_anything_is_written(tmp_path):
    out = tmp_path / "res"
    r = _cli(["run", "gym", "--env", "Pendulum-torch", "--out", str(out),
              "--storage", "postgresql://me:secret@127.0.0.1/db"], hide_drivers=True)
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: storage='postgresql://me:***@127.0.0.1/db'") and "torch-lpmppi[postgres]" in last
    assert "Traceback" not in r.stderr and "secret" not in r.stderr and not out.exists()


def test_unreachable_server_fails_before_config_json(tmp_path):
    pytest.importorskip("psycopg")
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "res"
    r = _cli(["run", "gym", "--env", "Pendulum-torch", "--out", str(out),
              "--storage", f"postgresql://me:secret@127.0.0.1:{port}/db"])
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
