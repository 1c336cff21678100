"""scripts/long_runs.sh: every run it lists is a valid study config that writes beside its storage."""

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
