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
    env = {**os.environ, "PY": str(fake), "LOG": str(log), "OUT_ROOT": str(tmp_path / "out"), "COMMIT": "0", **env}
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


BACKGROUND_PY = """#!/usr/bin/env bash
# stands in for python in scripts/background.sh: records each module call, runs `-c` for real
if [[ "$1" == "-c" ]]; then exec python3 "$@"; fi
if [[ "$1" == "-m" ]]; then
  echo "$@" >> "$LOG"
  if [[ "$2 $3" == "experiments status" ]]; then echo "{\\"finished\\": $FINISHED}"; fi
  exit 0
fi
cat > /dev/null  # long_runs.sh's compact script on stdin
"""


def _background(tmp_path, minutes, finished, trained=()):
    """Run scripts/background.sh with a stand-in python; ``trained``: policy folders (under a fresh
    POLICIES root) whose ``<env>.json`` says they reached their steps."""
    fake = tmp_path / "fakepy"
    fake.write_text(BACKGROUND_PY)
    fake.chmod(0o755)
    log = tmp_path / "calls.log"
    policies = tmp_path / "policies"
    for folder in trained:
        (policies / folder).mkdir(parents=True)
        env_id = "Humanoid-v5" if folder.startswith("Humanoid") else "Ant-v5"
        (policies / folder / f"{env_id}.json").write_text(json.dumps({"steps": 10, "steps_requested": 10}))
    env = {**os.environ, "PY": str(fake), "LOG": str(log), "OUT_ROOT": str(tmp_path / "out"), "COMMIT": "0",
           "LOG_DIR": str(tmp_path / "logs"), "FINISHED": finished, "POLICIES": str(policies)}
    proc = subprocess.run(["bash", os.path.join(ROOT, "scripts", "background.sh"), *minutes], env=env,
                          capture_output=True, text=True, timeout=60)
    calls = [line.split() for line in log.read_text().splitlines()] if log.exists() else []
    return proc, calls


def _option(argv, name):
    return argv[argv.index(name) + 1]


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_background_trains_tqc_runs_the_unfinished_long_runs_then_the_cross_checks_in_the_time_left(tmp_path):
    proc, calls = _background(tmp_path, ["12"], "false")
    assert proc.returncode == 0, proc.stderr
    train = {_option(c, "--algo"): c for c in calls if c[:2] == ["-m", "spectral.train"]}
    assert set(train) == {"tqc", "ppo", "sac", "td3"}
    tqc, ppo, sac, td3 = train["tqc"], train["ppo"], train["sac"], train["td3"]
    policies = str(tmp_path / "policies")
    assert _option(tqc, "--env") == "Humanoid-v5" and _option(tqc, "--out") == f"{policies}/Humanoid-v5-tqc"
    assert _option(tqc, "--max-minutes") == "12" and "--resume" in tqc and _option(tqc, "--checkpoint-minutes") == "40"
    assert _option(ppo, "--out") == f"{policies}/Humanoid-v5-ppo" and int(_option(ppo, "--max-minutes")) in (11, 12)
    runs = [c for c in calls if c[:3] == ["-m", "experiments", "run"]]
    assert len(runs) == 1 and _option(runs[0], "--out") == str(tmp_path / "out" / "gym-t100")
    assert _option(runs[0], "--time-budget") in ("719", "720") and _option(runs[0], "--workers") == "1"
    assert _option(td3, "--env") == "Ant-v5" and _option(td3, "--out") == f"{policies}/Ant-v5-td3"
    # the second Ant SAC run has a seed (and so a replay-buffer file) of its own; the others seed 0
    assert _option(sac, "--env") == "Ant-v5" and _option(sac, "--out") == f"{policies}/Ant-v5-sac-seed1"
    assert _option(sac, "--seed") == "1" and {_option(c, "--seed") for c in (tqc, ppo, td3)} == {"0"}
    # the cross-check agents train only after the long runs are done, one after the other
    assert calls.index(runs[0]) < calls.index(ppo) < calls.index(sac) < calls.index(td3)


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_background_skips_finished_long_runs_trained_agents_and_checks_minutes(tmp_path):
    proc, calls = _background(tmp_path, ["30"], "true")
    assert proc.returncode == 0, proc.stderr
    assert not [c for c in calls if c[:3] == ["-m", "experiments", "run"]]
    assert "gym-t100: finished, not run again" in proc.stderr
    assert sorted(_option(c, "--algo") for c in calls if c[:2] == ["-m", "spectral.train"]) == ["ppo", "sac", "td3", "tqc"]
    # an agent at its requested steps is not trained again (the committed Ant SAC: 1M of 1M)
    done = tmp_path / "done.json"
    done.write_text(json.dumps({"steps": 1000, "steps_requested": 1000}))
    assert subprocess.run(["bash", "-c", f'source <(sed -n "/^trained()/,/^}}/p" {ROOT}/scripts/background.sh); '
                                         f'PY={sys.executable}; trained {done}'], timeout=60).returncode == 0
    done.write_text(json.dumps({"steps": 999, "steps_requested": 1000}))
    assert subprocess.run(["bash", "-c", f'source <(sed -n "/^trained()/,/^}}/p" {ROOT}/scripts/background.sh); '
                                         f'PY={sys.executable}; trained {done}'], timeout=60).returncode == 1
    (tmp_path / "b").mkdir()
    proc, calls = _background(tmp_path / "b", ["soon"], "false")
    assert proc.returncode == 2 and "MINUTES must be a whole number" in proc.stderr and calls == []
    # trained agents are skipped: here TQC and Humanoid PPO
    (tmp_path / "c").mkdir()
    proc, calls = _background(tmp_path / "c", ["30"], "true", trained=["Humanoid-v5-tqc", "Humanoid-v5-ppo"])
    assert proc.returncode == 0, proc.stderr
    assert sorted(_option(c, "--algo") for c in calls if c[:2] == ["-m", "spectral.train"]) == ["sac", "td3"]
    assert "tqc Humanoid-v5: trained to the zoo's steps; core 1 takes cross-check agents" in proc.stderr
    assert "ppo Humanoid-v5: trained to the zoo's steps, not run again" in proc.stderr


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_background_cores_share_the_cross_checks_once_tqc_is_trained(tmp_path):
    """With TQC trained both cores take cross-check agents: each agent is trained by exactly one of
    them (the stand-in trains instantly and writes no record, so without the claims both cores
    would train every agent), and the claims are removed at the end."""
    for attempt in range(3):  # the cores race; any interleaving must give each agent once
        d = tmp_path / str(attempt)
        d.mkdir()
        proc, calls = _background(d, ["30"], "true", trained=["Humanoid-v5-tqc"])
        assert proc.returncode == 0, proc.stderr
        trains = [(_option(c, "--algo"), _option(c, "--env"), _option(c, "--seed"))
                  for c in calls if c[:2] == ["-m", "spectral.train"]]
        assert sorted(trains) == [("ppo", "Humanoid-v5", "0"), ("sac", "Ant-v5", "1"), ("td3", "Ant-v5", "0")]
        assert not list((d / "logs").glob("claims.*"))


COMMIT_PY = """#!/usr/bin/env bash
# stands in for python in a scratch repository: spectral.train writes a checkpoint record into --out,
# spectral.policies table writes "folder steps" of every record under ROOT into the README, and
# spectral.policies curves the same lines into its --figure
if [[ "$1" == "-c" ]]; then exec python3 "$@"; fi
if [[ "$2" == "experiments" ]]; then echo '{"finished": true}'; exit 0; fi
if [[ "$2" == "spectral.train" ]]; then
  exec python3 -c 'import json, sys; a = sys.argv[1:]; o, e = a[a.index("--out") + 1], a[a.index("--env") + 1]
import os; os.makedirs(o, exist_ok=True); open(f"{o}/{e}.json", "w").write(json.dumps({"steps": 5, "steps_requested": 10}))' "$@"
fi
if [[ "$2" == "spectral.policies" && "$3" == "table" ]]; then exec python3 "$(dirname "$0")/table.py" "$4" README.md; fi
if [[ "$2" == "spectral.policies" && "$3" == "curves" ]]; then exec python3 "$(dirname "$0")/table.py" "$4" "$6"; fi
exit 0
"""

TABLE_PY = """import json, pathlib, sys
rows = sorted(f"{j.parent.name} {json.loads(j.read_text())['steps']}" for j in pathlib.Path(sys.argv[1]).glob("*/*.json"))
out = pathlib.Path(sys.argv[2])
out.parent.mkdir(parents=True, exist_ok=True)
out.write_text("\\n".join(rows) + "\\n")
"""


@pytest.mark.skipif(shutil.which("bash") is None or shutil.which("git") is None or shutil.which("flock") is None,
                    reason="needs bash, git and flock")
def test_background_commits_each_agent_with_the_table_of_what_is_committed(tmp_path):
    """COMMIT=1 in a scratch repository: each trained agent is committed with the README table
    regenerated from the committed policy folders and its own, so another folder's uncommitted
    checkpoint (here Ant-v5's) never reaches the committed table, and the two cores' commits do not
    overwrite each other's rows."""
    repo = tmp_path / "repo"
    (repo / "scripts").mkdir(parents=True)
    shutil.copy(os.path.join(ROOT, "scripts", "background.sh"), repo / "scripts" / "background.sh")
    for folder, env_id, steps in (("Humanoid-v5-tqc", "Humanoid-v5", 10), ("Ant-v5", "Ant-v5", 1)):
        (repo / "spectral" / "policies" / folder).mkdir(parents=True)
        (repo / "spectral" / "policies" / folder / f"{env_id}.json").write_text(
            json.dumps({"steps": steps, "steps_requested": steps}))
    (repo / "README.md").write_text("table\n")
    fake = tmp_path / "fakepy"
    fake.write_text(COMMIT_PY)
    fake.chmod(0o755)
    (tmp_path / "table.py").write_text(TABLE_PY)
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "start"], check=True)
    (repo / "spectral" / "policies" / "Ant-v5" / "Ant-v5.json").write_text(json.dumps({"steps": 999}))
    env = {**os.environ, "PY": str(fake), "COMMIT": "1", "LOG_DIR": str(tmp_path / "logs"),
           "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    proc = subprocess.run(["bash", str(repo / "scripts" / "background.sh"), "30"], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    log = subprocess.run([*git, "log", "--format=%s"], capture_output=True, text=True, check=True).stdout
    assert log.count("at the end of a session") == 3, log  # ppo, sac, td3: TQC was trained
    committed = subprocess.run([*git, "show", "HEAD:README.md"], capture_output=True, text=True, check=True).stdout
    assert committed.splitlines() == ["Ant-v5 1", "Ant-v5-sac-seed1 5", "Ant-v5-td3 5", "Humanoid-v5-ppo 5",
                                      "Humanoid-v5-tqc 10"]
    # the learning-curve figure is made from the same folders and committed with them
    figure = subprocess.run([*git, "show", "HEAD:docs/figures/policies.png"], capture_output=True, text=True,
                            check=True).stdout
    assert figure == committed
    status = subprocess.run([*git, "status", "--porcelain"], capture_output=True, text=True, check=True).stdout
    assert status.split() == ["M", "spectral/policies/Ant-v5/Ant-v5.json"]  # left as it was, uncommitted
