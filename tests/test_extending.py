"""The variant in docs/guide/extending.md, run as written, against a step-by-step reference loop."""

import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch

import torch_lpmppi as lp

PAGE = Path(__file__).resolve().parents[1] / "docs" / "guide" / "extending.md"


def load_example(name="extending_example"):
    """Execute the page's ``EliteMPPI`` code block as a module (so that its class pickles)."""
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)
    code = next(b for b in blocks if "class EliteMPPI" in b)
    module = sys.modules.get(name)
    if module is None:
        module = types.ModuleType(name)
        exec(compile(code, str(PAGE), "exec"), module.__dict__)
        sys.modules[name] = module
    return module


A = np.array([[1.0, 0.1], [0.0, 1.0]])
Bu = np.array([0.0, 0.1])
B, N, H, K, STEP, SIGMA, ITERS = 2, 12, 6, 4, 0.6, 0.5, 2


def dynamics(x, u):
    return x @ torch.as_tensor(A.T, dtype=x.dtype) + u * torch.as_tensor(Bu, dtype=x.dtype)


def cost(x, u):
    return (x**2).sum(dim=1) + 0.1 * (u**2).sum(dim=1)


def reference(x0, seed, calls):
    """The elite update in plain loops: white draws from the same seed, clip, roll out, average the
    K cheapest, blend by STEP, clip; then the receding-horizon shift with zero fill."""
    g = torch.Generator().manual_seed(seed)
    nominal = np.zeros((B, H, 1))
    actions, plans = [], []
    for _ in range(calls):
        for _ in range(ITERS):
            z = torch.randn((H, B, N, 1), generator=g, dtype=torch.float64).numpy()
            for b in range(B):
                costs, seqs = [], []
                for n in range(N):
                    u = np.clip(nominal[b] + SIGMA * z[:, b, n], -1.0, 1.0)
                    x, j = x0[b].copy(), 0.0
                    for h in range(H):
                        j += float(x @ x) + 0.1 * float(u[h, 0] ** 2)
                        x = A @ x + Bu * u[h, 0]
                    costs.append(j)
                    seqs.append(u)
                elite = np.argsort(costs)[:K]
                target = np.mean([seqs[i] for i in elite], axis=0)
                nominal[b] = np.clip((1 - STEP) * nominal[b] + STEP * target, -1.0, 1.0)
        plans.append(nominal.copy())
        actions.append(nominal[:, 0].copy())
        nominal = np.concatenate([nominal[:, 1:], np.zeros((B, 1, 1))], axis=1)
    return np.array(actions), np.array(plans)


def make(**kw):
    elite = load_example().EliteMPPI
    args = dict(
        nu=1,
        horizon=H,
        num_samples=N,
        batch_size=B,
        sampler=lp.White(SIGMA),
        u_min=-1.0,
        u_max=1.0,
        iterations=ITERS,
        num_elites=K,
        step_size=STEP,
        seed=3,
        dtype=torch.float64,
    )
    return elite(dynamics, cost, **{**args, **kw})


def test_docs_variant_equals_the_step_by_step_elite_update():
    ctrl = make()
    x0 = np.array([[1.0, 0.0], [-0.5, 0.4]])
    want_actions, want_plans = reference(x0, 3, calls=3)
    for call in range(3):
        res = ctrl.plan(torch.as_tensor(x0))
        np.testing.assert_allclose(res.controls.numpy(), want_plans[call], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            res.controls[:, 0].numpy(), want_actions[call], rtol=1e-12, atol=1e-12
        )
        assert bool(((res.weights == 0) | (res.weights == 1.0 / K)).all()) and bool(
            (res.weights > 0).sum(1).eq(K).all()
        )
        ctrl.shift()


def test_docs_variant_never_picks_an_invalid_sample_and_keeps_an_all_invalid_row():
    ctrl = make(num_samples=6, num_elites=3)
    nan, inf = float("nan"), float("inf")
    costs = torch.tensor([[5.0, nan, 1.0, inf, 2.0, 9.0], [nan] * 6], dtype=torch.float64)
    costs_out, w, valid = ctrl.weights(costs)
    want = torch.tensor([[1, 0, 1, 0, 1, 0], [0] * 6], dtype=torch.float64) / 3  # 1.0, 2.0 and 5.0
    torch.testing.assert_close(w, want, rtol=0, atol=1e-15)
    assert valid.tolist() == [True, False] and bool(torch.isinf(costs_out[1]).all())
    few = ctrl.weights(torch.tensor([[inf, 2.0, inf, inf, inf, inf]] * 2, dtype=torch.float64))[1]
    assert few[:, 1].tolist() == [
        1.0,
        1.0,
    ]  # fewer valid samples than elites: the valid ones share the weight
    with pytest.raises(ValueError, match="num_elites"):
        make(num_elites=N + 1)
    with pytest.raises(ValueError, match="step_size"):
        make(step_size=0.0)


def test_docs_variant_runs_the_page_doctest():
    import doctest

    module = load_example()
    results = doctest.testmod(module, verbose=False)
    assert results.attempted >= 2 and results.failed == 0
