"""Panda arm: URDF chain vs independent DH kinematics; batched reaching with MPPI and LP-MPPI."""

import numpy as np
import pytest
import torch

pytest.importorskip("pytorch_kinematics")

from experiments.arm import (  # noqa: E402
    PANDA_Q_MAX, PANDA_Q_MIN, PANDA_Q_READY, ArmConfig, ArmReach, dh_forward_kinematics, load_panda_chain,
    main, run_reaching,
)


def test_urdf_chain_matches_dh_forward_kinematics():
    chain = load_panda_chain(torch.float64)
    assert chain.get_joint_parameter_names() == [f"panda_joint{i}" for i in range(1, 8)]
    q = np.random.default_rng(0).uniform(PANDA_Q_MIN, PANDA_Q_MAX, size=(200, 7))
    p_chain = chain.forward_kinematics(torch.tensor(q)).get_matrix()[:, :3, 3].numpy()
    np.testing.assert_allclose(p_chain, dh_forward_kinematics(q), rtol=0, atol=1e-6)


def test_dh_reference_known_poses():
    # All joints zero: the arm points up with the 88 mm offset of joint 7 along x.
    np.testing.assert_allclose(dh_forward_kinematics(np.zeros(7))[0], [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-12)
    # Joint 1 rotates the whole arm about the base z axis.
    q = np.array(PANDA_Q_READY)
    p0 = dh_forward_kinematics(q)[0]
    q1 = q.copy()
    q1[0] += 0.5
    p1 = dh_forward_kinematics(q1)[0]
    c, s = np.cos(0.5), np.sin(0.5)
    np.testing.assert_allclose(p1, [c * p0[0] - s * p0[1], s * p0[0] + c * p0[1], p0[2]], atol=1e-12)


def test_costs_and_joint_limit_penalty():
    task = ArmReach(dtype=torch.float64)
    q = torch.tensor([PANDA_Q_READY, PANDA_Q_READY], dtype=torch.float64)
    q[1, 3] = PANDA_Q_MAX[3] + 0.1  # joint 4 beyond its upper limit
    goal = task.ee_position(q[:1]).expand(2, 3)
    u = torch.zeros(2, 7, dtype=torch.float64)
    c = task.running_cost({"q": q, "goal": goal}, u)
    assert c[0].item() == pytest.approx(0.0, abs=1e-9)
    dist = task.distance({"q": q[1:], "goal": goal[1:]}).item()
    assert c[1].item() == pytest.approx(task.config.w_dist * dist + task.config.w_limit * 0.1**2, rel=1e-9)


@pytest.fixture(scope="module")
def reach_results():
    torch.set_num_threads(1)
    return {m: run_reaching(m, arms=4, steps=40, num_samples=48, seed=3, horizon=15) for m in ("MPPI", "LP-MPPI")}


@pytest.mark.parametrize("method", ["MPPI", "LP-MPPI"])
def test_batched_reaching_reaches_each_own_goal(reach_results, method):
    r = reach_results[method]
    task = ArmReach(dtype=torch.float64)
    q0 = torch.tensor(PANDA_Q_READY, dtype=torch.float64).expand(4, 7)
    start = task.distance({"q": q0, "goal": torch.tensor(r["goals"])}).numpy()
    assert np.all(r["final_distance_m"] < 0.05), r["final_distance_m"]
    assert np.all(r["final_distance_m"] < 0.3 * start)
    # Each arm went to *its* goal (the batch rows were not mixed up).
    ee = task.ee_position(torch.tensor(r["q"][-1])).numpy()
    d = np.linalg.norm(ee[:, None, :] - r["goals"][None, :, :], axis=2)
    assert np.all(np.argmin(d, axis=1) == np.arange(4))
    assert r["limit_violation"] < 0.02


def test_lpmppi_controls_are_smoother(reach_results):
    assert np.median(reach_results["LP-MPPI"]["mssd"]) < 0.5 * np.median(reach_results["MPPI"]["mssd"])


def test_cli_prints_table(capsys):
    main(["--arms", "2", "--steps", "5", "--num-samples", "8"])
    out = capsys.readouterr().out
    assert "| MPPI |" in out and "| LP-MPPI |" in out
