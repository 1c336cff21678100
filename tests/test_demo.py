"""The main job: tuned parameters from docs/results, a tiny run end to end, and its user errors."""

import csv
import json
import os

import pytest

pytest.importorskip("mujoco")
pytest.importorskip("matplotlib")

from experiments import demo  # noqa: E402


def test_tuned_params_are_the_best_tuning_trials_of_the_shipped_study():
    params = demo.tuned_params(demo.TUNED, "Ant-v5")
    with open(demo.TUNED / "tuning.csv") as f:
        rows = {r["method"]: r for r in csv.DictReader(f) if r["env"] == "Ant-v5"}
    temperature = json.loads((demo.TUNED / "config.json").read_text())["config"]["temperature"]
    for m in demo.METHODS:
        assert params[m] == {**json.loads(rows[m]["params"]), "temperature": temperature}
    assert set(params["LP-MPPI"]) == {"sigma", "cutoff_hz", "order", "temperature"}
    with pytest.raises(ValueError, match="no tuned parameters"):
        demo.tuned_params(demo.TUNED, "Hopper-v5")


def test_demo_tiny(tmp_path, capsys):
    out = str(tmp_path / "demo")
    rc = demo.main(
        [
            "--seeds",
            "2",
            "--steps",
            "12",
            "--num-samples",
            "8",
            "--horizon",
            "5",
            "--workers",
            "1",
            "--plot-seconds",
            "0.4",
            "--out",
            out,
            "--no-progress",
        ]
    )
    assert rc == 0
    for name in ("demo.png", "controls.csv", "summary.csv", "config.json"):
        assert os.path.getsize(os.path.join(out, name)) > 0
    with open(os.path.join(out, "summary.csv")) as f:
        summary = list(csv.DictReader(f))
    assert len(summary) == 4 and {s["seed"] for s in summary} == {"0", "1"}
    assert {s["method"] for s in summary} == set(demo.METHODS) and all(
        s["steps"] == "12" for s in summary
    )
    with open(os.path.join(out, "controls.csv")) as f:
        assert sum(1 for _ in f) == 1 + 2 * 12
    saved = json.loads(open(os.path.join(out, "config.json")).read())
    assert saved["params"] == demo.tuned_params(demo.TUNED, "Ant-v5")
    rows = {r["method"]: r for r in saved["summary"]}
    returns = {m: [float(s["return"]) for s in summary if s["method"] == m] for m in demo.METHODS}
    for m in demo.METHODS:
        assert rows[m]["return_mean"] == pytest.approx(sum(returns[m]) / 2)
    text = capsys.readouterr().out
    assert "| LP-MPPI |" in text and "cutoff_hz=3.53" in text


@pytest.mark.parametrize(
    "args, message",
    [
        (["--env", "NoSuchEnv-v0"], "unknown env"),
        (["--workers", "-1"], "workers must be an integer >= 1"),
        (["--tuned", "/nonexistent"], "has no tuning.csv"),
    ],
)
def test_demo_user_errors_exit_2(args, message, capsys):
    assert demo.main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err


def test_demo_rejects_bad_config():
    with pytest.raises(ValueError, match="horizon"):
        demo.DemoConfig(horizon=1)
    with pytest.raises(ValueError, match="joints"):
        demo.DemoConfig(joints=())
