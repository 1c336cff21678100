"""Command line: ``python -m experiments run|report|list``.

Examples::

    python -m experiments run gym --preset smoke --env Pendulum-torch
    python -m experiments run gym --preset paper --workers 8 --storage postgresql://user@host/db
    python -m experiments run overhead --preset paper --out results/overhead
    python -m experiments report results/gym-paper
"""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["main", "parser"]


def _override(text: str):
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--set expects KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def parser() -> argparse.ArgumentParser:
    from experiments.studies import STUDIES

    p = argparse.ArgumentParser(prog="python -m experiments", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run", help="run or resume a study",
        description="Run a study, or resume it: finished trials on the storage are kept and never redone. "
                    "Several machines can work on one study by running the same command with the same --storage.",
    )
    run.add_argument("study", choices=list(STUDIES), help="gym: tune + H x N grid; smoothness: MSSD/MSGFD at one cell; "
                                                         "overhead: planning time relative to MPPI; quadruped: "
                                                         "Dial-MPC / LP-Dial-MPC on a Go2 and an Aliengo")
    run.add_argument("--preset", default="smoke", choices=["smoke", "paper"],
                     help="smoke: CI-sized; paper: the paper's budget (default: smoke)")
    run.add_argument("--env", nargs="+", metavar="ENV", help="env ids replacing the preset's (e.g. Ant-v5 Pendulum-torch)")
    run.add_argument("--method", nargs="+", metavar="METHOD", help="methods replacing the preset's")
    run.add_argument("--storage", metavar="URL", help="SQLAlchemy URL of the Optuna storage "
                                                      "(default: sqlite:///<out>/optuna.db)")
    run.add_argument("--workers", type=int, default=1, metavar="K", help="local worker processes (default 1)")
    run.add_argument("--out", metavar="DIR", help="results folder (default results/<study>-<preset>)")
    run.add_argument("--set", dest="overrides", type=_override, action="append", default=[], metavar="KEY=VALUE",
                     help="override a config field; VALUE is JSON (e.g. --set tune_trials=20 --set 'horizons=[5,10]')")
    run.add_argument("--fail-running", action="store_true",
                     help="on resume, fail the RUNNING trials of a killed run at once instead of after the heartbeat "
                          "grace period (only when no other worker uses the storage)")
    run.add_argument("--no-progress", action="store_true", help="no progress bars")

    rep = sub.add_parser("report", help="render figures and Markdown tables of results folders")
    rep.add_argument("results", help="a study's results folder, or a folder of them")
    rep.add_argument("--out", metavar="DIR", help="report folder (default <results>/report)")

    sub.add_parser("list", help="list studies, presets, methods and envs")
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    if args.command == "list":
        from experiments.envs import ENVS
        from experiments.methods import METHODS
        from experiments.studies import STUDIES

        for name, cls in STUDIES.items():
            print(f"study {name}: presets {list(cls.PRESETS)}")
        for name, m in METHODS.items():
            ranges = ", ".join(f"{p.name} [{p.low:g}, {p.high:g}]{' log' if p.log else ''}{'' if p.tuned else ' (fixed ' + format(p.default, 'g') + ')'}"
                               for p in m.params)
            print(f"method {name}: {ranges}")
        for e in ENVS.values():
            print(f"env {e.env_id}: {e.kind}, dt={e.dt:g} s, {e.max_steps} steps")
        return 0
    if args.command == "report":
        from experiments.report import render_report

        for path in render_report(args.results, args.out):
            print(path)
        return 0

    from experiments.runner import make_config, run_study

    overrides = dict(args.overrides)
    try:
        cfg = make_config(args.study, args.preset, args.env, args.method, overrides)  # validate before any work
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"{args.study} ({args.preset}): budget {json.dumps(cfg.budget())}", file=sys.stderr)
    out, table = run_study(args.study, args.preset, envs=args.env, methods=args.method, overrides=overrides,
                           storage=args.storage, workers=args.workers, out=args.out, progress=not args.no_progress,
                           fail_running=args.fail_running)
    print(f"results in {out} ({len(table)} rows); render with: python -m experiments report {out}")
    return 0
