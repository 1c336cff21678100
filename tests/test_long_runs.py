"""scripts/long_runs.sh: every run it lists is a valid study config that writes beside its storage."""

import json
import os
import shlex
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_every_long_run_is_a_valid_config_with_its_storage_in_docs_results():
    from experiments.cli import parser
    from experiments.config import cli_overrides
    from experiments.runner import make_config
    from experiments.studies import get_study

    out = subprocess.run(["bash", os.path.join(ROOT, "scripts", "long_runs.sh"), "--list"], capture_output=True,
                         text=True, check=True, env={**os.environ, "PY": sys.executable}).stdout
    runs = dict(line.split(": ", 1) for line in out.strip().splitlines())
    assert set(runs) == {"gym-ant-t100", "gym-humanoid-t100", "smoothness-ant-t100", "smoothness-humanoid-t100",
                         "gym-t100", "racing-t50"}
    cfgs = {}
    for name, cmd in runs.items():
        argv = shlex.split(cmd)[3:]  # after "PY -m experiments"
        args = parser().parse_args(argv)
        study = get_study(args.study)
        cfg = make_config(args.study, args.preset, getattr(args, "env", None), getattr(args, "method", None),
                          {**dict(args.overrides), **cli_overrides(args, study.Config)})
        cfgs[name] = cfg
        assert args.out == f"docs/results/{name}" and args.time_budget == 3000
        storage = name.replace("smoothness-", "gym-")  # smoothness reuses the gym run's tuning
        assert args.storage == f"sqlite:///docs/results/{storage}/optuna.db"
    for env in ("ant", "humanoid"):  # the tuning settings of gym and smoothness agree (shared studies)
        from experiments.studies.gym import tune_study_name

        g, s = cfgs[f"gym-{env}-t100"], cfgs[f"smoothness-{env}-t100"]
        e = g.envs[0]
        assert all(tune_study_name(g, e, m) == tune_study_name(s, e, m) for m in g.methods)
        assert g.tune_trials == 100 and s.eval_seeds == 10
    assert cfgs["gym-t100"].tune_trials == 100 and cfgs["gym-t100"].eval_seeds == 10
    assert cfgs["racing-t50"].tune_trials == 50
    # each command continues its committed folder: the same config as its config.json records
    for name, cfg in cfgs.items():
        folder = os.path.join(ROOT, "docs", "results", name)
        if os.path.isfile(os.path.join(folder, "config.json")):
            with open(os.path.join(folder, "config.json")) as f:
                meta = json.load(f)
            recorded = get_study(meta["study"]).Config.from_record(meta["config"])
            assert recorded.identity() == cfg.identity(), name


FAKE_PY = """#!/usr/bin/env bash
# stands in for python: records each study slice's arguments, takes SLEEP seconds, exits RC
if [[ "$1 $2 $3" == "-m experiments run" ]]; then
  echo "$@" >> "$LOG"; sleep "$SLEEP"; exit "$RC"
fi
if [[ "$1 $2 $3" == "-m experiments status" ]]; then
  echo "$@" >> "$LOG.status"; echo "left in all: about 1.00 worker-hours"; exit 0
fi
cat > /dev/null  # compact's script on stdin, the report: nothing to do
"""


def _run_script(tmp_path, env, *runs, with_status=False):
    fake = tmp_path / "fakepy"
    fake.write_text(FAKE_PY)
    fake.chmod(0o755)
    log = tmp_path / "slices.log"
    env = {**os.environ, "PY": str(fake), "LOG": str(log), "OUT_ROOT": str(tmp_path / "out"), **env}
    subprocess.run(["bash", os.path.join(ROOT, "scripts", "long_runs.sh"), *runs], check=True, env=env,
                   capture_output=True, text=True, timeout=60)
    budgets = []
    for line in log.read_text().splitlines():
        argv = line.split()
        budgets.append(int(argv[argv.index("--time-budget") + 1]))
    status = tmp_path / "slices.log.status"
    return (budgets, status.read_text().splitlines() if status.exists() else []) if with_status else budgets


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_slices_are_cut_to_what_is_left_of_total(tmp_path):
    # Regression: TOTAL was checked only before a slice, so a full SLICE could start just before
    # TOTAL ran out and the script overran it by a whole slice.
    budgets = _run_script(tmp_path, {"SLICE": "100", "TOTAL": "5", "MIN_SLICE": "2", "SLEEP": "1.2", "RC": "3"},
                          "gym-ant-t100")
    assert 2 <= len(budgets) <= 4, budgets  # 5 s of 1.2 s slices, none started with under 2 s left
    assert budgets[0] in (4, 5) and all(2 <= b <= 5 for b in budgets), budgets
    assert budgets == sorted(budgets, reverse=True), budgets


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_a_finished_run_ends_its_slices_and_slice_bounds_each(tmp_path):
    budgets, status = _run_script(tmp_path, {"SLICE": "7", "TOTAL": "1000", "SLEEP": "0", "RC": "0"}, "gym-ant-t100",
                                  "racing-t50", with_status=True)
    assert budgets == [7, 7]  # one slice each (exit 0: finished), each of SLICE seconds
    assert status == []  # a finished run gets its report, not a status


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_each_unfinished_slice_is_followed_by_the_runs_status(tmp_path):
    budgets, status = _run_script(tmp_path, {"SLICE": "100", "TOTAL": "3", "MIN_SLICE": "1", "SLEEP": "1.1",
                                             "RC": "3", "WORKERS": "1"}, "gym-t100", with_status=True)
    out = str(tmp_path / "out" / "gym-t100")
    assert len(status) == len(budgets) >= 2
    assert all(line.split() == ["-m", "experiments", "status", out, "--workers", "1"] for line in status), status
