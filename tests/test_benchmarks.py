"""The benchmark scripts run, and what they report is consistent (they are not timed here)."""

import json

import pytest

from benchmarks import overhead


def test_overhead_script_reports_every_method_relative_to_mppi(tmp_path, capsys):
    out = tmp_path / "overhead.json"
    overhead.main(["--reps", "3", "--warmup", "1", "--cases", "10x8", "--no-compile", "--decompose", "--json", str(out)])
    data = json.loads(out.read_text())
    rows = {r["method"]: r for r in data["rows"]}
    assert {"MPPI", "LP-MPPI", "LP-MPPI (zero init)", "ColoredMPPI", "SCP-MPPI", "SMPPI", "bare dynamics",
            "draw: low-pass", "MPPI + identity GEMM", "MPPI, precomputed low-pass noise"} <= set(rows)
    assert rows["MPPI"]["vs_mppi"] == rows["MPPI"]["vs_mppi_paired"] == 1.0
    for r in rows.values():
        assert r["N"] == 10 and r["H"] == 8 and r["ms"] > 0
        assert r["vs_mppi"] == pytest.approx(r["ms"] / rows["MPPI"]["ms"])
        assert r["vs_bare"] == pytest.approx(r["ms"] / rows["bare dynamics"]["ms"])
    assert data["machine"]["torch"] and "| LP-MPPI |" in capsys.readouterr().out


def test_mujoco_rollout_script_costs_agree_with_the_env_step_loop(capsys):
    pytest.importorskip("mujoco")
    from benchmarks import mujoco_rollout

    rows = mujoco_rollout.main(["--envs", "Hopper-v5", "--num-samples", "4", "--horizon", "3", "--reps", "1", "--threads", "1"])
    (row,) = rows
    assert row["env"] == "Hopper-v5" and row["J_rel_err"] < 1e-6
    assert min(row["controller_ms"], row["bare_ms"], row["loop_ms"]) > 0
    assert "Hopper-v5" in capsys.readouterr().out


def test_quadruped_planner_script_times_planner_and_bare_rollout(capsys):
    pytest.importorskip("mujoco")
    from torch_lpmppi.models import quadruped

    try:
        quadruped.robot_model_dir()
    except ImportError as exc:  # pragma: no cover - setup installs the wheel
        pytest.skip(str(exc))
    from benchmarks import quadruped_planner

    rows = quadruped_planner.main(["--num-samples", "4", "--horizon", "6", "--reps", "1", "--warmup", "1", "--threads", "1"])
    assert [r["method"] for r in rows] == ["Dial-MPC", "LP-Dial-MPC"]
    for r in rows:
        assert r["planner_ms"] > 0 and r["bare_ms"] > 0 and r["ratio"] == pytest.approx(r["planner_ms"] / r["bare_ms"])
    assert "LP-Dial-MPC" in capsys.readouterr().out
