"""The batched MPPI controller; LP-MPPI and the baselines are the same class with another sampler."""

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
    """

    controls: torch.Tensor
    costs: torch.Tensor
    weights: torch.Tensor
    ess: torch.Tensor
    all_invalid: torch.Tensor

    @property
    def action(self) -> torch.Tensor:
        """First control of the plan, ``(B, nu)``."""
        return self.controls[:, 0]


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
    shift_fill : "repeat", "zero", float or (nu,) sequence
        How the last step is filled after the receding-horizon shift.
    u_init : float or (nu,) sequence
        Initial (and :meth:`reset`) nominal control, repeated over the horizon; default 0.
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
    """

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
        shift_fill: str | float | Sequence[float] = "repeat",
        u_init=0.0,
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

        sampler = White(1.0) if sampler is None else sampler
        if not isinstance(sampler, Sampler):
            raise ValueError(f"sampler must be a torch_lpmppi Sampler, got {type(sampler).__name__}")
        if sampler.nu is not None and sampler.nu != self.nu:
            raise ValueError(f"sampler sigma has {sampler.nu} entries but nu={self.nu}")

        # -- dynamics: one trajectory-model protocol behind both forms ---------------------
        if model is not None:
            if dynamics is not None or running_cost is not None or terminal_cost is not None:
                raise ValueError("give either model=... (trajectory form) or dynamics and running_cost (step form), not both")
            if compile:
                raise ValueError("compile=True applies to the step form (dynamics, running_cost) only")
            fn = getattr(model, "rollout", model)
            if not callable(fn):
                raise ValueError(f"model must be callable or have a rollout(state, U) method, got {type(model).__name__}")
            self.model = model  # the trajectory model, public (a submodule if it is an nn.Module)
            self.step_form = False
        else:
            if dynamics is None or running_cost is None:
                raise ValueError("the step form needs both dynamics f(x, u) and running_cost c(x, u)")
            self.model = StepRollout(dynamics, running_cost, terminal_cost)
            self.step_form = True
        self._iteration = torch.compile(self._iterate, dynamic=False) if compile else self._iterate

        # -- bounds and buffers ----------------------------------------------------------
        lo = self._vector("u_min", -np.inf if u_min is None else u_min, dtype, device)
        hi = self._vector("u_max", np.inf if u_max is None else u_max, dtype, device)
        init = self._vector("u_init", u_init, dtype, device, finite=True)
        if isinstance(shift_fill, str):
            if shift_fill not in ("repeat", "zero"):
                raise ValueError(f"shift_fill must be 'repeat', 'zero' or a value, got {shift_fill!r}")
            self.shift_mode = shift_fill
            fill = torch.zeros(self.nu, dtype=dtype, device=device)
        else:
            self.shift_mode = "value"
            fill = self._vector("shift_fill", shift_fill, dtype, device, finite=True)

        self.register_buffer("u_min", lo)
        self.register_buffer("u_max", hi)
        self.register_buffer("u_init", init)
        self.register_buffer("shift_value", fill)
        self.register_buffer("temperature", torch.tensor(float(temperature), dtype=dtype, device=device))
        self.register_buffer("nominal", init.expand(self.batch_size, self.horizon, self.nu).clone())
        # The one source of truth about the noise: the bound sampler (its state_dict entry is
        # the specification; loading another one rebinds it, see BoundSampler).
        self.noise = sampler.bind(self.horizon, self.nu, dtype=dtype, device=device)
        self._workspace = Workspace()  # the candidates of the last eager round
        self._refresh()
        self.register_load_state_dict_post_hook(lambda module, incompatible: module._refresh())

        if generator is None:
            generator = torch.Generator(device=device)
            if seed is None:
                generator.seed()
            else:
                generator.manual_seed(int(seed))
        elif torch.device(generator.device).type != device.type:
            raise ValueError(f"generator is on {generator.device} but the controller on {device}")
        self.generator = generator

    @property
    def sampler(self) -> Sampler:
        """The perturbation family in use (the bound sampler's specification, read-only)."""
        return self.noise.spec

    def _refresh(self) -> None:
        """Validate the buffers and recompute every flag derived from them.

        Runs after construction and after :meth:`load_state_dict`, so loaded bounds switch
        clipping on (or off) exactly as if they had been passed to the constructor.
        """
        lo, hi = self.u_min, self.u_max
        if bool(torch.isnan(lo).any() or torch.isnan(hi).any()) or bool((lo > hi).any()):
            raise ValueError(f"u_min must be <= u_max elementwise and not NaN, got u_min={lo.tolist()} and u_max={hi.tolist()}")
        init = self.u_init
        if bool(((init < lo) | (init > hi)).any()):
            raise ValueError(f"u_init={init.tolist()} lies outside [u_min, u_max] = [{lo.tolist()}, {hi.tolist()}]")
        self._bounded = bool(torch.isfinite(lo).any() or torch.isfinite(hi).any())
        # Bounds equal across dimensions clip as Python scalars: torch.clamp with (nu,) tensor
        # bounds is a slower kernel (7x at N=10000, H=30, nu=1 on CPU).
        self._clip = tuple(float(b[0]) if bool((b == b[0]).all()) else b for b in (lo, hi))
        t = self.temperature
        if not bool(torch.isfinite(t)) or not bool(t > 0):
            raise ValueError(
                f"temperature must be finite and > 0 in the controller's dtype {t.dtype}, got {float(t):g} "
                f"(smallest positive {t.dtype}: {torch.finfo(t.dtype).tiny:g}); rescale the costs so a larger "
                "temperature works, or use a wider dtype"
            )
        for name in ("u_init", "shift_value"):
            if not bool(torch.isfinite(getattr(self, name)).all()):
                raise ValueError(f"{name} must be finite, got {getattr(self, name).tolist()}")

    def _apply(self, fn, recurse=True):
        super()._apply(fn, recurse)
        self._refresh()  # e.g. .half() can underflow the temperature
        return self

    # ------------------------------------------------------------------------------------
    def _vector(self, name, value, dtype, device, finite=False) -> torch.Tensor:
        if torch.is_tensor(value):
            if value.device.type != device.type:
                raise ValueError(f"{name} is on {value.device} but the controller on {device}; move it or pass device=")
            if value.is_floating_point() and value.dtype != dtype:
                raise ValueError(f"{name} has dtype {value.dtype} but the controller uses {dtype}; cast it or pass dtype=")
        t = torch.as_tensor(value, dtype=dtype).to(device).detach().clone()
        if t.ndim == 0:
            t = t.expand(self.nu).clone()
        if t.shape != (self.nu,):
            raise ValueError(f"{name} must be a scalar or have shape (nu,) = ({self.nu},), got {tuple(t.shape)}")
        if torch.isnan(t).any():
            raise ValueError(f"{name} must not contain NaN, got {t.tolist()}")
        if finite and not bool(torch.isfinite(t).all()):
            raise ValueError(f"{name} must be finite, got {t.tolist()}")
        return t

    def _get_generator(self) -> torch.Generator:
        dev = self.nominal.device
        if torch.device(self.generator.device).type != dev.type:
            # The module was moved with .to(): continue deterministically on the new device.
            seed = int(torch.randint(0, 2**62, (1,), generator=self.generator))
            self.generator = torch.Generator(device=dev)
            self.generator.manual_seed(seed)
        return self.generator

    def get_extra_state(self) -> dict:
        """Saved with :meth:`state_dict`: the random generator's state, so a reload continues identically."""
        return {"generator_state": self.generator.get_state()}

    def set_extra_state(self, state: dict) -> None:
        self.generator.set_state(state["generator_state"])

    # -- the algorithm ---------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Reset the nominal sequence to ``u_init`` (and reseed the generator if ``seed`` is given)."""
        with torch.no_grad():
            self.nominal.copy_(self.u_init.expand_as(self.nominal))
        if seed is not None:
            self._get_generator().manual_seed(int(seed))

    def _prepare_state(self, state: Any) -> Any:
        """Check ``state: (B, ...)`` and return it, numpy leaves as tensors in the step form.

        Raises ``ValueError`` for a wrong batch size, device or dtype, and for NaN/inf in any
        floating leaf: no plan from such a state is meaningful (the rows are named).
        """
        if self.step_form:  # the user's torch dynamics get tensors, not numpy arrays
            state = pytree.tree_map(
                lambda v: torch.as_tensor(v, dtype=self.nominal.dtype if np.issubdtype(v.dtype, np.floating) else None,
                                          device=self.nominal.device) if isinstance(v, np.ndarray) else v,
                state,
            )
        for leaf in pytree.tree_leaves(state):
            if torch.is_tensor(leaf) or isinstance(leaf, np.ndarray):
                if leaf.ndim == 0 or leaf.shape[0] != self.batch_size:
                    raise ValueError(
                        f"state leaves must have shape (B, ...) with B = batch_size = {self.batch_size}, "
                        f"got {tuple(leaf.shape)}"
                    )
            if self.step_form and torch.is_tensor(leaf):
                if leaf.device.type != self.nominal.device.type:
                    raise ValueError(f"state is on {leaf.device} but the controller on {self.nominal.device}")
                if leaf.is_floating_point() and leaf.dtype != self.nominal.dtype:
                    raise ValueError(f"state has dtype {leaf.dtype} but the controller uses {self.nominal.dtype}")
            if torch.is_tensor(leaf) and (leaf.is_floating_point() or leaf.is_complex()):
                bad = ~torch.isfinite(leaf.reshape(leaf.shape[0], -1)).all(dim=1)
            elif isinstance(leaf, np.ndarray) and np.issubdtype(leaf.dtype, np.inexact):
                bad = torch.as_tensor(~np.isfinite(leaf.reshape(leaf.shape[0], -1)).all(axis=1))
            else:
                continue
            if bool(bad.any()):
                rows = torch.nonzero(bad).flatten().tolist()
                raise ValueError(f"state contains NaN or inf in problem row(s) {rows}; the controller cannot plan from it")
        return state

    def _perturbations(self) -> torch.Tensor:
        """Draw (B, N, H, nu) perturbations; sample 0 is zero when ``include_nominal``."""
        eps = self.noise.sample_reused((self.batch_size, self.num_samples), self._get_generator())
        if self.include_nominal:
            eps[:, 0] = 0.0
        return eps

    def _candidates(self, eps: torch.Tensor) -> torch.Tensor:
        """Perturbed, clipped control sequences (B, N, H, nu).

        Computed time-major (memory ``(H, B, N, nu)``, as :meth:`BoundSampler.sample` lays out ``eps``), so a
        step rollout reads each time step as one contiguous ``(M, nu)`` slice, without a copy.
        Eager, into memory reused from round to round (valid until the next round; ``eps`` is
        left as it is); inside a compiled round, as one fused kernel.
        """
        nominal, e = self.nominal.transpose(0, 1).unsqueeze(2), eps.movedim(-2, 0)
        if torch.compiler.is_compiling():
            u = nominal + e
            if self._bounded:
                u = torch.clamp(u, *self._clip)
        else:
            u = torch.add(nominal, e, out=self._workspace.get("candidates", e.shape, e.dtype, e.device))
            if self._bounded:
                u.clamp_(*self._clip)
        return u.movedim(0, -2)

    def _evaluate(self, state: Any, controls: torch.Tensor) -> torch.Tensor:
        costs = getattr(self.model, "rollout", self.model)(state, controls)
        if not torch.is_tensor(costs):
            costs = torch.as_tensor(np.asarray(costs))
        expected = (self.batch_size, self.num_samples)
        if costs.shape != expected:
            raise ValueError(f"the model must return costs of shape (B, N) = {expected}, got {tuple(costs.shape)}")
        return costs.to(device=self.nominal.device, dtype=self.nominal.dtype)

    def _weights(self, costs: torch.Tensor):
        costs = torch.where(torch.isfinite(costs), costs, torch.full_like(costs, float("inf")))
        best = costs.min(dim=1, keepdim=True).values
        valid = torch.isfinite(best)  # (B, 1)
        logits = -(costs - torch.where(valid, best, torch.zeros_like(best))) / self.temperature
        weights = torch.softmax(logits, dim=1)
        weights = torch.where(valid, weights, torch.zeros_like(weights))
        return costs, weights, valid.squeeze(1)

    def _update(self, weights: torch.Tensor, candidates: torch.Tensor, eps: torch.Tensor, valid: torch.Tensor) -> None:
        new = torch.einsum("bn,bnhd->bhd", weights, candidates)
        if self._bounded:  # a convex combination of in-box samples; clamp only absorbs rounding
            new = torch.clamp(new, *self._clip)
        self.nominal.copy_(torch.where(valid[:, None, None], new, self.nominal))

    def _extra_cost(self, candidates: torch.Tensor) -> torch.Tensor | None:
        return None

    def _iterate(self, state: Any, eps: torch.Tensor):
        """One sample/evaluate/update round given the perturbations ``eps: (B, N, H, nu)``.

        With ``compile=True`` this whole round (candidates, the rollout through the user's
        dynamics, weights and update) is one ``torch.compile``-d graph; only the random draw
        stays outside, so generators behave exactly as in eager mode.
        """
        candidates = self._candidates(eps)
        costs = self._evaluate(state, candidates)
        extra = self._extra_cost(candidates)
        if extra is not None:
            costs = costs + extra
        costs, weights, valid = self._weights(costs)
        self._update(weights, candidates, eps, valid)
        return costs, weights, valid

    @torch.no_grad()
    def plan(self, state: Any) -> PlanResult:
        """Run ``iterations`` MPPI updates of the nominal from ``state: (B, ...)``; no shift.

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
        for _ in range(self.iterations):
            costs, weights, valid = self._iteration(state, self._perturbations())
        ess = torch.where(valid, 1.0 / (weights**2).sum(dim=1).clamp_min(1e-30), torch.zeros_like(weights[:, 0]))
        return PlanResult(self._plan_controls().clone(), costs, weights, ess, ~valid)

    def _plan_controls(self) -> torch.Tensor:
        return self.nominal

    def shift(self) -> None:
        """Receding horizon: drop the first step, fill the last per ``shift_fill``."""
        self._shift(self.nominal, self.shift_mode)

    def _shift(self, seq: torch.Tensor, mode: str) -> None:
        last = seq[:, -1].clone()
        seq[:, :-1] = seq[:, 1:].clone()
        if mode == "repeat":
            seq[:, -1] = last
        elif mode == "zero":
            seq[:, -1] = 0.0
        else:
            seq[:, -1] = self.shift_value

    @torch.no_grad()
    def forward(self, state: Any) -> torch.Tensor:
        """Plan from ``state: (B, ...)``, return the first control ``(B, nu)``, then shift."""
        result = self.plan(state)
        self.shift()
        return result.action

    def extra_repr(self) -> str:
        return (
            f"nu={self.nu}, horizon={self.horizon}, num_samples={self.num_samples}, batch_size={self.batch_size}, "
            f"iterations={self.iterations}, temperature={float(self.temperature):g}"
        )


class SMPPI(MPPI):
    """Smooth MPPI by input lifting (Kim et al., 2022): the perturbation acts on the control derivative.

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
    """

    def __init__(self, dynamics=None, running_cost=None, *, dt: float, smoothness_weight: float = 1.0, dv_max=None, **kwargs):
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

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        with torch.no_grad():
            self.actions.copy_(self.nominal)
            self.nominal.zero_()

    def _derivatives(self, eps: torch.Tensor) -> torch.Tensor:
        v = self.nominal.transpose(0, 1).unsqueeze(2) + eps.movedim(-2, 0)  # time-major, see MPPI
        return torch.maximum(torch.minimum(v, self.dv_max), -self.dv_max).movedim(0, -2)

    def _candidates(self, eps: torch.Tensor) -> torch.Tensor:
        d = self._derivatives(eps).movedim(-2, 0)
        a = self.actions.transpose(0, 1).unsqueeze(2) + self.dt * d
        if self._bounded:
            a = torch.clamp(a, *self._clip)
        return a.movedim(0, -2)

    def _extra_cost(self, candidates: torch.Tensor) -> torch.Tensor | None:
        if self.smoothness_weight == 0:
            return None
        return self.smoothness_weight * (candidates.diff(dim=2) ** 2).sum(dim=(2, 3))

    def _update(self, weights, candidates, eps, valid) -> None:
        new_v = torch.einsum("bn,bnhd->bhd", weights, self._derivatives(eps))
        new_a = torch.einsum("bn,bnhd->bhd", weights, candidates)
        if self._bounded:
            new_a = torch.clamp(new_a, *self._clip)
        keep = valid[:, None, None]
        self.nominal.copy_(torch.where(keep, new_v, self.nominal))
        self.actions.copy_(torch.where(keep, new_a, self.actions))

    def _plan_controls(self) -> torch.Tensor:
        return self.actions

    def shift(self) -> None:
        """Shift actions per ``shift_fill``; the new last derivative is 0 (repeating it would keep
        the action drifting at the end of the horizon)."""
        self._shift(self.actions, self.shift_mode)
        self._shift(self.nominal, "zero")


def LPMPPI(dynamics=None, running_cost=None, *, sigma=1.0, cutoff_hz: float, order: int = 2, dt: float, init: str = "stationary", **kwargs) -> MPPI:
    """LP-MPPI (Algorithm 2): :class:`MPPI` with ``sampler=LowPass(sigma, cutoff_hz, order, dt, init)``."""
    return MPPI(dynamics, running_cost, sampler=LowPass(sigma, cutoff_hz, order, dt, init=init), **kwargs)


def ColoredMPPI(dynamics=None, running_cost=None, *, sigma=1.0, beta: float = 1.0, dt: float = 1.0, **kwargs) -> MPPI:
    """ColoredMPPI: :class:`MPPI` with ``sampler=Colored(sigma, beta)``."""
    return MPPI(dynamics, running_cost, sampler=Colored(sigma, beta, dt=dt), **kwargs)


def SCPMPPI(dynamics=None, running_cost=None, *, sigma=1.0, num_knots: int = 4, dt: float = 1.0, **kwargs) -> MPPI:
    """SCP-MPPI: :class:`MPPI` with ``sampler=Spline(sigma, num_knots)``."""
    return MPPI(dynamics, running_cost, sampler=Spline(sigma, num_knots, dt=dt), **kwargs)
