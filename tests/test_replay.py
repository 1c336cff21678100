"""``python -m experiments replay``: committed rows re-run from their recorded parameters.

The reference is the study itself: a smoothness study run with ``store_actions`` writes every
episode's controls; replaying a copy of its folder without those files must give the same
returns and write byte-equal controls, and a tampered return must be reported and write nothing.
"""

import os
import shutil

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("optuna")

from experiments.cli import main  # noqa: E402
from experiments.replay import replay_folder, select_rows  # noqa: E402
from experiments.runner import run_study  # noqa: E402

PEND = ["Pendulum-torch"]


@pytest.fixture(scope="module")
def smoothness_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smooth")
    run_study(
        "smoothness", "smoke", envs=PEND, out=str(out), progress=False, overrides={"eval_seeds": 2}
    )
    return out


def _copy_without_actions(src, dst):
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("actions", "optuna.db*"))
    assert not (dst / "actions").exists()
    return dst


def test_replay_reproduces_returns_and_writes_the_studys_own_controls(smoothness_run, tmp_path):
    folder = _copy_without_actions(smoothness_run, tmp_path / "copy")
    done = replay_folder(str(folder), store_actions=True, progress=False)
    df = pd.read_csv(folder / "results.csv")
    assert len(done) == df.method.nunique()  # lowest seed: one episode per method
    for r in done:
        assert r.matches and r.seed == 0
        assert r.replayed == pytest.approx(r.committed, rel=1e-12)
        ref = np.load(smoothness_run / "actions" / os.path.basename(r.actions_path))
        got = np.load(r.actions_path)
        assert got.dtype == ref.dtype == np.float32 and np.array_equal(got, ref)


def test_replay_all_rows_and_filters(smoothness_run):
    df = pd.read_csv(smoothness_run / "results.csv")
    assert len(select_rows(df, "all")) == len(df) == 2 * df.method.nunique()
    one = select_rows(df, "all", methods=["LP-MPPI"])
    assert set(one.method) == {"LP-MPPI"} and sorted(one.seed) == [0, 1]
    with pytest.raises(ValueError, match=r"method \['nope'\] not in the results"):
        select_rows(df, methods=["nope"])
    with pytest.raises(ValueError, match="select must be one of"):
        select_rows(df, "first")


def test_a_changed_return_is_reported_and_writes_nothing(smoothness_run, tmp_path, capsys):
    folder = _copy_without_actions(smoothness_run, tmp_path / "tampered")
    df = pd.read_csv(folder / "results.csv")
    df.loc[(df.method == "MPPI") & (df.seed == 0), "return"] += 1.0
    df.to_csv(folder / "results.csv", index=False)
    assert (
        main(
            [
                "replay",
                str(folder),
                "--method",
                "MPPI",
                "LP-MPPI",
                "--store-actions",
                "--no-progress",
            ]
        )
        == 1
    )
    out = capsys.readouterr()
    assert "DIFF Pendulum-torch MPPI" in out.out and "ok   Pendulum-torch LP-MPPI" in out.out
    assert "1 of 2 episodes reproduce" in out.err
    assert sorted(os.listdir(folder / "actions")) == [
        "Pendulum-torch__LP-MPPI__H10__N10__seed0.npy"
    ]


def test_replay_refuses_what_it_cannot_replay(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "missing")]) == 2
    assert "holds no results.csv" in capsys.readouterr().err
    (tmp_path / "results.csv").write_text("env,method\nx,y\n")
    assert main(["replay", str(tmp_path)]) == 2
    assert "lacks the columns" in capsys.readouterr().err
    with pytest.raises(ValueError, match="rel must be a finite number > 0"):
        replay_folder(str(tmp_path), rel=0.0)


def test_rows_record_this_platform_and_legacy_rows_get_the_documented_one(smoothness_run):
    from experiments.platform import LEGACY_PLATFORM, platform_key
    from experiments.replay import row_platform

    df = pd.read_csv(smoothness_run / "results.csv")
    assert (df.platform == platform_key()).all()
    assert platform_key().split(", ")[1].startswith("torch ") and "mujoco " in platform_key()
    assert row_platform(df.drop(columns="platform").iloc[0]) == LEGACY_PLATFORM


def test_update_re_evaluates_the_folder_as_recorded_on_another_platform(smoothness_run, tmp_path):
    import json

    folder = _copy_without_actions(smoothness_run, tmp_path / "other")
    df = pd.read_csv(folder / "results.csv")
    truth = df.copy()
    df["platform"] = "SomeVendor AVX9, torch 0.0, mujoco 0.0"
    df["return"] += 5.0  # what the other platform measured
    df["ms_per_step"] = -1.0
    df.to_csv(folder / "results.csv", index=False)
    with pytest.raises(ValueError, match="update=True re-evaluates the whole folder"):
        replay_folder(str(folder), "lowest-seed", update=True, progress=False)
    done = replay_folder(str(folder), "all", store_actions=True, update=True, progress=False)
    assert len(done) == len(truth) and not any(r.matches or r.same_platform for r in done)
    new = pd.read_csv(folder / "results.csv")
    assert np.array_equal(new["return"].to_numpy(), truth["return"].to_numpy())
    assert np.allclose(new.mssd, truth.mssd, rtol=1e-12) and (new.ms_per_step > 0).all()
    assert (new.platform == truth.platform).all()
    assert len(os.listdir(folder / "actions")) == len(truth)
    record = json.loads((folder / "config.json").read_text())["reevaluated"][-1]
    assert record["episodes"] == len(truth) and record["returns_changed"] == len(truth)
    assert record["previous_platforms"] == ["SomeVendor AVX9, torch 0.0, mujoco 0.0"]
    # and now the folder replays as it is
    assert all(r.matches and r.same_platform for r in replay_folder(str(folder), progress=False))
