"""The methods registry: ranges as data, controllers built as the core constructors build them."""

import math

import pytest
import torch

import torch_lpmppi as lp
from experiments.methods import (
    LEGACY_SETTINGS,
    METHOD_NAMES,
    METHODS,
    Context,
    adapt_params,
    build_controller,
    check_settings,
    resolve_params,
    search_space,
    settings_identity,
    unflatten_params,
)

PEND = lp.models.Pendulum()


def _build(method, params, horizon=12, num_samples=16, seed=3, **kw):
    return build_controller(
        method,
        params,
        dynamics=PEND.dynamics,
        running_cost=PEND.cost,
        nu=1,
        horizon=horizon,
        num_samples=num_samples,
        dt=PEND.dt,
        u_min=-2.0,
        u_max=2.0,
        seed=seed,
        **kw,
    )


def test_registry_names_and_ranges_are_data():
    assert METHOD_NAMES == ("MPPI", "LP-MPPI", "ColoredMPPI", "SMPPI", "SCP-MPPI")
    ctx = Context(dt=0.05, horizon=15)
    lpm = METHODS["LP-MPPI"]
    assert lpm.param("sigma").bounds(ctx) == (0.1, 20.0) and lpm.param("sigma").log
    lo, hi = lpm.param("cutoff_hz").bounds(ctx)
    assert lo == 0.1 and math.isclose(
        hi, 0.95 * 0.5 / 0.05
    )  # 0.95 x Nyquist caps the nominal 10 Hz
    assert lpm.param("cutoff_hz").bounds(Context(dt=0.008, horizon=15)) == (
        0.1,
        10.0,
    )  # Hopper: Nyquist 62.5 Hz
    assert lpm.param("order").bounds(ctx) == (1.0, 10.0)
    assert METHODS["ColoredMPPI"].param("beta").bounds(ctx) == (0.1, 10.0)
    assert METHODS["SCP-MPPI"].param("num_knots").bounds(ctx) == (4.0, 14.0)
    assert METHODS["SMPPI"].param("smoothness_weight").bounds(ctx) == (1e-3, 10.0)
    temp = METHODS["MPPI"].param("temperature")
    assert not temp.tuned and temp.default == 1e-2
    space = search_space("LP-MPPI", ctx)
    assert set(space) == {"sigma", "cutoff_hz", "order"}
    assert "temperature" in search_space("LP-MPPI", ctx, tune_temperature=True)


@pytest.mark.parametrize(
    "method, params, sampler_type, attrs",
    [
        ("MPPI", {"sigma": 0.7}, lp.White, {}),
        (
            "LP-MPPI",
            {"sigma": 0.7, "cutoff_hz": 2.5, "order": 3},
            lp.LowPass,
            {"cutoff_hz": 2.5, "order": 3},
        ),
        ("ColoredMPPI", {"sigma": 0.7, "beta": 2.0}, lp.Colored, {"beta": 2.0}),
        ("SMPPI", {"sigma": 0.7, "smoothness_weight": 0.3}, lp.White, {}),
        ("SCP-MPPI", {"sigma": 0.7, "num_knots": 6}, lp.Spline, {"num_knots": 6}),
    ],
)
@pytest.mark.parametrize("shift_fill", [None, "repeat"])
def test_build_controller_matches_core_constructor(method, params, sampler_type, attrs, shift_fill):
    settings = {} if shift_fill is None else {"shift_fill": shift_fill}
    ctrl = _build(method, {**params, "temperature": 0.05}, settings=settings)
    assert isinstance(ctrl.sampler, sampler_type)
    assert float(ctrl.sampler.sigma) == pytest.approx(0.7)
    assert float(ctrl.temperature) == pytest.approx(0.05)
    for k, v in attrs.items():
        assert getattr(ctrl.sampler, k) == v
    if method == "SMPPI":
        assert isinstance(ctrl, lp.SMPPI) and ctrl.smoothness_weight == 0.3 and ctrl.dt == PEND.dt
    # Same plan as the core's own named constructor with the same seed: the library's defaults
    # (shift_fill "zero" for MPPI, "repeat" for SMPPI) unless a setting says otherwise.
    library_default = "repeat" if method == "SMPPI" else "zero"
    assert ctrl.shift_mode == (shift_fill or library_default)
    common = dict(
        nu=1,
        horizon=12,
        num_samples=16,
        u_min=-2.0,
        u_max=2.0,
        seed=3,
        temperature=0.05,
        **settings,
    )
    ref = {
        "MPPI": lambda: lp.MPPI(PEND.dynamics, PEND.cost, sampler=lp.White(0.7), **common),
        "LP-MPPI": lambda: lp.LPMPPI(
            PEND.dynamics, PEND.cost, sigma=0.7, cutoff_hz=2.5, order=3, dt=PEND.dt, **common
        ),
        "ColoredMPPI": lambda: lp.ColoredMPPI(
            PEND.dynamics, PEND.cost, sigma=0.7, beta=2.0, dt=PEND.dt, **common
        ),
        "SMPPI": lambda: lp.SMPPI(
            PEND.dynamics,
            PEND.cost,
            dt=PEND.dt,
            smoothness_weight=0.3,
            sampler=lp.White(0.7),
            **common,
        ),
        "SCP-MPPI": lambda: lp.SCPMPPI(
            PEND.dynamics, PEND.cost, sigma=0.7, num_knots=6, dt=PEND.dt, **common
        ),
    }[method]()
    x = torch.tensor([[2.5, 0.3]])
    for _ in range(3):
        torch.testing.assert_close(ctrl(x), ref(x))


def test_defaults_fill_missing_parameters():
    p = resolve_params("LP-MPPI", {}, Context(0.05, 10))
    assert p == {"sigma": 1.0, "cutoff_hz": 3.0, "order": 2, "temperature": 1e-2}
    # The default knot count is clipped into [4, H - 1].
    assert resolve_params("SCP-MPPI", {}, Context(0.05, 5))["num_knots"] == 4


@pytest.mark.parametrize(
    "method, params, match",
    [
        (
            "LP-MPPI",
            {"cutoff_hz": 9.6},
            "cutoff_hz must lie in .*9.5",
        ),  # above 0.95 x Nyquist at dt = 0.05
        ("LP-MPPI", {"cutoff_hz": 10.0}, "cutoff_hz"),  # at Nyquist
        ("LP-MPPI", {"order": 0}, "order"),
        ("LP-MPPI", {"order": 2.5}, "order must be an integer"),
        ("MPPI", {"sigma": 0.0}, "sigma"),
        ("SCP-MPPI", {"num_knots": 12}, "num_knots must lie in \\[4, 11\\]"),
        ("MPPI", {"cutoff_hz": 1.0}, "unknown parameter"),
    ],
)
def test_bad_parameters_raise(method, params, match):
    with pytest.raises(ValueError, match=match):
        _build(method, params)


def test_unknown_method_and_bad_dt():
    with pytest.raises(ValueError, match="unknown method 'iLQR'"):
        _build("iLQR", {})
    with pytest.raises(ValueError, match="dt"):
        build_controller(
            "MPPI",
            {},
            dynamics=PEND.dynamics,
            running_cost=PEND.cost,
            nu=1,
            horizon=5,
            num_samples=4,
            dt=0.0,
            u_min=-2,
            u_max=2,
        )


def test_search_space_overrides_and_caps():
    ctx = Context(0.05, 15)
    from optuna.distributions import FloatDistribution, IntDistribution

    space = search_space("LP-MPPI", ctx, overrides={"cutoff_hz": (0.5, 5.0)})
    assert space["cutoff_hz"] == FloatDistribution(0.5, 5.0, log=True)
    assert space["order"] == IntDistribution(1, 10) and space["sigma"] == FloatDistribution(
        0.1, 20.0, log=True
    )
    with pytest.raises(ValueError, match="exceeds its limit"):
        search_space("LP-MPPI", ctx, overrides={"cutoff_hz": (0.5, 12.0)})
    with pytest.raises(ValueError, match="empty range"):
        search_space("SCP-MPPI", Context(0.05, 4))  # 4 knots need H - 1 >= 4


def test_adapt_params_clips_tuned_values_to_a_shorter_horizon():
    p = adapt_params(
        "SCP-MPPI", {"sigma": 2.0, "num_knots": 12, "temperature": 0.01}, Context(0.05, 6)
    )
    assert p == {"sigma": 2.0, "num_knots": 5, "temperature": 0.01}


def test_draws_from_the_search_space_are_valid_parameters():
    optuna = pytest.importorskip("optuna")
    space = search_space("LP-MPPI", Context(0.05, 15))
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(20):
        t = study.ask(fixed_distributions=space)
        p = unflatten_params(t.params)
        assert (
            0.1 <= p["sigma"] <= 20
            and 0.1 <= p["cutoff_hz"] <= 9.5 + 1e-12
            and p["order"] in range(1, 11)
        )
        resolve_params("LP-MPPI", p, Context(0.05, 15))  # every draw is a valid parameter set
        study.tell(t, 0.0)


def test_per_control_sigma_builds_a_vector_sampler():
    car_like = dict(
        dynamics=lambda x, u: x + 0.05 * u,
        running_cost=lambda x, u: (x**2).sum(-1),
        nu=2,
        horizon=8,
        num_samples=6,
        dt=0.05,
        u_min=[-0.4, -9.5],
        u_max=[0.4, 9.5],
        seed=1,
    )
    ctrl = build_controller("LP-MPPI", {"sigma": [0.1, 2.0], "cutoff_hz": 3.0}, **car_like)
    torch.testing.assert_close(ctrl.sampler.sigma, torch.tensor([0.1, 2.0], dtype=torch.float64))
    ref = lp.LPMPPI(
        car_like["dynamics"],
        car_like["running_cost"],
        sigma=[0.1, 2.0],
        cutoff_hz=3.0,
        order=2,
        dt=0.05,
        temperature=1e-2,
        **{k: v for k, v in car_like.items() if k not in ("dynamics", "running_cost", "dt")},
    )
    x = torch.tensor([[0.3, -0.2]])
    torch.testing.assert_close(ctrl(x), ref(x))
    # SMPPI's derivative sigma is in other units: a value above the default search range is valid.
    smppi = build_controller("SMPPI", {"sigma": [2.0, 40.0], "smoothness_weight": 0.01}, **car_like)
    assert smppi.sampler.sigma.tolist() == [2.0, 40.0]
    with pytest.raises(ValueError, match="sigma must lie in"):
        build_controller("MPPI", {"sigma": [0.1, 0.0]}, **car_like)  # each entry is checked
    with pytest.raises(ValueError, match="order must be a single number"):
        build_controller(
            "LP-MPPI", {"sigma": 1.0, "order": [2, 3]}, **car_like
        )  # only per_control params take lists
    # adapt_params clips entry by entry into the valid range
    assert adapt_params("MPPI", {"sigma": [1e-9, 3.0]}, Context(0.05, 10))["sigma"] == [1e-6, 3.0]


def test_per_control_search_space_round_trip():
    optuna = pytest.importorskip("optuna")
    ctx = Context(0.05, 30)
    space = search_space("SMPPI", ctx, overrides={"sigma": [(0.2, 8.0), (4.0, 160.0)]})
    from optuna.distributions import FloatDistribution

    assert space["sigma[0]"] == FloatDistribution(0.2, 8.0, log=True)
    assert space["sigma[1]"] == FloatDistribution(4.0, 160.0, log=True)
    assert "sigma" not in space and "smoothness_weight" in space
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(10):
        t = study.ask(fixed_distributions=space)
        p = unflatten_params(t.params)
        assert (
            len(p["sigma"]) == 2 and 0.2 <= p["sigma"][0] <= 8.0 and 4.0 <= p["sigma"][1] <= 160.0
        )
        resolve_params("SMPPI", p, ctx)
        assert (
            unflatten_params(study.trials[-1].params) == p
        )  # what the storage keeps maps back to the same parameters
        study.tell(t, 0.0)
    with pytest.raises(ValueError, match="single number"):
        search_space("LP-MPPI", ctx, overrides={"order": [(1, 3), (2, 4)]})
    with pytest.raises(ValueError, match="valid range"):
        search_space("MPPI", ctx, overrides={"sigma": [(0.0, 1.0), (0.5, 2.0)]})
    with pytest.raises(ValueError, match="indexed 0..1"):
        unflatten_params({"sigma[0]": 1.0, "sigma[2]": 2.0})


@pytest.mark.parametrize("method", ["Dial-MPC", "Colored Dial-MPC", "LP-Dial-MPC"])
def test_dial_methods_fill_the_shifted_horizon_with_zeros_as_dial_mpc_does(method):
    """Regression: the studies' old "repeat" pin once reached Dial-MPC too, whose public code
    (and ``lp.DialMPC``'s default) fills the receding horizon's new last step with zeros; the
    committed Go2 episodes, run with zeros, then no longer reproduced."""
    import inspect

    assert inspect.signature(lp.DialMPC.__init__).parameters["shift_fill"].default == "zero"
    ctrl = build_controller(
        method,
        {},
        dynamics=PEND.dynamics,
        running_cost=PEND.cost,
        nu=1,
        horizon=8,
        num_samples=16,
        dt=PEND.dt,
        u_min=-2.0,
        u_max=2.0,
        seed=0,
        iterations=1,
    )
    assert ctrl.shift_mode == "zero"
    ctrl(
        torch.tensor([[2.5, 0.3]])
    )  # plans, returns the first control and shifts the plan by one step
    assert torch.count_nonzero(ctrl.nominal[..., -1, :]) == 0
    assert torch.count_nonzero(ctrl.nominal[..., :-1, :]) > 0
    # a setting wins, and the legacy settings (what studies recorded without settings ran with)
    # leave Dial-MPC at its own default
    assert (
        build_controller(
            method,
            {},
            dynamics=PEND.dynamics,
            running_cost=PEND.cost,
            nu=1,
            horizon=8,
            num_samples=16,
            dt=PEND.dt,
            u_min=-2.0,
            u_max=2.0,
            settings={"shift_fill": "repeat"},
        ).shift_mode
        == "repeat"
    )
    assert method not in LEGACY_SETTINGS
    assert all(LEGACY_SETTINGS[m] == {"shift_fill": "repeat"} for m in METHOD_NAMES)


def test_sampler_settings_reach_the_sampler_and_change_the_draw():
    """A sampler keyword under "sampler" builds the sampler with it: LowPass(truncate=True) draws
    through the truncated eigen-factor, fewer normals for a steep filter, so the plan differs
    from the default draw's with the same seed; the same settings give the same plan."""
    params = {"sigma": 0.7, "cutoff_hz": 1.0, "order": 4, "temperature": 0.05}
    plain, again = (
        _build("LP-MPPI", params, horizon=30),
        _build("LP-MPPI", params, horizon=30, settings={}),
    )
    trunc = _build("LP-MPPI", params, horizon=30, settings={"sampler": {"truncate": True}})
    assert trunc.sampler.truncate and not plain.sampler.truncate
    x = torch.tensor([[2.5, 0.3]])
    a, b, c = plain(x), again(x), trunc(x)
    torch.testing.assert_close(a, b)
    assert not torch.equal(a, c)


@pytest.mark.parametrize(
    "settings, match",
    [
        ({"MPPI": {"sigma": 1.0}}, r"\['sigma'\] are no settings of MPPI"),  # a tuned parameter
        ({"MPPI": {"horizon": 5}}, r"\['horizon'\] are no settings of MPPI"),  # set by the study
        (
            {"LP-MPPI": {"sampler": {"cutoff": 2}}},
            r"\['cutoff'\] are no settings of LowPass; allowed: "
            r"\['cov', 'draw', 'init', 'mu', 'truncate'\]",
        ),
        ({"MPPI": {"sampler": 3}}, r"\['sampler'\] must be a mapping"),
        ({"NoSuch": {}}, "unknown method 'NoSuch'"),
        ({"MPPI": "repeat"}, r"planner_settings\['MPPI'\] must be a mapping"),
    ],
)
def test_bad_planner_settings_are_refused_naming_the_keyword(settings, match):
    with pytest.raises(ValueError, match=match):
        check_settings(settings)


def test_a_setting_the_caller_also_passes_is_refused():
    with pytest.raises(ValueError, match=r"\['iterations'\] given both"):
        _build("MPPI", {}, settings={"iterations": 2}, iterations=3)


def test_settings_enter_study_names_only_where_they_differ_from_the_legacy_ones():
    assert (
        settings_identity(LEGACY_SETTINGS, "MPPI") == {}
    )  # names of recorded studies stay as they were
    assert settings_identity({}, "Dial-MPC") == {}
    assert settings_identity({}, "MPPI") == {
        "planner_settings": {}
    }  # library defaults: another study
    assert settings_identity({"MPPI": {"shift_fill": "zero"}}, "MPPI") == {
        "planner_settings": {"shift_fill": "zero"}
    }
