"""Command lines: ``python -m`` usage lines, help with defaults on every option, ``--no-progress``,
and user errors as ``error: ...`` with exit status 2 (no traceback)."""

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _parsers():
    from experiments import demo
    from experiments.cli import parser

    top = parser()
    found = [top]
    stack = [top]
    while stack:
        p = stack.pop()
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                stack += list(a.choices.values())
                found += list(a.choices.values())
    return found + [demo.parser()]


def _shows_default(p: argparse.ArgumentParser, action: argparse.Action) -> bool:
    return issubclass(p.formatter_class, argparse.ArgumentDefaultsHelpFormatter) or "default" in (
        action.help or ""
    )


def test_every_option_has_help_with_its_default_and_usage_says_python_m():
    for p in _parsers():
        assert p.prog.startswith("python -m "), p.prog
        for a in p._actions:
            if not a.option_strings or isinstance(a, argparse._HelpAction):
                continue
            assert a.help, f"{p.prog} {a.option_strings}: no help"
            if a.nargs != 0:  # flags have no default worth printing
                assert _shows_default(p, a), (
                    f"{p.prog} {a.option_strings}: help does not show the default"
                )


def test_no_progress_everywhere():
    runs = [p for p in _parsers() if p.prog.startswith("python -m experiments run ")]
    assert {p.prog.split()[-1] for p in runs} >= {"gym", "smoothness", "overhead", "racing", "arm"}
    for p in runs + [_parsers()[-1]]:
        assert "--no-progress" in p.format_help(), p.prog


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (("experiments", "run", "gym", "--env", "NoSuchEnv-v0"), "unknown env"),
        (
            ("experiments", "run", "gym", "--env", "Pendulum-torch", "--workers", "-1"),
            "workers must be an integer >= 1",
        ),
        (("experiments", "report", "{empty}"), "is neither a study results folder"),
        (("experiments", "report", "{empty}/missing"), "does not exist"),
        (("experiments.demo", "--workers", "-1"), "workers must be an integer >= 1"),
        (("spectral.fit", "--env", "Ant-v5", "--policy", "{empty}/missing"), "does not exist"),
        (("spectral.policies", "show", "{empty}/missing"), "does not exist"),
    ],
)
def test_user_errors_print_error_and_exit_2(tmp_path, args, message):
    out = tmp_path / "out"
    args = [a.replace("{empty}", str(tmp_path)) for a in args]
    if args[:2] == ["experiments", "run"]:
        args += ["--out", str(out)]
    r = _run(*args)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error: ") and message in r.stderr
    assert not out.exists()
