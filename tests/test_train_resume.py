"""Resumable policy training (``spectral.train --resume``): a long run split over several
invocations."""

import json

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("rl_zoo3")

from spectral.train import main, train  # noqa: E402

KW = dict(
    seed=3,
    eval_episodes=0,
    progress=False,
    overrides={"learning_starts": 60, "buffer_size": 1000},
    return_model=True,
)


@pytest.mark.slow
def test_resume_continues_steps_updates_and_replay_buffer(tmp_path):
    out, buf = tmp_path / "pol", tmp_path / "buf"
    _, first = train("sac", "Pendulum-v1", steps=120, out=out, resume=True, buffer_dir=buf, **KW)
    assert first.num_timesteps == 120 and first.replay_buffer.size() == 120
    updates_first = first._n_updates
    assert updates_first > 0
    assert (buf / "Pendulum-v1-sac-seed3.pkl").is_file()

    meta, second = train(
        "sac", "Pendulum-v1", steps=200, out=out, resume=True, buffer_dir=buf, **KW
    )
    assert second.num_timesteps == 200 and meta["steps"] == 200 and meta["finished"]
    # the first run's 120 transitions came back from disk and 80 new ones were added
    assert second.replay_buffer.size() == 200
    # gradient steps continued (one per env step after learning_starts), not restarted
    assert second._n_updates == updates_first + 80
    assert meta["resumes"][0]["at_steps"] == 120
    assert meta["resumes"][0]["replay_buffer"].startswith("loaded (120")
    saved = json.loads((out / "Pendulum-v1.json").read_text())
    assert saved["steps"] == 200 and "checkpoint" not in saved


@pytest.mark.slow
def test_resume_without_buffer_refills_with_the_policy_not_random_actions(tmp_path, monkeypatch):
    """Regression: a resume without its replay buffer refilled it with uniform random actions
    (``learning_starts`` moved past the resume step), and a 661k-step Ant SAC agent's training
    return fell from 1315 to about 0 within 50k steps. The refill now uses the loaded policy's
    own actions, takes no gradient step and does not count as training steps."""
    import numpy as np

    out = tmp_path / "pol"
    _, first = train(
        "sac", "Pendulum-v1", steps=100, out=out, resume=True, buffer_dir=tmp_path / "a", **KW
    )

    def no_uniform(*a, **k):
        raise AssertionError("refill drew a uniform warm-up action")

    from gymnasium import spaces

    monkeypatch.setattr(spaces.Box, "sample", no_uniform)
    meta, second = train(
        "sac",
        "Pendulum-v1",
        steps=200,
        out=out,
        resume=True,
        buffer_dir=tmp_path / "empty",
        refill_steps=70,
        **KW,
    )
    # 70 refill transitions without gradient steps, then all 100 remaining steps trained
    assert second.num_timesteps == 200 and meta["steps"] == 200
    assert second._n_updates == first._n_updates + 100
    assert second.replay_buffer.size() == 70 + 100
    note = meta["resumes"][0]
    assert (
        note["refill_env_steps"] == 70
        and "refilled with 70 transitions of the policy" in note["replay_buffer"]
    )
    # stored transitions chain: each next observation is the following row's observation
    buf = second.replay_buffer
    obs, nxt, done = buf.observations[:170, 0], buf.next_observations[:170, 0], buf.dones[:170, 0]
    timeouts = buf.timeouts[:170, 0]
    cont = (done == 0) & (timeouts == 0)
    np.testing.assert_array_equal(nxt[:-1][cont[:-1]], obs[1:][cont[:-1]])


@pytest.mark.slow
def test_refill_uses_the_policy_distribution_and_validates(tmp_path):
    """The refilled actions are the SAC actor's samples: inside tanh-squashed bounds, centred on
    the deterministic action for the stored observation (an independent forward pass)."""
    import numpy as np
    import torch

    from spectral.train import refill_replay_buffer

    _, model = train(
        "sac",
        "Pendulum-v1",
        steps=80,
        out=tmp_path / "p",
        resume=True,
        buffer_dir=tmp_path / "b",
        **KW,
    )
    model.replay_buffer.reset()
    assert refill_replay_buffer(model, 300) == 300 and model.replay_buffer.size() == 300
    obs = torch.as_tensor(model.replay_buffer.observations[:300, 0])
    acts = model.replay_buffer.actions[:300, 0]  # scaled to [-1, 1]
    with torch.no_grad():
        mean, log_std, _ = model.actor.get_action_dist_params(obs)
    # a sample of tanh(N(mean, std)): its atanh lies within 5 std of the mean
    z = (np.arctanh(np.clip(acts, -1 + 1e-6, 1 - 1e-6)) - mean.numpy()) / log_std.exp().numpy()
    assert np.abs(z).max() < 5 and abs(z.mean()) < 0.3
    with pytest.raises(ValueError, match="n_steps"):
        refill_replay_buffer(model, -1)
    with pytest.raises(ValueError, match="refill_steps"):
        train("sac", "Pendulum-v1", steps=10, out=tmp_path, refill_steps=-5, **KW)


@pytest.mark.slow
def test_resume_finished_run_trains_no_further_and_checks_identity(tmp_path, capsys):
    out = tmp_path / "pol"
    train("sac", "Pendulum-v1", steps=80, out=out, resume=True, buffer_dir=tmp_path / "b", **KW)
    meta, again = train(
        "sac", "Pendulum-v1", steps=80, out=out, resume=True, buffer_dir=tmp_path / "b", **KW
    )
    assert again.num_timesteps == 80 and "already has 80" in capsys.readouterr().out
    with pytest.raises(ValueError, match="seed"):
        train(
            "sac",
            "Pendulum-v1",
            steps=90,
            out=out,
            resume=True,
            buffer_dir=tmp_path / "b",
            **{**KW, "seed": 4},
        )


@pytest.mark.slow
def test_periodic_checkpoint_is_resumable(tmp_path, monkeypatch):
    """A run killed after a checkpoint resumes from it: simulated by a save at every step."""
    out, buf = tmp_path / "pol", tmp_path / "buf"
    seen = []
    import spectral.train as st

    real = st._make_callbacks

    def spy(*a, checkpoint=None, **k):
        def wrapped(cb):
            checkpoint(cb)
            seen.append(json.loads((out / "Pendulum-v1.json").read_text()))

        return real(*a, checkpoint=wrapped, **k)

    monkeypatch.setattr(st, "_make_callbacks", spy)
    train("sac", "Pendulum-v1", steps=30, out=out, checkpoint_minutes=1e-9, buffer_dir=buf, **KW)
    assert len(seen) >= 20 and all(m["checkpoint"] for m in seen)
    assert [m["steps"] for m in seen] == sorted(m["steps"] for m in seen)
    assert (buf / "Pendulum-v1-sac-seed3.pkl").is_file()


def test_checkpoint_minutes_validated_and_cli_flags(tmp_path):
    with pytest.raises(ValueError, match="checkpoint_minutes"):
        train("sac", "Pendulum-v1", steps=10, out=tmp_path, checkpoint_minutes=0, **KW)
    with pytest.raises(SystemExit):
        main(["--algo", "sac", "--env", "Pendulum-v1", "--checkpoint-minutes", "x"])


@pytest.mark.slow
def test_tqc_trains_resumes_and_loads(tmp_path):
    """TQC (sb3-contrib; the zoo's best on Humanoid) through the same resumable path and loader."""
    import numpy as np

    from spectral.policies import load_policy

    out, buf = tmp_path / "pol", tmp_path / "buf"
    kw = {**KW, "overrides": {"learning_starts": 50, "buffer_size": 500}}
    train("tqc", "Pendulum-v1", steps=60, out=out, resume=True, buffer_dir=buf, **kw)
    meta, model = train("tqc", "Pendulum-v1", steps=90, out=out, resume=True, buffer_dir=buf, **kw)
    assert type(model).__name__ == "TQC" and model.num_timesteps == 90 and meta["algo"] == "tqc"
    assert model.replay_buffer.size() == 90
    obs = np.zeros((3, 3), dtype=np.float32)
    np.testing.assert_allclose(
        load_policy(out).predict(obs), model.predict(obs, deterministic=True)[0], atol=1e-6
    )


def test_first_signal_asks_for_a_stop_second_interrupts_handlers_restored():
    import os
    import signal

    from spectral.train import _stop_on_signals

    before = signal.getsignal(signal.SIGTERM)
    with _stop_on_signals() as stop_request:
        assert stop_request() is None
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop_request() == "SIGTERM"
        with pytest.raises(KeyboardInterrupt, match="second SIGINT"):
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is before


@pytest.mark.slow
def test_sigterm_stops_cleanly_saves_and_the_run_resumes(tmp_path):
    """``kill PID`` of a training run (e.g. a batch job's time limit) saves model and replay
    buffer at the current step, as the wall-clock cap does, instead of losing everything since the
    last checkpoint."""
    import os
    import signal
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out, buf = tmp_path / "pol", tmp_path / "buf"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "spectral.train",
            "--algo",
            "sac",
            "--env",
            "Pendulum-v1",
            "--steps",
            "1000000",
            "--seed",
            "3",
            "--out",
            str(out),
            "--resume",
            "--buffer-dir",
            str(buf),
            "--eval-episodes",
            "0",
            "--no-progress",
            "--log-every",
            "0.5",
        ],
        cwd=root,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        for (
            line
        ) in proc.stdout:  # training has started (the handlers are in place) once it logs a rate
            if line.startswith("[train] steps="):
                break
        proc.send_signal(signal.SIGTERM)
        rest, _ = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, rest
    assert "SIGTERM received at" in rest and "evaluation skipped" in rest
    saved = json.loads((out / "Pendulum-v1.json").read_text())
    assert (
        saved["stopped_by_signal"] == "SIGTERM"
        and not saved["finished"]
        and "checkpoint" not in saved
    )
    done = saved["steps"]
    assert 0 < done < 1_000_000
    meta, model = train(
        "sac",
        "Pendulum-v1",
        steps=done + 20,
        out=out,
        resume=True,
        buffer_dir=buf,
        **{**KW, "overrides": {}},
    )
    assert model.num_timesteps == done + 20 and meta["stopped_by_signal"] is None
    # SB3 counts the step on which a callback stops training but stores its transition only
    # after the callback, so the buffer holds one transition fewer than the steps (as at the
    # wall-clock cap)
    assert meta["resumes"][0]["replay_buffer"] == f"loaded ({done - 1} transitions)"
    assert model.replay_buffer.size() == done - 1 + 20


@pytest.mark.slow
def test_evaluations_are_recorded_and_carried_across_resumes(tmp_path):
    """The final evaluation of each run and ``spectral.policies evaluate --record`` land in the
    policy's ``<env>.json``; a resume keeps them; the same seeds give the same returns."""
    from spectral.policies import main as policies_main

    out, buf = tmp_path / "pol", tmp_path / "buf"
    kw = {**KW, "eval_episodes": 1}
    meta, _ = train("sac", "Pendulum-v1", steps=70, out=out, resume=True, buffer_dir=buf, **kw)
    assert [(e["steps"], e["episodes"], e["by"]) for e in meta["evaluations"]] == [
        (70, 1, "spectral.train")
    ]
    assert policies_main(["evaluate", str(out), "--episodes", "2", "--seed", "3", "--record"]) == 0
    evals = json.loads((out / "Pendulum-v1.json").read_text())["evaluations"]
    assert [(e["steps"], e["episodes"]) for e in evals] == [(70, 1), (70, 2)]
    # episode e is reset with seed + 10000 + e in both: the first episodes agree
    assert evals[1]["returns"][0] == pytest.approx(evals[0]["returns"][0], rel=1e-9)
    assert evals[0]["return_mean"] == pytest.approx(meta["eval_return_mean"])
    # recording the same evaluation again replaces it
    assert policies_main(["evaluate", str(out), "--episodes", "2", "--seed", "3", "--record"]) == 0
    assert len(json.loads((out / "Pendulum-v1.json").read_text())["evaluations"]) == 2
    meta, _ = train("sac", "Pendulum-v1", steps=100, out=out, resume=True, buffer_dir=buf, **kw)
    assert [(e["steps"], e["episodes"]) for e in meta["evaluations"]] == [
        (70, 1),
        (70, 2),
        (100, 1),
    ]
    # a fresh start (no --resume) is another model: its record starts anew
    meta, _ = train("sac", "Pendulum-v1", steps=60, out=out, buffer_dir=buf, **kw)
    assert [(e["steps"], e["episodes"]) for e in meta["evaluations"]] == [(60, 1)]


@pytest.mark.slow
def test_td3_trains_with_the_zoos_action_noise_and_resumes(tmp_path):
    """TD3 (the Ant cross-check agent of scripts/background.sh): the zoo's ``noise_type`` /
    ``noise_std`` become SB3's action noise, and the run resumes with its replay buffer."""
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise

    from spectral.train import zoo_hyperparams

    hp, _ = zoo_hyperparams("td3", "Pendulum-v1")
    out, buf = tmp_path / "pol", tmp_path / "buf"
    kw = {**KW, "overrides": {"learning_starts": 50, "buffer_size": 500}}
    _, first = train("td3", "Pendulum-v1", steps=60, out=out, resume=True, buffer_dir=buf, **kw)
    assert isinstance(first.action_noise, NormalActionNoise) and hp["noise_type"] == "normal"
    np.testing.assert_allclose(first.action_noise._sigma, float(hp["noise_std"]) * np.ones(1))
    meta, second = train("td3", "Pendulum-v1", steps=90, out=out, resume=True, buffer_dir=buf, **kw)
    assert (
        second.num_timesteps == 90 and meta["algo"] == "td3" and second.replay_buffer.size() == 90
    )
    assert second._n_updates > first._n_updates


def test_saves_are_atomic_a_failed_write_leaves_the_previous_file(tmp_path):
    """Regression guard: the 5.6 GB Humanoid replay buffer takes about a minute to write; a run
    killed meanwhile must leave the previous checkpoint loadable, not a truncated file."""
    from spectral.policies import atomic_write as _atomic_write

    target = tmp_path / "buffer.pkl"
    target.write_bytes(b"previous")

    def dies_halfway(tmp):
        tmp.write_bytes(b"trunc")
        raise KeyboardInterrupt("killed while saving")

    with pytest.raises(KeyboardInterrupt):
        _atomic_write(target, dies_halfway)
    assert target.read_bytes() == b"previous" and sorted(p.name for p in tmp_path.iterdir()) == [
        "buffer.pkl"
    ]
    _atomic_write(target, lambda tmp: tmp.write_bytes(b"new"))
    assert target.read_bytes() == b"new" and sorted(p.name for p in tmp_path.iterdir()) == [
        "buffer.pkl"
    ]

    out, buf = tmp_path / "pol", tmp_path / "buf"
    train("sac", "Pendulum-v1", steps=70, out=out, resume=True, buffer_dir=buf, **KW)
    assert not [p for p in list(out.iterdir()) + list(buf.iterdir()) if ".partial" in p.name]
    assert (buf / "Pendulum-v1-sac-seed3.pkl").is_file() and (out / "Pendulum-v1.zip").is_file()
