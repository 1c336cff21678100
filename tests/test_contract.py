"""The controller contract, checked for every controller class the library ships.

Each case builds a controller on a small double integrator (module-level dynamics and cost, so
the whole module pickles) and checks what a user may rely on whatever the variant (including the
one built in docs/guide/extending.md): ``plan`` with
``return_rollouts``, ``change_horizon``, ``state_dict`` into a fresh instance, ``torch.save`` /
``torch.load`` and ``deepcopy`` of the whole module, ``.to(torch.float64)``, independent rows of
a batch, ``reset(seed)`` and the per-row reset, ``compile=True`` (slow tier) and CUDA.

The compat classes are checked on their core (``.controller``, the ``torch_lpmppi.MPPI`` under
them) and, for pickling, as the whole pytorch_mppi-style object. Their rows: pytorch_mppi's
MPPI, SMPPI and KMPPI plan one problem, so only ``MPPI_Batched`` is checked with B > 1.
"""

import copy
import io
import re
import sys
import types
from pathlib import Path

import pytest
import torch

import torch_lpmppi as lp
from torch_lpmppi.compat import pytorch_mppi as compat
from torch_lpmppi.dial import ColoredDialMPC, DialMPC, LPDialMPC

NX, NU, H, N = 2, 1, 8, 16
DT = 0.1


def dynamics(x, u):
    """Double integrator, ``(M, 2), (M, 1) -> (M, 2)``."""
    return torch.stack([x[:, 0] + DT * x[:, 1], x[:, 1] + DT * u[:, 0]], dim=1)


def running_cost(x, u):
    return (x**2).sum(dim=1) + 0.01 * (u**2).sum(dim=1)


def _core(**kw):
    return dict(nu=NU, horizon=H, num_samples=N, u_min=-1.0, u_max=1.0, temperature=0.5, **kw)


def _docs_variant():
    """The ``EliteMPPI`` of docs/guide/extending.md, run as written (as a module, so it pickles)."""
    name = "extending_example"
    if name not in sys.modules:
        page = Path(__file__).resolve().parents[1] / "docs" / "guide" / "extending.md"
        code = next(
            b
            for b in re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)
            if "class EliteMPPI" in b
        )
        module = types.ModuleType(name)
        exec(compile(code, str(page), "exec"), module.__dict__)
        sys.modules[name] = module
    return sys.modules[name].EliteMPPI


CORE = {
    "MPPI-White": lambda **kw: lp.MPPI(
        dynamics, running_cost, sampler=lp.White(0.5), **_core(**kw)
    ),
    "MPPI-LowPass": lambda **kw: lp.MPPI(
        dynamics, running_cost, sampler=lp.LowPass(0.5, 2.0, 2, DT), **_core(**kw)
    ),
    "MPPI-Colored": lambda **kw: lp.MPPI(
        dynamics, running_cost, sampler=lp.Colored(0.5, 1.0), **_core(**kw)
    ),
    "MPPI-Spline": lambda **kw: lp.MPPI(
        dynamics, running_cost, sampler=lp.Spline(0.5, 4), **_core(**kw)
    ),
    "MPPI-Kernel": lambda **kw: lp.MPPI(
        dynamics, running_cost, sampler=lp.Kernel(0.5, 4), **_core(**kw)
    ),
    "SMPPI": lambda **kw: lp.SMPPI(dynamics, running_cost, dt=DT, **_core(**kw)),
    "DialMPC": lambda **kw: DialMPC(dynamics, running_cost, first_iterations=3, **_core(**kw)),
    "LPDialMPC": lambda **kw: LPDialMPC(
        dynamics, running_cost, cutoff_hz=2.0, dt=DT, first_iterations=3, **_core(**kw)
    ),
    "ColoredDialMPC": lambda **kw: ColoredDialMPC(
        dynamics, running_cost, beta=1.0, first_iterations=3, **_core(**kw)
    ),
    "EliteMPPI (docs)": lambda **kw: _docs_variant()(
        dynamics, running_cost, sampler=lp.LowPass(0.5, 2.0, 2, DT), num_elites=4, **_core(**kw)
    ),
}


def _compat(cls, batch_size=1, seed=0, dtype=torch.float32, device="cpu"):
    torch.manual_seed(seed)  # pytorch_mppi's classes draw from torch's global generator
    kw = dict(
        nx=NX,
        noise_sigma=0.25 * torch.eye(NU, dtype=dtype),
        num_samples=N,
        horizon=H,
        device=device,
        u_min=torch.tensor([-1.0], dtype=dtype),
        u_max=torch.tensor([1.0], dtype=dtype),
        lambda_=0.5,
    )
    if cls is compat.MPPI_Batched:
        return compat.MPPI_Batched(dynamics, running_cost, num_envs=batch_size, **kw)
    if batch_size != 1:
        pytest.skip("pytorch_mppi's MPPI, SMPPI and KMPPI plan one problem (MPPI_Batched: many)")
    return cls(dynamics, running_cost, **kw)


COMPAT = {
    "compat.MPPI": compat.MPPI,
    "compat.SMPPI": compat.SMPPI,
    "compat.KMPPI": compat.KMPPI,
    "compat.MPPI_Batched": compat.MPPI_Batched,
}
CASES = list(CORE) + list(COMPAT)


def build(case, batch_size=1, seed=0, dtype=torch.float32, device="cpu"):
    """``(controller module, pytorch_mppi-style wrapper or None)``."""
    if case in CORE:
        return CORE[case](batch_size=batch_size, seed=seed, dtype=dtype, device=device), None
    wrapper = _compat(COMPAT[case], batch_size, seed, dtype, device)
    return wrapper.controller, wrapper


def start(batch_size=1, dtype=torch.float32, device="cpu"):
    return torch.tensor(
        [[1.0, 0.0], [-0.5, 0.3], [0.2, -0.4]][:batch_size], dtype=dtype, device=device
    )


def warm_up(ctrl, x, steps=2):
    for _ in range(steps):
        ctrl(x)


PER_DIMENSION = {"u_min", "u_max", "u_init", "shift_value", "dv_max"}  # (nu,), not per row


def rows_buffers(ctrl):
    """The per-row state: the controller's own buffers whose leading dimension is the batch."""
    return {
        n: b
        for n, b in ctrl.named_buffers(recurse=False)
        if b.ndim >= 1 and b.shape[0] == ctrl.batch_size and n not in PER_DIMENSION
    }


def same_plan(a, b, x, exact=True):
    """Plan once with each (the second from the first's generator state if they share torch's)."""
    shared = a.generator is b.generator
    state = a.generator.get_state()
    ra = a.plan(x)
    if shared:
        b.generator.set_state(state)
    rb = b.plan(x)
    tol = dict(rtol=0, atol=0) if exact else {}
    torch.testing.assert_close(ra.controls, rb.controls, **tol)
    torch.testing.assert_close(ra.weights, rb.weights, **tol)


# -- the contract ------------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_plan_returns_its_rollouts(case):
    ctrl, _ = build(case)
    x = start()
    res = ctrl.plan(x, return_rollouts=True)
    assert (
        res.candidates.shape == (1, N, H, NU)
        and res.costs.shape == (1, N)
        and res.weights.shape == (1, N)
    )
    assert bool(
        ((res.candidates >= ctrl.u_min) & (res.candidates <= ctrl.u_max)).all()
    )  # in the box
    torch.testing.assert_close(res.controls, ctrl.plan_controls())
    # the reported states are those of the reported candidates, start state first
    states, costs = ctrl.rollouts(x, res.candidates)
    assert res.states.shape == (1, N, H + 1, NX)
    torch.testing.assert_close(res.states, states)
    torch.testing.assert_close(res.states[:, :, 0], x[:, None].expand(1, N, NX))
    assert (
        res.candidates.data_ptr() != ctrl.plan(x, return_rollouts=True).candidates.data_ptr()
    )  # kept, not reused


@pytest.mark.parametrize("case", CASES)
def test_change_horizon_then_plan(case):
    ctrl, wrapper = build(case)
    x = start()
    warm_up(ctrl, x)
    if case == "compat.KMPPI":  # as in the wrapper: the support points depend on the horizon
        with pytest.raises(NotImplementedError, match="KMPPI"):
            ctrl.change_horizon(H + 3)
        return
    before = ctrl.plan_controls().clone()
    for h in (H + 3, H - 3):
        ctrl.change_horizon(h)
        assert ctrl.horizon == h and ctrl.noise.horizon == h
        for name in ctrl.plan_buffers():
            assert getattr(ctrl, name).shape == (1, h, NU), name
        if isinstance(ctrl, DialMPC):
            assert ctrl.mixes.shape[1] == h and ctrl.projection.shape == (h, h)
        res = ctrl.plan(x, return_rollouts=True)
        assert res.controls.shape == (1, h, NU) and res.candidates.shape == (1, N, h, NU)
        assert bool(torch.isfinite(res.controls).all())
    ctrl2, _ = build(case)
    warm_up(ctrl2, x)
    ctrl2.change_horizon(H - 3)  # truncation keeps the head of the plan
    torch.testing.assert_close(ctrl2.plan_controls(), before[:, : H - 3], rtol=0, atol=0)


@pytest.mark.parametrize("case", CASES)
def test_state_dict_into_a_fresh_instance_plans_the_same(case):
    a, _ = build(case, seed=0)
    x = start()
    warm_up(a, x)
    b, _ = build(case, seed=1)
    b.load_state_dict(a.state_dict())
    same_plan(a, b, x)
    a.shift(), b.shift()
    same_plan(a, b, x)


@pytest.mark.parametrize("case", CASES)
def test_torch_save_and_load_of_the_whole_module(case):
    a, wrapper = build(case)
    x = start()
    warm_up(a, x)
    buf = io.BytesIO()
    torch.save(a, buf)
    buf.seek(0)
    b = torch.load(buf, weights_only=False)
    assert type(b) is type(a)
    same_plan(a, b, x)
    if wrapper is not None:  # the pytorch_mppi-style object too, with its global generator
        buf = io.BytesIO()
        torch.save(wrapper, buf)
        buf.seek(0)
        w2 = torch.load(buf, weights_only=False)
        assert w2.controller.generator is torch.default_generator
        state = torch.get_rng_state()
        s = x if isinstance(wrapper, compat.MPPI_Batched) else x[0]
        u1 = wrapper.command(s)
        torch.set_rng_state(state)
        u2 = w2.command(s)
        torch.testing.assert_close(u1, u2, rtol=0, atol=0)


@pytest.mark.parametrize("case", CASES)
def test_deepcopy_plans_the_same_and_shares_no_state(case):
    a, _ = build(case)
    x = start()
    warm_up(a, x)
    b = copy.deepcopy(a)
    assert b.nominal.data_ptr() != a.nominal.data_ptr()
    same_plan(a, b, x)
    b.reset()
    assert not torch.equal(a.plan_controls(), b.plan_controls())


@pytest.mark.parametrize("case", CASES)
def test_to_float64_plans_in_float64(case):
    ctrl, _ = build(case)
    x = start()
    ctrl.to(torch.float64)
    assert all(b.dtype == torch.float64 for b in ctrl.buffers() if b.is_floating_point())
    assert ctrl.noise.dtype == torch.float64
    res = ctrl.plan(x.double(), return_rollouts=True)
    assert res.controls.dtype == res.costs.dtype == res.candidates.dtype == torch.float64
    assert bool(torch.isfinite(res.controls).all())
    with pytest.raises(ValueError, match="dtype"):
        ctrl.plan(x)
    if (
        case in CORE
    ):  # converted equals built in float64: the derived tensors are re-designed, not rounded
        a, _ = build(case, dtype=torch.float64)
        b, _ = build(case)
        b.to(torch.float64)
        for (name, t), (_, u) in zip(a.named_buffers(), b.named_buffers()):
            torch.testing.assert_close(t, u, rtol=0, atol=0, msg=name)
        same_plan(a, b, x.double())


@pytest.mark.parametrize("case", CASES)
def test_rows_of_a_batch_plan_as_single_problems(case):
    big, _ = build(case, batch_size=3)
    x = start(3)
    draws, draw = [], big.sample_perturbations

    def recorded():
        draws.append(draw().clone())
        return draws[-1]

    big.sample_perturbations = recorded
    initial = {n: b.clone() for n, b in rows_buffers(big).items()}
    got = big.plan(x)
    assert got.controls.shape == (3, H, NU)
    for row in range(3):
        one, _ = build(case, batch_size=1)
        for name, buf in initial.items():  # the same start (compat draws a random initial plan)
            getattr(one, name).copy_(buf[row : row + 1])
        it = iter([d[row : row + 1] for d in draws])
        one.sample_perturbations = lambda it=it: next(it).clone()
        want = one.plan(x[row : row + 1])
        torch.testing.assert_close(got.controls[row], want.controls[0], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(got.weights[row], want.weights[0], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("case", CASES)
def test_reset_seed_reproduces_the_plans(case):
    ctrl, _ = build(case)
    x = start()
    runs = []
    for _ in range(2):
        ctrl.reset(seed=11)
        runs.append(torch.stack([ctrl(x) for _ in range(3)]))
        warm_up(ctrl, x)  # the history between the runs must not matter
    torch.testing.assert_close(runs[0], runs[1], rtol=0, atol=0)
    ctrl.reset(seed=12)
    assert not torch.equal(torch.stack([ctrl(x) for _ in range(3)]), runs[0])


@pytest.mark.parametrize("case", CASES)
def test_per_row_reset(case):
    ctrl, _ = build(case, batch_size=2)
    x = start(2)
    warm_up(ctrl, x, 3)
    before = {n: b.clone() for n, b in rows_buffers(ctrl).items()}
    initial, _ = build(case, batch_size=2, seed=5)
    initial.reset()  # the initial plan, every per-row buffer as after a reset
    ctrl.reset(rows=[1])
    for name, buf in rows_buffers(ctrl).items():
        torch.testing.assert_close(
            buf[0], before[name][0], rtol=0, atol=0, msg=name
        )  # row 0 keeps its warm start
        torch.testing.assert_close(buf[1], getattr(initial, name)[1], rtol=0, atol=0, msg=name)
    changed = [n for n, b in rows_buffers(ctrl).items() if not torch.equal(before[n][1], b[1])]
    assert changed  # the warm start of row 1 was not its initial plan
    res = ctrl.plan(x)
    assert bool(torch.isfinite(res.controls).all())
    with pytest.raises(ValueError, match="rows"):
        ctrl.reset(rows=[2])


# -- compile and CUDA ---------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("case", ["MPPI-LowPass", "DialMPC"])
def test_compiled_rounds_plan_as_eager_and_pickle(case):
    eager, _ = build(case)
    compiled = CORE[case](batch_size=1, seed=0, compile=True)
    assert compiled.compiled
    x = start()
    for _ in range(2):
        torch.testing.assert_close(compiled(x), eager(x), rtol=1e-5, atol=1e-6)
    b = copy.deepcopy(compiled)
    assert b.compiled and b.compile_options == {"dynamic": False}
    same_plan(compiled, b, x, exact=False)
    buf = io.BytesIO()
    torch.save(compiled, buf)
    buf.seek(0)
    same_plan(compiled, torch.load(buf, weights_only=False), x, exact=False)
    late, _ = build(case)  # compiled after construction, as compat's compile() does
    late.compile_rounds(backend="eager")
    assert copy.deepcopy(late).compile_options == {"dynamic": False, "backend": "eager"}
    torch.testing.assert_close(late(x), build(case)[0](x), rtol=1e-5, atol=1e-6)
    model_form = lp.MPPI(model=lambda s, u: (u**2).sum((2, 3)), **_core())
    with pytest.raises(ValueError, match="step form"):
        model_form.compile_rounds()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("case", CASES)
def test_cuda_plans_as_cpu_for_the_same_draws(case):
    cpu, _ = build(case, dtype=torch.float64)
    moved = copy.deepcopy(cpu)
    gpu, _ = build(case, dtype=torch.float64, device="cuda")
    for name, buf in rows_buffers(cpu).items():
        getattr(gpu, name).copy_(buf)
    rounds = getattr(cpu, "first_iterations", cpu.iterations)
    draws = [cpu.sample_perturbations().clone() for _ in range(rounds)]
    cpu._round = gpu._round = 0  # (DialMPC's schedule position)
    for ctrl, dev in ((cpu, "cpu"), (gpu, "cuda")):
        it = iter([d.to(dev) for d in draws])
        ctrl.sample_perturbations = lambda it=it: next(it).clone()
    x = start(dtype=torch.float64)
    a, b = cpu.plan(x, return_rollouts=True), gpu.plan(x.cuda(), return_rollouts=True)
    assert b.controls.device.type == "cuda" and b.candidates.device.type == "cuda"
    torch.testing.assert_close(b.controls.cpu(), a.controls, rtol=1e-9, atol=1e-10)
    torch.testing.assert_close(b.weights.cpu(), a.weights, rtol=1e-9, atol=1e-10)
    moved.to("cuda")  # a module moved after construction plans on the device
    res = moved.plan(x.cuda(), return_rollouts=True)
    assert res.controls.device.type == "cuda" and res.states.device.type == "cuda"
    assert moved.get_generator().device.type == "cuda"
    warm_up(moved, x.cuda())
    moved.reset(seed=3, rows=[0])
    assert torch.equal(moved.plan_controls()[0], moved.plan_init[0])


# -- the hooks are the extension surface ---------------------------------------------------------
def _all_subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from _all_subclasses(sub)


def test_no_variant_outside_the_controller_module_overrides_a_private_method_of_mppi():
    private = {n for n in vars(lp.MPPI) if n.startswith("_") and not n.endswith("__")}
    private |= {n for n in vars(torch.nn.Module) if n.startswith("_") and not n.endswith("__")}
    variants = [c for c in _all_subclasses(lp.MPPI) if c.__module__.startswith("torch_lpmppi")]
    assert {"DialMPC", "_MPPICore", "_SMPPICore", "_KMPPICore"} <= {c.__name__ for c in variants}
    for cls in variants:
        for klass in cls.__mro__[: cls.__mro__.index(lp.MPPI)]:
            if klass.__module__ == "torch_lpmppi.controller":
                continue
            overridden = private & set(vars(klass))
            assert not overridden, f"{klass.__qualname__} overrides {overridden}"


def test_an_old_private_hook_name_is_refused_not_silently_skipped():
    with pytest.raises(TypeError, match=r"override \['update'\]"):

        class Old(lp.MPPI):
            def _update(self, weights, candidates, eps, valid):
                pass

    class Mixin:
        def _weights(self, costs):
            pass

    with pytest.raises(TypeError, match=r"override \['weights'\]"):  # in a mixin too

        class Mixed(Mixin, lp.MPPI):
            pass

    ctrl, _ = build("MPPI-White")
    with pytest.raises(AttributeError, match="sample_perturbations"):
        ctrl._perturbations = lambda: None
