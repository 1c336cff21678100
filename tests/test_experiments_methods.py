"""The methods registry: ranges as data, controllers built as the core constructors build them."""

import math

import pytest
import torch

import torch_lpmppi as lp
from experiments.methods import (METHOD_NAMES, METHODS, Context, adapt_params, build_controller, resolve_params,
                                 search_space, suggest_params)

PEND = lp.models.Pendulum()


def _build(method, params, horizon=12, num_samples=16, seed=3):
    return build_controller(method, params, dynamics=PEND.dynamics, running_cost=PEND.cost, nu=1, horizon=horizon,
                            num_samples=num_samples, dt=PEND.dt, u_min=-2.0, u_max=2.0, seed=seed)


def test_registry_names_and_ranges_are_data():
    assert METHOD_NAMES == ("MPPI", "LP-MPPI", "ColoredMPPI", "SMPPI", "SCP-MPPI")
    ctx = Context(dt=0.05, horizon=15)
    lpm = METHODS["LP-MPPI"]
    assert lpm.param("sigma").bounds(ctx) == (0.1, 20.0) and lpm.param("sigma").log
    lo, hi = lpm.param("cutoff_hz").bounds(ctx)
    assert lo == 0.1 and math.isclose(hi, 0.95 * 0.5 / 0.05)  # 0.95 x Nyquist caps the nominal 10 Hz
    assert lpm.param("cutoff_hz").bounds(Context(dt=0.008, horizon=15)) == (0.1, 10.0)  # Hopper: Nyquist 62.5 Hz
    assert lpm.param("order").bounds(ctx) == (1.0, 10.0)
    assert METHODS["ColoredMPPI"].param("beta").bounds(ctx) == (0.1, 10.0)
    assert METHODS["SCP-MPPI"].param("num_knots").bounds(ctx) == (4.0, 14.0)
    assert METHODS["SMPPI"].param("smoothness_weight").bounds(ctx) == (1e-3, 10.0)
    temp = METHODS["MPPI"].param("temperature")
    assert not temp.tuned and temp.default == 1e-2
    space = search_space("LP-MPPI", ctx)
    assert set(space) == {"sigma", "cutoff_hz", "order"}
    assert "temperature" in search_space("LP-MPPI", ctx, tune_temperature=True)


@pytest.mark.parametrize("method, params, sampler_type, attrs", [
    ("MPPI", {"sigma": 0.7}, lp.White, {}),
    ("LP-MPPI", {"sigma": 0.7, "cutoff_hz": 2.5, "order": 3}, lp.LowPass, {"cutoff_hz": 2.5, "order": 3}),
    ("ColoredMPPI", {"sigma": 0.7, "beta": 2.0}, lp.Colored, {"beta": 2.0}),
    ("SMPPI", {"sigma": 0.7, "smoothness_weight": 0.3}, lp.White, {}),
    ("SCP-MPPI", {"sigma": 0.7, "num_knots": 6}, lp.Spline, {"num_knots": 6}),
])
def test_build_controller_matches_core_constructor(method, params, sampler_type, attrs):
    ctrl = _build(method, {**params, "temperature": 0.05})
    assert isinstance(ctrl.sampler, sampler_type)
    assert float(ctrl.sampler.sigma) == pytest.approx(0.7)
    assert float(ctrl.temperature) == pytest.approx(0.05)
    for k, v in attrs.items():
        assert getattr(ctrl.sampler, k) == v
    if method == "SMPPI":
        assert isinstance(ctrl, lp.SMPPI) and ctrl.smoothness_weight == 0.3 and ctrl.dt == PEND.dt
    # Same plan as the core's own named constructor with the same seed.
    common = dict(nu=1, horizon=12, num_samples=16, u_min=-2.0, u_max=2.0, seed=3, temperature=0.05)
    ref = {
        "MPPI": lambda: lp.MPPI(PEND.dynamics, PEND.cost, sampler=lp.White(0.7), **common),
        "LP-MPPI": lambda: lp.LPMPPI(PEND.dynamics, PEND.cost, sigma=0.7, cutoff_hz=2.5, order=3, dt=PEND.dt, **common),
        "ColoredMPPI": lambda: lp.ColoredMPPI(PEND.dynamics, PEND.cost, sigma=0.7, beta=2.0, dt=PEND.dt, **common),
        "SMPPI": lambda: lp.SMPPI(PEND.dynamics, PEND.cost, dt=PEND.dt, smoothness_weight=0.3, dv_max=1e9,
                                  sampler=lp.White(0.7), **common),
        "SCP-MPPI": lambda: lp.SCPMPPI(PEND.dynamics, PEND.cost, sigma=0.7, num_knots=6, dt=PEND.dt, **common),
    }[method]()
    x = torch.tensor([[2.5, 0.3]])
    for _ in range(3):
        torch.testing.assert_close(ctrl(x), ref(x))


def test_defaults_fill_missing_parameters():
    p = resolve_params("LP-MPPI", {}, Context(0.05, 10))
    assert p == {"sigma": 1.0, "cutoff_hz": 3.0, "order": 2, "temperature": 1e-2}
    # The default knot count is clipped into [4, H - 1].
    assert resolve_params("SCP-MPPI", {}, Context(0.05, 5))["num_knots"] == 4


@pytest.mark.parametrize("method, params, match", [
    ("LP-MPPI", {"cutoff_hz": 9.6}, "cutoff_hz must lie in .*9.5"),   # above 0.95 x Nyquist at dt = 0.05
    ("LP-MPPI", {"cutoff_hz": 10.0}, "cutoff_hz"),                     # at Nyquist
    ("LP-MPPI", {"order": 0}, "order"),
    ("LP-MPPI", {"order": 2.5}, "order must be an integer"),
    ("MPPI", {"sigma": 0.0}, "sigma"),
    ("SCP-MPPI", {"num_knots": 12}, "num_knots must lie in \\[4, 11\\]"),
    ("MPPI", {"cutoff_hz": 1.0}, "unknown parameter"),
])
def test_bad_parameters_raise(method, params, match):
    with pytest.raises(ValueError, match=match):
        _build(method, params)


def test_unknown_method_and_bad_dt():
    with pytest.raises(ValueError, match="unknown method 'iLQR'"):
        _build("iLQR", {})
    with pytest.raises(ValueError, match="dt"):
        build_controller("MPPI", {}, dynamics=PEND.dynamics, running_cost=PEND.cost, nu=1, horizon=5, num_samples=4,
                         dt=0.0, u_min=-2, u_max=2)


def test_search_space_overrides_and_caps():
    ctx = Context(0.05, 15)
    assert search_space("LP-MPPI", ctx, overrides={"cutoff_hz": (0.5, 5.0)})["cutoff_hz"] == ("float", 0.5, 5.0, True)
    with pytest.raises(ValueError, match="exceeds its limit"):
        search_space("LP-MPPI", ctx, overrides={"cutoff_hz": (0.5, 12.0)})
    with pytest.raises(ValueError, match="empty range"):
        search_space("SCP-MPPI", Context(0.05, 4))  # 4 knots need H - 1 >= 4


def test_adapt_params_clips_tuned_values_to_a_shorter_horizon():
    p = adapt_params("SCP-MPPI", {"sigma": 2.0, "num_knots": 12, "temperature": 0.01}, Context(0.05, 6))
    assert p == {"sigma": 2.0, "num_knots": 5, "temperature": 0.01}


def test_suggest_params_draws_inside_the_space():
    optuna = pytest.importorskip("optuna")
    space = search_space("LP-MPPI", Context(0.05, 15))
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(20):
        t = study.ask()
        p = suggest_params(t, space)
        assert 0.1 <= p["sigma"] <= 20 and 0.1 <= p["cutoff_hz"] <= 9.5 + 1e-12 and p["order"] in range(1, 11)
        resolve_params("LP-MPPI", p, Context(0.05, 15))  # every draw is a valid parameter set
        study.tell(t, 0.0)
