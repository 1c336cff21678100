"""Racing: the paper's cost against hand-computed values, a short LP-MPPI trial, the study through
the runner (hand-tuned and tuned, resumed) and its report."""

import json
import math

import numpy as np
import pytest
import torch

from experiments.episode import run_episodes
from experiments.runner import run_study
from experiments.studies.base import controller_for
from experiments.studies.racing import DEFAULT_PARAMS, RacingStudyConfig
from experiments.tasks.racing import RacingConfig, RacingTask


def _trial(method, params, n, seed, duration_s, runs):
    task = RacingTask()
    ctrl = controller_for(task, method, params, 30, n, seed, runs)
    return task, run_episodes(task, ctrl, task.steps_for(duration_s), seed, runs)


def _state(task, s, n, dpsi=0.0, vx=2.0, vy=0.0):
    s_t = torch.tensor([s], dtype=torch.float64)
    x, y = task.track.to_cartesian(s_t, torch.tensor([n], dtype=torch.float64))
    theta = task.track.centerline(s_t)[2]
    return torch.tensor(
        [[x.item(), y.item(), theta.item() + dpsi, vx, vy, 0.0, 0.0]], dtype=torch.float64
    )


def test_cost_matches_formula():
    task = RacingTask(dtype=torch.float64)
    u = torch.zeros(1, 2, dtype=torch.float64)
    R = task.track.radius
    # On the straight, on the centerline, aligned: -v + 100 log(1 + e^-50).
    c = task.cost(_state(task, 1.0, 0.0), u).item()
    assert c == pytest.approx(-2.0 + 100 * math.log1p(math.exp(-50.0)), abs=1e-9)
    # In the corner, 0.2 m inside: v_f = v / (1 - n kappa).
    s_arc = task.track.s1 + 1.0
    c = task.cost(_state(task, s_arc, 0.2), u).item()
    assert c == pytest.approx(
        -2.0 / (1 - 0.2 / R) + 100 * math.log1p(math.exp(-100 * 0.3)), rel=1e-9
    )
    # Outside the track (|n| = 0.6 on the outer side): the soft barrier dominates.
    c = task.cost(_state(task, 2.0, -0.6), u).item()
    assert c == pytest.approx(-2.0 + 100 * math.log1p(math.exp(10.0)), rel=1e-9)
    # Sideslip beyond 0.3 rad and a heading error given with an extra full turn (wrapped).
    vx, vy = 2.0, 2.0 * math.tan(0.4)
    c = task.cost(_state(task, 1.0, 0.0, dpsi=0.1 + 2 * math.pi, vx=vx, vy=vy), u).item()
    v_f = vx * math.cos(0.1) - vy * math.sin(0.1)
    assert c == pytest.approx(
        -v_f + 100 * math.log1p(math.exp(-50.0)) + 100 * 0.1 + 2 * 0.1**2, rel=1e-6
    )


def test_simulated_car_differs_from_planner_model():
    task = RacingTask()
    assert task.real_car.params.mu != task.planner_car.params.mu
    assert task.real_car.dt == pytest.approx(1 / 30)
    assert task.real_car.dt / task.real_car.substeps <= 0.005 + 1e-12
    with pytest.raises(ValueError, match="start_jitter_m"):
        RacingConfig(start_jitter_m=0.7)


@pytest.mark.slow
def test_lpmppi_laps_without_leaving_the_track():
    torch.set_num_threads(1)
    task, eps = _trial("LP-MPPI", DEFAULT_PARAMS["LP-MPPI"], 50, seed=0, duration_s=9.0, runs=2)
    assert (
        min(e.total_return for e in eps) > 14.2
    )  # at least one full lap of the 14.2 m oval in 9 s
    assert not any(e.info["off_track"].any() for e in eps)
    # The recorded driven line stays inside the 1 m wide track.
    ref = RacingTask(dtype=torch.float64)
    for e in eps:
        assert e.steps == 270 and e.actions.shape == (270, 2)
        n = ref.track.to_frenet(torch.tensor(e.info["x"]), torch.tensor(e.info["y"]))[1]
        assert n.abs().max().item() < 0.5


def test_racing_config_validation():
    with pytest.raises(ValueError, match="duration_s must be a finite number > 0"):
        RacingStudyConfig(duration_s=-1.0)
    with pytest.raises(ValueError, match="unknown method 'NoSuchMPPI'"):
        RacingStudyConfig(methods=("NoSuchMPPI",))
    with pytest.raises(ValueError, match="cutoff_hz must lie in"):
        RacingStudyConfig(params={"LP-MPPI": {"cutoff_hz": 12.0}})
    with pytest.raises(ValueError, match="'racing' runs a fixed task"):
        run_study("racing", "smoke", envs=["Ant-v5"], out="/nonexistent/never-written")


@pytest.mark.slow
def test_hand_tuned_study_and_report(tmp_path):
    """tune_trials = 0: the given parameters, evaluated through the runner; the same numbers as a
    batch of episodes run by hand; the report renders the table and both figures."""
    torch.set_num_threads(1)
    over = dict(tune_trials=0, methods=["MPPI", "SMPPI"], num_samples=[5], runs=2, duration_s=0.5)
    out, df = run_study("racing", "smoke", overrides=over, out=str(tmp_path), progress=False)
    assert len(df) == 2 * 2 and list(df.columns[:4]) == [
        "method",
        "num_samples",
        "run",
        "distance_m",
    ]
    for m in ("MPPI", "SMPPI"):
        _, eps = _trial(m, DEFAULT_PARAMS[m], 5, 0, 0.5, 2)
        got = df[df.method == m].sort_values("run")
        np.testing.assert_allclose(got.distance_m, [e.total_return for e in eps], rtol=1e-5)
        np.testing.assert_allclose(got.mssd, [e.mssd for e in eps], rtol=1e-5)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (
        summary["method_params"]["SMPPI"]["5"] == DEFAULT_PARAMS["SMPPI"] and not summary["tuned"]
    )
    from experiments.report import render_report

    files = render_report(str(tmp_path))
    assert [f.rsplit("/", 1)[1] for f in files] == [
        "racing.md",
        "racing_box.png",
        "racing_line.png",
    ]
    assert "| SMPPI | 5 |" in open(files[0]).read()


def test_committed_racing_results_render(tmp_path):
    from experiments.report import render_report

    files = render_report("docs/results/racing-tuned", str(tmp_path))
    text = open(files[0]).read()
    assert "| LP-MPPI | 50 | 121.60 |" in text  # the README's tuned LP-MPPI median at N = 50


def test_racing_report_paired_median_differences(tmp_path):
    """The paired table of the 50-trial run: each difference is LP-MPPI's median distance minus the
    baseline's, read from distances.csv step by step, and lies inside its bootstrap interval."""
    import csv

    from experiments.report import render_report

    files = render_report("docs/results/racing-t50", str(tmp_path))
    text = open(files[0]).read()
    dist: dict = {}
    with open("docs/results/racing-t50/distances.csv") as f:
        for r in csv.DictReader(f):
            dist.setdefault((r["method"], int(r["num_samples"])), []).append(float(r["distance_m"]))
    rows = [
        line
        for line in text.splitlines()
        if line.startswith("| ")
        and line.rstrip(" |").endswith("]")
        and line.count("|") == 6
        and not line.startswith("| baseline")
    ]
    assert len(rows) == 8  # 4 baselines x 2 N
    for line in rows:
        m, n, runs, d, ci = [c.strip() for c in line.strip("|").split("|")]
        ref, base = dist[("LP-MPPI", int(n))], dist[(m, int(n))]
        assert int(runs) == len(base) == 15
        assert float(d) == pytest.approx(float(np.median(ref) - np.median(base)), abs=0.006)
        lo, hi = (float(x) for x in ci.strip("[]").split(","))
        assert lo <= float(d) <= hi


@pytest.mark.slow
def test_tuning_runs_resumes_and_writes_params(tmp_path):
    """The smoke preset as is (CI runs it here) tunes 2 TPE trials per method and N: exactly 2
    COMPLETE trials, the best one's parameters are evaluated and written; a re-run resumes
    without new trials."""
    optuna = pytest.importorskip("optuna")
    from optuna.trial import TrialState

    from experiments.methods import Context, resolve_params
    from experiments.studies import STUDIES
    from experiments.studies.batched import TUNE_SEED_OFFSET

    torch.set_num_threads(1)
    over = {}
    out, df = run_study("racing", "smoke", out=str(tmp_path), progress=False)
    assert set(df.method) == {"MPPI", "LP-MPPI"}
    df = df[df.method == "LP-MPPI"]
    doc = json.loads((tmp_path / "tuned_params.json").read_text())
    rec = doc["tuned"]["LP-MPPI"]["5"]
    cfg = STUDIES["racing"].config("smoke", over)
    assert rec["trials"] == 2 and rec["study"] == STUDIES["racing"].tune_study_name(
        cfg, "LP-MPPI", 5
    )
    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    trials = optuna.load_study(study_name=rec["study"], storage=storage).get_trials()
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    assert len(trials) == len(done) == 2
    best = max(done, key=lambda t: t.value)
    assert rec["best_value"] == best.value and rec["best_trial"] == best.number
    # The written parameters: the fixed temperature plus the best trial's draws (sigma per control),
    # valid for the registry; re-simulating the tuning batch with them reproduces its value.
    p = rec["params"]
    assert p["temperature"] == DEFAULT_PARAMS["LP-MPPI"]["temperature"]
    assert p["sigma"] == [best.params["sigma[0]"], best.params["sigma[1]"]]
    assert 0.02 <= p["sigma"][0] <= 0.4 and 0.5 <= p["sigma"][1] <= 8.0
    resolve_params("LP-MPPI", p, Context(0.05, 30))
    _, eps = _trial("LP-MPPI", p, 5, TUNE_SEED_OFFSET, cfg.tune_duration_s, cfg.tune_runs)
    score = np.mean([0.0 if e.info["off_track"].any() else e.total_return for e in eps])
    assert score == pytest.approx(best.value, rel=1e-9)
    # The evaluation used those parameters (seed 0, not a tuning seed).
    _, eps = _trial("LP-MPPI", p, 5, 0, cfg.duration_s, cfg.runs)
    np.testing.assert_allclose(
        df.sort_values("run").distance_m, [e.total_return for e in eps], rtol=1e-5
    )
    # Resume: the same command finds the study complete and runs no new trial.
    run_study("racing", "smoke", out=str(tmp_path), progress=False)
    trials2 = optuna.load_study(study_name=rec["study"], storage=storage).get_trials()
    assert [(t.number, t.value, t.params) for t in trials2] == [
        (t.number, t.value, t.params) for t in trials
    ]
    assert json.loads((tmp_path / "tuned_params.json").read_text())["tuned"] == doc["tuned"]
