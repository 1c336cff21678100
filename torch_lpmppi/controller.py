"""The batched MPPI controller; LP-MPPI and the baselines are the same class with another
sampler."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.utils import _pytree as pytree

from ._validation import check_int_at_least, check_positive
from ._workspace import Workspace
from .rollout import StepRollout
from .samplers import Colored, LowPass, Sampler, Spline, White

__all__ = ["MPPI", "SMPPI", "PlanResult", "LPMPPI", "ColoredMPPI", "SCPMPPI"]


@dataclass
class PlanResult:
    """What one call of :meth:`MPPI.plan` produced (all tensors detached).

    Attributes
    ----------
    controls : (B, H, nu)
        The updated nominal sequence (before the receding-horizon shift).
    costs : (B, N)
        Sample costs of the last iteration; NaN/inf costs are reported as +inf.
    weights : (B, N)
        Importance weights of the last iteration (rows sum to 1; zeros where all invalid).
    ess : (B,)
        Effective sample size ``1 / sum w**2`` (0 where every sample was invalid).
    all_invalid : (B,) bool
        True where every sample's cost was NaN/inf, so the nominal was kept unchanged.
    candidates : (B, N, H, nu) or None
        The clipped control sequences of the last iteration (``plan(x, return_rollouts=True)``).
    states : pytree or None
        Step form with ``return_rollouts=True``: the simulated states of the candidates, leaves
        ``(B, N, H+1, ...)`` (``(B, N, R, H+1, ...)`` with ``rollout_samples = R > 1``).

    Examples
    --------
    >>> import torch, torch_lpmppi as lp
    >>> ctrl = lp.MPPI(lambda x, u: x + 0.1 * u, lambda x, u: (x ** 2).sum(-1), nu=1,
    ...                horizon=10, num_samples=32, batch_size=2, seed=0)
    >>> r = ctrl.plan(torch.ones(2, 1), return_rollouts=True)
    >>> tuple(r.controls.shape), tuple(r.costs.shape), tuple(r.ess.shape)
    ((2, 10, 1), (2, 32), (2,))
    >>> r.weights.sum(-1).round(decimals=4).tolist(), r.all_invalid.tolist()
    ([1.0, 1.0], [False, False])
    >>> tuple(r.candidates.shape), tuple(r.states.shape)  # the start state and H steps
    ((2, 32, 10, 1), (2, 32, 11, 1))
    """

    controls: torch.Tensor
    costs: torch.Tensor
    weights: torch.Tensor
    ess: torch.Tensor
    all_invalid: torch.Tensor
    candidates: torch.Tensor | None = None
    states: Any = None

    @property
    def action(self) -> torch.Tensor:
        """First control of the plan, ``(B, nu)``."""
        return self.controls[:, 0]


#: The private hooks of earlier versions and the public hooks that replace them.
_RENAMED_HOOKS = {
    "_perturbations": "sample_perturbations",
    "_candidates": "candidates",
    "_evaluate": "evaluate",
    "_extra_cost": "extra_cost",
    "_sampled_perturbation": "sampled_perturbation",
    "_weights": "weights",
    "_update": "update",
    "_shift": "shift_sequence",
    "_plan_controls": "plan_controls",
    "_plan_buffers": "plan_buffers",
    "_refresh": "refresh",
}


def _refresh_after_load(module: "MPPI", incompatible_keys) -> None:
    """``load_state_dict`` post hook: re-check and re-derive what the loaded buffers imply."""
    module.refresh()


def _global_generator(device: torch.device) -> torch.Generator:
    if device.type == "cuda":
        index = device.index if device.index is not None else torch.cuda.current_device()
        return torch.cuda.default_generators[index]
    return torch.default_generator


def _is_global_generator(g: torch.Generator) -> bool:
    cuda = torch.cuda.default_generators if torch.cuda.is_available() else ()
    return g is torch.default_generator or any(g is d for d in cuda)


class MPPI(nn.Module):
    """Model Predictive Path Integral control for B independent problems at once.

    Each optimisation iteration draws N perturbations per problem from ``sampler``, clips the
    perturbed controls to ``[u_min, u_max]``, evaluates their costs ``J: (B, N)``, and moves
    the nominal sequence to the weighted mean of the (clipped) samples with weights
    ``softmax(-(J - min J) / temperature)`` (Algorithm 1 of the paper; with
    ``sampler=LowPass(...)`` it is Algorithm 2, LP-MPPI).

    Parameters
    ----------
    dynamics, running_cost : callable, optional
        Step form: ``f(x: (M, ...), u: (M, nu)) -> x_next`` and ``c(x, u) -> (M,)``,
        ``M = B * N``; see :class:`~torch_lpmppi.rollout.StepRollout`.
    nu : int
        Control dimension.
    horizon : int
        Planning horizon H (>= 2).
    num_samples : int
        Perturbed sequences N per problem (>= 1).
    sampler : Sampler
        Perturbation family; default ``White(1.0)`` (plain MPPI).
    temperature : float
        Softmax temperature lambda (> 0), in cost units.
    terminal_cost : callable, optional
        ``phi(x_H) -> (M,)`` (step form only).
    model : callable or object with ``rollout``, optional
        Trajectory form instead of ``dynamics``: ``rollout(state, U: (B, N, H, nu)) -> J (B, N)``.
    u_min, u_max : float or (nu,) sequence, optional
        Control bounds; perturbed controls are clipped and the clipped perturbation is used in
        the update, so the plan never leaves the box.
    batch_size : int
        Number B of independent problems planned per call.
    iterations : int
        Sample/evaluate/update rounds per control step (>= 1).
    include_nominal : bool
        Keep sample 0 of each problem unperturbed (the current nominal).
    shift_fill : "repeat", "zero", float or (nu,) sequence, optional
        How the last step is filled after the receding-horizon shift (and the steps added by
        :meth:`change_horizon`). Default ``"zero"``: a repeated last control lets an unbounded
        plan drift, while inside bounds both plan alike (docs/design.md, "shift_fill default");
        :class:`SMPPI` repeats its last action by default (and fills its derivative with 0, which
        holds the action still).
    u_init : float or (nu,) sequence
        Initial (and :meth:`reset`) nominal control, repeated over the horizon; default 0.
    U_init : (B, H, nu) or (H, nu) tensor, optional
        A whole initial (and :meth:`reset`) plan instead; overrides ``u_init`` for the plan.
    u_per_command : int
        Controls returned by :meth:`forward` per call, ``k >= 1``: ``(B, nu)`` for 1, else
        ``(B, k, nu)``; the plan is shifted by k steps (execute all k before the next call).
    control_cost : {None, "quadratic", "abs"}
        Add MPPI's control-cost (importance-sampling) term to every sample's cost:
        ``temperature * <U, C^+ e S^-1>`` summed over the horizon, with ``U`` the nominal, ``e``
        the sample's (clipped) perturbation and ``C^+``, ``S^-1`` the sampler's time and
        dimension precisions (:meth:`BoundSampler.precision`: an eigen-truncated pseudo-inverse of
        the time covariance; for white noise this is Williams et al.'s ``lambda u^T Sigma^-1 eps``
        per step). ``"abs"`` uses ``|e|`` (pytorch_mppi's ``noise_abs_cost``). Default: none.
    control_cost_rcond : float
        Relative eigenvalue cut-off of that pseudo-inverse (see :meth:`BoundSampler.precision`).
    cost_timing : {"before", "after"}
        Step form: running cost on the state before the control, ``c(x_t, u_t)`` (default), or
        after it, ``c(x_{t+1}, u_t)`` (pytorch_mppi's convention).
    step_dependent : bool
        Step form: call ``dynamics(x, u, t)`` and ``running_cost(x, u, t)`` with the step index.
    rollout_samples, rollout_var_cost, rollout_var_discount
        Step form, stochastic dynamics: R rollouts per sample, mean cost plus a discounted
        variance penalty (see :class:`~torch_lpmppi.rollout.StepRollout`).
    state_per_sample : bool
        The state passed to :meth:`plan` has leaves ``(B, N, ...)``: one start state per sample
        (a distribution over the initial state). Step form.
    seed : int, optional
        Seed for a private ``torch.Generator``. Ignored if ``generator`` is given.
    generator : torch.Generator, optional
        Random source for the perturbations; same seed, same plan.
    dtype, device
        Of every buffer; states passed to :meth:`forward` must match (step form).
    compile : bool
        Step form only: compile each optimisation round (candidates, the horizon loop through
        the user's dynamics and cost, weights, update) with ``torch.compile``. The first call
        pays the compilation (seconds to a minute); later calls with the same shapes reuse it.

    Notes
    -----
    The planner hooks, in the order one round calls them (a variant overrides some; see
    docs/guide/extending.md for the contract):

    * :meth:`sample_perturbations` ``() -> eps (B, N, H, nu)``: draw through ``self.noise``;
    * :meth:`candidates` ``(eps) -> U (B, N, H, nu)``: perturb and clip the plan;
    * :meth:`evaluate` ``(state, U, record) -> (costs (B, N), states)``: the model's costs;
    * :meth:`extra_cost` ``(U) -> (B, N) or None``, :meth:`sampled_perturbation` ``(eps, U)``
      (for ``control_cost``);
    * :meth:`weights` ``(costs) -> (costs, weights (B, N), valid (B,))``;
    * :meth:`update` ``(weights, U, eps, valid)``: move the plan in place;
    * :meth:`shift` ``(steps)``, :meth:`reset_plan` ``(mask)``, :meth:`plan_controls`,
      :meth:`plan_buffers`: between plans.

    Examples
    --------
    Bring a double integrator (position, velocity; ``dt = 0.1`` s) from rest at 1 to the origin
    in closed loop, one control per call:

    >>> import torch, torch_lpmppi as lp
    >>> def f(x, u):
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> ctrl = lp.MPPI(f, c, nu=1, horizon=20, num_samples=64, u_min=-1, u_max=1, seed=0)
    >>> x = torch.tensor([[1.0, 0.0]])
    >>> ctrl(x).shape  # (B, nu)
    torch.Size([1, 1])
    >>> for _ in range(40):
    ...     x = f(x, ctrl(x))
    >>> bool(abs(x[0, 0]) < 0.1)  # the cost x**2 fell from 1 to below 0.01
    True
    >>> tuple(ctrl.nominal.shape)  # the warm-started plan (B, H, nu)
    (1, 20, 1)
    """

    #: ``shift_fill`` when none is given.
    default_shift_fill = "zero"

    def __init__(
        self,
        dynamics: Callable | None = None,
        running_cost: Callable | None = None,
        *,
        nu: int,
        horizon: int,
        num_samples: int,
        sampler: Sampler | None = None,
        temperature: float = 1.0,
        terminal_cost: Callable | None = None,
        model: Any = None,
        u_min=None,
        u_max=None,
        batch_size: int = 1,
        iterations: int = 1,
        include_nominal: bool = False,
        shift_fill: str | float | Sequence[float] | None = None,
        u_init=0.0,
        U_init=None,
        u_per_command: int = 1,
        control_cost: str | None = None,
        control_cost_rcond: float = 1e-2,
        cost_timing: str = "before",
        step_dependent: bool = False,
        rollout_samples: int = 1,
        rollout_var_cost: float = 0.0,
        rollout_var_discount: float = 0.95,
        state_per_sample: bool = False,
        seed: int | None = None,
        generator: torch.Generator | None = None,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
        compile: bool = False,
    ):
        super().__init__()
        self.nu = check_int_at_least("nu", nu, 1)
        self.horizon = check_int_at_least("horizon", horizon, 2)
        self.num_samples = check_int_at_least("num_samples", num_samples, 1)
        self.batch_size = check_int_at_least("batch_size", batch_size, 1)
        self.iterations = check_int_at_least("iterations", iterations, 1)
        check_positive("temperature", temperature)
        if dtype not in (torch.float32, torch.float64, torch.float16, torch.bfloat16):
            raise ValueError(f"dtype must be a floating torch dtype, got {dtype!r}")
        device = torch.device(device) if device is not None else torch.device("cpu")
        self.include_nominal = bool(include_nominal)
        self.u_per_command = check_int_at_least("u_per_command", u_per_command, 1)
        if self.u_per_command > self.horizon:
            raise ValueError(
                f"u_per_command must be <= horizon={self.horizon}, got {self.u_per_command}"
            )
        if control_cost not in (None, "quadratic", "abs"):
            raise ValueError(
                f"control_cost must be None, 'quadratic' or 'abs', got {control_cost!r}"
            )
        self.control_cost = control_cost
        check_positive("control_cost_rcond", control_cost_rcond)
        self.control_cost_rcond = float(control_cost_rcond)
        self.state_per_sample = bool(state_per_sample)

        sampler = White(1.0) if sampler is None else sampler
        if not isinstance(sampler, Sampler):
            raise ValueError(
                f"sampler must be a torch_lpmppi Sampler, got {type(sampler).__name__}"
            )
        if sampler.nu is not None and sampler.nu != self.nu:
            raise ValueError(f"sampler sigma has {sampler.nu} entries but nu={self.nu}")

        # -- dynamics: one trajectory-model protocol behind both forms ---------------------
        if model is not None:
            if dynamics is not None or running_cost is not None or terminal_cost is not None:
                raise ValueError(
                    "give either model=... (trajectory form) or dynamics and running_cost "
                    "(step form), not both"
                )
            step_only = dict(
                cost_timing=cost_timing != "before",
                step_dependent=step_dependent,
                rollout_samples=rollout_samples != 1,
                rollout_var_cost=rollout_var_cost != 0,
                state_per_sample=state_per_sample,
            )
            if any(step_only.values()):
                raise ValueError(
                    f"{[k for k, v in step_only.items() if v]} apply to the step form "
                    "(dynamics, running_cost) only"
                )
            if compile:
                raise ValueError(
                    "compile=True applies to the step form (dynamics, running_cost) only"
                )
            fn = getattr(model, "rollout", model)
            if not callable(fn):
                raise ValueError(
                    "model must be callable or have a rollout(state, U) method, "
                    f"got {type(model).__name__}"
                )
            self.model = model  # the trajectory model, public (a submodule if it is an nn.Module)
            self.step_form = False
        else:
            if dynamics is None or running_cost is None:
                raise ValueError(
                    "the step form needs both dynamics f(x, u) and running_cost c(x, u)"
                )
            self.model = StepRollout(
                dynamics,
                running_cost,
                terminal_cost,
                cost_timing=cost_timing,
                step_dependent=step_dependent,
                rollout_samples=rollout_samples,
                rollout_var_cost=rollout_var_cost,
                rollout_var_discount=rollout_var_discount,
            )
            self.step_form = True
        self.compile_options = {"dynamic": False} if compile else None
        self._iteration = self._round_function()

        # -- bounds and buffers ----------------------------------------------------------
        lo = self._vector("u_min", -np.inf if u_min is None else u_min, dtype, device)
        hi = self._vector("u_max", np.inf if u_max is None else u_max, dtype, device)
        init = self._vector("u_init", u_init, dtype, device, finite=True)
        shift_fill = self.default_shift_fill if shift_fill is None else shift_fill
        if isinstance(shift_fill, str):
            if shift_fill not in ("repeat", "zero"):
                raise ValueError(
                    f"shift_fill must be 'repeat', 'zero' or a value, got {shift_fill!r}"
                )
            self.shift_mode = shift_fill
            fill = torch.zeros(self.nu, dtype=dtype, device=device)
        else:
            self.shift_mode = "value"
            fill = self._vector("shift_fill", shift_fill, dtype, device, finite=True)

        self.register_buffer("u_min", lo)
        self.register_buffer("u_max", hi)
        self.register_buffer("u_init", init)
        self.register_buffer("shift_value", fill)
        self.register_buffer(
            "temperature", torch.tensor(float(temperature), dtype=dtype, device=device)
        )
        self.register_buffer("plan_init", self._initial_plan(U_init, init, dtype, device))
        self.register_buffer("nominal", self.plan_init.clone())
        # The one source of truth about the noise: the bound sampler (its state_dict entry is
        # the specification; loading another one rebinds it, see BoundSampler).
        self.noise = sampler.bind(self.horizon, self.nu, dtype=dtype, device=device)
        self._workspace = Workspace()  # the candidates of the last eager round
        self.refresh()
        self.register_load_state_dict_post_hook(_refresh_after_load)  # module-level: it pickles

        if generator is None:
            generator = torch.Generator(device=device)
            if seed is None:
                generator.seed()
            else:
                generator.manual_seed(int(seed))
        elif torch.device(generator.device).type != device.type:
            raise ValueError(f"generator is on {generator.device} but the controller on {device}")
        self.generator = generator

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        mro = cls.__mro__[: cls.__mro__.index(MPPI)]  # the class and its mixins, up to MPPI
        old = sorted(set().union(*(vars(k) for k in mro)) & set(_RENAMED_HOOKS))
        if old:
            new = [_RENAMED_HOOKS[n] for n in old]
            raise TypeError(
                f"{cls.__name__} defines {old}: the planner hooks are public now, "
                f"override {new} instead (docs/guide/extending.md)"
            )

    def __setattr__(self, name: str, value) -> None:
        if name in _RENAMED_HOOKS:  # a patched old hook would silently never be called
            raise AttributeError(
                f"{name} is no hook of {type(self).__name__} any more; set {_RENAMED_HOOKS[name]}"
            )
        super().__setattr__(name, value)

    @property
    def compiled(self) -> bool:
        """Whether each round runs compiled (``compile=True`` or :meth:`compile_rounds`)."""
        return self.compile_options is not None

    def compile_rounds(self, **options) -> None:
        """Compile each optimisation round with ``torch.compile(**options)`` from now on.

        What ``compile=True`` does (``dynamic=False`` unless given), after construction; the
        options are kept, so a pickled or deep-copied controller compiles the same way.

        Raises
        ------
        ValueError
            In the trajectory form (``model=``): the round calls an external model.
        """
        if not self.step_form:
            raise ValueError("compile_rounds applies to the step form (dynamics, running_cost)")
        self.compile_options = {"dynamic": False, **options}
        self._iteration = self._round_function()

    def _round_function(self) -> Callable:
        if self.compile_options is None:
            return self._iterate
        return torch.compile(self._iterate, **self.compile_options)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_iteration"] = None  # a compiled round does not pickle; __setstate__ rebuilds it
        if _is_global_generator(self.generator):  # torch's global generator stays the global one
            state["generator"] = ("global", str(self.generator.device))
        return state

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        if isinstance(self.generator, tuple):
            self.generator = _global_generator(torch.device(self.generator[1]))
        self._iteration = self._round_function()

    def _initial_plan(self, U_init, u_init: torch.Tensor, dtype, device) -> torch.Tensor:
        shape = (self.batch_size, self.horizon, self.nu)
        if U_init is None:
            return u_init.expand(shape).clone()
        u = torch.as_tensor(U_init).detach().to(dtype=dtype, device=device)
        if u.ndim == 2:
            u = u.expand(self.batch_size, *u.shape)
        if tuple(u.shape) != shape:
            raise ValueError(
                f"U_init must have shape (B, H, nu) = {shape} or (H, nu), "
                f"got {tuple(torch.as_tensor(U_init).shape)}"
            )
        if not bool(torch.isfinite(u).all()):
            raise ValueError("U_init must be finite")
        return u.clone()

    @property
    def sampler(self) -> Sampler:
        """The perturbation family in use (the bound sampler's specification, read-only)."""
        return self.noise.spec

    def refresh(self) -> None:
        """Hook: validate the buffers and recompute every flag and tensor derived from them.

        Runs after construction, ``.to(...)`` and :meth:`load_state_dict`, so loaded bounds switch
        clipping on (or off) exactly as if they had been passed to the constructor.
        """
        lo, hi = self.u_min, self.u_max
        if bool(torch.isnan(lo).any() or torch.isnan(hi).any()) or bool((lo > hi).any()):
            raise ValueError(
                f"u_min must be <= u_max elementwise and not NaN, got u_min={lo.tolist()} "
                f"and u_max={hi.tolist()}"
            )
        init = self.u_init
        if bool(((init < lo) | (init > hi)).any()):
            raise ValueError(
                f"u_init={init.tolist()} lies outside [u_min, u_max] = "
                f"[{lo.tolist()}, {hi.tolist()}]"
            )
        self._bounded = bool(torch.isfinite(lo).any() or torch.isfinite(hi).any())
        # Eager, bounds equal across dimensions clip as Python scalars: torch.clamp with (nu,)
        # tensor bounds is a much slower CPU kernel (docs/design.md, "Clipping"); see _bounds.
        self._clip = tuple(float(b[0]) if bool((b == b[0]).all()) else b for b in (lo, hi))
        t = self.temperature
        if not bool(torch.isfinite(t)) or not bool(t > 0):
            raise ValueError(
                f"temperature must be finite and > 0 in the controller's dtype {t.dtype}, "
                f"got {float(t):g} (smallest normal {t.dtype}: {torch.finfo(t.dtype).tiny:g}); "
                "rescale the costs so a larger temperature works, or use a wider dtype"
            )
        if bool(((self.plan_init < lo) | (self.plan_init > hi)).any()):
            raise ValueError(f"U_init lies outside [u_min, u_max] = [{lo.tolist()}, {hi.tolist()}]")
        for name in ("u_init", "shift_value"):
            if not bool(torch.isfinite(getattr(self, name)).all()):
                raise ValueError(f"{name} must be finite, got {getattr(self, name).tolist()}")

    def _apply(self, fn, recurse=True):
        super()._apply(fn, recurse)
        self.refresh()  # e.g. .half() can underflow the temperature
        return self

    def _bounds(self) -> tuple:
        """``(lo, hi)`` to clip with: the scalars of ``_clip`` eager, the ``(nu,)`` buffers inside
        a compiled round, where tensor bounds keep inductor's fusion of the round (docs/design.md,
        "Clipping")."""
        return (self.u_min, self.u_max) if torch.compiler.is_compiling() else self._clip

    def clip(self, u: torch.Tensor) -> torch.Tensor:
        """``u: (..., nu)`` clipped to ``[u_min, u_max]`` (new memory; ``u`` when unbounded)."""
        return torch.clamp(u, *self._bounds()) if self._bounded else u

    # ------------------------------------------------------------------------------------
    def _vector(self, name, value, dtype, device, finite=False) -> torch.Tensor:
        if torch.is_tensor(value):
            if value.device.type != device.type:
                raise ValueError(
                    f"{name} is on {value.device} but the controller on {device}; "
                    "move it or pass device="
                )
            if value.is_floating_point() and value.dtype != dtype:
                raise ValueError(
                    f"{name} has dtype {value.dtype} but the controller uses {dtype}; "
                    "cast it or pass dtype="
                )
        t = torch.as_tensor(value, dtype=dtype).to(device).detach().clone()
        if t.ndim == 0:
            t = t.expand(self.nu).clone()
        if t.shape != (self.nu,):
            raise ValueError(
                f"{name} must be a scalar or have shape (nu,) = ({self.nu},), got {tuple(t.shape)}"
            )
        if torch.isnan(t).any():
            raise ValueError(f"{name} must not contain NaN, got {t.tolist()}")
        if finite and not bool(torch.isfinite(t).all()):
            raise ValueError(f"{name} must be finite, got {t.tolist()}")
        return t

    def get_generator(self) -> torch.Generator:
        """The controller's random generator, on its device.

        After ``.to(device)`` to another device type, a new generator there, seeded from the old.
        """
        dev = self.nominal.device
        if torch.device(self.generator.device).type != dev.type:
            # The module was moved with .to(): continue deterministically on the new device.
            seed = int(torch.randint(0, 2**62, (1,), generator=self.generator))
            self.generator = torch.Generator(device=dev)
            self.generator.manual_seed(seed)
        return self.generator

    def get_extra_state(self) -> dict:
        """Saved with :meth:`state_dict`: the random generator's state, so a reload continues
        identically."""
        return {"generator_state": self.generator.get_state()}

    def set_extra_state(self, state: dict) -> None:
        self.generator.set_state(state["generator_state"])

    # -- the algorithm ---------------------------------------------------------------------
    def reset(self, seed: int | None = None, rows=None) -> None:
        """Return the plan to the initial plan (``U_init``, else ``u_init``); reseed if ``seed``.

        Parameters
        ----------
        seed : int, optional
            Reseed the controller's random generator. There is one generator for the whole
            batch (the B problems draw from one stream), so a seed makes the next draws of every
            row reproducible, whichever rows are reset.
        rows : (B,) bool mask, or sequence / 1-D tensor of row indices, optional
            Reset only these problems: their plan and warm start (every per-row ``(B, ...)``
            state, see :meth:`reset_plan`) return to the initial plan; the other rows keep
            theirs. Default: every row.

        Raises
        ------
        ValueError
            If ``rows`` is not a (B,) bool mask or indices in ``[-B, B)``, or ``seed`` is not an
            integer.

        Examples
        --------
        >>> import torch, torch_lpmppi as lp
        >>> ctrl = lp.MPPI(lambda x, u: x + u, lambda x, u: (x ** 2).sum(-1), nu=1, horizon=5,
        ...                num_samples=16, batch_size=2, seed=0)
        >>> _ = ctrl.plan(torch.ones(2, 1))
        >>> ctrl.reset(rows=[1])
        >>> bool((ctrl.nominal[1] == 0).all()), bool((ctrl.nominal[0] != 0).any())
        (True, True)
        """
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise ValueError(f"seed must be an int or None, got {seed!r}")
        mask = self.row_mask(rows)
        with torch.no_grad():
            self.reset_plan(mask)
        if seed is not None:
            self.get_generator().manual_seed(int(seed))

    def row_mask(self, rows=None) -> torch.Tensor:
        """``rows`` (None, a (B,) bool mask or row indices) as a ``(B,)`` bool tensor.

        On the controller's device. Raises ``ValueError`` naming ``rows`` for another shape or
        dtype, or an index outside ``[-B, B)``.
        """
        b, device = self.batch_size, self.nominal.device
        if rows is None:
            return torch.ones(b, dtype=torch.bool, device=device)
        try:
            r = torch.as_tensor(rows if torch.is_tensor(rows) else np.asarray(rows))
        except (TypeError, ValueError, RuntimeError) as err:
            raise ValueError(
                f"rows must be a (B,) bool mask or a sequence of row indices, got {rows!r}"
            ) from err
        if r.dtype == torch.bool:
            if tuple(r.shape) != (b,):
                raise ValueError(
                    f"rows as a bool mask must have shape (B,) = ({b},), got {tuple(r.shape)}"
                )
            return r.to(device)
        if r.ndim > 1 or (r.numel() and (r.is_floating_point() or r.is_complex())):
            raise ValueError(
                f"rows must be a (B,) bool mask or a 1-D sequence of integer indices, got {rows!r}"
            )
        r = r.reshape(-1).to(torch.long)
        if r.numel() and bool(((r < -b) | (r >= b)).any()):
            raise ValueError(
                f"rows must index the batch of B={b} problems (in [-{b}, {b})), got {r.tolist()}"
            )
        mask = torch.zeros(b, dtype=torch.bool)
        mask[r] = True
        return mask.to(device)

    def reset_plan(self, mask: torch.Tensor) -> None:
        """Hook of :meth:`reset`: return the rows where ``mask: (B,)`` is True to the initial plan.

        Every per-row state buffer of a variant (a second plan, a warm start, a schedule's
        position) is reset here; extend it, calling ``super().reset_plan(mask)``.
        """
        keep = mask[:, None, None]
        self.nominal.copy_(torch.where(keep, self.plan_init, self.nominal))

    def _prepare_state(self, state: Any) -> Any:
        """Check ``state: (B, ...)`` and return it, numpy leaves as tensors in the step form.

        Raises ``ValueError`` for a wrong batch size, device or dtype, and for NaN/inf in any
        floating leaf: no plan from such a state is meaningful (the rows are named).
        """
        leaves = [state] if torch.is_tensor(state) else pytree.tree_leaves(state)
        if self.step_form and any(
            isinstance(v, np.ndarray) for v in leaves
        ):  # the user's torch dynamics get tensors
            state = pytree.tree_map(
                lambda v: (
                    torch.as_tensor(
                        v,
                        dtype=self.nominal.dtype if np.issubdtype(v.dtype, np.floating) else None,
                        device=self.nominal.device,
                    )
                    if isinstance(v, np.ndarray)
                    else v
                ),
                state,
            )
            leaves = pytree.tree_leaves(state)
        for leaf in leaves:
            if torch.is_tensor(leaf) or isinstance(leaf, np.ndarray):
                if leaf.ndim == 0 or leaf.shape[0] != self.batch_size:
                    raise ValueError(
                        "state leaves must have shape (B, ...) with B = batch_size = "
                        f"{self.batch_size}, got {tuple(leaf.shape)}"
                    )
            if self.step_form and torch.is_tensor(leaf):
                if leaf.device.type != self.nominal.device.type:
                    raise ValueError(
                        f"state is on {leaf.device} but the controller on {self.nominal.device}"
                    )
                if leaf.is_floating_point() and leaf.dtype != self.nominal.dtype:
                    raise ValueError(
                        f"state has dtype {leaf.dtype} but the controller uses {self.nominal.dtype}"
                    )
            if torch.is_tensor(leaf) and (leaf.is_floating_point() or leaf.is_complex()):
                if bool(torch.isfinite(leaf).all()):
                    continue
                bad = ~torch.isfinite(leaf.reshape(leaf.shape[0], -1)).all(dim=1)
            elif isinstance(leaf, np.ndarray) and np.issubdtype(leaf.dtype, np.inexact):
                bad = torch.as_tensor(~np.isfinite(leaf.reshape(leaf.shape[0], -1)).all(axis=1))
            else:
                continue
            if bool(bad.any()):
                rows = torch.nonzero(bad).flatten().tolist()
                raise ValueError(
                    f"state contains NaN or inf in problem row(s) {rows}; "
                    "the controller cannot plan from it"
                )
        return state

    # -- the planner hooks (docs/guide/extending.md); a variant overrides some of them --------
    def sample_perturbations(self) -> torch.Tensor:
        """Hook: this round's perturbations ``eps: (B, N, H, nu)``.

        Sample 0 is zero with ``include_nominal``.

        Drawn by the bound sampler ``self.noise`` (its scale, mean and covariance) from
        :meth:`get_generator`, into memory reused from round to round (clone to keep). Called
        once per round, outside a compiled round.
        """
        eps = self.noise.sample_reused((self.batch_size, self.num_samples), self.get_generator())
        if self.include_nominal:
            eps[:, 0] = 0.0
        return eps

    def candidates(self, eps: torch.Tensor) -> torch.Tensor:
        """Hook: the candidates ``(B, N, H, nu)``, the plan perturbed by ``eps`` and clipped.

        Computed time-major (memory ``(H, B, N, nu)``, as :meth:`BoundSampler.sample` lays out
        ``eps``), so a step rollout reads each time step as one contiguous ``(M, nu)`` slice,
        without a copy. Eager, into memory reused from round to round (valid until the next
        round; ``eps`` is left as it is); inside a compiled round, as one fused kernel.
        """
        nominal, e = self.nominal.transpose(0, 1).unsqueeze(2), eps.movedim(-2, 0)
        if torch.compiler.is_compiling():
            u = nominal + e
            if self._bounded:
                u = torch.clamp(u, *self._bounds())
        else:
            u = torch.add(
                nominal, e, out=self._workspace.get("candidates", e.shape, e.dtype, e.device)
            )
            if self._bounded:
                u.clamp_(*self._bounds())
        return u.movedim(0, -2)

    def evaluate(self, state: Any, controls: torch.Tensor, record: bool = False):
        """Hook: ``(costs (B, N), states)`` of ``controls: (B, N, H, nu)``.

        ``states`` are the simulated states when ``record`` (step form), else None. NaN/inf
        costs mark invalid samples (weight 0 in :meth:`weights`).
        """
        if self.step_form:
            out = self.model.rollout(
                state, controls, state_per_sample=self.state_per_sample, return_states=record
            )
            costs, states = out if record else (out, None)
        else:
            costs, states = getattr(self.model, "rollout", self.model)(state, controls), None
        if not torch.is_tensor(costs):
            costs = torch.as_tensor(np.asarray(costs))
        expected = (self.batch_size, self.num_samples)
        if costs.shape != expected:
            raise ValueError(
                f"the model must return costs of shape (B, N) = {expected}, "
                f"got {tuple(costs.shape)}"
            )
        return costs.to(device=self.nominal.device, dtype=self.nominal.dtype), states

    def weights(self, costs: torch.Tensor):
        """Hook: ``(costs, weights, valid)`` from the costs ``(B, N)`` of one round.

        ``costs`` with NaN/inf as +inf ``(B, N)``; ``weights (B, N)``, each valid row summing to 1:
        ``softmax(-(J - min J) / temperature)``; ``valid (B,)`` False where every cost is +inf.
        """
        costs = torch.where(torch.isfinite(costs), costs, torch.full_like(costs, float("inf")))
        best = costs.min(dim=1, keepdim=True).values
        valid = torch.isfinite(best)  # (B, 1)
        logits = -(costs - torch.where(valid, best, torch.zeros_like(best))) / self.temperature
        weights = torch.softmax(logits, dim=1)
        weights = torch.where(valid, weights, torch.zeros_like(weights))
        return costs, weights, valid.squeeze(1)

    def update(
        self,
        weights: torch.Tensor,
        candidates: torch.Tensor,
        eps: torch.Tensor,
        valid: torch.Tensor,
    ) -> None:
        """Hook: move the plan in place to the ``weights``-mean of the candidates (``valid`` rows).

        ``eps`` is the round's draw (for variants that average the perturbation instead).
        """
        new = torch.einsum("bn,bnhd->bhd", weights, candidates)
        if self._bounded:  # a convex combination of in-box samples; clamp only absorbs rounding
            new = torch.clamp(new, *self._bounds())
        self.nominal.copy_(torch.where(valid[:, None, None], new, self.nominal))

    def extra_cost(self, candidates: torch.Tensor) -> torch.Tensor | None:
        """Hook: a cost ``(B, N)`` added to the model's, or None (:class:`SMPPI`: smoothness)."""
        return None

    def sampled_perturbation(self, eps: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        """Hook: the perturbation of the sampled variable after clipping, ``(B, N, H, nu)``.

        What :meth:`control_cost_term` weighs (with ``control_cost=``).
        """
        return candidates - self.nominal.unsqueeze(1)

    def control_cost_term(self, perturbation: torch.Tensor) -> torch.Tensor:
        """MPPI's control-cost term ``temperature * <U, C^+ e S^-1>`` per sample, ``(B, N)``.

        Parameters
        ----------
        perturbation : (B, N, H, nu) tensor
            ``e``: the (clipped) perturbation of each sample around the nominal ``U`` (the
            derivative's, for :class:`SMPPI`).

        Notes
        -----
        The sampled sequence is Gaussian with covariance ``kron(C, S)`` (time x dimensions), so
        the importance-sampling term of Williams et al. (2017), ``lambda U^T Sigma^-1 e`` over
        the flattened sequence, is ``lambda * sum_{t,s,d,e} U[t,d] C^+[t,s] S^-1[d,e] e[s,e]``.
        ``C^+`` is :meth:`BoundSampler.precision`'s eigen-truncated pseudo-inverse (exact on the
        directions the noise explores; see there for why). It is computed as one
        ``(B, H, nu)`` weight ``W = lambda C^+ U S^-1`` per iteration and ``<W, e>``.
        """
        time, dims = self.noise.precision(self.control_cost_rcond)
        w = self.temperature * (time @ self.nominal @ dims)
        e = perturbation.abs() if self.control_cost == "abs" else perturbation
        return torch.einsum("bhd,bnhd->bn", w, e)

    def _iterate(self, state: Any, eps: torch.Tensor, record: bool = False):
        """One sample/evaluate/update round given the perturbations ``eps: (B, N, H, nu)``.

        With ``compile=True`` this whole round (candidates, the rollout through the user's
        dynamics, weights and update) is one ``torch.compile``-d graph; only the random draw
        stays outside, so generators behave exactly as in eager mode.
        """
        candidates = self.candidates(eps)
        costs, states = self.evaluate(state, candidates, record)
        extra = self.extra_cost(candidates)
        if extra is not None:
            costs = costs + extra
        if self.control_cost is not None:
            costs = costs + self.control_cost_term(self.sampled_perturbation(eps, candidates))
        costs, weights, valid = self.weights(costs)
        self.update(weights, candidates, eps, valid)
        return costs, weights, valid, (candidates if record else None), states

    @torch.no_grad()
    def plan(self, state: Any, return_rollouts: bool = False) -> PlanResult:
        """Run ``iterations`` MPPI updates of the nominal from ``state: (B, ...)``; no shift.

        Parameters
        ----------
        state : pytree of (B, ...) tensors (numpy arrays are converted in the step form)
            Leaves ``(B, N, ...)`` with ``state_per_sample=True``.
        return_rollouts : bool
            Also return the last iteration's candidates ``(B, N, H, nu)`` and, in the step
            form, their simulated states (:class:`PlanResult` ``candidates``, ``states``).

        Returns
        -------
        PlanResult
            ``controls (B, H, nu)``, ``costs (B, N)``, ``weights (B, N)``, ``ess (B,)``,
            ``all_invalid (B,)``.

        Raises
        ------
        ValueError
            If ``state`` has the wrong batch size, device or dtype, or NaN/inf in any floating
            leaf (a diverged simulation: planning from it would silently return the old
            nominal). NaN/inf *costs* of individual samples are not an error: they get weight 0.
        """
        state = self._prepare_state(state)
        if self.control_cost is not None:
            self.noise.precision(
                self.control_cost_rcond
            )  # designed (and cached) outside a compiled round
        for i in range(self.iterations):
            record = return_rollouts and i == self.iterations - 1
            eps = self.sample_perturbations()
            costs, weights, valid, candidates, states = self._iteration(state, eps, record)
        ess = torch.where(
            valid, 1.0 / (weights**2).sum(dim=1).clamp_min(1e-30), torch.zeros_like(weights[:, 0])
        )
        if candidates is not None:  # eager, they live in memory the next round reuses
            candidates = candidates.clone()
        controls = self.plan_controls().clone()
        return PlanResult(controls, costs, weights, ess, ~valid, candidates, states)

    def plan_controls(self) -> torch.Tensor:
        """Hook: the planned controls ``(B, H, nu)`` that :meth:`plan` reports (the buffer)."""
        return self.nominal

    @torch.no_grad()
    def rollouts(self, state: Any, U: torch.Tensor):
        """Simulate given control sequences (step form), e.g. the current plan: pytorch_mppi's
        ``get_rollouts``.

        Parameters
        ----------
        state : pytree of (B, ...) tensors (``(B, K, ...)`` with ``state_per_sample``)
        U : (B, K, H', nu) or (B, H', nu) tensor
            Sequences to apply as they are (not clipped); any length H'.

        Returns
        -------
        states : pytree
            Leaves ``(B, K, H'+1, ...)`` (``(B, H'+1, ...)`` for a ``(B, H', nu)`` U), start state
            first; ``(B, K, R, H'+1, ...)`` with ``rollout_samples = R > 1``.
        costs : (B, K) or (B,) tensor
            Their costs (running and terminal; no control-cost term).
        """
        if not self.step_form:
            raise ValueError(
                "rollouts() needs the step form (dynamics, running_cost); "
                "a trajectory model returns costs only"
            )
        state = self._prepare_state(state)
        u = torch.as_tensor(U, dtype=self.nominal.dtype, device=self.nominal.device)
        single = u.ndim == 3
        if single:
            u = u.unsqueeze(1)
        if u.ndim != 4 or u.shape[0] != self.batch_size or u.shape[-1] != self.nu:
            raise ValueError(
                f"U must have shape (B, K, H, nu) or (B, H, nu) with B={self.batch_size}, "
                f"nu={self.nu}, got {tuple(u.shape)}"
            )
        costs, states = self.model.rollout(
            state, u, state_per_sample=self.state_per_sample, return_states=True
        )
        if single:
            states = pytree.tree_map(lambda v: v[:, 0] if torch.is_tensor(v) else v, states)
            costs = costs[:, 0]
        return states, costs

    def shift(self, steps: int = 1) -> None:
        """Hook: receding horizon: drop the first ``steps`` steps, fill per ``shift_fill``."""
        self.shift_sequence(self.nominal, self.shift_mode, steps)

    def _fill(self, seq: torch.Tensor, mode: str, count: int) -> torch.Tensor:
        """``count`` steps ``(B, count, nu)`` to append to ``seq`` per ``mode``."""
        if mode == "repeat":
            row = seq[:, -1:]
        elif mode == "zero":
            row = torch.zeros_like(seq[:, -1:])
        else:
            row = self.shift_value.expand_as(seq[:, -1:])
        return row.expand(-1, count, -1)

    def shift_sequence(self, seq: torch.Tensor, mode: str, steps: int = 1) -> None:
        """Shift the ``(B, H, nu)`` buffer ``seq`` in place by ``steps``, filling per ``mode``
        (``"repeat"``, ``"zero"`` or ``"value"``: ``shift_fill``'s value)."""
        if steps >= seq.shape[1]:
            seq.copy_(self._fill(seq, mode, seq.shape[1]).clone())
            return
        seq[:, :-steps] = seq[:, steps:].clone()
        if mode == "zero":
            seq[:, -steps:] = 0.0
        elif mode == "repeat":
            seq[:, -steps:] = seq[:, -steps - 1 : -steps]  # the old last step, now at H-1-steps
        else:
            seq[:, -steps:] = self.shift_value

    def plan_buffers(self) -> dict:
        """Hook: ``{name: mode}``, the ``(B, H, nu)`` buffers and how :meth:`change_horizon`
        extends each."""
        return {"nominal": self.shift_mode, "plan_init": self.shift_mode}

    @torch.no_grad()
    def change_horizon(self, horizon: int) -> None:
        """Change H, keeping the plan: truncate it, or extend it per ``shift_fill``; the
        sampler is rebound (its mixing matrix designed for the new H)."""
        horizon = check_int_at_least("horizon", horizon, 2)
        if self.u_per_command > horizon:
            raise ValueError(
                f"horizon must be >= u_per_command={self.u_per_command}, got {horizon}"
            )
        noise = self.noise.spec.bind(
            horizon, self.nu, dtype=self.nominal.dtype, device=self.nominal.device
        )
        for name, mode in self.plan_buffers().items():
            seq = getattr(self, name)
            if horizon <= seq.shape[1]:
                new = seq[:, :horizon].clone()
            else:
                new = torch.cat([seq, self._fill(seq, mode, horizon - seq.shape[1])], dim=1)
            setattr(self, name, new)
        self.horizon = horizon
        self.noise = noise

    @torch.no_grad()
    def forward(self, state: Any) -> torch.Tensor:
        """Plan from ``state: (B, ...)``, return the first control ``(B, nu)`` (the first
        ``u_per_command = k`` controls ``(B, k, nu)`` if k > 1), then shift by k steps."""
        result = self.plan(state)
        k = self.u_per_command
        self.shift(k)
        return result.action if k == 1 else result.controls[:, :k]

    def extra_repr(self) -> str:
        return (
            f"nu={self.nu}, horizon={self.horizon}, num_samples={self.num_samples}, "
            f"batch_size={self.batch_size}, iterations={self.iterations}, "
            f"temperature={float(self.temperature):g}"
        )


class SMPPI(MPPI):
    """Smooth MPPI by input lifting (Kim et al., 2022): the perturbation acts on the control
    derivative.

    The planner keeps a nominal action sequence ``A: (B, H, nu)`` and a nominal derivative
    sequence ``V: (B, H, nu)`` (the buffer ``nominal``). Candidates are
    ``a_i = clip(A + dt * clip(V + eps_i, -dv_max, dv_max))``; their cost gets the action-sequence
    smoothness term ``smoothness_weight * sum_h ||a_{h+1} - a_h||**2``; the update sets ``V`` to
    the weighted mean of the derivative candidates and ``A`` to the weighted mean of the action
    candidates (which equals ``clip(A + dt * V)`` without active bounds). ``sampler`` draws
    ``eps`` (usually :class:`White`).

    Parameters
    ----------
    dt : float
        Integration step of the lifted input (> 0).
    smoothness_weight : float
        Weight of the action-sequence smoothness cost (>= 0).
    dv_max : float or (nu,) sequence, optional
        Bound on the derivative; default unbounded.

    Examples
    --------
    The double integrator of :class:`MPPI`, planned through the control derivative:

    >>> import torch, torch_lpmppi as lp
    >>> def f(x, u):
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> ctrl = lp.SMPPI(f, c, nu=1, horizon=20, num_samples=64, dt=0.1, u_min=-1, u_max=1,
    ...                 seed=0)
    >>> x = torch.tensor([[1.0, 0.0]])
    >>> for _ in range(40):
    ...     x = f(x, ctrl(x))
    >>> bool(abs(x[0, 0]) < 0.3)
    True
    >>> tuple(ctrl.actions.shape), tuple(ctrl.nominal.shape)  # actions A and derivatives V
    ((1, 20, 1), (1, 20, 1))
    """

    default_shift_fill = "repeat"  # the last action again; its derivative is filled with 0

    def __init__(
        self,
        dynamics=None,
        running_cost=None,
        *,
        dt: float,
        smoothness_weight: float = 1.0,
        dv_max=None,
        **kwargs,
    ):
        super().__init__(dynamics, running_cost, **kwargs)
        check_positive("dt", dt)
        if not float(smoothness_weight) >= 0:
            raise ValueError(f"smoothness_weight must be >= 0, got {smoothness_weight!r}")
        self.dt = float(dt)
        self.smoothness_weight = float(smoothness_weight)
        dtype, device = self.nominal.dtype, self.nominal.device
        dv = self._vector("dv_max", np.inf if dv_max is None else dv_max, dtype, device)
        if not bool((dv > 0).all()):
            raise ValueError(f"dv_max must be > 0, got {dv.tolist()}")
        self.register_buffer("dv_max", dv)
        # The nominal derivative starts at zero; the action sequence at u_init.
        self.register_buffer("actions", self.nominal.clone())
        self.nominal.zero_()

    def reset_plan(self, mask: torch.Tensor) -> None:
        """The reset rows' actions to the initial plan, their derivative to 0."""
        keep = mask[:, None, None]
        self.actions.copy_(torch.where(keep, self.plan_init, self.actions))
        self.nominal.masked_fill_(keep, 0.0)

    def _derivatives(self, eps: torch.Tensor) -> torch.Tensor:
        v = self.nominal.transpose(0, 1).unsqueeze(2) + eps.movedim(-2, 0)  # time-major, see MPPI
        return torch.maximum(torch.minimum(v, self.dv_max), -self.dv_max).movedim(0, -2)

    def candidates(self, eps: torch.Tensor) -> torch.Tensor:
        d = self._derivatives(eps).movedim(-2, 0)
        a = self.actions.transpose(0, 1).unsqueeze(2) + self.dt * d
        if self._bounded:
            a = torch.clamp(a, *self._bounds())
        return a.movedim(0, -2)

    def extra_cost(self, candidates: torch.Tensor) -> torch.Tensor | None:
        if self.smoothness_weight == 0:
            return None
        return self.smoothness_weight * (candidates.diff(dim=2) ** 2).sum(dim=(2, 3))

    def update(self, weights, candidates, eps, valid) -> None:
        new_v = torch.einsum("bn,bnhd->bhd", weights, self._derivatives(eps))
        new_a = torch.einsum("bn,bnhd->bhd", weights, candidates)
        if self._bounded:
            new_a = torch.clamp(new_a, *self._bounds())
        keep = valid[:, None, None]
        self.nominal.copy_(torch.where(keep, new_v, self.nominal))
        self.actions.copy_(torch.where(keep, new_a, self.actions))

    def plan_controls(self) -> torch.Tensor:
        return self.actions

    def sampled_perturbation(self, eps: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        return self._derivatives(eps) - self.nominal.unsqueeze(
            1
        )  # the derivative is what is sampled

    def plan_buffers(self) -> dict:
        return {"nominal": "zero", "plan_init": self.shift_mode, "actions": self.shift_mode}

    def shift(self, steps: int = 1) -> None:
        """Shift actions per ``shift_fill``; the new last derivatives are 0 (repeating them would
        keep the action drifting at the end of the horizon)."""
        self.shift_sequence(self.actions, self.shift_mode, steps)
        self.shift_sequence(self.nominal, "zero", steps)


def LPMPPI(
    dynamics=None,
    running_cost=None,
    *,
    sigma=1.0,
    cutoff_hz: float,
    order: int = 2,
    dt: float,
    init: str = "stationary",
    **kwargs,
) -> MPPI:
    """LP-MPPI (Algorithm 2): :class:`MPPI` with ``sampler=LowPass(sigma, cutoff_hz, order, dt,
    init)``.

    Examples
    --------
    >>> import torch, torch_lpmppi as lp
    >>> def f(x, u):  # double integrator, dt = 0.1 s
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> ctrl = lp.LPMPPI(f, c, nu=1, horizon=20, num_samples=64, cutoff_hz=1.0, dt=0.1,
    ...                  u_min=-1, u_max=1, seed=0)
    >>> ctrl.sampler
    LowPass(sigma=1.0, cutoff_hz=1, order=2, init='stationary', dt=0.1)
    >>> x = torch.tensor([[1.0, 0.0]])
    >>> for _ in range(40):
    ...     x = f(x, ctrl(x))
    >>> bool(abs(x[0, 0]) < 0.1)
    True
    """
    return MPPI(
        dynamics, running_cost, sampler=LowPass(sigma, cutoff_hz, order, dt, init=init), **kwargs
    )


def ColoredMPPI(
    dynamics=None, running_cost=None, *, sigma=1.0, beta: float = 1.0, dt: float = 1.0, **kwargs
) -> MPPI:
    """ColoredMPPI: :class:`MPPI` with ``sampler=Colored(sigma, beta)``.

    Examples
    --------
    >>> import torch, torch_lpmppi as lp
    >>> def f(x, u):  # double integrator, dt = 0.1 s
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> ctrl = lp.ColoredMPPI(f, c, nu=1, horizon=20, num_samples=64, beta=2.0, dt=0.1,
    ...                       u_min=-1, u_max=1, seed=0)
    >>> ctrl.sampler
    Colored(sigma=1.0, beta=2, dt=0.1)
    >>> x = torch.tensor([[1.0, 0.0]])
    >>> for _ in range(40):
    ...     x = f(x, ctrl(x))
    >>> bool(abs(x[0, 0]) < 0.1)
    True
    """
    return MPPI(dynamics, running_cost, sampler=Colored(sigma, beta, dt=dt), **kwargs)


def SCPMPPI(
    dynamics=None, running_cost=None, *, sigma=1.0, num_knots: int = 4, dt: float = 1.0, **kwargs
) -> MPPI:
    """SCP-MPPI: :class:`MPPI` with ``sampler=Spline(sigma, num_knots)``.

    Examples
    --------
    >>> import torch, torch_lpmppi as lp
    >>> def f(x, u):  # double integrator, dt = 0.1 s
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> ctrl = lp.SCPMPPI(f, c, nu=1, horizon=20, num_samples=64, num_knots=4, dt=0.1,
    ...                   u_min=-1, u_max=1, seed=0)
    >>> ctrl.sampler
    Spline(sigma=1.0, num_knots=4, dt=0.1)
    >>> x = torch.tensor([[1.0, 0.0]])
    >>> for _ in range(40):
    ...     x = f(x, ctrl(x))
    >>> bool(abs(x[0, 0]) < 0.1)
    True
    """
    return MPPI(dynamics, running_cost, sampler=Spline(sigma, num_knots, dt=dt), **kwargs)
