"""The benchmark scripts run, and what they report is consistent (they are not timed here)."""

import json
import subprocess
import sys
from pathlib import Path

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


def test_mujoco_rollout_compare_ref_loads_a_committed_version_beside_the_working_tree(capsys):
    """--compare-ref HEAD imports HEAD's torch_lpmppi as a second package: its costs equal the tree's
    wherever the model code is unchanged (HEAD), and the table reports both timings."""
    pytest.importorskip("mujoco")
    root = Path(__file__).resolve().parents[1]
    if subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True).returncode != 0:
        pytest.skip("not a git checkout")
    from benchmarks import mujoco_rollout

    rows = mujoco_rollout.main(["--compare-ref", "HEAD", "--envs", "Swimmer-v5", "--num-samples", "3", "--horizon", "2",
                                "--reps", "1", "--threads", "1"])
    (row,) = rows
    assert row["env"] == "Swimmer-v5" and row["ref_ms"] > 0 and row["new_ms"] > 0
    assert row["ratio"] == pytest.approx(row["new_ms"] / row["ref_ms"])
    assert sys.modules["torch_lpmppi_ref"].__file__ != sys.modules["torch_lpmppi"].__file__  # really another copy
    if not subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "torch_lpmppi"], cwd=root).returncode:
        assert row["J_max_diff"] == 0.0
    assert "tree/ref" in capsys.readouterr().out


def test_pytorch_mppi_parity_script_reports_every_planner(capsys):
    pytest.importorskip("pytorch_mppi")
    from benchmarks import pytorch_mppi_parity

    rows = pytorch_mppi_parity.main(["--seeds", "2", "--num-samples", "8", "--horizon", "4", "--steps", "3", "--no-progress"])
    names = [r["planner"] for r in rows]
    assert names[0].startswith("pytorch_mppi.MPPI") and names[1].startswith("compat.MPPI") and len(names) == 11
    for r in rows:
        assert len(r["scores"]) == 2 and r["mean"] == pytest.approx(sum(r["scores"]) / 2)
    assert "| compat.MPPI (the same arguments) |" in capsys.readouterr().out


def test_plan_step_script_times_each_env_and_n(tmp_path, capsys):
    pytest.importorskip("mujoco")
    from benchmarks import plan_step

    out = tmp_path / "p.json"
    rows = plan_step.main(["--envs", "Hopper-v5", "HalfCheetah-v5", "--num-samples", "3", "5", "--horizon", "3",
                           "--steps", "2", "--reps", "1", "--json", str(out)])
    assert [(r["env"], r["N"]) for r in rows] == [("Hopper-v5", 3), ("HalfCheetah-v5", 3), ("Hopper-v5", 5),
                                                  ("HalfCheetah-v5", 5)]
    for r in rows:
        assert r["wall_ms"] > 0 and r["cpu_ms"] > 0 and r["steps"] == 2 and r["H"] == 3
        first = next(x for x in rows if x["env"] == "Hopper-v5" and x["N"] == r["N"])
        assert r["cpu_ratio"] == pytest.approx(r["cpu_ms"] / first["cpu_ms"])
    assert json.loads(out.read_text())["rows"] == rows and "HalfCheetah-v5" in capsys.readouterr().out
