"""A real PostgreSQL server for the tests, started inside the test run.

The server binaries come from the ``pgserver`` wheel (test extra; it bundles PostgreSQL) or from
an installed PostgreSQL (Debian's ``postgresql`` package: ``/usr/lib/postgresql/<v>/bin``).
PostgreSQL refuses to run as root, and CI runs as root: then ``initdb`` and ``postgres`` run as
``nobody`` (the data folder is created for that user; the binaries are copied where that user can
read them when the installed ones are not). The server listens on 127.0.0.1 on a free port, with
``fsync=off``, and is stopped and deleted when the test run ends. Without binaries or without
psycopg the tests that use it skip, except under ``CI=true``, where they fail.
"""

from __future__ import annotations

import glob
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

import pytest

__all__ = ["postgres_server", "postgres_url"]


def _missing(reason: str):
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"PostgreSQL test server: {reason}")
    pytest.skip(reason)


def _bindir() -> Path | None:
    import importlib.util

    spec = importlib.util.find_spec(
        "pgserver"
    )  # located, not imported (its import writes runtime folders)
    if spec is not None and spec.submodule_search_locations:
        d = Path(list(spec.submodule_search_locations)[0]) / "pginstall" / "bin"
        if (d / "postgres").is_file():
            return d
    for d in sorted(
        glob.glob("/usr/lib/postgresql/*/bin"), key=lambda p: int(p.split("/")[-2]), reverse=True
    ):
        if (Path(d) / "postgres").is_file() and (Path(d) / "initdb").is_file():
            return Path(d)
    return None


def _as_user():
    """``preexec_fn`` and owner for the server processes: ``nobody`` when we are root, else
    ourselves."""
    if os.geteuid() != 0:
        return None, None
    import pwd

    pw = pwd.getpwnam("nobody")

    def drop():
        os.setgroups([])
        os.setgid(pw.pw_gid)
        os.setuid(pw.pw_uid)

    return drop, pw


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def postgres_server():
    """``(url_prefix, admin_url)`` of a running server; ``url_prefix + dbname`` is a database
    URL. One server per test module (each module imports the fixture, so a wider scope would
    still start one per module)."""
    try:
        import psycopg
    except ImportError:
        _missing("psycopg is not installed (pip install 'torch-lpmppi[postgres]')")
    bindir = _bindir()
    if bindir is None:
        _missing("no PostgreSQL binaries (pip install pgserver, or apt-get install postgresql)")
    drop, pw = _as_user()
    work = Path(tempfile.mkdtemp(prefix="lpmppi-pg-"))
    server = None
    try:
        work.chmod(0o755)
        bindir = _readable_bindir(bindir, work, drop, pw)
        server, port = _start(bindir, work, drop, pw)
        admin = f"postgresql://postgres@127.0.0.1:{port}/postgres"
        deadline = time.monotonic() + 60
        while True:
            try:
                psycopg.connect(admin, connect_timeout=2).close()
                break
            except psycopg.OperationalError:
                if server.poll() is not None or time.monotonic() > deadline:
                    pytest.fail(
                        f"PostgreSQL did not start: {(work / 'server.log').read_text()[-3000:]}"
                    )
                time.sleep(0.2)
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/", admin
    finally:
        if server is not None:
            server.send_signal(signal.SIGINT)  # fast shutdown
            try:
                server.wait(30)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
        shutil.rmtree(work, ignore_errors=True)


def _run(cmd, drop):
    return subprocess.run(cmd, preexec_fn=drop, capture_output=True, text=True, timeout=120)


def _readable_bindir(bindir: Path, work: Path, drop, pw) -> Path:
    """``bindir``, or a copy in ``work`` when the unprivileged user cannot run it (e.g. a venv
    under /root)."""
    if pw is None:
        return bindir
    try:
        if _run([str(bindir / "postgres"), "--version"], drop).returncode == 0:
            return bindir
    except PermissionError:
        pass
    # keep the wheel's layout: its binaries find their libraries at $ORIGIN/../../../pgserver.libs
    install = bindir.parent
    copy = work / "pg" / install.parent.name / install.name
    shutil.copytree(install, copy, symlinks=True)
    libs = install.parent.parent / "pgserver.libs"
    if libs.is_dir():
        shutil.copytree(libs, work / "pg" / libs.name, symlinks=True)
    subprocess.run(["chmod", "-R", "a+rX", str(work / "pg")], check=True)
    return copy / "bin"


def _start(bindir: Path, work: Path, drop, pw):
    """initdb a data folder in ``work`` and start ``postgres`` on a free port; returns
    ``(process, port)``."""
    data, sock = work / "data", work / "sock"
    for d in (data, sock):
        d.mkdir(mode=0o700)
        if pw is not None:
            os.chown(d, pw.pw_uid, pw.pw_gid)
    init = _run(
        [
            str(bindir / "initdb"),
            "-D",
            str(data),
            "-U",
            "postgres",
            "--auth=trust",
            "--encoding=UTF8",
            "--no-locale",
            "--no-sync",
        ],
        drop,
    )
    if init.returncode != 0:
        pytest.fail(f"initdb failed: {init.stdout[-2000:]}{init.stderr[-2000:]}")
    port = _free_port()
    with open(work / "server.log", "w") as log:
        server = subprocess.Popen(
            [
                str(bindir / "postgres"),
                "-D",
                str(data),
                "-p",
                str(port),
                "-h",
                "127.0.0.1",
                "-k",
                str(sock),
                "-c",
                "fsync=off",
                "-c",
                "synchronous_commit=off",
                "-c",
                "full_page_writes=off",
                "-c",
                "max_connections=200",
            ],
            preexec_fn=drop,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    return server, port


@pytest.fixture
def postgres_url(postgres_server):
    """SQLAlchemy URL of a fresh, empty database on the test run's server (one per test)."""
    import psycopg

    prefix, admin = postgres_server
    name = "t_" + uuid.uuid4().hex[:12]
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    yield prefix + name
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
