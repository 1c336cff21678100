"""Panda arm: URDF chain vs independent DH kinematics; batched reaching with MPPI and LP-MPPI;
the study."""

import numpy as np
import pytest
import torch

pytest.importorskip("pytorch_kinematics")

from experiments.episode import run_episodes  # noqa: E402
from experiments.studies.arm import DEFAULT_ARM_PARAMS  # noqa: E402
from experiments.studies.base import controller_for  # noqa: E402
from experiments.tasks.arm import (  # noqa: E402
    PANDA_Q_MAX,
    PANDA_Q_MIN,
    PANDA_Q_READY,
    ArmReach,
    dh_forward_kinematics,
    load_panda_chain,
)


def test_urdf_chain_matches_dh_forward_kinematics():
    chain = load_panda_chain(torch.float64)
    assert chain.get_joint_parameter_names() == [f"panda_joint{i}" for i in range(1, 8)]
    q = np.random.default_rng(0).uniform(PANDA_Q_MIN, PANDA_Q_MAX, size=(200, 7))
    p_chain = chain.forward_kinematics(torch.tensor(q)).get_matrix()[:, :3, 3].numpy()
    np.testing.assert_allclose(p_chain, dh_forward_kinematics(q), rtol=0, atol=1e-6)


def test_dh_reference_known_poses():
    # All joints zero: the arm points up with the 88 mm offset of joint 7 along x.
    np.testing.assert_allclose(
        dh_forward_kinematics(np.zeros(7))[0],
        [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107],
        atol=1e-12,
    )
    # Joint 1 rotates the whole arm about the base z axis.
    q = np.array(PANDA_Q_READY)
    p0 = dh_forward_kinematics(q)[0]
    q1 = q.copy()
    q1[0] += 0.5
    p1 = dh_forward_kinematics(q1)[0]
    c, s = np.cos(0.5), np.sin(0.5)
    np.testing.assert_allclose(
        p1, [c * p0[0] - s * p0[1], s * p0[0] + c * p0[1], p0[2]], atol=1e-12
    )


def test_costs_and_joint_limit_penalty():
    task = ArmReach(dtype=torch.float64)
    q = torch.tensor([PANDA_Q_READY, PANDA_Q_READY], dtype=torch.float64)
    q[1, 3] = PANDA_Q_MAX[3] + 0.1  # joint 4 beyond its upper limit
    goal = task.ee_position(q[:1]).expand(2, 3)
    u = torch.zeros(2, 7, dtype=torch.float64)
    c = task.running_cost({"q": q, "goal": goal}, u)
    assert c[0].item() == pytest.approx(0.0, abs=1e-9)
    dist = task.distance({"q": q[1:], "goal": goal[1:]}).item()
    assert c[1].item() == pytest.approx(
        task.config.w_dist * dist + task.config.w_limit * 0.1**2, rel=1e-9
    )


@pytest.fixture(scope="module")
def reach_results():
    torch.set_num_threads(1)
    task = ArmReach()
    out = {}
    for m in ("MPPI", "LP-MPPI"):
        ctrl = controller_for(task, m, DEFAULT_ARM_PARAMS[m], 15, 48, 3, 4)
        out[m] = run_episodes(task, ctrl, 40, 3, 4)
    return out


@pytest.mark.parametrize("method", ["MPPI", "LP-MPPI"])
def test_batched_reaching_reaches_each_own_goal(reach_results, method):
    eps = reach_results[method]
    task = ArmReach(dtype=torch.float64)
    goals = ArmReach().reset(4, 3)["goal"].double()  # the goals the episodes were given
    q0 = torch.tensor(PANDA_Q_READY, dtype=torch.float64).expand(4, 7)
    start = task.distance({"q": q0, "goal": goals}).numpy()
    final = np.array([e.info["distance"][-1] for e in eps])
    assert np.all(final < 0.05), final
    assert np.all(final < 0.3 * start)
    # Each arm went to *its* goal (the batch rows were not mixed up): integrate its applied joint
    # velocities independently and compare the flange with every goal.
    q = q0 + task.config.dt * torch.tensor(np.stack([e.actions for e in eps])).sum(dim=1)
    ee = task.ee_position(q).numpy()
    d = np.linalg.norm(ee[:, None, :] - goals.numpy()[None, :, :], axis=2)
    assert np.all(np.argmin(d, axis=1) == np.arange(4))
    np.testing.assert_allclose(d[np.arange(4), np.arange(4)], final, atol=1e-4)
    assert max(e.info["limit_violation"].max() for e in eps) < 0.02


def test_lpmppi_controls_are_smoother(reach_results):
    mssd = {m: np.median([e.mssd for e in eps]) for m, eps in reach_results.items()}
    assert mssd["LP-MPPI"] < 0.5 * mssd["MPPI"]


def test_arm_study_smoke_and_report(tmp_path):
    import pandas as pd

    from experiments.cli import main
    from experiments.report import render_report

    assert main(["run", "arm", "--preset", "smoke", "--out", str(tmp_path), "--no-progress"]) == 0
    df = pd.read_csv(tmp_path / "reaching.csv")
    assert len(df) == 2 * 2 and set(df.method) == {"MPPI", "LP-MPPI"}
    assert (df.final_distance_m > 0).all()
    np.testing.assert_allclose(
        df.mssd_per_s, df.mssd / 0.05**4, rtol=1e-5
    )  # per step -> per second (6 digits in the CSV)
    text = open(render_report(str(tmp_path))[0]).read()
    assert "| MPPI | 8 |" in text and "| LP-MPPI | 8 |" in text
