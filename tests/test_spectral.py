"""Tests for the spectral package: fits on synthetic signals, policy loader, hub error, CLI."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
import torch_lpmppi as lp  # noqa: E402

pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")

from spectral.families import band_mask, fit_all, fit_colored, fit_lowpass, fit_white  # noqa: E402
from spectral.fit import main as fit_main  # noqa: E402
from spectral.policies import (  # noqa: E402
    PACKAGE_POLICIES,
    HubUnavailableError,
    algo_from_zip,
    download_from_hub,
    load_policy,
)
from spectral.policies import main as policies_main  # noqa: E402
from spectral.psd import auto_nperseg, policy_spectrum, welch_psd  # noqa: E402
from spectral.train import train, zoo_hyperparams  # noqa: E402

DT = 0.05  # Ant-v5's control period


def _butter_noise(cutoff, order, n=40000, nu=4, seed=0, scale=0.3):
    """White noise through scipy's Butterworth filter (independent of torch_lpmppi)."""
    rng = np.random.default_rng(seed)
    sos = scipy.signal.butter(order, cutoff, fs=1 / DT, output="sos")
    return scale * scipy.signal.sosfilt(sos, rng.standard_normal((n, nu)), axis=0)[2000:]


def test_fit_module_reexports_the_families_and_report_names():
    """``spectral.fit`` was one module before the fits moved to ``spectral.families`` and the
    outputs to ``spectral.report``: every name it exports is the very object of its new module."""
    import spectral.families
    import spectral.fit
    import spectral.report

    homes = {}
    for mod in (spectral.families, spectral.report):
        homes.update({k: getattr(mod, k) for k in vars(mod) if not k.startswith("_")})
    moved = [n for n in spectral.fit.__all__ if n not in ("run", "main")]
    assert moved and all(getattr(spectral.fit, n) is homes[n] for n in moved)
    assert {
        "fit_all",
        "bootstrap_verdict",
        "UnitSpectra",
        "plot",
        "write_readme",
        "README_MARKERS",
    } <= set(moved)


def test_lowpass_fit_recovers_cutoff_and_order():
    x = _butter_noise(3.0, 2)
    f, p = welch_psd(x, DT, 256)
    r = fit_lowpass(f, p.mean(axis=1), DT)
    assert r.params["order"] == 2
    assert abs(r.params["cutoff_hz"] - 3.0) / 3.0 < 0.10
    # sigma is the per-step std of the stationary process (lp.LowPass convention)
    assert r.params["sigma"] == pytest.approx(x.std(), rel=0.10)
    # the winning order is clearly better than its neighbours
    assert r.per_order[2][1] < 0.5 * min(r.per_order[1][1], r.per_order[3][1])


def test_lowpass_fit_other_order():
    x = _butter_noise(1.2, 4, seed=1)
    f, p = welch_psd(x, DT, 256)
    # above ~6 Hz this spectrum is 15 decades below its peak: the float64 round-off floor of the
    # FFT, so the fit band stops there
    r = fit_lowpass(f, p.mean(axis=1), DT, band=(0.0, 6.0), orders=range(1, 11))
    assert r.params["order"] == 4
    assert abs(r.params["cutoff_hz"] - 1.2) / 1.2 < 0.10


def test_colored_fit_recovers_beta():
    cn = pytest.importorskip("colorednoise")
    y = np.stack([cn.powerlaw_psd_gaussian(1.5, 2**15, random_state=i) for i in range(4)], axis=1)
    f, p = welch_psd(y, DT, 256)
    fits = fit_all(f, p.mean(axis=1), DT)
    assert abs(fits["colored"].params["beta"] - 1.5) < 0.1
    assert fits["colored"].residual_rms < fits["white"].residual_rms
    assert fits["colored"].residual_rms < fits["lowpass"].residual_rms


def test_white_fit_level_and_ranking():
    rng = np.random.default_rng(3)
    x = 0.7 * rng.standard_normal((20000, 3))
    f, p = welch_psd(x, DT, 128)
    fits = fit_all(f, p.mean(axis=1), DT)
    assert fits["white"].params["sigma"] == pytest.approx(0.7, rel=0.05)
    assert fits["colored"].params["beta"] < 0.1
    assert fits["white"].residual_rms < 0.05


def test_linear_norm_recovers_lowpass_and_level_is_least_squares():
    """Under the linear norm an exact Butterworth spectrum is recovered, and sigma^2 is the
    least-squares level (checked against numpy's lstsq on the fitted shape)."""
    f = np.linspace(0, 0.5 / DT, 129)
    truth = lp.LowPass(0.4, cutoff_hz=2.0, order=3, dt=DT)
    p = truth.psd(f, horizon=None)
    r = fit_lowpass(f, p, DT, norm="linear", orders=range(1, 6))
    assert r.norm == "linear" and r.params["order"] == 3
    assert r.params["cutoff_hz"] == pytest.approx(2.0, rel=1e-3) and r.params[
        "sigma"
    ] == pytest.approx(0.4, rel=1e-3)
    assert r.residual_l2 < 1e-3
    # level: sigma^2 = argmin_s ||s u - p|| for the unit spectrum u of the fitted shape
    rng = np.random.default_rng(0)
    noisy = p * np.exp(rng.normal(0, 0.3, p.shape))
    w = fit_white(f, noisy, DT, norm="linear")
    m = band_mask(f, DT)
    u = lp.White(1.0, dt=DT).psd(f[m])
    s2 = np.linalg.lstsq(u[:, None], noisy[m], rcond=None)[0][0]
    assert w.params["sigma"] == pytest.approx(np.sqrt(s2), rel=1e-9)
    assert w.residual_l2 == pytest.approx(
        np.linalg.norm(s2 * u - noisy[m]) / np.linalg.norm(noisy[m]), rel=1e-9
    )


def test_norms_disagree_on_a_bump_over_a_floor():
    """A 2 Hz low-pass bump over a flat floor two decades down: the log norm is dominated by the
    floor (many high bins), the linear norm by the bump, so low-pass wins clearly only there."""
    f = np.linspace(0, 0.5 / DT, 129)
    p = lp.LowPass(1.0, cutoff_hz=2.0, order=4, dt=DT).psd(f, horizon=None) + 1e-2 * lp.White(
        1.0, dt=DT
    ).psd(f)
    lin = fit_all(f, p, DT, norm="linear")
    log = fit_all(f, p, DT, norm="log")
    assert lin["lowpass"].residual_l2 < 0.2 * lin["white"].residual_l2
    assert lin["lowpass"].params["cutoff_hz"] < 3.0
    assert log["lowpass"].residual_l2 > 0.5 * log["white"].residual_l2
    with pytest.raises(ValueError, match="norm='l1'"):
        fit_white(f, p, DT, norm="l1")


def test_figure_panels_keep_the_policy_spectrum_in_view(tmp_path):
    """Regression: a high-order low-pass fit far below the policy past its cutoff (what the linear
    norm picked for the 10M-step Humanoid PPO agent, 4 Hz order 10) set the panel's lower limit to
    1e-48, squashing the policy spectrum into a line at the top."""
    from spectral.report import plot
    from spectral.psd import PolicySpectrum

    f = np.linspace(0, 0.5 / DT, 129)
    p = lp.LowPass(1.0, cutoff_hz=2.0, order=4, dt=DT).psd(f, horizon=None) + 1e-2 * lp.White(
        1.0, dt=DT
    ).psd(f)
    fits = fit_all(f, p, DT, norm="linear", orders=[10])
    inner = (f > 0) & (f < 0.5 / DT * (1 - 1e-9))
    assert fits["lowpass"].psd(f[inner]).min() < 1e-20 * p[inner].min()  # the fit does fall away
    spec = PolicySpectrum(
        env_id="Ant-v5",
        dt=DT,
        freqs=f,
        psd=p,
        psd_joint=p[:, None],
        seeds=[0],
        lengths=np.array([256]),
        skipped_seeds=[],
        returns=np.array([0.0]),
        nperseg=128,
        lengths_all=np.array([256]),
        returns_all=np.array([0.0]),
    )
    ((bottom, top),) = plot([(spec, fits)], tmp_path / "f.png")  # the default margin: one decade
    assert (tmp_path / "f.png").is_file()
    assert bottom == pytest.approx(p[inner].min() / 10, rel=1e-9)
    assert top >= p[inner].max() and top <= 10 * max(
        p[inner].max(), *(r.psd(f[inner]).max() for r in fits.values())
    )
    with pytest.raises(ValueError, match="margin must be"):
        plot([(spec, fits)], tmp_path / "g.png", margin=-1.0)


def _episode_spectrum(n_ep=12, cutoff=3.0, order=2, seed=0):
    """A PolicySpectrum of ``n_ep`` episodes of scipy-filtered Butterworth noise (3 joints)."""
    from spectral.psd import PolicySpectrum

    per = []
    for e in range(n_ep):
        f, p = welch_psd(_butter_noise(cutoff, order, n=3000, nu=3, seed=seed + e), DT, 128)
        per.append(p.mean(axis=1))
    per = np.asarray(per)
    return PolicySpectrum(
        env_id="Ant-v5",
        dt=DT,
        freqs=f,
        psd=per.mean(axis=0),
        psd_joint=per.mean(axis=0)[:, None],
        seeds=list(range(n_ep)),
        lengths=np.full(n_ep, 1000),
        returns=np.zeros(n_ep),
        nperseg=128,
        psd_episodes=per,
    )


@pytest.mark.parametrize("norm", ["log", "linear"])
def test_bootstrap_verdict_is_the_refit_of_each_resample(norm):
    """Against a plain loop: draw the episodes with numpy's generator, average, fit_all afresh (no
    shared memo of unit spectra); the intervals are the percentiles of those ratios, and low-pass
    noise fits Butterworth-filtered noise best in every resample."""
    from spectral.families import bootstrap_verdict

    spec = _episode_spectrum()
    b = bootstrap_verdict(spec, norm, n_boot=6, seed=5, orders=range(1, 5))
    rng = np.random.default_rng(5)
    ratios, best = [], []
    for _ in range(6):
        idx = rng.integers(0, 12, 12)
        fits = fit_all(
            spec.freqs, spec.psd_episodes[idx].mean(axis=0), DT, orders=range(1, 5), norm=norm
        )
        res = {k: v.residual_l2 for k, v in fits.items()}
        ratios.append((res["lowpass"] / res["colored"], res["lowpass"] / res["white"]))
        best.append(min(res, key=res.get))
    lo, hi = np.percentile(np.asarray(ratios), [2.5, 97.5], axis=0)
    assert b["lowpass_vs_colored_ci"] == pytest.approx([lo[0], hi[0]], rel=1e-12)
    assert b["lowpass_vs_white_ci"] == pytest.approx([lo[1], hi[1]], rel=1e-12)
    assert b["best_share"] == {f: best.count(f) / 6 for f in ("white", "colored", "lowpass")}
    assert b["best_share"]["lowpass"] == 1.0 and b["lowpass_vs_colored_ci"][1] < 0.5
    assert (b["n_boot"], b["seed"], b["episodes"]) == (6, 5, 12)


def test_bootstrap_verdict_rejects_bad_input():
    from spectral.families import UnitSpectra, bootstrap_verdict, fit_lowpass

    spec = _episode_spectrum(n_ep=2)
    with pytest.raises(ValueError, match="n_boot=0 must be an integer >= 1"):
        bootstrap_verdict(spec, n_boot=0)
    spec.psd_episodes = spec.psd_episodes[:1]
    with pytest.raises(ValueError, match="E >= 2 episodes"):
        bootstrap_verdict(spec)
    with pytest.raises(ValueError, match="norm='l1'"):
        bootstrap_verdict(spec, norm="l1")
    with pytest.raises(ValueError, match="one memo serves one band"):  # a memo of other frequencies
        fit_lowpass(spec.freqs, spec.psd, DT, unit=UnitSpectra(spec.freqs[1:-1] * 2, DT))


def test_fit_rejects_bad_input():
    f = np.linspace(0, 10, 129)
    p = np.ones_like(f)
    with pytest.raises(ValueError, match="band"):
        band_mask(f, DT, band=(5.0, 5.05))
    with pytest.raises(ValueError, match="shape"):
        fit_white(f, p[:-1], DT)
    with pytest.raises(ValueError, match="psd must be finite"):
        fit_white(f, np.where(f > 3, 0.0, 1.0), DT)
    with pytest.raises(ValueError, match="orders"):
        fit_lowpass(f, p, DT, orders=[0, 1])
    with pytest.raises(ValueError, match="beta_range"):
        fit_colored(f, p, DT, beta_range=(2.0, 1.0))
    with pytest.raises(ValueError, match="nperseg"):
        welch_psd(np.zeros(10), DT, 64)


def test_auto_nperseg():
    assert auto_nperseg([1000] * 10) == 256
    assert auto_nperseg([1000] * 7 + [100] * 3, coverage=0.75) == 64
    assert auto_nperseg([1000] * 8 + [100] * 2, coverage=0.75) == 256
    assert auto_nperseg([5, 6], min_nperseg=16) == 16
    assert auto_nperseg([300] * 4, max_nperseg=200) == 128
    with pytest.raises(ValueError, match="coverage"):
        auto_nperseg([10], coverage=0.0)


def test_zoo_hyperparams_read_from_package():
    hp, key = zoo_hyperparams("sac", "Ant-v5")
    assert key == "Ant-v4" and hp["learning_starts"] == 10000
    hp, key = zoo_hyperparams("sac", "Humanoid-v5")
    assert key == "Humanoid-v4" and float(hp["n_timesteps"]) == 2e6
    with pytest.raises(ValueError, match="algo"):
        zoo_hyperparams("dqnx", "Ant-v5")
    with pytest.raises(ValueError, match="env"):
        zoo_hyperparams("sac", "NoSuchEnv-v3")


@pytest.fixture(scope="module")
def tiny_sac(tmp_path_factory):
    """A SAC Pendulum agent trained for 200 steps (80 gradient steps), saved in both layouts."""
    root = tmp_path_factory.mktemp("pol")
    kw = dict(
        steps=200,
        seed=1,
        eval_episodes=1,
        progress=False,
        overrides={"learning_starts": 120},
        return_model=True,
    )
    meta, model = train("sac", "Pendulum-v1", out=root / "plain", layout="plain", **kw)
    train("sac", "Pendulum-v1", out=root / "zoo", layout="zoo", **kw)
    return root, meta, model


@pytest.mark.slow
def test_loader_round_trip_both_layouts(tiny_sac):
    root, meta, model = tiny_sac
    assert meta["steps"] == 200 and meta["algo"] == "sac" and meta["seed"] == 1
    assert set(meta) >= {"wall_time_s", "eval_return_mean", "steps_per_s", "hyperparams"}
    obs = np.random.default_rng(0).uniform(-1, 1, size=(16, 3)).astype(np.float32)
    expect, _ = model.predict(obs, deterministic=True)
    sources = [
        root / "plain" / "Pendulum-v1.zip",
        root / "plain",
        root / "zoo" / "sac" / "Pendulum-v1_1",
    ]
    for src in sources:
        pol = load_policy(src)
        assert pol.algo == "sac" and pol.env_id == "Pendulum-v1"
        np.testing.assert_allclose(pol.predict(obs), expect, rtol=0, atol=1e-6)
    # zoo log root + algo/env picks the latest run; zoo config.yml (OrderedDict tag) is parsed
    pol = load_policy(root / "zoo", algo="sac", env_id="Pendulum-v1")
    assert pol.config["learning_starts"] == 120 and pol.config["learning_rate"] == 1e-3
    np.testing.assert_allclose(pol.predict(obs), expect, rtol=0, atol=1e-6)
    # a bare zip (no json, no zoo folders) still loads: algorithm read from the zip
    bare = root / "bare" / "Pendulum-v1.zip"
    bare.parent.mkdir()
    bare.write_bytes((root / "plain" / "Pendulum-v1.zip").read_bytes())
    assert algo_from_zip(bare) == "sac"
    np.testing.assert_allclose(load_policy(bare).predict(obs), expect, rtol=0, atol=1e-6)


@pytest.fixture(scope="module")
def tiny_ppo_ant(tmp_path_factory):
    """PPO on Ant-v5 for 64 steps in the zoo layout (the zoo's Ant config normalises
    observations)."""
    root = tmp_path_factory.mktemp("ppo")
    meta, model = train(
        "ppo",
        "Ant-v5",
        steps=64,
        seed=0,
        out=root,
        layout="zoo",
        eval_episodes=0,
        progress=False,
        overrides={"n_steps": 64, "batch_size": 64, "n_epochs": 1},
        return_model=True,
    )
    return root, model


@pytest.mark.slow
def test_loader_applies_vecnormalize(tiny_ppo_ant):
    """PPO on Ant uses normalize: true in the zoo; the loader must apply the saved statistics."""
    root, model = tiny_ppo_ant
    run = root / "ppo" / "Ant-v5_1"
    assert (run / "Ant-v5" / "vecnormalize.pkl").is_file()
    pol = load_policy(run)
    assert pol.algo == "ppo" and pol.vecnormalize is not None
    assert (
        pol.vecnormalize_path == run / "Ant-v5" / "vecnormalize.pkl"
        and str(pol.vecnormalize_path) in pol.describe()
    )
    obs = np.random.default_rng(1).normal(size=(5, 105)) * 3
    vn = model.get_vec_normalize_env()
    expect, _ = model.predict(vn.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(pol.predict(obs), np.clip(expect, -1, 1), atol=1e-6)
    raw, _ = model.predict(obs, deterministic=True)
    assert not np.allclose(np.clip(raw, -1, 1), pol.predict(obs))


def _run(*cmd, cwd, timeout=300):
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, *cmd], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    return out.stdout + out.stderr


@pytest.mark.slow
def test_zoo_layout_loads_in_rl_zoo3_enjoy(tiny_ppo_ant):
    """``spectral.train --layout zoo`` writes what ``rl_zoo3.enjoy`` reads: model, config,
    args.yml, statistics."""
    pytest.importorskip("rl_zoo3")
    root, _ = tiny_ppo_ant
    log = _run(
        "-m",
        "rl_zoo3.enjoy",
        "--algo",
        "ppo",
        "--env",
        "Ant-v5",
        "-f",
        str(root),
        "--exp-id",
        "1",
        "--no-render",
        "-n",
        "20",
        "--device",
        "cpu",
        "--num-threads",
        "1",
        cwd=root,
    )
    assert (
        f"Loading {root / 'ppo' / 'Ant-v5_1' / 'Ant-v5.zip'}" in log
        and "Loading running average" in log
    )


@pytest.fixture(scope="module")
def zoo_v4_run(tmp_path_factory):
    """A run written by ``python -m rl_zoo3.train`` itself: PPO on Ant-v4 (as the hub's agents),
    128 steps, with the evaluation callback's ``best_model.zip`` beside the final model."""
    pytest.importorskip("rl_zoo3")
    root = tmp_path_factory.mktemp("zoo")
    _run(
        "-m",
        "rl_zoo3.train",
        "--algo",
        "ppo",
        "--env",
        "Ant-v4",
        "-n",
        "128",
        "-f",
        str(root),
        "--seed",
        "0",
        "--device",
        "cpu",
        "--num-threads",
        "1",
        "--eval-freq",
        "64",
        "--eval-episodes",
        "1",
        "--eval-env-kwargs",
        "max_episode_steps:20",
        "--hyperparams",
        "n_steps:64",
        "batch_size:64",
        "n_epochs:1",
        "--verbose",
        "0",
        cwd=root,
    )
    run = root / "ppo" / "Ant-v4_1"
    assert (run / "best_model.zip").is_file() and (run / "Ant-v4.zip").is_file()
    return root, run


@pytest.mark.slow
def test_zoo_v4_run_used_with_v5_env_finds_its_statistics(zoo_v4_run, capsys):
    import pickle

    from stable_baselines3 import PPO

    root, run = zoo_v4_run
    stats = run / "Ant-v4" / "vecnormalize.pkl"
    with open(stats, "rb") as f:
        vn = pickle.load(f)
    model = PPO.load(run / "Ant-v4.zip", device="cpu")
    obs = np.random.default_rng(2).normal(size=(4, model.observation_space.shape[0])) * 2
    expect = np.clip(model.predict(vn.normalize_obs(obs), deterministic=True)[0], -1, 1)
    # the run folder, and the log root with --algo/--env: the v5 id finds the v4 run and
    # <run>/Ant-v4/
    for pol in (load_policy(run, env_id="Ant-v5"), load_policy(root, algo="ppo", env_id="Ant-v5")):
        assert (
            pol.path == run / "Ant-v4.zip" and pol.env_id == "Ant-v5" and pol.zoo_env_id == "Ant-v4"
        )
        assert pol.vecnormalize_path == stats and pol.config["normalize"] is True
        assert "trained on Ant-v4" in pol.describe() and str(stats) in pol.describe()
        np.testing.assert_allclose(pol.predict(obs), expect, atol=1e-6)
    assert load_policy(run, env_id="Ant-v5", best=True).path == run / "best_model.zip"
    # `show` with best_model.zip beside the final model
    assert policies_main(["show", str(run), "--env", "Ant-v5"]) == 0
    shown = capsys.readouterr().out
    assert f"zip: {run / 'Ant-v4.zip'}" in shown and f"vecnormalize: {stats}" in shown
    assert (
        policies_main(["show", str(root), "--env", "Ant-v5"]) == 0
    )  # the only algo there is picked


@pytest.mark.slow
def test_zoo_run_without_its_statistics_is_an_error(zoo_v4_run, tmp_path, capsys):
    import shutil

    _, run = zoo_v4_run
    copy = tmp_path / "ppo" / "Ant-v4_1"
    shutil.copytree(run, copy)
    (copy / "Ant-v4" / "vecnormalize.pkl").unlink()
    with pytest.raises(FileNotFoundError, match="normalize: True"):
        load_policy(copy, env_id="Ant-v5")
    assert policies_main(["show", str(copy)]) == 2
    assert capsys.readouterr().err.startswith("error: ")


def test_loader_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_policy(tmp_path / "missing.zip")
    with pytest.raises(FileNotFoundError, match="zip"):
        load_policy(tmp_path)


def test_hub_offline_error(tmp_path, monkeypatch, capsys):
    with pytest.raises(HubUnavailableError) as e:
        download_from_hub("sac", "Ant-v5", tmp_path, endpoint="http://127.0.0.1:9", timeout=1.0)
    msg = str(e.value)
    assert "sb3/sac-Ant-v5" in msg
    assert str(tmp_path / "sac" / "Ant-v5_1" / "Ant-v5.zip") in msg and "load_policy" in msg
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(HubUnavailableError, match="cannot reach"):
        download_from_hub("sac", "Ant-v5", tmp_path)
    with pytest.raises(ValueError, match="algo"):
        download_from_hub("nope", "Ant-v5", tmp_path)
    # the CLI reports the same message and exits with 2
    assert (
        policies_main(["download", "--algo", "sac", "--env", "Ant-v5", "--folder", str(tmp_path)])
        == 2
    )
    assert "cannot reach" in capsys.readouterr().err


@pytest.mark.slow
def test_policy_spectrum_of_tiny_policy(tiny_sac):
    root, _, _ = tiny_sac
    pol = load_policy(root / "plain")
    spec = policy_spectrum(pol, seeds=[0, 1, 2], max_steps=150, nperseg=64)
    assert spec.freqs.shape == (33,) and spec.psd_joint.shape == (33, 1)
    assert spec.dt == pytest.approx(0.05) and spec.seeds == [0, 1, 2]
    np.testing.assert_allclose(spec.psd, spec.psd_joint.mean(axis=1))
    with pytest.raises(ValueError, match="nperseg"):
        policy_spectrum(pol, seeds=2, max_steps=20, nperseg=64)
    with pytest.raises(ValueError, match="nperseg"):
        policy_spectrum(pol, seeds=2, max_steps=20, nperseg="big")
    assert policy_spectrum(pol, seeds=2, max_steps=100, nperseg="auto").nperseg == 64
    with pytest.raises(ValueError, match="observations of shape"):
        policy_spectrum(pol, env_id="InvertedPendulum-v5", seeds=1, max_steps=70, nperseg=64)


@pytest.mark.slow
def test_cli_end_to_end(tiny_sac, tmp_path):
    root, _, _ = tiny_sac
    out = tmp_path / "res"
    fig = tmp_path / "fig.png"
    readme = tmp_path / "section.md"
    rc = fit_main(
        [
            "--env",
            "Pendulum-v1",
            "--policy",
            str(root / "plain"),
            "--seeds",
            "3",
            "--max-steps",
            "128",
            "--nperseg",
            "64",
            "--max-order",
            "4",
            "--out",
            str(out),
            "--figure",
            str(fig),
            "--readme",
            str(readme),
            "--bootstrap",
            "4",
            "--bootstrap-seed",
            "7",
            "--no-progress",
        ]
    )
    assert rc == 0
    with open(out / "fits.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["norm"], r["family"]) for r in rows] == [
        (n, f) for n in ("log", "linear") for f in ("white", "colored", "lowpass")
    ]
    for norm in ("log", "linear"):
        res = {r["family"]: float(r["residual_rms"]) for r in rows if r["norm"] == norm}
        assert all(np.isfinite(v) and v >= 0 for v in res.values())
        # white is nested in colored (beta=0), so colored can never fit worse
        assert res["colored"] <= res["white"] + 1e-9
    assert all(1 <= int(r["order"]) <= 4 for r in rows if r["family"] == "lowpass")
    data = json.loads((out / "fits.json").read_text())
    assert data["settings"]["seeds"] == 3 and data["settings"]["norms"] == ["log", "linear"]
    from experiments.platform import platform_key

    assert (
        data["settings"]["platform"] == platform_key()
    )  # a fit's roll-outs reproduce only on their platform
    assert {k: len(v) for k, v in data["lowpass_per_order"]["plain"].items()} == {
        "log": 4,
        "linear": 4,
    }
    assert [(v["env"], v["agent"], v["norm"]) for v in data["verdicts"]] == [
        ("Pendulum-v1", "plain", "log"),
        ("Pendulum-v1", "plain", "linear"),
    ]
    with open(out / "spectra.csv") as f:
        spec = list(csv.DictReader(f))
    assert {(r["series"], r["norm"]) for r in spec} == {("policy", "")} | {
        (f, n) for f in ("white", "colored", "lowpass") for n in ("log", "linear")
    }
    assert fig.stat().st_size > 1000
    text = readme.read_text()
    assert str(fig) in text and "| Pendulum-v1 | plain | log | lowpass |" in text
    assert (
        "| Pendulum-v1 | plain | linear |" in text and "Across agents" not in text
    )  # one agent: no summary
    boot = data["bootstrap"]
    assert [(b["agent"], b["norm"], b["n_boot"], b["seed"], b["episodes"]) for b in boot] == [
        ("plain", n, 4, 7, 3) for n in ("log", "linear")
    ]
    for b in boot:
        assert b["lowpass_vs_colored_ci"][0] <= b["lowpass_vs_colored_ci"][1]
        assert sum(b["best_share"].values()) == pytest.approx(1.0)
        v = next(v for v in data["verdicts"] if v["norm"] == b["norm"])
        lo, hi = b["lowpass_vs_colored_ci"]
        assert f"| {v['lowpass_vs_colored']:.3f} [{lo:.3f}, {hi:.3f}] |" in text
    assert "4 bootstrap resamples" in text
    assert f"Rolled out on {platform_key()} ({data['settings']['date']})" in text
    with pytest.raises(SystemExit) as e:
        fit_main(["--env", "Pendulum-v1", "--policy", str(root / "plain"), "--bootstrap", "-1"])
    assert e.value.code == 2


@pytest.mark.slow
def test_several_agents_of_one_env_fit_side_by_side(tiny_sac, tmp_path, capsys):
    """Two agents of Pendulum-v1 (the plain and the rl-zoo3 copy of one run), their env read from
    each policy: every output is per agent, each agent's fit is its fit alone, and the summary
    across agents counts the per-agent verdicts."""
    import shutil
    from collections import Counter

    root, _, _ = tiny_sac
    zoo_run = root / "zoo" / "sac" / "Pendulum-v1_1"
    common = [
        "--seeds",
        "3",
        "--max-steps",
        "128",
        "--nperseg",
        "64",
        "--max-order",
        "3",
        "--bootstrap",
        "2",
        "--no-progress",
    ]

    def fit(name, *args):
        return fit_main(
            [
                *args,
                *common,
                "--out",
                str(tmp_path / name),
                "--figure",
                str(tmp_path / f"{name}.png"),
                "--readme",
                str(tmp_path / f"{name}.md"),
            ]
        )

    assert fit("both", "--policy", str(root / "plain"), str(zoo_run)) == 0
    data = json.loads((tmp_path / "both" / "fits.json").read_text())
    agents = ["plain", "Pendulum-v1_1"]
    assert [(v["env"], v["agent"], v["norm"]) for v in data["verdicts"]] == [
        ("Pendulum-v1", a, n) for a in agents for n in ("log", "linear")
    ]
    assert list(data["lowpass_per_order"]) == agents
    assert fit("alone", "--env", "Pendulum-v1", "--policy", str(zoo_run)) == 0
    alone = json.loads((tmp_path / "alone" / "fits.json").read_text())["fits"]
    side = [r for r in data["fits"] if r["agent"] == "Pendulum-v1_1"]
    assert len(side) == len(alone) == 6
    for a, b in zip(alone, side):
        for k in (
            "norm",
            "family",
            "sigma",
            "beta",
            "cutoff_hz",
            "order",
            "residual_l2",
            "episodes",
        ):
            assert a[k] == b[k], k
    for summary in data["across_agents"]:
        mine = [v for v in data["verdicts"] if v["norm"] == summary["norm"]]
        assert summary["env"] == "Pendulum-v1" and summary["agents"] == 2
        assert summary["best"] == {
            f: Counter(v["best"] for v in mine)[f] for f in ("white", "colored", "lowpass")
        }
        ratios = [v["lowpass_vs_colored"] for v in mine]
        assert (summary["lowpass_vs_colored_min"], summary["lowpass_vs_colored_max"]) == (
            min(ratios),
            max(ratios),
        )
    with open(tmp_path / "both" / "spectra.csv") as f:
        assert {r["agent"] for r in csv.DictReader(f)} == set(agents)
    text = (tmp_path / "both.md").read_text()
    assert "Across agents" in text and "| Pendulum-v1 | log | 2 |" in text
    assert (
        "| Pendulum-v1 | plain | SAC |" in text and "| Pendulum-v1 | Pendulum-v1_1 | SAC |" in text
    )
    # two agents of one name, and --env not one per --policy, are user errors
    shutil.copytree(root / "plain", tmp_path / "copy" / "plain")
    capsys.readouterr()
    assert fit("dup", "--policy", str(root / "plain"), str(tmp_path / "copy" / "plain")) == 2
    assert "two agents named 'plain'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        fit("mismatch", "--env", "Pendulum-v1", "--policy", str(root / "plain"), str(zoo_run))
    assert e.value.code == 2 and "one env per policy" in capsys.readouterr().err
    from spectral.fit import run

    with pytest.raises(ValueError, match="both empty"):
        run(None, None, out=tmp_path / "none")
    with pytest.raises(ValueError, match="neither env nor policy"):
        run([None, None], [str(root / "plain"), None], out=tmp_path / "none")
    with pytest.raises(ValueError, match="nperseg has 3 entries but there are 2 agents"):
        run(None, [str(root / "plain"), str(zoo_run)], nperseg=[64, 64, 64], out=tmp_path / "none")


@pytest.mark.slow
def test_cli_log_root_with_algo(tiny_sac, tmp_path, capsys):
    """``--policy <zoo log root> --algo``: the latest run of the env; user errors print
    ``error:`` and exit 2."""
    root, _, _ = tiny_sac
    (root / "zoo" / "td3").mkdir(exist_ok=True)  # a second algorithm: --algo is needed
    common = [
        "--env",
        "Pendulum-v1",
        "--seeds",
        "2",
        "--max-steps",
        "64",
        "--nperseg",
        "32",
        "--max-order",
        "2",
        "--out",
        str(tmp_path),
        "--figure",
        str(tmp_path / "f.png"),
        "--bootstrap",
        "0",
        "--no-progress",
    ]
    assert fit_main([*common, "--policy", str(root / "zoo")]) == 2
    assert "pass algo= (--algo)" in capsys.readouterr().err
    assert fit_main([*common, "--policy", str(root / "zoo"), "--algo", "sac"]) == 0
    assert "sac" in capsys.readouterr().out.lower()
    fits = json.loads((tmp_path / "fits.json").read_text())["fits"]
    assert fits[0]["policy"] == str(root / "zoo" / "sac" / "Pendulum-v1_1" / "Pendulum-v1.zip")
    assert fit_main([*common, "--policy", str(tmp_path / "missing")]) == 2
    assert fit_main([*common[:1], "NoSuchEnv-v0", *common[2:]]) == 2
    err = capsys.readouterr().err
    assert "error: policy path" in err and "error: --env NoSuchEnv-v0" in err


@pytest.mark.slow
@pytest.mark.parametrize("env_id,algo", [("Ant-v5", "sac"), ("Humanoid-v5", "tqc")])
def test_packaged_policies(env_id, algo):
    """The default policy of each env (``--env`` without ``--policy``) is its best-trained agent."""
    from spectral.policies import packaged_policy_path

    folder = packaged_policy_path(env_id)
    meta = json.loads((folder / f"{env_id}.json").read_text())
    assert meta["algo"] == algo and meta["env_id"] == env_id and not meta.get("not_trained_further")
    assert meta["steps"] > 10000 and meta["wall_time_s"] > 0
    # a run still training (spectral.train --resume) is committed at a checkpoint, evaluated
    # at its end
    assert meta.get("checkpoint") or "eval_return_mean" in meta
    assert (folder / f"{env_id}.zip").stat().st_size < 10 * 2**20
    pol = load_policy(folder)
    obs_dim = pol.model.observation_space.shape[0]
    act = pol.predict(np.zeros((2, obs_dim)))
    assert act.shape == (2, pol.model.action_space.shape[0])


@pytest.mark.slow
def test_cli_on_packaged_policy(tmp_path):
    """Default policy lookup (no --policy): the committed Ant-v5 agent, 2 short episodes."""
    out = tmp_path / "res"
    assert (
        fit_main(
            [
                "--env",
                "Ant-v5",
                "--seeds",
                "2",
                "--max-steps",
                "64",
                "--nperseg",
                "32",
                "--max-order",
                "3",
                "--out",
                str(out),
                "--figure",
                str(tmp_path / "f.png"),
                "--bootstrap",
                "0",
                "--no-progress",
            ]
        )
        == 0
    )
    rows = json.loads((out / "fits.json").read_text())["fits"]
    assert rows[0]["policy"].endswith("Ant-v5.zip") and rows[0]["train_steps"] > 10000
    assert rows[0]["episodes"] + rows[0]["skipped_episodes"] == 2 and rows[0]["nperseg"] == 32
    with pytest.raises(
        FileNotFoundError, match=r"'Hopper-v5': no packaged policy; envs with one: .*'Humanoid-v5'"
    ):
        from spectral.policies import packaged_policy_path

        packaged_policy_path("Hopper-v5")


@pytest.mark.slow
def test_evaluate_cli_repeats_the_training_runs_own_evaluation(tmp_path, capsys):
    """``spectral.policies evaluate`` on a PPO Ant agent (zip + VecNormalize statistics, loaded from
    disk) gives, episode for episode, the returns its training run measured from the model in memory
    at the end of training (``eval_returns`` in its json): the loader rebuilds the same agent. Both
    run here, so this holds on any platform; the record names the platform it ran on."""
    from experiments.platform import platform_key

    meta = train(
        "ppo",
        "Ant-v5",
        steps=64,
        seed=3,
        out=tmp_path / "ppo",
        eval_episodes=2,
        progress=False,
        overrides={"n_steps": 64, "batch_size": 64, "n_epochs": 1},
    )
    assert meta["evaluations"][-1]["platform"] == platform_key()
    assert policies_main(["evaluate", str(tmp_path / "ppo"), "--episodes", "2", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["train_steps"] == meta["steps"] == 64 and res["eval_episodes"] == 2
    # regression: --seed defaulted to 0, not the agent's training seed, so a seed-1 agent was
    # evaluated on other episodes than its training run's (and recorded with seed 0)
    assert res["seed"] == 3
    np.testing.assert_allclose(res["eval_returns"], meta["eval_returns"], rtol=1e-9)
    assert (
        policies_main(
            ["evaluate", str(tmp_path / "ppo"), "--episodes", "2", "--seed", "0", "--json"]
        )
        == 0
    )
    other = json.loads(capsys.readouterr().out)
    assert other["seed"] == 0 and other["eval_returns"] != res["eval_returns"]


@pytest.mark.slow
def test_evaluate_cli_repeats_the_committed_ppo_record(capsys):
    """The same on the committed PPO Ant agent at 1M steps, against its training run's record: an
    evaluation reproduces only on the platform that recorded it, so this runs on that platform."""
    from experiments.platform import platform_key

    folder = PACKAGE_POLICIES / "Ant-v5-ppo"
    meta = json.loads((folder / "Ant-v5.json").read_text())
    assert meta["algo"] == "ppo" and (folder / "vecnormalize.pkl").is_file()
    n = 2
    assert policies_main(["evaluate", str(folder / "missing.zip")]) == 2
    assert capsys.readouterr().err.startswith("error: ")
    with pytest.raises(SystemExit):
        policies_main(["evaluate", str(folder), "--episodes", "0"])
    assert "--episodes=0 must be >= 1" in capsys.readouterr().err
    mine = [
        e
        for e in meta["evaluations"]
        if e.get("platform") == platform_key() and e["steps"] == meta["steps"]
    ]
    if not mine:
        pytest.skip(
            "the record's evaluations ran on "
            f"{sorted({e.get('platform') for e in meta['evaluations']})}, "
            f"running on {platform_key()!r}"
        )
    assert policies_main(["evaluate", str(folder), "--episodes", str(n), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["train_steps"] == meta["steps"] and res["eval_episodes"] == n
    np.testing.assert_allclose(res["eval_returns"], mine[0]["returns"][:n], rtol=1e-9)


def test_policy_table_rows_from_the_json_records_and_the_zoo_results(tmp_path):
    import json

    from spectral.policies import ZOO_PUBLISHED, policy_table, record_evaluation

    zoo = {(z["algo"], z["env"]): z for z in json.loads(ZOO_PUBLISHED.read_text())["entries"]}
    done, going = tmp_path / "a-sac", tmp_path / "h-ppo"
    for d, meta in (
        (
            done,
            {
                "algo": "sac",
                "env_id": "Ant-v5",
                "steps": 1000,
                "steps_requested": 1000,
                "wall_time_s": 7200.0,
                "eval_episodes": 5,
                "eval_return_mean": 1234.4,
                "eval_return_std": 56.6,
                "eval_length_mean": 900.0,
                "resumes": [
                    {"replay_buffer": "loaded (9 transitions)"},
                    {"replay_buffer": "missing; refilled with 5 transitions"},
                ],
            },
        ),
        (
            going,
            {
                "algo": "ppo",
                "env_id": "Humanoid-v5",
                "steps": 300,
                "steps_requested": 1000,
                "wall_time_s": 1800.0,
                "checkpoint": True,
            },
        ),
    ):
        d.mkdir()
        (d / f"{meta['env_id']}.zip").write_bytes(b"")
        (d / f"{meta['env_id']}.json").write_text(json.dumps(meta))
    (tmp_path / "not-a-policy").mkdir()
    res = {
        "eval_episodes": 3,
        "eval_return_mean": 10.0,
        "eval_return_std": 1.0,
        "eval_length_mean": 5.0,
        "eval_returns": [9.0, 10.0, 11.0],
    }
    record_evaluation(
        going / "Humanoid-v5.json", res, steps=200, seed=0, by="test"
    )  # at older steps
    lines = policy_table(tmp_path).splitlines()
    assert len(lines) == 4
    z = zoo["sac", "Ant-v3"]
    assert lines[2] == (
        f"| `a-sac` | SAC | Ant-v5 | 1,000 of 1,000 | 2.0 h | 2 (1) | 1234 +- 57 (5) | "
        f"{z['mean_reward']:.0f} +- {z['std_reward']:.0f} (Ant-v3, 1,000,000 steps) |"
    )
    # 300 steps in 0.5 h: the 700 left take 700 / 600 h at that rate
    assert lines[3] == (
        "| `h-ppo` | PPO | Humanoid-v5 | 300 of 1,000 "
        "(unfinished; about 1.2 h left at its rate so far) "
        "| 0.5 h | 0 (0) | "
        "not evaluated at these steps | none published |"
    )
    record_evaluation(going / "Humanoid-v5.json", res, steps=300, seed=0, by="test")
    assert "| 10 +- 1 (3) |" in policy_table(tmp_path).splitlines()[3]
    # a record marked as not trained further (a snapshot) says why instead of the time left
    meta = json.loads((going / "Humanoid-v5.json").read_text())
    (going / "Humanoid-v5.json").write_text(
        json.dumps({**meta, "not_trained_further": "a snapshot"})
    )
    assert (
        "| 300 of 1,000 (unfinished; not trained further: a snapshot) |"
        in policy_table(tmp_path).splitlines()[3]
    )
    with pytest.raises(FileNotFoundError, match="meta_json"):
        record_evaluation(tmp_path / "none.json", res, steps=1, seed=0, by="test")


def test_spectral_page_policies_table_is_the_committed_records():
    """The spectral results page's table of trained policies is what ``python -m spectral.policies
    table`` makes of the committed ``<env>.json`` files (regenerate with ``python docs/generate.py``
    after a checkpoint)."""
    import os

    from spectral.policies import PACKAGE_POLICIES, policy_table

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    text = open(os.path.join(root, "docs", "results", "spectral.md")).read()
    assert "## The policies\n\n" + policy_table(PACKAGE_POLICIES) in text, (
        "docs/results/spectral.md is stale: python docs/generate.py"
    )


def test_spectral_page_carries_the_committed_fit():
    """The spectral results page carries exactly what the committed ``spectral/results/fits.json``
    renders to (:func:`spectral.report.section_from_fits`): rerun the fit command it names after
    changing the fit, then ``python docs/generate.py``."""
    import os

    from spectral.report import section_from_fits

    root = Path(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    snippet = section_from_fits(root / "spectral" / "results" / "fits.json").split("\n", 2)[2]
    text = (root / "docs" / "results" / "spectral.md").read_text()
    body = snippet.replace("](docs/figures/", "](../figures/").strip("\n")
    assert body.split("\n", 1)[0] in text and body.rsplit("\n", 1)[-1] in text
    for line in body.splitlines():
        if line.startswith("| "):
            assert line in text, (
                f"docs/results/spectral.md is stale: python docs/generate.py ({line[:60]})"
            )
    data = json.loads((root / "spectral" / "results" / "fits.json").read_text())
    assert (root / data["settings"]["figure"]).is_file()


def _policy_folder(root, name, meta):
    import json

    d = root / name
    d.mkdir()
    (d / f"{meta['env_id']}.zip").write_bytes(b"")
    (d / f"{meta['env_id']}.json").write_text(json.dumps(meta))
    return d


def test_learning_curves_take_each_step_counts_largest_evaluation_and_skip_snapshots(
    tmp_path, capsys
):
    import json

    from spectral.curves import (
        HISTORY_MARKERS,
        history_table,
        learning_curves,
        plot_learning_curves,
    )
    from spectral.policies import ZOO_PUBLISHED, main

    def ev(steps, episodes, mean, std):
        return {
            "steps": steps,
            "episodes": episodes,
            "seed": 0,
            "return_mean": mean,
            "return_std": std,
        }

    _policy_folder(
        tmp_path,
        "a-sac",
        {
            "algo": "sac",
            "env_id": "Ant-v5",
            "steps": 2_000_000,
            "steps_requested": 2_000_000,
            "resumes": [
                {"at_steps": 60_000, "replay_buffer": "missing; refilled with 5 transitions"},
                {"at_steps": 80_000, "replay_buffer": "loaded (9 transitions)"},
            ],
            # unsorted, and at 2M a 5-episode and a 10-episode evaluation: the 10-episode one is
            # the point
            "evaluations": [
                ev(2_000_000, 5, 900.0, 10.0),
                ev(1_600, 5, 12.4, 3.6),
                {**ev(2_000_000, 10, 1000.4, 20.6), "length_mean": 999.6},
            ],
        },
    )
    _policy_folder(
        tmp_path,
        "a-sac-1k",
        {
            "algo": "sac",
            "env_id": "Ant-v5",
            "steps": 1_600,
            "steps_requested": 2_000_000,
            "not_trained_further": "a snapshot",
            "evaluations": [ev(1_600, 5, 12.4, 3.6)],
        },
    )
    _policy_folder(
        tmp_path,
        "h-ppo",
        {"algo": "ppo", "env_id": "Humanoid-v5", "steps": 1_001_472, "steps_requested": 10_000_000},
    )
    (tmp_path / "not-a-policy").mkdir()
    curves = learning_curves(tmp_path)
    assert [c["policy"] for c in curves] == ["a-sac", "h-ppo"]
    a = curves[0]
    assert [
        (p["steps"], p["episodes"], p["return_mean"], p["length_mean"]) for p in a["points"]
    ] == [(1_600, 5, 12.4, None), (2_000_000, 10, 1000.4, 999.6)]
    assert a["refills"] == [60_000]
    zoo = {(z["algo"], z["env"]): z for z in json.loads(ZOO_PUBLISHED.read_text())["entries"]}[
        "sac", "Ant-v3"
    ]
    assert a["zoo"] == zoo and curves[1]["zoo"] is None and curves[1]["points"] == []
    lines = history_table(tmp_path).splitlines()
    assert lines[2] == (
        f"| `a-sac` (SAC) | 2k: 12 +- 4 (5); 2M: 1000 +- 21 (10, 1000 steps) "
        f"(replay buffer refilled at 60k) | "
        f"{zoo['mean_reward']:.0f} +- {zoo['std_reward']:.0f} at 1M (Ant-v3) |"
    )
    assert lines[3] == "| `h-ppo` (PPO) | not evaluated | none published |"

    png = tmp_path / "fig" / "curves.png"
    plot_learning_curves(curves, png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    with pytest.raises(ValueError, match="curves is empty"):
        plot_learning_curves([], png)
    with pytest.raises(FileNotFoundError, match="root="):
        learning_curves(tmp_path / "missing")

    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{HISTORY_MARKERS[0]}\nold\n{HISTORY_MARKERS[1]}\noutro\n")
    assert main(["curves", str(tmp_path), "--readme", str(readme)]) == 0
    assert (
        readme.read_text()
        == f"intro\n{HISTORY_MARKERS[0]}\n{history_table(tmp_path)}{HISTORY_MARKERS[1]}\noutro\n"
    )
    assert main(["curves", str(tmp_path), "--readme", str(readme)]) == 0
    assert capsys.readouterr().out.endswith("already up to date\n")
    readme.write_text("no markers\n")
    assert main(["curves", str(tmp_path), "--readme", str(readme)]) == 2
    assert "has no markers" in capsys.readouterr().err


def test_spectral_page_evaluation_history_is_the_committed_records():
    """The spectral results page's evaluation history is what ``spectral.curves.history_table``
    makes of the committed ``<env>.json`` files (``python docs/generate.py`` writes it)."""
    import os

    from spectral.curves import history_table
    from spectral.policies import PACKAGE_POLICIES

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    text = open(os.path.join(root, "docs", "results", "spectral.md")).read()
    assert "## Evaluation history\n" in text, (
        "docs/results/spectral.md lacks its evaluation history"
    )
    block = text.split("## Evaluation history\n", 1)[1].split("\n## ", 1)[0].split("![", 1)[0]
    assert block.strip() == history_table(PACKAGE_POLICIES).strip(), (
        "docs/results/spectral.md evaluation history is stale: python docs/generate.py"
    )


def test_write_readme_splices_between_markers_and_never_overwrites_a_foreign_file(tmp_path):
    """``--readme`` puts the snippet between the markers of a marked file (the rest untouched),
    writes a new file or an earlier snippet whole, and refuses an unmarked file of other text, or
    a file with one marker, before any roll-out."""
    import os

    from spectral.fit import run
    from spectral.report import README_MARKERS, section_from_fits, write_readme

    fits = (
        Path(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        / "spectral"
        / "results"
        / "fits.json"
    )
    snippet = section_from_fits(fits)
    start, end = README_MARKERS
    marked = tmp_path / "README.md"
    marked.write_text(
        f"# title\n\n### Policy action spectra (`spectral`)\n\n{start}\nold table\n{end}\n\nprose\n"
    )
    assert write_readme(marked, fits) is True
    assert marked.read_text() == (
        f"# title\n\n### Policy action spectra (`spectral`)\n\n{start}\n"
        + snippet.split("\n", 2)[2]
        + f"{end}\n\nprose\n"
    )
    assert write_readme(marked, fits) is False  # unchanged the second time

    new = tmp_path / "section.md"
    assert write_readme(new, fits) is True and new.read_text() == snippet
    new.write_text(snippet.replace("| log |", "| LOG |"))  # an earlier snippet is overwritten
    assert write_readme(new, fits) is True and new.read_text() == snippet

    foreign = tmp_path / "notes.md"
    foreign.write_text("my notes\n")
    with pytest.raises(ValueError, match="has no markers"):
        write_readme(foreign, fits)
    for text, what in [
        (f"a\n{start}\nb\n", "only the start"),
        (f"a\n{end}\nb\n", "only the end"),
        (f"{end}\nb\n{start}\n", "the end only before the start"),
    ]:
        foreign.write_text(text)
        with pytest.raises(ValueError, match=what):
            write_readme(foreign, fits)
        assert foreign.read_text() == text
    # checked before the policies are loaded and rolled out (this policy does not exist)
    with pytest.raises(ValueError, match="the end only before the start"):
        run(
            ["Pendulum-v1"],
            [str(tmp_path / "no-such-policy")],
            readme=foreign,
            figure=None,
            out=tmp_path / "o",
        )
