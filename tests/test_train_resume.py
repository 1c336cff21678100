"""Resumable policy training (``spectral.train --resume``): a long run split over sessions."""

import json

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("rl_zoo3")

from spectral.train import main, train  # noqa: E402

KW = dict(seed=3, eval_episodes=0, progress=False, overrides={"learning_starts": 60, "buffer_size": 1000},
          return_model=True)


def test_resume_continues_steps_updates_and_replay_buffer(tmp_path):
    out, buf = tmp_path / "pol", tmp_path / "buf"
    _, first = train("sac", "Pendulum-v1", steps=120, out=out, resume=True, buffer_dir=buf, **KW)
    assert first.num_timesteps == 120 and first.replay_buffer.size() == 120
    updates_first = first._n_updates
    assert updates_first > 0
    assert (buf / "Pendulum-v1-sac-seed3.pkl").is_file()

    meta, second = train("sac", "Pendulum-v1", steps=200, out=out, resume=True, buffer_dir=buf, **KW)
    assert second.num_timesteps == 200 and meta["steps"] == 200 and meta["finished"]
    # the first run's 120 transitions came back from disk and 80 new ones were added
    assert second.replay_buffer.size() == 200
    # gradient steps continued (one per env step after learning_starts), not restarted
    assert second._n_updates == updates_first + 80
    assert meta["resumes"][0]["at_steps"] == 120
    assert meta["resumes"][0]["replay_buffer"].startswith("loaded (120")
    saved = json.loads((out / "Pendulum-v1.json").read_text())
    assert saved["steps"] == 200 and "checkpoint" not in saved


def test_resume_without_buffer_refills_before_training(tmp_path):
    out = tmp_path / "pol"
    _, first = train("sac", "Pendulum-v1", steps=100, out=out, resume=True, buffer_dir=tmp_path / "a", **KW)
    meta, second = train("sac", "Pendulum-v1", steps=200, out=out, resume=True,
                         buffer_dir=tmp_path / "empty", **KW)
    assert second.num_timesteps == 200
    # 60 refill steps (learning_starts) without gradient steps, then one update per step
    assert second._n_updates == first._n_updates + (200 - 100 - 60)
    assert "missing; refilled until step 160" in meta["resumes"][0]["replay_buffer"]


def test_resume_finished_run_trains_no_further_and_checks_identity(tmp_path, capsys):
    out = tmp_path / "pol"
    train("sac", "Pendulum-v1", steps=80, out=out, resume=True, buffer_dir=tmp_path / "b", **KW)
    meta, again = train("sac", "Pendulum-v1", steps=80, out=out, resume=True, buffer_dir=tmp_path / "b", **KW)
    assert again.num_timesteps == 80 and "already has 80" in capsys.readouterr().out
    with pytest.raises(ValueError, match="seed"):
        train("sac", "Pendulum-v1", steps=90, out=out, resume=True, buffer_dir=tmp_path / "b",
              **{**KW, "seed": 4})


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
    np.testing.assert_allclose(load_policy(out).predict(obs), model.predict(obs, deterministic=True)[0], atol=1e-6)
