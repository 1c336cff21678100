"""The benchmark scripts run, and what they report is consistent (they are not timed here)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from benchmarks import overhead


def test_overhead_script_reports_every_method_relative_to_mppi(tmp_path, capsys):
    out = tmp_path / "overhead.json"
    overhead.main(
        [
            "--reps",
            "3",
            "--warmup",
            "1",
            "--cases",
            "10x8x2",
            "--clock",
            "cpu",
            "--no-compile",
            "--decompose",
            "--json",
            str(out),
        ]
    )
    data = json.loads(out.read_text())
    rows = {r["method"]: r for r in data["rows"]}
    assert {
        "MPPI",
        "LP-MPPI",
        "LP-MPPI (zero init)",
        "ColoredMPPI",
        "SCP-MPPI",
        "SMPPI",
        "bare dynamics",
        "draw: low-pass",
        "MPPI + identity GEMM",
        "MPPI, precomputed low-pass noise",
    } <= set(rows)
    assert "pytorch-mppi command()" not in rows  # B = 2: the peer plans one problem per call
    assert rows["MPPI"]["vs_mppi"] == rows["bare dynamics"]["vs_bare"] == 1.0
    for name, r in rows.items():
        assert (r["N"], r["H"], r["B"]) == (10, 8, 2) and r["ms"] > 0 and r["vs_bare"] > 0
        assert (r["vs_mppi"] is None) == (
            name
            in (
                "bare dynamics",
                "draw: white",
                "draw: low-pass",
                "MPPI + identity GEMM",
                "MPPI, precomputed low-pass noise",
            )
        )
    assert data["machine"]["torch"] and "| LP-MPPI |" in capsys.readouterr().out


def test_overhead_script_pairs_compiled_entries_with_compiled_mppi(monkeypatch, capsys):
    # Stand-in for torch.compile (compiling is slow and is not what this checks): the pairing,
    # the peer column and the table are the same.
    monkeypatch.setattr(overhead.lp.controller.torch, "compile", lambda fn, **kw: fn)
    rows = {
        r["method"]: r for r in overhead.main(["--reps", "3", "--warmup", "1", "--cases", "8x6"])
    }
    assert (
        rows["MPPI compiled"]["reference"] == "MPPI compiled"
        and rows["MPPI compiled"]["vs_mppi"] == 1.0
    )
    assert (
        rows["LP-MPPI compiled"]["reference"] == "MPPI compiled"
        and rows["LP-MPPI"]["reference"] == "MPPI"
    )
    if "pytorch-mppi command()" in rows:
        assert rows["pytorch-mppi command()"]["vs_peer"] == 1.0 and rows["MPPI"]["vs_peer"] > 0
    assert "| LP-MPPI compiled |" in capsys.readouterr().out


@pytest.mark.parametrize("case", ["10", "10x1", "0x30", "10x30x", "axb"])
def test_overhead_script_rejects_malformed_cases(case):
    with pytest.raises(ValueError, match="NxH"):
        overhead.parse_case(case)


def test_mujoco_rollout_script_costs_agree_with_the_env_step_loop(capsys):
    pytest.importorskip("mujoco")
    from benchmarks import mujoco_rollout

    rows = mujoco_rollout.main(
        [
            "--envs",
            "Hopper-v5",
            "--num-samples",
            "4",
            "--horizon",
            "3",
            "--reps",
            "1",
            "--threads",
            "1",
        ]
    )
    (row,) = rows
    assert row["env"] == "Hopper-v5" and row["J_rel_err"] < 1e-6
    assert min(row["controller_ms"], row["bare_ms"], row["loop_ms"]) > 0
    # one repetition: its paired ratios are the ratios of its own times
    assert row["ctrl_vs_bare"] == pytest.approx(row["controller_ms"] / row["bare_ms"])
    assert row["loop_vs_ctrl"] == pytest.approx(row["loop_ms"] / row["controller_ms"])
    assert "Hopper-v5" in capsys.readouterr().out


def test_mujoco_rollout_compare_ref_loads_a_committed_version_beside_the_working_tree(capsys):
    """--compare-ref HEAD imports HEAD's torch_lpmppi as a second package: its costs equal the
    tree's wherever the model code is unchanged (HEAD), and the table reports both timings."""
    pytest.importorskip("mujoco")
    root = Path(__file__).resolve().parents[1]
    if subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True).returncode != 0:
        pytest.skip("not a git checkout")
    from benchmarks import mujoco_rollout

    rows = mujoco_rollout.main(
        [
            "--compare-ref",
            "HEAD",
            "--envs",
            "Swimmer-v5",
            "--num-samples",
            "3",
            "--horizon",
            "2",
            "--reps",
            "1",
            "--threads",
            "1",
        ]
    )
    (row,) = rows
    assert row["env"] == "Swimmer-v5" and row["ref_ms"] > 0 and row["new_ms"] > 0
    assert row["ratio"] == pytest.approx(row["new_ms"] / row["ref_ms"])
    assert (
        sys.modules["torch_lpmppi_ref"].__file__ != sys.modules["torch_lpmppi"].__file__
    )  # really another copy
    if not subprocess.run(
        ["git", "diff", "--quiet", "HEAD", "--", "torch_lpmppi"], cwd=root
    ).returncode:
        assert row["J_max_diff"] == 0.0
    assert "tree/ref" in capsys.readouterr().out


def test_pytorch_mppi_parity_script_reports_every_planner(capsys):
    pytest.importorskip("pytorch_mppi")
    from benchmarks import pytorch_mppi_parity

    rows = pytorch_mppi_parity.main(
        ["--seeds", "2", "--num-samples", "8", "--horizon", "4", "--steps", "3", "--no-progress"]
    )
    names = [r["planner"] for r in rows]
    assert (
        names[0].startswith("pytorch_mppi.MPPI")
        and names[1].startswith("compat.MPPI")
        and len(names) == 11
    )
    for r in rows:
        assert len(r["scores"]) == 2 and r["mean"] == pytest.approx(sum(r["scores"]) / 2)
    assert "| compat.MPPI (the same arguments) |" in capsys.readouterr().out


def test_overhead_script_refuses_what_it_cannot_measure():
    if not torch.cuda.is_available():
        with pytest.raises(SystemExit, match="CUDA"):
            overhead.main(["--device", "cuda", "--cases", "8x6"])
    with pytest.raises(SystemExit, match="one thread"):
        overhead.main(["--clock", "cpu", "--threads", "2", "--cases", "8x6"])


def test_quadruped_planner_script_times_planner_and_bare_rollout(capsys):
    pytest.importorskip("mujoco")
    from torch_lpmppi.models import quadruped

    try:
        quadruped.robot_model_dir()
    except ImportError as exc:  # pragma: no cover - setup installs the wheel
        pytest.skip(str(exc))
    from benchmarks import quadruped_planner

    rows = quadruped_planner.main(
        ["--num-samples", "4", "--horizon", "6", "--reps", "1", "--warmup", "1", "--threads", "1"]
    )
    assert [r["method"] for r in rows] == ["Dial-MPC", "LP-Dial-MPC"]
    for r in rows:
        assert (
            r["planner_ms"] > 0
            and r["bare_ms"] > 0
            and r["ratio"] == pytest.approx(r["planner_ms"] / r["bare_ms"])
        )
    assert "LP-Dial-MPC" in capsys.readouterr().out


def test_plan_step_script_times_each_env_and_n(tmp_path, capsys):
    pytest.importorskip("mujoco")
    from benchmarks import plan_step

    out = tmp_path / "p.json"
    rows = plan_step.main(
        [
            "--envs",
            "Hopper-v5",
            "HalfCheetah-v5",
            "--num-samples",
            "3",
            "5",
            "--horizon",
            "3",
            "--steps",
            "2",
            "--reps",
            "1",
            "--json",
            str(out),
        ]
    )
    assert [(r["env"], r["N"]) for r in rows] == [
        ("Hopper-v5", 3),
        ("HalfCheetah-v5", 3),
        ("Hopper-v5", 5),
        ("HalfCheetah-v5", 5),
    ]
    for r in rows:
        assert r["wall_ms"] > 0 and r["cpu_ms"] > 0 and r["steps"] == 2 and r["H"] == 3
        first = next(x for x in rows if x["env"] == "Hopper-v5" and x["N"] == r["N"])
        assert r["cpu_ratio"] == pytest.approx(r["cpu_ms"] / first["cpu_ms"])
    assert (
        json.loads(out.read_text())["rows"] == rows and "HalfCheetah-v5" in capsys.readouterr().out
    )


def test_overhead_profile_puts_the_filter_gemm_on_lp_mppi_only(capsys):
    """``--profile``: MPPI's white draw has no GEMM and LP-MPPI's has exactly one ``mm`` per call,
    so ``aten::mm`` must show up as LP-MPPI's extra time and nowhere in MPPI's calls."""
    rows = overhead.main(["--profile", "4", "--cases", "200x8", "--no-compile"])
    mm = next(r for r in rows if r["op"] == "aten::mm")
    assert mm["mppi_us"] == 0.0 and mm["lp_us"] > 0.0 and mm["mode"] == "eager"
    out = capsys.readouterr().out
    assert (
        "#### Profile, eager: N=200, H=8, B=1, 4 calls each" in out
        and "| `aten::mm` | 0.0 |" in out
    )
    with pytest.raises(SystemExit):
        overhead.main(["--profile", "-1"])


def test_overhead_draws_times_lp_mppi_drawn_other_ways(monkeypatch, capsys):
    monkeypatch.setattr(overhead.lp.controller.torch, "compile", lambda fn, **kw: fn)
    rows = {
        r["method"]: r
        for r in overhead.main(["--reps", "2", "--warmup", "1", "--cases", "8x6", "--draws"])
    }
    for name in (
        "LP-MPPI recursion",
        "LP-MPPI filter in graph",
        "LP-MPPI sigma folded",
        "LP-MPPI matrix in graph",
    ):
        assert (
            rows[name]["reference"] == "MPPI"
            and rows[name + " compiled"]["reference"] == "MPPI compiled"
        )
    rows = overhead.main(
        [
            "--reps",
            "2",
            "--warmup",
            "1",
            "--cases",
            "8x6",
            "--no-compile",
            "--draws",
            "--only",
            "LP-MPPI recursion",
        ]
    )
    assert {r["method"] for r in rows} >= {"MPPI", "LP-MPPI recursion", "bare dynamics"}
    assert "LP-MPPI" not in {r["method"] for r in rows}
    with pytest.raises(SystemExit, match="--only"):
        overhead.main(["--cases", "8x6", "--no-compile", "--only", "no such entry"])


def test_overhead_filter_in_graph_plans_with_the_low_pass_distribution():
    """The benchmark's filter-in-the-round planner perturbs the plan by draws whose covariance is
    the low-pass one (empirical, 4000 samples, within 0.1 of sigma^2 C entrywise)."""
    pend = overhead.lp.models.Pendulum()
    rec = overhead.lp.LowPass(1.0, 3.0, 2, pend.dt, draw="recursion")
    c = overhead.FilterInGraph(
        pend.dynamics, pend.cost, nu=1, horizon=12, num_samples=4000, sampler=rec, seed=0
    )
    eps = c.candidates(c.sample_perturbations())[0, :, :, 0].double()  # nominal 0, no bounds
    emp = (eps.T @ eps / len(eps)).numpy()
    assert abs(emp - rec.covariance(12)).max() < 0.1
