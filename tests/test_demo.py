"""The main job runs end to end on a tiny configuration and writes its table, CSVs and plot."""

import csv
import os

import pytest

pytest.importorskip("mujoco")
pytest.importorskip("matplotlib")

from experiments import demo  # noqa: E402


def test_demo_tiny(tmp_path, capsys):
    out = str(tmp_path / "demo")
    rows = demo.main(["--episodes", "2", "--steps", "12", "--num-samples", "8", "--horizon", "5", "--out", out, "--no-progress"])
    assert [r["method"] for r in rows] == ["MPPI", "LP-MPPI"]
    for r in rows:
        assert r["steps"] == 12 and r["plan_ms"] > 0 and r["mssd"] >= 0 and r["msgfd"] >= 0
    for name in ("controls.png", "controls.csv", "summary.csv", "config.csv"):
        assert os.path.getsize(os.path.join(out, name)) > 0
    with open(os.path.join(out, "summary.csv")) as f:
        summary = list(csv.DictReader(f))
    assert len(summary) == 4 and {s["seed"] for s in summary} == {"0", "1"}
    with open(os.path.join(out, "controls.csv")) as f:
        assert sum(1 for _ in f) == 1 + 2 * 12
    text = capsys.readouterr().out
    assert "LP-MPPI" in text and "MSSD" in text


def test_demo_rejects_bad_config():
    with pytest.raises(ValueError, match="horizon"):
        demo.DemoConfig(horizon=1)
    with pytest.raises(ValueError, match="temperature"):
        demo.DemoConfig(temperature=0.0)
