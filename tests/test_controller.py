"""The MPPI controller: Algorithm 1 reference, bounds, reproducibility, numerics, closed loop."""

import math

import numpy as np
import pytest
import torch

import torch_lpmppi as lp


# -- a tiny linear problem with a loop-based reference of Algorithm 1 ------------------------
A = np.array([[1.0, 0.1], [0.0, 1.0]])
Bm = np.array([[0.0, 0.5], [0.1, 0.0]])


def lin_dyn(x, u):
    return x @ torch.as_tensor(A.T, dtype=x.dtype) + u @ torch.as_tensor(Bm.T, dtype=x.dtype)


def lin_cost(x, u):
    return (x**2).sum(dim=1) + 0.1 * (u**2).sum(dim=1)


def lin_terminal(x):
    return 3.0 * (x**2).sum(dim=1)


def reference_algorithm1(x0, nominal, eps, temperature, u_min, u_max):
    """Plain-Python MPPI update (one iteration) for every problem b."""
    b_count, n_count, h_count, nu = eps.shape
    new = np.zeros_like(nominal)
    for b in range(b_count):
        costs, controls = [], []
        for i in range(n_count):
            u_seq = np.clip(nominal[b] + eps[b, i], u_min, u_max)
            x = x0[b].copy()
            j = 0.0
            for h in range(h_count):
                j += float(x @ x) + 0.1 * float(u_seq[h] @ u_seq[h])
                x = A @ x + Bm @ u_seq[h]
            j += 3.0 * float(x @ x)
            costs.append(j)
            controls.append(u_seq)
        costs = np.array(costs)
        w = np.exp(-(costs - costs.min()) / temperature)
        w /= w.sum()
        for i in range(n_count):
            new[b] += w[i] * controls[i]
    return new


@pytest.mark.parametrize("bounds", [(None, None), (-0.3, 0.4)])
def test_update_equals_loop_based_algorithm1_with_fixed_noise(bounds, monkeypatch):
    b, n, h, nu = 2, 6, 5, 2
    rng = np.random.default_rng(0)
    eps = rng.standard_normal((b, n, h, nu))
    x0 = rng.standard_normal((b, 2))
    ctrl = lp.MPPI(
        lin_dyn,
        lin_cost,
        terminal_cost=lin_terminal,
        nu=nu,
        horizon=h,
        num_samples=n,
        batch_size=b,
        temperature=0.7,
        u_min=bounds[0],
        u_max=bounds[1],
        u_init=0.1 if bounds[0] is None else 0.0,
        dtype=torch.float64,
    )
    nominal0 = ctrl.nominal.numpy().copy()
    monkeypatch.setattr(ctrl, "sample_perturbations", lambda: torch.as_tensor(eps))
    res = ctrl.plan(torch.as_tensor(x0))
    lo = -np.inf if bounds[0] is None else bounds[0]
    hi = np.inf if bounds[1] is None else bounds[1]
    ref = reference_algorithm1(x0, nominal0, eps, 0.7, lo, hi)
    np.testing.assert_allclose(res.controls.numpy(), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.weights.sum(dim=1).numpy(), 1.0)
    assert res.costs.shape == (b, n) and res.ess.shape == (b,)
    assert torch.all((res.ess >= 1) & (res.ess <= n))


def test_forward_returns_first_control_and_shifts_with_repeat_fill():
    ctrl = lp.MPPI(
        lin_dyn,
        lin_cost,
        nu=2,
        horizon=4,
        num_samples=8,
        seed=0,
        dtype=torch.float64,
        shift_fill="repeat",
    )
    x = torch.zeros(1, 2, dtype=torch.float64)
    res = ctrl.plan(x)
    planned = res.controls.clone()
    ctrl.shift()
    assert torch.equal(ctrl.nominal[:, :-1], planned[:, 1:])
    assert torch.equal(ctrl.nominal[:, -1], planned[:, -1])
    u = ctrl(x)
    assert u.shape == (1, 2)


def test_default_shift_fill_is_zero_for_mppi_and_repeat_for_smppi_actions():
    mppi = lp.MPPI(lin_dyn, lin_cost, nu=2, horizon=4, num_samples=8, seed=0, u_init=0.3)
    mppi.shift()
    assert torch.all(mppi.nominal[:, -1] == 0) and torch.all(mppi.nominal[:, :-1] == 0.3)
    smppi = lp.SMPPI(lin_dyn, lin_cost, dt=0.1, nu=2, horizon=4, num_samples=8, seed=0, u_init=0.3)
    smppi.shift()
    assert torch.all(smppi.actions == 0.3) and torch.all(smppi.nominal == 0)


def test_plans_never_leave_the_control_box():
    seen = []

    def dyn(x, u):
        seen.append(u.clone())
        return x + 0.1 * u

    ctrl = lp.LPMPPI(
        dyn,
        lambda x, u: ((x - 5.0) ** 2).sum(1),
        sigma=3.0,
        cutoff_hz=2.0,
        order=2,
        dt=0.05,
        nu=2,
        horizon=10,
        num_samples=64,
        batch_size=3,
        u_min=[-0.5, -1.0],
        u_max=[0.2, 1.0],
        seed=1,
    )
    x = torch.zeros(3, 2)
    for _ in range(15):
        u = ctrl(x)
        assert torch.all(u >= ctrl.u_min) and torch.all(u <= ctrl.u_max)
        assert torch.all(ctrl.nominal >= ctrl.u_min) and torch.all(ctrl.nominal <= ctrl.u_max)
        x = x + 0.1 * u
    allu = torch.cat(seen)
    assert torch.all(allu >= ctrl.u_min) and torch.all(allu <= ctrl.u_max)
    # The goal lies outside the box: the plan saturates at the upper bound.
    assert torch.allclose(u, ctrl.u_max.expand(3, 2), atol=0.05)


def test_same_seed_same_plan_and_different_seed_different_plan():
    pend = lp.models.Pendulum()
    x = torch.tensor([[2.0, 0.5]])

    def make(seed):
        return lp.LPMPPI(
            pend.dynamics,
            pend.cost,
            sigma=1.0,
            cutoff_hz=3.0,
            order=2,
            dt=0.05,
            nu=1,
            horizon=20,
            num_samples=64,
            seed=seed,
        )

    a, b, c = make(3).plan(x), make(3).plan(x), make(4).plan(x)
    assert torch.equal(a.controls, b.controls) and torch.equal(a.costs, b.costs)
    assert not torch.equal(a.controls, c.controls)


def test_state_dict_round_trips_the_warm_start_and_the_random_stream():
    pend = lp.models.Pendulum()
    kw = dict(sigma=1.0, cutoff_hz=3.0, order=2, dt=0.05, nu=1, horizon=20, num_samples=32)
    a = lp.LPMPPI(pend.dynamics, pend.cost, seed=0, **kw)
    x = torch.tensor([[math.pi, 0.0]])
    for _ in range(3):
        x = pend.dynamics(x, a(x))
    b = lp.LPMPPI(pend.dynamics, pend.cost, seed=99, **kw)
    b.load_state_dict(a.state_dict())
    assert torch.equal(a.nominal, b.nominal)
    assert torch.equal(a(x), b(x))


def test_loading_another_controllers_state_swaps_the_noise_together_with_sampler_and_repr():
    # Trap: the controller used to copy sigma and the mixing matrix into its own buffers, so
    # loading an LP-MPPI state into an MPPI controller swapped the noise while ctrl.sampler and
    # the repr still said White.
    pend = lp.models.Pendulum()
    kw = dict(nu=1, horizon=20, num_samples=32)
    src = lp.LPMPPI(
        pend.dynamics, pend.cost, sigma=0.6, cutoff_hz=2.0, order=3, dt=0.05, seed=0, **kw
    )
    dst = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), seed=5, **kw)
    dst.load_state_dict(src.state_dict())
    assert dst.sampler == src.sampler and isinstance(dst.sampler, lp.LowPass)
    assert "LowPass(sigma=0.6" in repr(dst) and "White" not in repr(dst)
    assert torch.equal(dst.noise.mix, src.noise.mix) and torch.equal(
        dst.noise.scale, src.noise.scale
    )
    x = torch.tensor([[math.pi, 0.0]])
    assert torch.equal(dst(x), src(x))
    # A state bound to another horizon is refused with a clear error, not half-loaded.
    other = lp.MPPI(pend.dynamics, pend.cost, nu=1, horizon=25, num_samples=32)
    with pytest.raises(ValueError, match="horizon=20, this sampler to horizon=25"):
        other.load_state_dict(src.state_dict())


def test_loaded_bounds_switch_clipping_on():
    # Trap: loading bounds into an unbounded controller set the u_min/u_max buffers but left
    # clipping off, and the plan reached |u| = 5.8 with u_max = 1 loaded.
    def dyn(x, u):
        return x + 0.1 * u

    def cost(x, u):
        return ((x - 50.0) ** 2).sum(1)  # pulls the controls far beyond the box

    kw = dict(nu=1, horizon=10, num_samples=64, sampler=lp.White(3.0), seed=0)
    bounded = lp.MPPI(dyn, cost, u_min=-1.0, u_max=1.0, **kw)
    free = lp.MPPI(dyn, cost, **kw)
    free.load_state_dict(bounded.state_dict())
    x = torch.zeros(1, 1)
    for _ in range(10):
        res = free.plan(x)
        assert res.controls.abs().max() <= 1.0
        x = dyn(x, free(x))
    # And the other way round: loading infinite bounds switches clipping off again.
    bounded.load_state_dict(lp.MPPI(dyn, cost, **kw).state_dict())
    assert bounded.plan(torch.zeros(1, 1)).controls.abs().max() > 1.0
    bad = bounded.state_dict()
    bad["u_min"] = torch.tensor([2.0])
    bad["u_max"] = torch.tensor([1.0])
    with pytest.raises(ValueError, match="u_min must be <= u_max"):
        bounded.load_state_dict(bad)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtype_is_kept_end_to_end(dtype):
    pend = lp.models.Pendulum()
    ctrl = lp.MPPI(pend.dynamics, pend.cost, nu=1, horizon=10, num_samples=16, seed=0, dtype=dtype)
    res = ctrl.plan(torch.tensor([[1.0, 0.0]], dtype=dtype))
    assert res.controls.dtype == dtype and res.costs.dtype == dtype and ctrl.nominal.dtype == dtype
    other = torch.float64 if dtype == torch.float32 else torch.float32
    with pytest.raises(ValueError, match="dtype"):
        ctrl(torch.tensor([[1.0, 0.0]], dtype=other))
    ctrl.to(other)
    assert (
        ctrl.nominal.dtype == other and ctrl(torch.tensor([[1.0, 0.0]], dtype=other)).dtype == other
    )


def test_nan_and_inf_costs_are_ignored_and_all_invalid_keeps_the_nominal():
    class Model:
        def __init__(self):
            self.bad = "some"

        def rollout(self, state, U):
            j = (U**2).sum(dim=(2, 3))
            if self.bad == "some":
                j[:, ::2] = float("nan")
                j[:, 1] = float("inf")
            elif self.bad == "row":
                j[0] = float("nan")
            return j

    model = Model()
    ctrl = lp.MPPI(model=model, nu=1, horizon=5, num_samples=10, batch_size=2, seed=0, u_init=0.3)
    res = ctrl.plan(torch.zeros(2, 1))
    assert torch.all(res.weights[:, ::2] == 0) and torch.all(res.weights[:, 1] == 0)
    assert torch.isinf(res.costs[:, ::2]).all()
    assert not res.all_invalid.any()
    model.bad = "row"
    before = ctrl.nominal.clone()
    res = ctrl.plan(torch.zeros(2, 1))
    assert res.all_invalid.tolist() == [True, False]
    assert torch.equal(ctrl.nominal[0], before[0]) and not torch.equal(ctrl.nominal[1], before[1])
    assert res.ess[0] == 0 and torch.all(res.weights[0] == 0)


def test_include_nominal_keeps_the_unperturbed_sequence_as_sample_zero():
    got = {}

    def model(state, U):
        got["U"] = U.clone()
        return (U**2).sum(dim=(2, 3))

    ctrl = lp.MPPI(
        model=model,
        nu=2,
        horizon=6,
        num_samples=5,
        batch_size=2,
        include_nominal=True,
        u_init=0.25,
        seed=0,
    )
    ctrl.plan(torch.zeros(2, 3))
    assert torch.all(got["U"][:, 0] == 0.25)
    assert not torch.all(got["U"][:, 1] == 0.25)


def test_batched_problems_with_a_pytree_state_reach_their_own_goals():
    goals = torch.tensor([[-1.0], [0.5], [2.0]])

    def dyn(x, u):
        return {"pos": x["pos"] + 0.1 * u, "goal": x["goal"]}

    def cost(x, u):
        return ((x["pos"] - x["goal"]) ** 2).sum(1) + 1e-3 * (u**2).sum(1)

    ctrl = lp.LPMPPI(
        dyn,
        cost,
        sigma=1.0,
        cutoff_hz=2.0,
        order=2,
        dt=0.1,
        nu=1,
        horizon=15,
        num_samples=128,
        batch_size=3,
        temperature=0.02,
        seed=0,
    )
    x = {"pos": torch.zeros(3, 1), "goal": goals}
    tail = []
    for t in range(60):
        x = dyn(x, ctrl(x))
        if t >= 40:
            tail.append(x["pos"])
    tail = torch.stack(tail)
    assert torch.all((tail.mean(0) - goals).abs() < 0.1)  # every problem holds its own goal
    assert torch.all((tail - goals).abs() < 0.5)


def test_more_iterations_lower_the_planned_cost():
    def costs_after(iterations):
        ctrl = lp.MPPI(
            lin_dyn,
            lin_cost,
            terminal_cost=lin_terminal,
            nu=2,
            horizon=10,
            num_samples=32,
            iterations=iterations,
            temperature=0.5,
            seed=0,
            dtype=torch.float64,
        )
        x = torch.tensor([[2.0, -1.0]], dtype=torch.float64)
        ctrl.plan(x)
        probe = lp.MPPI(
            lin_dyn,
            lin_cost,
            terminal_cost=lin_terminal,
            nu=2,
            horizon=10,
            num_samples=1,
            include_nominal=True,
            dtype=torch.float64,
        )
        probe.nominal.copy_(ctrl.nominal)
        return float(probe.plan(x).costs[0, 0])

    assert costs_after(8) < 0.9 * costs_after(1)


def pendulum_episode(ctrl, seed, steps=120):
    pend = lp.models.Pendulum()
    ctrl.reset(seed)
    x = torch.tensor([[math.pi, 0.0]], dtype=ctrl.nominal.dtype)
    costs, us = [], []
    for _ in range(steps):
        u = ctrl(x)
        costs.append(float(pend.cost(x, u)))
        us.append(u)
        x = pend.dynamics(x, u)
    return np.array(costs), torch.cat(us)


PENDULUM_MEAN_COST_THRESHOLD = 3.5  # per step over 120 steps; hanging at the bottom scores 9.87
PENDULUM_FINAL_COST_THRESHOLD = 0.05  # upright and still over the last 30 steps


@pytest.mark.parametrize(
    "sampler",
    [
        pytest.param(lp.White(1.0), id="MPPI"),
        pytest.param(
            lp.LowPass(1.0, cutoff_hz=3.0, order=2, dt=0.05, init="zero"), id="LP-MPPI-zero"
        ),
        pytest.param(
            lp.LowPass(1.0, cutoff_hz=3.0, order=2, dt=0.05, init="stationary"),
            id="LP-MPPI-stationary",
        ),
        pytest.param(lp.Colored(1.0, beta=1.0), id="ColoredMPPI"),
        pytest.param(lp.Spline(1.0, num_knots=6), id="SCP-MPPI"),
    ],
)
def test_torch_pendulum_swing_up_is_solved_over_five_seeds(sampler):
    pend = lp.models.Pendulum()
    ctrl = lp.MPPI(
        pend.dynamics,
        pend.cost,
        sampler=sampler,
        nu=1,
        horizon=30,
        num_samples=256,
        temperature=1.0,
        u_min=-2.0,
        u_max=2.0,
        seed=0,
    )
    means, finals = [], []
    for seed in range(5):
        costs, us = pendulum_episode(ctrl, seed)
        means.append(costs.mean())
        finals.append(costs[-30:].mean())
        assert torch.all(us.abs() <= 2.0)
    assert np.mean(means) < PENDULUM_MEAN_COST_THRESHOLD
    assert max(finals) < PENDULUM_FINAL_COST_THRESHOLD


def test_smppi_swings_up_the_pendulum_with_smoother_controls_than_mppi():
    pend = lp.models.Pendulum()
    common = dict(nu=1, horizon=30, num_samples=256, temperature=1.0, u_min=-2.0, u_max=2.0, seed=0)
    smppi = lp.SMPPI(
        pend.dynamics,
        pend.cost,
        dt=pend.dt,
        smoothness_weight=0.3,
        sampler=lp.White(10.0),
        **common,
    )
    mppi = lp.MPPI(pend.dynamics, pend.cost, sampler=lp.White(1.0), **common)
    for seed in range(3):
        cs, us = pendulum_episode(smppi, seed, steps=150)
        cm, um = pendulum_episode(mppi, seed, steps=150)
        # The lifted input settles more slowly than MPPI: looser, stated thresholds
        # (upright within ~0.35 rad).
        assert cs.mean() < 3.0 and cs[-30:].mean() < 0.15
        assert lp.metrics.mssd(us) < 0.5 * lp.metrics.mssd(um)


@pytest.mark.slow
def test_compiled_rollout_gives_the_same_costs_as_eager():
    pend = lp.models.Pendulum()
    kw = dict(nu=1, horizon=8, num_samples=16, seed=0, dtype=torch.float64)
    eager = lp.MPPI(pend.dynamics, pend.cost, **kw)
    compiled = lp.MPPI(pend.dynamics, pend.cost, compile=True, **kw)
    x = torch.tensor([[2.0, 0.1]], dtype=torch.float64)
    a, b = eager.plan(x), compiled.plan(x)
    torch.testing.assert_close(a.costs, b.costs, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(a.controls, b.controls, rtol=1e-10, atol=1e-10)


# -- bad input ---------------------------------------------------------------------------------
PEND = lp.models.Pendulum()
OK = dict(nu=1, horizon=10, num_samples=8)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(horizon=1), "horizon must be an integer >= 2, got 1"),
        (dict(num_samples=0), "num_samples must be an integer >= 1, got 0"),
        (dict(temperature=0.0), "temperature must be finite and > 0"),
        (dict(u_min=1.0, u_max=-1.0), r"u_min must be <= u_max.*\[1.0\].*\[-1.0\]"),
        (dict(u_min=[-1.0, -1.0]), r"u_min must be a scalar or have shape \(nu,\) = \(1,\)"),
        (dict(u_min=-1.0, u_max=1.0, u_init=3.0), "u_init"),
        (dict(iterations=0), "iterations"),
        (dict(batch_size=0), "batch_size"),
        (dict(u_max=torch.tensor([1.0], dtype=torch.float64)), "u_max has dtype torch.float64"),
        (dict(sampler=lp.White([1.0, 2.0])), "sampler sigma has 2 entries but nu=1"),
        (dict(shift_fill="mirror"), "shift_fill"),
    ],
)
def test_controller_rejects_bad_parameters_with_named_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        lp.MPPI(PEND.dynamics, PEND.cost, **{**OK, **kwargs})


def test_wrong_shapes_from_user_functions_name_the_expected_shape():
    bad_cost = lp.MPPI(PEND.dynamics, lambda x, u: x, **OK)
    with pytest.raises(
        ValueError, match=r"running_cost must return a tensor of shape \(M,\) = \(8,\)"
    ):
        bad_cost.plan(torch.zeros(1, 2))
    bad_dyn = lp.MPPI(lambda x, u: x[:, :1], PEND.cost, **OK)
    with pytest.raises(
        ValueError, match=r"dynamics must return the next state with shape \(8, 2\)"
    ):
        bad_dyn.plan(torch.zeros(1, 2))
    bad_model = lp.MPPI(model=lambda s, U: U.sum(dim=(2, 3)).T, batch_size=2, **OK)
    with pytest.raises(ValueError, match=r"costs of shape \(B, N\) = \(2, 8\), got \(8, 2\)"):
        bad_model.plan(torch.zeros(2, 2))
    ok = lp.MPPI(PEND.dynamics, PEND.cost, batch_size=2, **OK)
    with pytest.raises(ValueError, match=r"B = batch_size = 2, got \(3, 2\)"):
        ok.plan(torch.zeros(3, 2))


def test_step_and_trajectory_forms_are_exclusive():
    with pytest.raises(ValueError, match="not both"):
        lp.MPPI(PEND.dynamics, PEND.cost, model=lambda s, U: None, **OK)
    with pytest.raises(ValueError, match="needs both"):
        lp.MPPI(PEND.dynamics, **OK)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_plan_matches_cpu_plan_for_the_same_noise(monkeypatch):
    pend = lp.models.Pendulum()
    eps = torch.randn(2, 64, 20, 1, dtype=torch.float64)
    plans = []
    for device in ("cpu", "cuda"):
        ctrl = lp.LPMPPI(
            pend.dynamics,
            pend.cost,
            sigma=1.0,
            cutoff_hz=3.0,
            order=2,
            dt=0.05,
            nu=1,
            horizon=20,
            num_samples=64,
            batch_size=2,
            u_min=-2,
            u_max=2,
            dtype=torch.float64,
            device=device,
            seed=0,
        )
        monkeypatch.setattr(ctrl, "sample_perturbations", lambda d=device: eps.to(d))
        plans.append(
            ctrl.plan(
                torch.tensor([[3.0, 0.0], [1.0, 0.5]], dtype=torch.float64, device=device)
            ).controls.cpu()
        )
        assert (
            ctrl(torch.zeros(2, 2, dtype=torch.float64, device=device)).device.type == "cuda"
            or device == "cpu"
        )
    torch.testing.assert_close(plans[0], plans[1], rtol=1e-9, atol=1e-9)


# -- regression tests for defects found with bad input ---------------------------------------------
def test_bug_nan_or_inf_state_raises_instead_of_returning_the_stale_nominal():
    ctrl = lp.MPPI(PEND.dynamics, PEND.cost, batch_size=3, seed=0, **OK)
    x = torch.zeros(3, 2)
    x[1, 0] = float("nan")
    x[2, 1] = float("inf")
    with pytest.raises(ValueError, match=r"NaN or inf in problem row\(s\) \[1, 2\]"):
        ctrl(x)
    traj = lp.MPPI(model=lambda s, U: U.sum(dim=(2, 3)), **OK)
    with pytest.raises(ValueError, match=r"row\(s\) \[0\]"):
        traj.plan(np.array([[np.nan, 0.0]]))


def test_bug_numpy_state_in_the_step_form_reaches_the_dynamics_as_an_expanded_tensor():
    seen = {}

    def dyn(x, u):
        seen["x"] = x
        return PEND.dynamics(x, u)

    ctrl = lp.MPPI(dyn, PEND.cost, seed=0, **OK)
    u = ctrl(np.array([[1.0, 0.0]]))
    assert (
        torch.is_tensor(seen["x"])
        and seen["x"].shape == (8, 2)
        and seen["x"].dtype == torch.float32
    )
    ref = lp.MPPI(dyn, PEND.cost, seed=0, **OK)(torch.tensor([[1.0, 0.0]]))
    assert torch.equal(u, ref)


@pytest.mark.parametrize("dtype,temperature", [(torch.float16, 1e-8), (torch.float32, 1e-46)])
def test_bug_temperature_that_underflows_in_the_dtype_is_refused(dtype, temperature):
    with pytest.raises(
        ValueError, match=rf"temperature must be finite and > 0 in the controller's dtype {dtype}"
    ):
        lp.MPPI(model=lambda s, U: U.sum(dim=(2, 3)), temperature=temperature, dtype=dtype, **OK)
    ctrl = lp.MPPI(model=lambda s, U: U.sum(dim=(2, 3)), temperature=1e-30, **OK)
    with pytest.raises(ValueError, match="temperature"):
        ctrl.half()  # converting the buffers would underflow it too


@pytest.mark.parametrize("name", ["u_init", "shift_fill"])
def test_bug_infinite_u_init_or_shift_fill_is_refused(name):
    with pytest.raises(ValueError, match=rf"{name} must be finite, got \[inf\]"):
        lp.MPPI(PEND.dynamics, PEND.cost, **{**OK, name: float("inf")})


def test_bug_obscure_errors_now_name_the_parameter():
    with pytest.raises(ValueError, match="horizon must be an integer >= 2, got None"):
        lp.MPPI(PEND.dynamics, PEND.cost, nu=1, horizon=None, num_samples=8)
    with pytest.raises(ValueError, match="sigma is the per-dimension standard deviation"):
        lp.MPPI(
            PEND.dynamics, PEND.cost, sampler=lp.White(torch.eye(2)), nu=2, horizon=5, num_samples=4
        )
    with pytest.raises(ValueError, match="freqs_hz must be finite"):
        lp.LowPass(1.0, 2.0, 2, 0.05).psd([float("nan")])


def test_bug_stationary_lowpass_beyond_1024_steps():
    s = lp.LowPass(1.0, 2.0, 2, 0.05)
    cov = s.covariance(1500)
    np.testing.assert_allclose(np.diag(cov), 1.0, atol=1e-9)
    r = _autocovariance_from_sosfilt(s.sos, 1500)
    np.testing.assert_allclose(cov[0, 1100:1110], r[1100:1110] / r[0], atol=1e-12)
    eps = s.bind(1025, 1).sample((2,))  # the case that once failed (the square root takes seconds)
    assert eps.shape == (2, 1025, 1) and bool(torch.isfinite(eps).all())


def _autocovariance_from_sosfilt(sos, lags):
    import scipy.signal

    h = scipy.signal.sosfilt(sos, np.r_[1.0, np.zeros(8191)])
    return np.array([h[: len(h) - k] @ h[k:] for k in range(lags)])


# -- per-row reset ----------------------------------------------------------------------------
def _tracking_model(state, U):
    """Trajectory model ``J = sum_h (u_h - sin(0.4 h))**2``; rows and samples are independent."""
    target = torch.sin(0.4 * torch.arange(U.shape[2], dtype=U.dtype))[:, None]
    return ((U - target) ** 2).sum(dim=(2, 3))


def _feed(ctrl, draws):
    """Make ``ctrl`` use the given perturbations, one per round, in order."""
    it = iter(draws)
    ctrl.sample_perturbations = lambda: next(it).clone()


ROW_KW = dict(
    model=_tracking_model,
    nu=1,
    horizon=6,
    num_samples=16,
    temperature=0.5,
    u_min=-1.0,
    u_max=1.0,
    u_init=0.2,
    dtype=torch.float64,
)


@pytest.mark.parametrize("cls", [lp.MPPI, lp.SMPPI])
def test_per_row_reset_equals_a_fresh_row_and_keeps_the_other_rows_warm_start(cls):
    kw = dict(ROW_KW, **({"dt": 0.5} if cls is lp.SMPPI else {}))
    names = ("nominal", "actions") if cls is lp.SMPPI else ("nominal",)
    ctrl = cls(batch_size=2, seed=0, **kw)
    for _ in range(3):  # a warm start: plan and shift
        ctrl(torch.zeros(2, 1))
    warm = {n: getattr(ctrl, n)[0].clone() for n in names}
    assert not torch.equal(ctrl.plan_controls()[1], ctrl.plan_init[1])
    ctrl.reset(rows=[1])
    torch.testing.assert_close(ctrl.plan_controls()[1], ctrl.plan_init[1], rtol=0, atol=0)
    for n in names:
        torch.testing.assert_close(getattr(ctrl, n)[0], warm[n], rtol=0, atol=0)
    if cls is lp.SMPPI:
        assert bool((ctrl.nominal[1] == 0).all())  # the derivative's warm start is gone too
    eps = ctrl.noise.sample((2, 16), torch.Generator().manual_seed(5)).clone()
    _feed(ctrl, [eps])
    got = ctrl.plan(torch.zeros(2, 1))
    # references: single-row controllers, one fresh and one carrying row 0's warm start
    fresh, kept = cls(batch_size=1, **kw), cls(batch_size=1, **kw)
    for n in names:
        getattr(kept, n).copy_(warm[n][None])
    for ref, row in ((fresh, 1), (kept, 0)):
        _feed(ref, [eps[row : row + 1]])
        want = ref.plan(torch.zeros(1, 1))
        torch.testing.assert_close(got.controls[row], want.controls[0], rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(got.weights[row], want.weights[0], rtol=1e-12, atol=1e-12)


def test_reset_rows_accepts_masks_and_indices_and_names_bad_input():
    ctrl = lp.MPPI(batch_size=3, seed=0, **ROW_KW)
    ctrl.plan(torch.zeros(3, 1))
    planned = ctrl.nominal.clone()
    outcomes = []
    masks = (torch.tensor([False, True, False]), [False, True, False])
    for rows in ([1], (-2,), np.array([1]), torch.tensor([1]), *masks):
        ctrl.nominal.copy_(planned)
        ctrl.reset(rows=rows)
        outcomes.append(ctrl.nominal.clone())
    assert all(torch.equal(o, outcomes[0]) for o in outcomes)
    assert torch.equal(outcomes[0][[0, 2]], planned[[0, 2]])
    assert torch.equal(outcomes[0][1], ctrl.plan_init[1])
    ctrl.nominal.copy_(planned)
    ctrl.reset(rows=[])  # no row
    assert torch.equal(ctrl.nominal, planned)
    ctrl.reset()  # every row
    assert torch.equal(ctrl.nominal, ctrl.plan_init)
    for bad in ([3], [-4], [0.5], [[0, 1]], torch.tensor([True, False]), "all"):
        with pytest.raises(ValueError, match="rows"):
            ctrl.reset(rows=bad)
    with pytest.raises(ValueError, match="seed"):
        ctrl.reset(seed="1")


def test_reset_seed_reseeds_one_generator_for_the_batch_whichever_rows_are_reset():
    ctrl = lp.MPPI(batch_size=2, seed=0, **ROW_KW)
    ctrl.plan(torch.zeros(2, 1))
    ctrl.reset(seed=7, rows=[0])
    first = ctrl.plan(torch.zeros(2, 1)).costs
    other = lp.MPPI(batch_size=2, seed=1, **ROW_KW)
    other.reset(seed=7)  # another history, every row reset: row 0 plans the same
    second = other.plan(torch.zeros(2, 1)).costs
    torch.testing.assert_close(first[0], second[0], rtol=0, atol=0)
