"""Racing study: the paper's cost against hand-computed values, a short LP-MPPI trial, the CLI."""

import math

import numpy as np
import pytest
import torch

from experiments.racing import DEFAULT_PARAMS, RacingConfig, RacingTask, main, racing_trial


def _state(task, s, n, dpsi=0.0, vx=2.0, vy=0.0):
    s_t = torch.tensor([s], dtype=torch.float64)
    x, y = task.track.to_cartesian(s_t, torch.tensor([n], dtype=torch.float64))
    theta = task.track.centerline(s_t)[2]
    return torch.tensor([[x.item(), y.item(), theta.item() + dpsi, vx, vy, 0.0, 0.0]], dtype=torch.float64)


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
    assert c == pytest.approx(-2.0 / (1 - 0.2 / R) + 100 * math.log1p(math.exp(-100 * 0.3)), rel=1e-9)
    # Outside the track (|n| = 0.6 on the outer side): the soft barrier dominates.
    c = task.cost(_state(task, 2.0, -0.6), u).item()
    assert c == pytest.approx(-2.0 + 100 * math.log1p(math.exp(10.0)), rel=1e-9)
    # Sideslip beyond 0.3 rad and a heading error given with an extra full turn (wrapped).
    vx, vy = 2.0, 2.0 * math.tan(0.4)
    c = task.cost(_state(task, 1.0, 0.0, dpsi=0.1 + 2 * math.pi, vx=vx, vy=vy), u).item()
    v_f = vx * math.cos(0.1) - vy * math.sin(0.1)
    assert c == pytest.approx(-v_f + 100 * math.log1p(math.exp(-50.0)) + 100 * 0.1 + 2 * 0.1**2, rel=1e-6)


def test_simulated_car_differs_from_planner_model():
    task = RacingTask()
    assert task.real_car.params.mu != task.planner_car.params.mu
    assert task.real_car.dt == pytest.approx(1 / 30)
    assert task.real_car.dt / task.real_car.substeps <= 0.005 + 1e-12
    with pytest.raises(ValueError, match="start_jitter_m"):
        RacingConfig(start_jitter_m=0.7)


def test_lpmppi_laps_without_leaving_the_track():
    torch.set_num_threads(1)
    r = racing_trial("LP-MPPI", DEFAULT_PARAMS["LP-MPPI"], 50, seed=0, duration_s=9.0, runs=2, record=True)
    assert min(r["distances_m"]) > 14.2  # at least one full lap of the 14.2 m oval in 9 s
    assert r["off_track_steps"] == 0
    # The recorded driven line stays inside the 1 m wide track.
    task = RacingTask(dtype=torch.float64)
    xy = torch.tensor(r["states"][:, :, :2]).reshape(-1, 2)
    n = task.track.to_frenet(xy[:, 0], xy[:, 1])[1]
    assert n.abs().max().item() < 0.5
    assert r["states"].shape == (271, 2, 7) and r["controls"].shape == (270, 2, 2)


def test_racing_trial_validation():
    with pytest.raises(ValueError, match="method"):
        racing_trial("NoSuchMPPI", {"sigma": [0.1, 1.0]}, 5, 0, 0.1)
    with pytest.raises(ValueError, match="duration_s"):
        racing_trial("MPPI", DEFAULT_PARAMS["MPPI"], 5, 0, -1.0)


def test_cli_small(tmp_path):
    rows = main(["--runs", "2", "--num-samples", "5", "--methods", "MPPI", "SMPPI", "--duration", "0.5",
                 "--out", str(tmp_path)])
    assert len(rows) == 2 * 2
    for name in ("distances.csv", "summary.json", "racing_box.png", "racing_line.png"):
        assert (tmp_path / name).stat().st_size > 0
    lines = (tmp_path / "distances.csv").read_text().splitlines()
    assert lines[0].startswith("method,num_samples,run,distance_m") and len(lines) == 5
    assert np.isfinite([r["distance_m"] for r in rows]).all()


def test_tuning_runs_resumes_and_writes_params(tmp_path):
    """--tune-trials 2 for one method: exactly 2 COMPLETE trials, the best one's parameters are
    evaluated and written; a re-run resumes the finished study without new trials."""
    import json

    optuna = pytest.importorskip("optuna")
    from optuna.trial import TrialState

    from experiments.methods import Context, resolve_params
    from experiments.racing import TUNE_SEED_OFFSET, TuneSettings, tune_study_name

    torch.set_num_threads(1)
    argv = ["--methods", "LP-MPPI", "--num-samples", "5", "--runs", "1", "--duration", "0.4", "--no-plots",
            "--tune-trials", "2", "--tune-duration", "0.3", "--tune-runs", "1", "--startup-trials", "1",
            "--out", str(tmp_path)]
    rows = main(argv)
    doc = json.loads((tmp_path / "tuned_params.json").read_text())
    rec = doc["tuned"]["LP-MPPI"]["5"]
    assert rec["trials"] == 2 and doc["settings"]["n_trials"] == 2
    settings = TuneSettings(**doc["settings"])
    assert rec["study"] == tune_study_name(settings, "LP-MPPI", 5)
    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    trials = optuna.load_study(study_name=rec["study"], storage=storage).get_trials()
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    assert len(trials) == len(done) == 2
    best = max(done, key=lambda t: t.value)
    assert rec["best_distance_m"] == best.value and rec["best_trial"] == best.number
    # The written parameters: the fixed temperature plus the best trial's draws (sigma per control),
    # valid for the registry; re-simulating the tuning trial with them reproduces its value.
    p = rec["params"]
    assert p["temperature"] == DEFAULT_PARAMS["LP-MPPI"]["temperature"]
    assert p["sigma"] == [best.params["sigma[0]"], best.params["sigma[1]"]]
    assert 0.02 <= p["sigma"][0] <= 0.4 and 0.5 <= p["sigma"][1] <= 8.0
    resolve_params("LP-MPPI", p, Context(0.05, 30))
    again = racing_trial("LP-MPPI", p, 5, seed=TUNE_SEED_OFFSET, duration_s=0.3, runs=1)
    assert again["distance_m"] == pytest.approx(best.value, rel=1e-9)
    # The evaluation used those parameters (seed 0, not a tuning seed).
    ev = racing_trial("LP-MPPI", p, 5, seed=0, duration_s=0.4, runs=1)
    assert rows[0]["distance_m"] == pytest.approx(ev["distances_m"][0], rel=1e-9)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["tuned"] and summary["method_params"]["LP-MPPI"]["5"] == p
    # Resume: the same command finds the study complete and runs no new trial.
    main(argv)
    trials2 = optuna.load_study(study_name=rec["study"], storage=storage).get_trials()
    assert [(t.number, t.value, t.params) for t in trials2] == [(t.number, t.value, t.params) for t in trials]
    assert json.loads((tmp_path / "tuned_params.json").read_text())["tuned"] == doc["tuned"]
