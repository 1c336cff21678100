"""Reports render from small fixture tables; numbers match hand computations."""

import json
import os
import re

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("matplotlib")

from experiments.report import improvement_pct, markdown_table, render_report, reward_grid  # noqa: E402
from experiments.studies.overhead import summarize  # noqa: E402

# Mean returns per (method, H, N) of the fixture; two seeds at mean +- 1.
MEANS = {
    "LP-MPPI": {(5, 10): -50.0, (5, 30): -40.0, (10, 10): -30.0, (10, 30): -20.0},
    "MPPI": {(5, 10): -100.0, (5, 30): -40.0, (10, 10): -25.0, (10, 30): -40.0},
    "ColoredMPPI": {(5, 10): -60.0, (5, 30): -50.0, (10, 10): -30.0, (10, 30): -10.0},
}


def _write(folder, study, df=None, files=None):
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "config.json"), "w") as f:
        json.dump({"study": study, "preset": "smoke", "config": {}}, f)
    if df is not None:
        df.to_csv(os.path.join(folder, files or "results.csv"), index=False)


def _gym_table():
    rows = []
    for m, cells in MEANS.items():
        for (h, n), mean in cells.items():
            for seed, d in enumerate((-1.0, 1.0)):
                rows.append(
                    dict(
                        study="gym",
                        env="Toy-v0",
                        method=m,
                        horizon=h,
                        num_samples=n,
                        seed=seed,
                        episode=seed,
                        **{"return": mean + d},
                        mssd=0.1,
                        msgfd=0.01,
                        ms_per_step=1.0,
                    )
                )
    return pd.DataFrame(rows)


def _md_grid(text, title):
    """Parse the Markdown table following ``title`` into {(H, N): value}."""
    rest = text.split(title, 1)[1]
    block = rest[rest.index("\n|") + 1 :].split("\n\n")[0].strip().splitlines()
    cols = [int(c) for c in block[0].strip("|").split("|")[1:]]
    out = {}
    for line in block[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        for n, v in zip(cols, cells[1:]):
            out[(int(cells[0]), n)] = float(v)
    return out


def test_gym_report_heatmaps_and_improvements(tmp_path):
    df = _gym_table()
    _write(tmp_path / "gym", "gym", df)
    files = render_report(str(tmp_path / "gym"))
    png, md = files
    assert os.path.getsize(png) > 10_000
    text = open(md).read()
    ref = _md_grid(text, "LP-MPPI mean return (rows H, columns N):")
    assert ref == pytest.approx(MEANS["LP-MPPI"], rel=1e-3)
    for base in ("MPPI", "ColoredMPPI"):
        got = _md_grid(text, f"Improvement over {base} [%]")
        want = {k: 100 * (MEANS["LP-MPPI"][k] - v) / abs(v) for k, v in MEANS[base].items()}
        assert got == pytest.approx(want, rel=1e-3, abs=1e-3)
    # Hand values: -50 vs -100 is +50 %, -30 vs -25 is -20 %, -20 vs -10 is -100 %.
    assert _md_grid(text, "Improvement over MPPI [%]")[(5, 10)] == pytest.approx(50.0)
    assert _md_grid(text, "Improvement over MPPI [%]")[(10, 10)] == pytest.approx(-20.0)
    assert _md_grid(text, "Improvement over ColoredMPPI [%]")[(10, 30)] == pytest.approx(-100.0)
    assert "mean +" in text or "mean -" in text


def test_reward_grid_and_improvement_pct():
    g = reward_grid(_gym_table(), "Toy-v0", "MPPI")
    assert list(g.index) == [5, 10] and list(g.columns) == [10, 30]
    assert g.loc[5, 10] == -100.0 and g.loc[10, 30] == -40.0
    imp = improvement_pct(pd.Series([-50.0, 12.0]), pd.Series([-100.0, 10.0]))
    assert list(imp) == pytest.approx([50.0, 20.0])


def test_smoothness_report_table_and_figure(tmp_path):
    rng = np.random.default_rng(0)
    rows = []
    os.makedirs(tmp_path / "actions")
    for m, mssd in (("MPPI", [2.0, 4.0]), ("LP-MPPI", [0.3, 0.5])):
        for seed in range(2):
            rows.append(
                dict(
                    env="Toy-v0",
                    method=m,
                    horizon=15,
                    num_samples=100,
                    seed=seed,
                    **{"return": -1.0},
                    mssd=mssd[seed],
                    msgfd=mssd[seed] / 10,
                )
            )
            np.save(
                tmp_path / "actions" / f"Toy-v0__{m}__H15__N100__seed{seed}.npy",
                rng.uniform(-1, 1, (40, 3)),
            )
    _write(tmp_path, "smoothness", pd.DataFrame(rows))
    files = render_report(str(tmp_path), str(tmp_path / "rep"))
    text = open(files[0]).read()
    # MPPI over LP-MPPI: 3 / 0.4 = 7.5; the paired resamples of 2 seeds give 2/0.3, 7.5 or 4/0.5.
    assert re.search(
        r"\| MPPI \| 3 \+- 1 \| 7\.5 \[6\.67, 8\] \| 0\.3 \+- 0\.1 \| 7\.5 \[6\.67, 8\] \|", text
    )
    assert re.search(r"\| LP-MPPI \| 0\.4 \+- 0\.1 \| - \| 0\.04 \+- 0\.01 \| - \|", text)
    assert "reference LP-MPPI" in text
    assert files[1].endswith("_controls.png") and os.path.getsize(files[1]) > 10_000


def test_smoothness_controls_figure_in_the_envs_action_units(tmp_path, monkeypatch):
    """Regression: the controls figure fixed its y range at [-1.1, 1.1] and titled it "normalised",
    but the stored controls are the env's own (Humanoid-v5's lie in [-0.4, 0.4])."""
    import matplotlib.figure

    saved = {}  # file name -> the figure saved there
    savefig = matplotlib.figure.Figure.savefig

    def spy(fig, fname, *args, **kwargs):
        saved[os.path.basename(str(fname))] = fig
        return savefig(fig, fname, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    rng = np.random.default_rng(1)
    os.makedirs(tmp_path / "actions")
    rows = []
    for m in ("MPPI", "LP-MPPI"):
        for seed in range(2):
            rows.append(
                dict(
                    env="Toy-v0",
                    method=m,
                    horizon=15,
                    num_samples=100,
                    seed=seed,
                    **{"return": -1.0},
                    mssd=1.0 + seed,
                    msgfd=0.1,
                )
            )
            a = rng.uniform(-0.3, 0.3, (40, 3))
            a[5, 1] = (
                -0.4 if m == "LP-MPPI" and seed == 0 else a[5, 1]
            )  # the largest shown |control|
            np.save(tmp_path / "actions" / f"Toy-v0__{m}__H15__N100__seed{seed}.npy", a)
    _write(tmp_path, "smoothness", pd.DataFrame(rows))
    render_report(str(tmp_path), str(tmp_path / "rep"))
    fig = saved["smoothness_Toy-v0_controls.png"]
    for ax in fig.axes:
        assert ax.get_ylim() == pytest.approx((-0.44, 0.44))
    assert all("normalised" not in ax.get_title() for ax in fig.axes)


def test_overhead_summary_and_report(tmp_path):
    raw = pd.DataFrame(
        [
            dict(env="car", horizon=30, num_samples=10, method=m, round=0, step=i, plan_ms=v)
            for m, vals in (
                ("MPPI", [1.0, 2.0, 3.0]),
                ("LP-MPPI", [1.0, 2.1, 9.0]),
                ("SMPPI", [3.0, 3.0, 3.0]),
            )
            for i, v in enumerate(vals)
        ]
    )
    s = summarize(raw).set_index("method")
    assert s.loc["MPPI", "median_ms"] == 2.0 and s.loc["LP-MPPI", "relative_pct"] == pytest.approx(
        5.0
    )
    assert s.loc["SMPPI", "relative_pct"] == pytest.approx(50.0)
    _write(tmp_path, "overhead", summarize(raw), "overhead_summary.csv")
    text = open(render_report(str(tmp_path))[0]).read()
    assert "| car (H=30, N=10) | 2 ms (+0.0%) | 2.1 ms (+5.0%) | 3 ms (+50.0%) |" in text
    assert text.index("MPPI") < text.index("LP-MPPI")  # MPPI (the reference) first


def test_report_of_a_folder_of_studies_and_cli(tmp_path):
    _write(tmp_path / "gym-a", "gym", _gym_table())
    _write(tmp_path / "gym-b", "gym", _gym_table())
    from experiments.cli import main

    assert main(["report", str(tmp_path)]) == 0
    names = sorted(os.listdir(tmp_path / "report"))
    assert names == [
        "README.md",
        "gym-a.md",
        "gym-a_heatmaps.png",
        "gym-b.md",
        "gym-b_heatmaps.png",
    ]
    with pytest.raises(ValueError, match="neither a study results folder"):
        render_report(str(tmp_path / "report"))
    with pytest.raises(ValueError, match="does not exist"):
        render_report(str(tmp_path / "missing"))


def test_markdown_table():
    assert (
        markdown_table(["a", "b"], [[1, 0.5], ["x", float("nan")]])
        == "| a | b |\n|---|---|\n| 1 | 0.5 |\n| x | nan |\n"
    )


def test_gym_report_pools_every_cell_and_seed_with_standard_errors(tmp_path):
    df = _gym_table()
    _write(tmp_path / "gym", "gym", df)
    text = open(render_report(str(tmp_path / "gym"))[1]).read()
    block = text.split("Pooled over every (H, N) cell and seed of Toy-v0", 1)[1].split(
        "paired by seed", 1
    )[0]
    lines = [
        ln for ln in block.splitlines() if ln.startswith("| ") and not ln.startswith("| method")
    ]
    got = {
        c[0]: [float(v) for v in c[1:]]
        for c in ([x.strip() for x in ln.strip("|").split("|")] for ln in lines)
    }
    lp_mean = np.mean(list(MEANS["LP-MPPI"].values()))
    for m, cells in MEANS.items():
        returns = [mu + d for mu in cells.values() for d in (-1.0, 1.0)]  # the fixture's episodes
        mean, sem, episodes, imp = got[m]
        assert mean == pytest.approx(np.mean(returns), rel=1e-3)
        assert sem == pytest.approx(np.std(returns, ddof=1) / np.sqrt(len(returns)), rel=1e-3)
        assert episodes == len(returns)
        assert imp == pytest.approx(
            100 * (lp_mean - np.mean(returns)) / abs(np.mean(returns)), rel=1e-3, abs=1e-3
        )
    assert got["LP-MPPI"][3] == 0.0


@pytest.mark.slow
def test_committed_results_render_to_the_committed_tables(tmp_path):
    """Every folder of docs/results renders with its study's renderer, and every committed report
    (``<folder>/<study>.md``, the tables the README quotes) comes out as committed: no committed
    number is older than the code that renders it."""
    root = os.path.join(
        os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs", "results"
    )
    files = render_report(root, str(tmp_path))
    names = {os.path.basename(f) for f in files}
    assert {
        "gym.md",
        "gym-ant.md",
        "gym-ant-rep.md",
        "overhead.md",
        "smoothness.md",
        "racing-tuned.md",
    } <= names
    compared = []
    for folder in sorted(os.listdir(root)):
        config = os.path.join(root, folder, "config.json")
        if not os.path.isfile(config):
            continue  # the quadruped study writes its own tables
        study = json.load(open(config))["study"]
        committed = os.path.join(root, folder, f"{study}.md")
        if not os.path.isfile(committed) or f"{folder}.md" not in names:
            continue  # a run that has not finished, or one whose report was never committed
        got = open(tmp_path / f"{folder}.md").read().split("\n", 1)[1]  # the title names the folder
        want = open(committed).read().split("\n", 1)[1]
        assert got == want, (
            f"docs/results/{folder}/{study}.md differs from its rendering: rerun the report"
        )
        compared.append(folder)
    assert {
        "gym",
        "overhead",
        "gym-ant-t100",
        "gym-humanoid-t100",
        "smoothness-ant-t100",
        "smoothness-humanoid-t100",
        "racing-t50",
    } <= set(compared)


def test_gym_report_paired_statistics_by_hand(tmp_path):
    # Both methods have the same seed offsets (-1, +1) in every cell, so the paired differences are
    # constant within a cell: the bootstrap interval of the difference and of the wins is the point.
    _write(tmp_path / "gym", "gym", _gym_table())
    _, md = render_report(str(tmp_path / "gym"))
    text = open(md).read()
    row = next(line for line in text.splitlines() if line.startswith("| MPPI | +"))
    cells = [c.strip() for c in row.strip("|").split("|")]

    def value_and_interval(cell):
        v, lo, hi = (
            float(x) for x in cell.replace("[", "").replace("]", "").replace(",", "").split()
        )
        assert lo <= v <= hi
        return v

    # cells: +50, 0 (a tie, no win), -20, +50 -> mean +20 %, 2 wins of 4; pooled -35 vs -51.25
    assert value_and_interval(cells[1]) == pytest.approx(20.0, abs=0.05)
    assert value_and_interval(cells[2]) == pytest.approx(100 * 16.25 / 51.25, abs=0.05)
    assert cells[3] == "+16.2 [+16.2, +16.2]" and cells[4] == "-35.0 / -51.2"
    assert cells[5] == "2/4" and cells[7] == "[0.50, 0.50]" and cells[8] == "8 (2)"
    from experiments.stats import wilson_interval

    lo, hi = wilson_interval(2, 4)
    assert cells[6] == f"[{lo:.2f}, {hi:.2f}]"


def test_an_unfinished_run_beside_finished_ones_is_skipped(tmp_path, capsys):
    """A long run between slices has config.json and no result table: a report of the folder
    of studies skips it (and says so); a report of that folder alone is an error."""
    _write(tmp_path / "gym", "gym", _gym_table())
    (tmp_path / "long").mkdir()
    (tmp_path / "long" / "config.json").write_text(
        json.dumps({"study": "gym", "preset": "paper", "config": {}})
    )
    files = render_report(str(tmp_path), str(tmp_path / "out"))
    assert any(os.path.basename(f) == "gym.md" for f in files)
    assert not any("long" in os.path.basename(f) for f in files)
    assert "skipped:" in capsys.readouterr().err
    with pytest.raises(ValueError, match="has no results.csv"):
        render_report(str(tmp_path / "long"), str(tmp_path / "out2"))


def test_smoothness_ratio_is_a_dash_where_there_is_no_ratio():
    from experiments.studies.smoothness import SmoothnessStudy

    d = pd.DataFrame(
        dict(
            method=["LP-MPPI"] * 3 + ["MPPI"] * 3,
            seed=[0, 1, 2] * 2,
            mssd=[0.5, np.nan, 0.5, 2.0, 3.0, 4.0],
            msgfd=[0.0, 0.0, 0.0, 1.0, 1.0, 1.0],
        )
    )
    assert SmoothnessStudy._ratio(d, "LP-MPPI", "MPPI", "mssd") == "-"  # a short episode's NaN
    assert SmoothnessStudy._ratio(d, "LP-MPPI", "MPPI", "msgfd") == "-"  # the reference's mean is 0
    assert SmoothnessStudy._ratio(d, "LP-MPPI", "LP-MPPI", "mssd") == "-"
    assert SmoothnessStudy._ratio(d[d.seed != 1], "LP-MPPI", "MPPI", "mssd").startswith(
        "6 ["
    )  # 3 / 0.5


@pytest.mark.slow
def test_partial_report_of_the_envs_whose_evaluation_is_complete(tmp_path, capsys):
    """``report --partial`` of a run whose second env lacks one episode: the first env's results and
    report section are those of the finished run, the second env is left out and named, and the
    run's folder gets no results.csv (which would mark it finished)."""
    import shutil
    import sqlite3

    import pandas as pd

    from experiments.cli import main
    from experiments.runner import make_config
    from experiments.studies.gym import eval_study_name

    envs = ["Pendulum-torch", "Swimmer-v5"]
    sets = ["--set", "tune_trials=2", "--set", "eval_seeds=1", "--set", "episode_steps=5"]
    full = tmp_path / "full"
    assert (
        main(
            [
                "run",
                "gym",
                "--preset",
                "smoke",
                "--env",
                *envs,
                "--out",
                str(full),
                "--no-progress",
                *sets,
            ]
        )
        == 0
    )
    run = tmp_path / "run"  # the same run with one Swimmer-v5 episode failed: unfinished
    run.mkdir()
    shutil.copy(full / "optuna.db", run / "optuna.db")
    meta = json.loads((full / "config.json").read_text())
    (run / "config.json").write_text(
        json.dumps({**meta, "storage": f"sqlite:///{run / 'optuna.db'}"})
    )
    cfg = make_config(
        "gym", "smoke", envs, overrides=dict(tune_trials=2, eval_seeds=1, episode_steps=5)
    )

    def fail_one(env):
        with sqlite3.connect(run / "optuna.db") as con:
            (tid,) = con.execute(
                "select min(t.trial_id) from trials t join studies s using(study_id) where "
                "s.study_name = ? and t.state = 'COMPLETE'",
                (eval_study_name(cfg, "gym", env, "MPPI"),),
            ).fetchone()
            con.execute("update trials set state = 'FAIL' where trial_id = ?", (tid,))

    fail_one("Swimmer-v5")
    out = tmp_path / "partial"
    capsys.readouterr()
    assert main(["report", str(run), "--partial", "--out", str(out)]) == 0
    assert not (run / "results.csv").exists()
    whole = pd.read_csv(full / "results.csv")
    pd.testing.assert_frame_equal(
        pd.read_csv(out / "results.csv"),
        whole[whole.env == "Pendulum-torch"].reset_index(drop=True),
    )
    part = json.loads((out / "config.json").read_text())["partial"]
    assert part["envs"] == ["Pendulum-torch"] and part["unfinished_envs"] == ["Swimmer-v5"]
    text = (out / "run.md").read_text()
    assert (
        "**Partial report**" in text
        and "Swimmer-v5 still evaluating" in text
        and "## Swimmer-v5" not in text
    )
    assert main(["report", str(full), "--out", str(tmp_path / "report")]) == 0
    whole_md = (tmp_path / "report" / "gym.md").read_text()

    def section(md, env):
        return md.split(f"\n## {env}\n", 1)[1].split("\n## ", 1)[0]

    assert section(text, "Pendulum-torch") == section(whole_md, "Pendulum-torch")
    # user errors: no --out, the run's own folder as --out, no env complete
    capsys.readouterr()
    assert main(["report", str(run), "--partial"]) == 2
    assert main(["report", str(run), "--partial", "--out", str(run)]) == 2
    fail_one("Pendulum-torch")
    assert main(["report", str(run), "--partial", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "needs --out" in err and "would mark the run finished" in err and "no env of" in err
    # a run not started (its sqlite storage missing) is an error, and no empty storage is created
    (run / "optuna.db").unlink()
    assert main(["report", str(run), "--partial", "--out", str(out)]) == 2
    assert "has not started" in capsys.readouterr().err and not (run / "optuna.db").exists()


def test_report_into_another_folder_brings_the_run_data_so_it_renders_again(tmp_path):
    """``report RUN --out DIR`` copies the run's data (not its Optuna storage) into DIR, which then
    renders to the same report: the committed folders under docs/results are such folders."""
    run, out, again = tmp_path / "run", tmp_path / "out", tmp_path / "again"
    _write(run, "gym", _gym_table())
    (run / "optuna.db").write_bytes(b"storage")
    (run / "optuna.db.lock").write_bytes(b"")
    (run / "actions").mkdir()
    (run / "actions" / "a.npy").write_bytes(b"x")
    (run / "gym.md").write_text("an old report\n")  # rendered afresh, not copied over the new one
    render_report(str(run), str(out))
    assert sorted(os.listdir(out)) == [
        "README.md",
        "actions",
        "config.json",
        "gym.md",
        "gym_heatmaps.png",
        "results.csv",
    ]
    assert (out / "results.csv").read_text() == (run / "results.csv").read_text()
    assert (out / "actions" / "a.npy").read_bytes() == b"x"
    assert (out / "gym.md").read_text() != "an old report\n"
    render_report(str(out), str(again))
    assert (again / "gym.md").read_text() == (out / "gym.md").read_text()
    # into the run's own folder (the long runs) or a folder of runs: nothing is copied
    render_report(str(run), str(run / "report"))
    assert not (run / "report" / "results.csv").exists()
    both = tmp_path / "both"
    _write(both / "a", "gym", _gym_table())
    _write(both / "b", "gym", _gym_table())
    render_report(str(both), str(tmp_path / "both-out"))
    assert not (tmp_path / "both-out" / "config.json").exists()
