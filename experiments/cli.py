"""Command line: ``python -m experiments run STUDY|report|replay|status|list``.

Examples::

    python -m experiments run gym --preset smoke --env Pendulum-torch
    python -m experiments run gym --preset paper --workers 8 --storage postgresql://user@host/db
    python -m experiments run gym --preset paper --tune-trials 60 --horizons 5 10 15 30
    python -m experiments run overhead --preset paper --out results/overhead
    python -m experiments report results/gym-paper
    python -m experiments replay docs/results/smoothness --store-actions
    python -m experiments status docs/results/gym-t100 --workers 2

Every study's options are derived from its config dataclass (``run STUDY --help``).
"""

from __future__ import annotations

import argparse
import json
import sys

from experiments.config import add_config_arguments, cli_overrides

__all__ = ["main", "parser"]


def _override(text: str):
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--set expects KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def _folder_command(
    sub, name: str, what: str, summary: str, description: str
) -> argparse.ArgumentParser:
    """A subcommand on one results folder (positional ``results``), its defaults shown in --help."""
    p = sub.add_parser(
        name,
        help=summary,
        description=description,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("results", help=what)
    return p


def parser() -> argparse.ArgumentParser:
    """The argument parser; ``run STUDY`` has one option per field of the study's config."""
    from experiments.studies import STUDIES

    p = argparse.ArgumentParser(
        prog="python -m experiments",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run",
        help="run or resume a study",
        description="Run a study, or resume it: finished trials on the storage are kept and never "
        "redone. Several machines can work on one study by running the same command with the "
        "same --storage.",
    )
    studies = run.add_subparsers(dest="study", required=True, metavar="STUDY")
    for name, study in STUDIES.items():
        r = studies.add_parser(
            name,
            help=study.about,
            description=study.about,
            formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        )
        r.add_argument(
            "--preset",
            default="smoke",
            choices=list(study.Config.PRESETS),
            help="smoke: CI-sized; paper: the paper's budget",
        )
        fields = study.Config.field_names()
        if study.takes_envs():
            r.add_argument(
                "--env",
                nargs="+",
                metavar="ENV",
                default=None,
                help="task names replacing the preset's (python -m experiments list)",
            )
        if "methods" in fields:
            r.add_argument(
                "--method",
                nargs="+",
                metavar="METHOD",
                default=None,
                help="methods replacing the preset's",
            )
        r.add_argument(
            "--storage",
            metavar="URL",
            default=None,
            help="SQLAlchemy URL of the Optuna storage (None: sqlite:///<out>/optuna.db)",
        )
        r.add_argument(
            "--workers",
            type=int,
            default=1,
            metavar="K",
            help="local worker processes"
            + (f" (at most {study.max_workers})" if study.max_workers else ""),
        )
        r.add_argument(
            "--out",
            metavar="DIR",
            default=None,
            help="results folder (None: results/<study>-<preset>)",
        )
        r.add_argument(
            "--set",
            dest="overrides",
            type=_override,
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help="override a config field; VALUE is JSON "
            "(e.g. --set tune_trials=20 --set 'horizons=[5,10]')",
        )
        r.add_argument(
            "--fail-running",
            action="store_true",
            help="on resume, fail the RUNNING trials of a killed run at once instead of after the "
            "heartbeat grace period (only when no other worker uses the storage)",
        )
        r.add_argument(
            "--time-budget",
            type=float,
            default=None,
            metavar="SECONDS",
            help="start no trial after this many seconds (those running finish); an unfinished "
            "study then exits with status 3 and the same command continues it",
        )
        r.add_argument("--no-progress", action="store_true", help="no progress bars")
        add_config_arguments(
            r,
            study.Config,
            skip=("envs", "methods"),
            title=f"{study.Config.__name__} fields (replace the preset's values)",
        )

    rep = sub.add_parser("report", help="render figures and Markdown tables of results folders")
    rep.add_argument("results", help="a study's results folder, or a folder of them")
    rep.add_argument(
        "--out",
        metavar="DIR",
        help="report folder (default <results>/report); a folder outside one results folder also "
        "gets its data (config.json, tables, stored controls; not the storage), so it renders "
        "again to the same report",
    )
    rep.add_argument(
        "--partial",
        action="store_true",
        help="an unfinished gym/smoothness run: report the envs whose evaluation is complete, "
        "read from its storage without writing to it (needs --out, another folder than RESULTS)",
    )

    rp = _folder_command(
        sub,
        "replay",
        "a gym or smoothness results folder",
        "re-run committed episodes of a gym/smoothness folder and check their returns",
        "Re-run rows of RESULTS/results.csv from their recorded parameters with the current code "
        "and check each gives its committed return; --store-actions also writes the applied "
        "controls to RESULTS/actions/ (for the smoothness figure of a folder run without "
        "store_actions).",
    )
    rp.add_argument(
        "--rows",
        choices=("lowest-seed", "all"),
        default="lowest-seed",
        help="lowest-seed: one episode per env, method, H and N (the one the figure shows); "
        "all: every row",
    )
    rp.add_argument("--env", nargs="+", metavar="ENV", default=None, help="only these envs")
    rp.add_argument(
        "--method", nargs="+", metavar="METHOD", default=None, help="only these methods"
    )
    rp.add_argument(
        "--store-actions",
        action="store_true",
        help="write the matching episodes' controls to actions/",
    )
    rp.add_argument(
        "--update",
        action="store_true",
        help="re-evaluate on the platform running the replay: with --rows all, run every row "
        "again with its recorded parameters and rewrite results.csv (returns, metrics, timings, "
        "platform) and the stored controls",
    )
    rp.add_argument("--rel", type=float, default=1e-9, help="relative tolerance on the return")
    rp.add_argument("--no-progress", action="store_true", help="no progress bar")

    stp = _folder_command(
        sub,
        "status",
        "a study's results folder (with config.json)",
        "how far a results folder's run has got, and the worker-hours left",
        "Count the COMPLETE, RUNNING and FAILED trials of every tuning study and evaluation grid "
        "of RESULTS's run on its storage, and estimate the worker-hours left from the completed "
        "ones. Writes nothing; safe while workers run.",
    )
    stp.add_argument(
        "--storage",
        metavar="URL",
        default=None,
        help="storage URL replacing config.json's (needed when that one hides a password)",
    )
    stp.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="K",
        help="workers the wall time left is divided by",
    )
    stp.add_argument("--json", action="store_true", help="print the status as JSON")

    sub.add_parser("list", help="list studies, presets, methods and tasks")
    return p


def _list() -> None:
    from experiments.methods import METHODS
    from experiments.studies import STUDIES
    from experiments.tasks import TASKS

    for name, s in STUDIES.items():
        print(f"study {name}: presets {list(s.Config.PRESETS)}; {s.about}")
    for name, m in METHODS.items():
        ranges = ", ".join(
            f"{p.name} [{p.low:g}, {p.high:g}]{' log' if p.log else ''}"
            f"{'' if p.tuned else ' (fixed ' + format(p.default, 'g') + ')'}"
            for p in m.params
        )
        print(f"method {name}: {ranges}")
    for t in TASKS.values():
        print(
            f"env {t.name}: {t.kind}, dt={t.dt:g} s, {t.max_steps} steps"
            f"{', batched' if t.batched else ''}; {t.about}"
        )


def _replay(args) -> int:
    from experiments.replay import replay_folder

    try:
        done = replay_folder(
            args.results,
            args.rows,
            args.env,
            args.method,
            args.store_actions,
            args.rel,
            progress=not args.no_progress,
            update=args.update,
        )
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from experiments.platform import platform_key

    for r in done:
        where = f" -> {r.actions_path}" if r.actions_path else ""
        other = "" if r.same_platform else f" [run on {r.platform}]"
        print(
            f"{'ok  ' if r.matches else 'DIFF'} {r.env} {r.method} H={r.horizon} "
            f"N={r.num_samples} seed={r.seed}: committed {r.committed:.10g}, "
            f"replayed {r.replayed:.10g} ({r.steps} steps){other}{where}"
        )
    bad = sum(not r.matches for r in done)
    print(
        f"{len(done) - bad} of {len(done)} episodes reproduce the committed return "
        f"(replayed on {platform_key()})",
        file=sys.stderr,
    )
    if bad and not all(r.same_platform for r in done if not r.matches):
        print(
            "episodes reproduce bit for bit only on the platform that ran them (CPU kernels, "
            "MuJoCo version); --rows all --update re-evaluates the folder on this one",
            file=sys.stderr,
        )
    if args.update:
        print(
            f"re-evaluated {len(done)} episodes: {args.results}/results.csv rewritten",
            file=sys.stderr,
        )
        return 0
    return 1 if bad else 0


def main(argv=None) -> int:
    """Entry point; returns the exit status (2 for a bad config, nothing written then; 3 when
    ``--time-budget`` stopped an unfinished study; 1 when a replayed episode differs)."""
    args = parser().parse_args(argv)
    if args.command == "list":
        _list()
        return 0
    if args.command == "report":
        from experiments.report import render_partial, render_report

        if args.partial and not args.out:
            print(
                "error: --partial needs --out DIR (another folder than the run's)", file=sys.stderr
            )
            return 2
        try:
            paths = (
                render_partial(args.results, args.out)
                if args.partial
                else render_report(args.results, args.out)
            )
        except ValueError as err:  # no such folder, no results in it, unfinished run
            print(f"error: {err}", file=sys.stderr)
            return 2
        for path in paths:
            print(path)
        return 0

    if args.command == "replay":
        return _replay(args)

    if args.command == "status":
        from experiments.engine import StorageError
        from experiments.status import format_status, run_status, status_json

        try:
            st = run_status(args.results, args.storage)
            print(
                json.dumps(status_json(st), indent=2)
                if args.json
                else format_status(st, args.workers)
            )
        except (ValueError, StorageError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        return 0

    from experiments.engine import StorageError, TimeBudgetReached, storage_url
    from experiments.runner import make_config, run_study
    from experiments.studies import get_study

    study = get_study(args.study)
    overrides = {**dict(args.overrides), **cli_overrides(args, study.Config)}
    envs, methods = getattr(args, "env", None), getattr(args, "method", None)
    try:
        cfg = make_config(
            args.study, args.preset, envs, methods, overrides
        )  # validate before any work
        if args.storage is not None:
            storage_url(args.storage)
        print(f"{args.study} ({args.preset}): budget {json.dumps(cfg.budget())}", file=sys.stderr)
        out, table = run_study(
            args.study,
            args.preset,
            envs=envs,
            methods=methods,
            overrides=overrides,
            storage=args.storage,
            workers=args.workers,
            out=args.out,
            progress=not args.no_progress,
            fail_running=args.fail_running,
            time_budget=args.time_budget,
        )
    except (ValueError, StorageError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except TimeBudgetReached as err:
        print(f"unfinished: {err}", file=sys.stderr)
        return 3
    print(f"results in {out} ({len(table)} rows); render with: python -m experiments report {out}")
    return 0
