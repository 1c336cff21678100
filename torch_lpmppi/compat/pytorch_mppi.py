"""pytorch_mppi 0.9's public API on the torch_lpmppi core: change one import to migrate.

``from torch_lpmppi.compat.pytorch_mppi import MPPI, SMPPI, KMPPI, MPPI_Batched`` takes the
constructor arguments of UM-ARM-Lab's ``pytorch_mppi`` (https://github.com/UM-ARM-Lab/pytorch_mppi)
with their meanings, and offers its methods and attributes, so that code written for it runs
unchanged and plans the same in distribution:

* ``noise_sigma`` is the ``(nu, nu)`` noise *covariance* (``noise_mu`` its mean); the dtype
  comes from it; ``lambda_`` is the temperature;
* ``u_min``/``u_max``: giving one bounds symmetrically (``u_min = -u_max``);
* ``u_init`` fills the end of the plan after each shift; the initial plan is ``U_init`` or a
  draw of the noise; :meth:`MPPI.reset` draws a new one;
* the running cost is evaluated on the state *after* each step, ``c(x_{t+1}, u_t)``, with
  the control scaled by ``u_scale``; ``terminal_state_cost(states, actions)`` sees the whole
  ``(M, K, T, nx)`` state and ``(M, K, T, nu)`` action trajectories;
* the control-cost term ``lambda_ * U^T Sigma^-1 noise`` is always added (``noise_abs_cost``:
  on ``|noise|``);
* ``command(state)`` first shifts the plan, then optimises it and returns ``U[0]``
  (``U[:u_per_command]``); ``state`` may be ``(nx,)``, numpy, or ``(K, nx)`` start states;
* sampling uses torch's *global* random generator (``torch.manual_seed`` seeds it);
* ``specific_action_sampler=`` takes a :class:`SpecificActionSampler` (its action sequences
  replace the first samples, its ``specific_dynamics`` post-processes every step), and
  ``compile(**kwargs)`` compiles the planner's hot path with ``torch.compile``;
* :class:`KMPPI` interpolates with any :class:`TimeKernel` (:class:`RBFKernel` by default) and
  offers ``deparameterize_to_trajectory_single``/``_batch``; :class:`SMPPI` its
  ``action_sequence``; :func:`run_mppi` runs a gym-style closed loop that refits a model.

What this layer adds: ``sampler=`` takes any :mod:`torch_lpmppi` sampler for the time structure
of the noise (``noise_sigma`` still gives the covariance across control dimensions), e.g.
``MPPI(..., sampler=lp.LowPass(cutoff_hz=3.0, order=2, dt=0.05))`` is LP-MPPI. The controller
underneath is public as ``.controller`` (a :class:`torch_lpmppi.MPPI`).
"""

from __future__ import annotations

import logging
import time
from typing import Callable

import numpy as np
import torch

from .. import controller as _core
from ..rollout import StepRollout
from ..samplers import Kernel, Sampler, White

__all__ = [
    "MPPI",
    "SMPPI",
    "KMPPI",
    "MPPI_Batched",
    "RBFKernel",
    "TimeKernel",
    "SpecificActionSampler",
    "run_mppi",
]

_log = logging.getLogger(__name__)


# -- helpers ----------------------------------------------------------------------------------
def _covariance(noise_sigma) -> torch.Tensor:
    s = torch.as_tensor(noise_sigma)
    if not s.is_floating_point():
        raise ValueError(
            f"noise_sigma must be a floating tensor (it sets the dtype), got {s.dtype}"
        )
    nu = 1 if s.ndim == 0 else s.shape[0]
    return s.reshape(nu, nu)


def _spec(cov: torch.Tensor, noise_mu, sampler: Sampler | None) -> Sampler:
    """``sampler``'s time structure (white by default) with covariance ``cov`` and mean
    ``noise_mu``."""
    base = White() if sampler is None else sampler
    if not isinstance(base, Sampler):
        raise ValueError(f"sampler must be a torch_lpmppi Sampler, got {type(base).__name__}")
    if base.cov is not None or base.mu is not None or not bool((base.sigma == 1).all()):
        raise ValueError(
            f"sampler={base!r}: leave its sigma at 1 and give no cov/mu; here noise_sigma is the "
            "covariance and noise_mu the mean"
        )
    c = cov.to(torch.float64)
    cfg = {k: v for k, v in base.config().items() if k not in ("sigma", "cov", "mu")}
    if torch.equal(c, torch.diag(c.diagonal())):
        cfg["sigma"] = c.diagonal().sqrt().tolist()
    else:
        cfg["cov"] = c.tolist()
    if noise_mu is not None:
        mu = torch.as_tensor(noise_mu, dtype=torch.float64).reshape(-1).expand(c.shape[0])
        if bool((mu != 0).any()):
            cfg["mu"] = mu.tolist()
    return Sampler.from_config(base.family(), cfg)


def _bounds(u_min, u_max):
    """pytorch_mppi's rule: one bound given means the symmetric box."""
    if u_max is not None and u_min is None:
        u_min = -torch.as_tensor(u_max)
    if u_min is not None and u_max is None:
        u_max = -torch.as_tensor(u_min)
    return u_min, u_max


def _global_generator(device: torch.device) -> torch.Generator:
    if device.type == "cuda":
        return torch.cuda.default_generators[
            device.index if device.index is not None else torch.cuda.current_device()
        ]
    return torch.default_generator


class _Scaled:
    """``fn`` with its control scaled by ``u_scale`` (a class, not a closure: it pickles)."""

    def __init__(self, fn: Callable, u_scale):
        self.fn, self.u_scale = fn, u_scale

    def __call__(self, x, u, *t):
        return self.fn(x, self.u_scale * u, *t)


def _scaled(fn: Callable, u_scale, step_dependent: bool) -> Callable:
    return _Scaled(fn, u_scale)


def _draw(shape, cov: torch.Tensor, mu: torch.Tensor) -> torch.Tensor:
    """One draw of ``N(mu, cov)`` per row from the global generator, pytorch_mppi's layout."""
    z = torch.randn(*shape, cov.shape[0], dtype=cov.dtype, device=cov.device)
    return z @ torch.linalg.cholesky(cov).mT + mu


class SpecificActionSampler:
    """Action sequences planned alongside the random samples: pytorch_mppi's
    ``specific_action_sampler=`` (e.g. a braking manoeuvre, a previous plan, a demonstration).

    Subclass it and implement :meth:`sample_trajectories`. Before each optimisation,
    ``sample_trajectories(state, info)`` returns ``n`` action sequences (anything that reshapes to
    ``(n, T, nu)``); they replace samples ``i .. i+n-1`` (``i = 1`` with ``sample_null_action``,
    else 0), are clipped to the action bounds like every sample and are weighted by their cost
    like every sample; :meth:`register_sample_start_end` records ``i`` and ``i + n`` first
    (``start_idx``, ``end_idx``, ``slice``). :meth:`specific_dynamics` is applied after every
    dynamics step of the planning rollouts (not of ``get_rollouts``), to all ``M x K`` rows.

    Examples
    --------
    >>> import torch
    >>> from torch_lpmppi.compat.pytorch_mppi import MPPI, SpecificActionSampler
    >>> class Coast(SpecificActionSampler):
    ...     def sample_trajectories(self, state, info):
    ...         return torch.zeros(2, 10, 1)  # two "do nothing" plans
    >>> _ = torch.manual_seed(0)
    >>> ctrl = MPPI(lambda x, u: x + u, lambda x, u: (x**2).sum(1), 1, torch.eye(1),
    ...             num_samples=50, horizon=10, specific_action_sampler=Coast())
    >>> ctrl.command(torch.tensor([1.0])).shape
    torch.Size([1])
    >>> ctrl.specific_action_sampler.slice
    slice(0, 2, None)
    """

    def __init__(self):
        self.start_idx = 0
        self.end_idx = 0
        self.slice = slice(0, 0)

    def sample_trajectories(self, state, info):
        """``(n, T, nu)`` action sequences (or any shape of ``n * T * nu`` elements) to plan
        with, given the ``state`` and ``info`` passed to ``command``."""
        name = type(self).__name__
        raise NotImplementedError(f"{name} must implement sample_trajectories(state, info)")

    def specific_dynamics(self, next_state, state, action, t):
        """Post-process a dynamics step, ``(M, K, nx) -> (M, K, nx)``; default: ``next_state``.

        Arguments as pytorch_mppi 0.9 passes them: ``next_state`` after step ``t`` of all
        ``M x K`` rollouts, ``action (M, K, nu)`` (scaled by ``u_scale``), and ``state``: with
        ``rollout_samples=1`` the next state again, else the start states ``(M, K, nx)``.
        """
        return next_state

    def register_sample_start_end(self, start_idx, end_idx):
        """Record which samples hold this sampler's sequences (``start_idx <= k < end_idx``)."""
        self.start_idx = start_idx
        self.end_idx = end_idx
        self.slice = slice(start_idx, end_idx)


def _check_specific(sampler):
    if sampler is None:
        return None
    need = ("sample_trajectories", "specific_dynamics", "register_sample_start_end")
    missing = [m for m in need if not callable(getattr(sampler, m, None))]
    if missing:
        raise ValueError(
            f"specific_action_sampler must be a SpecificActionSampler (methods {', '.join(need)}); "
            f"{type(sampler).__name__} lacks {', '.join(missing)}"
        )
    return sampler


class _SpecificDynamics:
    """``f(x, u, t)`` that applies the user's dynamics (actions scaled by ``u_scale``), then the
    specific action sampler's ``specific_dynamics`` on ``(M, K, nx)``, as pytorch_mppi does."""

    def __init__(self, dynamics, u_scale, step_dependent, owner):
        self.dynamics, self.u_scale, self.step_dependent = dynamics, u_scale, step_dependent
        self.owner = owner

    def __call__(self, x, u, t):
        u = self.u_scale * u
        nxt = self.dynamics(x, u, t) if self.step_dependent else self.dynamics(x, u)
        o = self.owner
        m, k, post = o.M, o.K, o.specific_action_sampler.specific_dynamics
        if m == 1:  # pytorch_mppi passes the next state as both next_state and state here
            return post(nxt.unsqueeze(0), nxt.unsqueeze(0), u.unsqueeze(0), t).squeeze(0)
        x0 = o.state
        start = x0 if tuple(x0.shape) == (k, o.nx) else x0.reshape(1, -1).expand(k, -1)
        out = post(nxt.reshape(m, k, -1), start.repeat(m, 1, 1), u.reshape(m, k, -1), t)
        return out.reshape(m * k, -1)


class _IgnoreStep:
    """``c(x, u, t)`` from ``c(x, u)``."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, x, u, t):
        return self.fn(x, u)


class _Compat:
    """Overrides shared by the cores under the compat classes (mixed into torch_lpmppi
    controllers)."""

    null_action = False
    shared_noise = False
    terminal_traj = None
    u_scale = 1.0
    last_states = last_actions = None

    def _insert_specific(self, u):
        """Samples ``i .. i+n-1`` of ``u: (B, N, H, nu)`` become the (clipped) specific action
        sequences, ``i = 1`` after a null action (pytorch_mppi's ``_sample_specific_actions``):
        the buffer ``specific_actions (n, H, nu)``, refilled before each plan."""
        a = self._buffers.get("specific_actions")
        if a is not None:
            i = int(self.null_action)
            u[:, i : i + a.shape[0]] = torch.clamp(a, self.u_min, self.u_max)
        return u

    def sample_perturbations(self):
        if self.shared_noise:  # MPPI_Batched: one noise draw shared by all B problems
            eps = self.noise.sample((1, self.num_samples), self.get_generator())
            return eps.expand(self.batch_size, *eps.shape[1:])
        return super().sample_perturbations()

    def candidates(self, eps):
        u = super().candidates(eps)
        if self.null_action:  # pytorch_mppi's null action is the all-zero sequence (clipped)
            u[:, 0] = torch.clamp(torch.zeros_like(u[:, 0]), self.u_min, self.u_max)
        u = self._insert_specific(u)
        return u

    def evaluate(self, state, controls, record=False):
        if self.terminal_traj is None:
            return super().evaluate(state, controls, record)
        costs, states = super().evaluate(state, controls, True)
        r = self.model.rollout_samples
        s = states[0] if r > 1 else states[0].unsqueeze(1)  # (K, M, T+1, nx)
        s = s[:, :, 1:].transpose(0, 1)  # (M, K, T, nx): the states after each step
        a = (self.u_scale * controls[0]).expand(r, *controls.shape[1:])
        c = torch.as_tensor(self.terminal_traj(s, a), dtype=costs.dtype, device=costs.device)
        c = c.reshape(-1, self.num_samples).mean(dim=0) if c.ndim > 1 else c
        self.last_states, self.last_actions = s, a / self.u_scale
        return costs + c.reshape(1, -1), (states if record else None)


class _MPPICore(_Compat, _core.MPPI):
    pass


class _SMPPICore(_Compat, _core.SMPPI):
    """pytorch_mppi's SMPPI: the derivative update and control cost use the *effective*
    derivative ``(a - A) / dt`` after the action bounds (the derivative itself is unbounded, see
    :class:`SMPPI`)."""

    def sampled_perturbation(self, eps, candidates):
        return (candidates - self.actions.unsqueeze(1)) / self.dt - self.nominal.unsqueeze(1)

    def update(self, weights, candidates, eps, valid):
        new_v = torch.einsum(
            "bn,bnhd->bhd", weights, (candidates - self.actions.unsqueeze(1)) / self.dt
        )
        keep = valid[:, None, None]
        self.nominal.copy_(torch.where(keep, new_v, self.nominal))
        self.actions.copy_(torch.where(keep, self.actions + self.dt * self.nominal, self.actions))

    def shift(self, steps: int = 1):
        self.shift_sequence(self.actions, "repeat", steps)
        self.shift_sequence(self.nominal, "value", steps)  # the derivative's end gets u_init


class _KMPPICore(_Compat, _core.MPPI):
    """pytorch_mppi's KMPPI: the plan is ``theta`` at S support points; ``U = W theta``.

    ``self.noise`` samples the support points (white, ``(B, N, S, nu)``); ``W`` is the
    :class:`~torch_lpmppi.samplers.Kernel` interpolation matrix. Support values and the
    interpolated actions are both clipped; the control cost is the per-step white-noise term on
    the time-domain noise, as in pytorch_mppi.
    """

    def setup(self, kernel: Kernel):
        self.kernel = kernel
        w = kernel.unit_matrix(self.horizon)
        self.register_buffer(
            "interp", torch.as_tensor(w, dtype=self.nominal.dtype, device=self.nominal.device)
        )
        tk = kernel.support(self.horizon)
        shift = np.linalg.solve(
            kernel._rbf(tk, tk), kernel._rbf(tk + 1.0, tk).T
        ).T  # theta values at t_s + 1
        self.register_buffer(
            "shift_interp",
            torch.as_tensor(shift, dtype=self.nominal.dtype, device=self.nominal.device),
        )
        self.register_buffer(
            "theta",
            torch.zeros(
                self.batch_size,
                w.shape[1],
                self.nu,
                dtype=self.nominal.dtype,
                device=self.nominal.device,
            ),
        )

    def candidates(self, eps):
        pts = torch.clamp(self.theta.unsqueeze(1) + eps, self.u_min, self.u_max)
        self._noise_theta = pts - self.theta.unsqueeze(1)
        u = torch.clamp(self.interp @ pts, self.u_min, self.u_max)
        if self.null_action:
            u[:, 0] = torch.clamp(torch.zeros_like(u[:, 0]), self.u_min, self.u_max)
        u = self._insert_specific(u)
        return u

    def control_cost_term(self, perturbation):
        _, dims = self.noise.precision()
        w = self.temperature * (self.nominal @ dims)
        e = perturbation.abs() if self.control_cost == "abs" else perturbation
        return torch.einsum("bhd,bnhd->bn", w, e)

    def update(self, weights, candidates, eps, valid):
        theta = self.theta + torch.einsum("bn,bnsd->bsd", weights, self._noise_theta)
        keep = valid[:, None, None]
        self.theta.copy_(torch.where(keep, theta, self.theta))
        self.nominal.copy_(torch.where(keep, self.interp @ self.theta, self.nominal))

    def reset_plan(self, mask):
        super().reset_plan(mask)
        self.theta.masked_fill_(mask[:, None, None], 0.0)

    def change_horizon(self, horizon: int) -> None:
        raise NotImplementedError(
            "KMPPI.change_horizon: build a new KMPPI (the support points depend on the horizon)"
        )

    def shift(self, steps: int = 1):
        super().shift(steps)
        for _ in range(steps):
            self.theta.copy_(self.shift_interp @ self.theta)


# -- the public classes ------------------------------------------------------------------------
class MPPI:
    """pytorch_mppi's ``MPPI`` (Williams et al., 2017) on the torch_lpmppi core.

    Parameters
    ----------
    dynamics : callable
        ``f(state (K, nx), action (K, nu)) -> next_state`` (``f(state, action, t)`` with
        ``step_dependent_dynamics``).
    running_cost : callable
        ``c(state, action) -> (K,)`` on the state *after* the step (``c(state, action, t)``).
    nx : int
        State dimension.
    noise_sigma : (nu, nu) tensor
        Control noise *covariance*; its dtype is the controller's.
    num_samples, horizon : int
        K and T.
    device : str or torch.device
    terminal_state_cost : callable, optional
        ``phi(states (M, K, T, nx), actions (M, K, T, nu)) -> (M, K) or (K,)``.
    lambda_ : float
        Temperature.
    noise_mu : (nu,) tensor, optional
        Noise mean.
    u_min, u_max : tensor, optional
        Control bounds; one alone gives the symmetric box.
    u_init : (nu,) tensor, optional
        Fill of the plan's end after each shift (and of :meth:`change_horizon`); default 0.
    U_init : (T, nu) tensor, optional
        Initial plan; default a draw of the noise.
    u_scale : float
        Factor applied to the actions passed to ``dynamics`` and ``running_cost``.
    u_per_command : int
        Number of actions :meth:`command` returns (``(nu,)`` for 1, else ``(k, nu)``).
    step_dependent_dynamics : bool
        Pass the step index to ``dynamics`` and ``running_cost``.
    rollout_samples, rollout_var_cost, rollout_var_discount
        M rollouts per sample (stochastic dynamics), the weight and discount of the variance cost.
    sample_null_action : bool
        Make sample 0 the all-zero action sequence.
    specific_action_sampler : SpecificActionSampler, optional
        Action sequences to plan with besides the random samples (they take the samples after
        the null action), and a post-processing of every dynamics step.
    noise_abs_cost : bool
        Control cost on ``|noise|``.
    sampler : torch_lpmppi Sampler, optional
        *Addition*: the noise's time structure
        (e.g. ``lp.LowPass(cutoff_hz=..., order=..., dt=...)`` for LP-MPPI); keep its sigma at 1.

    Examples
    --------
    pytorch_mppi's calls, one state ``(nx,)`` in and one action out (the noise comes from the
    global generator, as there):

    >>> import torch
    >>> def f(x, u):  # double integrator, dt = 0.1 s: x = (position, velocity)
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> one = torch.tensor([1.0])
    >>> from torch_lpmppi.compat.pytorch_mppi import MPPI
    >>> _ = torch.manual_seed(0)
    >>> ctrl = MPPI(f, c, 2, torch.eye(1), num_samples=64, horizon=20, u_min=-one, u_max=one)
    >>> x = torch.tensor([1.0, 0.0])
    >>> ctrl.command(x).shape  # (nu,)
    torch.Size([1])
    >>> for _ in range(40):
    ...     x = f(x[None], ctrl.command(x)[None])[0]
    >>> bool(abs(x[0]) < 0.2)  # from 1 to the origin
    True
    >>> ctrl.U.shape  # the plan (T, nu)
    torch.Size([20, 1])

    The one added argument makes it LP-MPPI:

    >>> import torch_lpmppi as lp
    >>> ctrl = MPPI(f, c, 2, torch.eye(1), num_samples=64, horizon=20, u_min=-one, u_max=one,
    ...             sampler=lp.LowPass(cutoff_hz=1.0, order=2, dt=0.1))
    >>> ctrl.command(torch.tensor([1.0, 0.0])).shape
    torch.Size([1])
    """

    _core_class = _MPPICore

    def __init__(
        self,
        dynamics,
        running_cost,
        nx,
        noise_sigma,
        num_samples=100,
        horizon=15,
        device="cpu",
        terminal_state_cost=None,
        lambda_=1.0,
        noise_mu=None,
        u_min=None,
        u_max=None,
        u_init=None,
        U_init=None,
        u_scale=1,
        u_per_command=1,
        step_dependent_dynamics=False,
        rollout_samples=1,
        rollout_var_cost=0,
        rollout_var_discount=0.95,
        sample_null_action=False,
        specific_action_sampler=None,
        noise_abs_cost=False,
        sampler: Sampler | None = None,
        **core_kwargs,
    ):
        self.specific_action_sampler = _check_specific(specific_action_sampler)
        self.d = torch.device(device)
        cov = _covariance(noise_sigma).to(self.d)
        self.dtype = cov.dtype
        self.nx, self.nu, self.K, self.M = (
            int(nx),
            cov.shape[0],
            int(num_samples),
            int(rollout_samples),
        )
        self.u_scale = u_scale
        self.u_per_command = int(u_per_command)
        self.noise_sigma = cov
        self.noise_mu = (
            (
                torch.zeros(self.nu, dtype=self.dtype)
                if noise_mu is None
                else torch.as_tensor(noise_mu, dtype=self.dtype)
            )
            .reshape(-1)
            .to(self.d)
        )
        self.noise_sigma_inv = torch.linalg.inv(cov)
        self.step_dependency = bool(step_dependent_dynamics)
        self.F, self.running_cost, self.terminal_state_cost = (
            dynamics,
            running_cost,
            terminal_state_cost,
        )
        self.sample_null_action, self.noise_abs_cost = (
            bool(sample_null_action),
            bool(noise_abs_cost),
        )
        u_min, u_max = _bounds(u_min, u_max)
        self._u_bounds = (u_min, u_max)
        fill = (
            torch.zeros(self.nu, dtype=self.dtype)
            if u_init is None
            else torch.as_tensor(u_init, dtype=self.dtype)
        )
        kw = dict(
            nu=self.nu,
            horizon=int(horizon),
            num_samples=self.K,
            sampler=self._sampler(cov, noise_mu, sampler),
            temperature=float(lambda_),
            u_min=_cpu(u_min),
            u_max=_cpu(u_max),
            shift_fill=_cpu(fill.reshape(-1)),
            control_cost="abs" if noise_abs_cost else "quadratic",
            cost_timing="after",
            step_dependent=self.step_dependency,
            rollout_samples=self.M,
            rollout_var_cost=float(rollout_var_cost),
            rollout_var_discount=float(rollout_var_discount),
            generator=_global_generator(self.d),
            dtype=self.dtype,
            device=self.d,
        )
        kw.update(self._core_kwargs())
        kw.update(core_kwargs)
        step = _scaled(dynamics, u_scale, self.step_dependency)
        cost = _scaled(running_cost, u_scale, self.step_dependency)
        if self.specific_action_sampler is not None:  # specific_dynamics needs the step index
            step = _SpecificDynamics(dynamics, u_scale, self.step_dependency, self)
            cost = cost if self.step_dependency else _IgnoreStep(cost)
            kw["step_dependent"] = True
        self.controller = self._core_class(step, cost, **kw)
        c = self.controller
        c.u_scale = u_scale
        c.null_action = self.sample_null_action
        c.terminal_traj = terminal_state_cost
        self._setup()
        self._initial_plan(U_init)
        self.state = self.info = self.cost_total = self.omega = self.states = self.actions = None

    # hooks for the subclasses
    def _sampler(self, cov, noise_mu, sampler):
        return _spec(cov, noise_mu, sampler)

    def _core_kwargs(self) -> dict:
        return {}

    def _setup(self) -> None:
        pass

    def _initial_plan(self, U_init) -> None:
        with torch.no_grad():
            u = (
                self._noise_draw((self.T,))
                if U_init is None
                else torch.as_tensor(U_init, dtype=self.dtype, device=self.d)
            )
            self.controller.nominal.copy_(u.reshape(self.controller.nominal.shape))

    def _noise_draw(self, shape) -> torch.Tensor:
        return _draw(shape, self.noise_sigma, self.noise_mu)

    # -- attributes ---------------------------------------------------------------------------
    @property
    def U(self) -> torch.Tensor:
        """The nominal control sequence ``(T, nu)`` (a view of the core's plan)."""
        return self.controller.nominal[0]

    @U.setter
    def U(self, value) -> None:
        with torch.no_grad():
            self.controller.nominal[0] = torch.as_tensor(
                value, dtype=self.dtype, device=self.d
            ).reshape(self.T, self.nu)

    @property
    def T(self) -> int:
        return self.controller.horizon

    @property
    def u_init(self) -> torch.Tensor:
        return self.controller.shift_value

    @u_init.setter
    def u_init(self, value) -> None:
        self.controller.shift_value.copy_(
            torch.as_tensor(value, dtype=self.dtype).reshape(-1).expand(self.nu)
        )

    @property
    def u_min(self) -> torch.Tensor:
        return self.controller.u_min

    @property
    def u_max(self) -> torch.Tensor:
        return self.controller.u_max

    @property
    def lambda_(self) -> float:
        return float(self.controller.temperature)

    @lambda_.setter
    def lambda_(self, value: float) -> None:
        self.controller.temperature.fill_(float(value))
        self.controller.refresh()

    def get_params(self) -> str:
        return (
            f"K={self.K} T={self.T} M={self.M} lambda={self.lambda_} "
            f"noise_mu={self.noise_mu.cpu().numpy()} noise_sigma={self.noise_sigma.cpu().numpy()}"
        ).replace("\n", ",")

    # -- methods ------------------------------------------------------------------------------
    def get_action_sequence(self) -> torch.Tensor:
        return self.U

    def shift_nominal_trajectory(self) -> None:
        """Drop the first step of the plan and append ``u_init``."""
        with torch.no_grad():
            self.controller.shift()

    def command(self, state, shift_nominal_trajectory=True, info=None):
        """Shift (by default), optimise the plan from ``state`` and return its first action(s).

        Parameters
        ----------
        state : (nx,) or (K, nx) tensor or array
            Current state, or K start states (one per sample).
        shift_nominal_trajectory : bool
            Shift first (True when the last command was executed; False to refine the plan).

        Returns
        -------
        (nu,) tensor, or (u_per_command, nu)
        """
        self.info = info
        if shift_nominal_trajectory:
            self.shift_nominal_trajectory()
        self.state = torch.as_tensor(np.asarray(state) if not torch.is_tensor(state) else state).to(
            dtype=self.dtype, device=self.d
        )
        return self._command(self.state)

    def _command(self, state):
        c = self.controller
        c.state_per_sample = state.ndim == 2 and state.shape == (self.K, self.nx)
        self._load_specific_actions(self._specific_actions(state))
        res = c.plan(state.unsqueeze(0) if c.state_per_sample else state.reshape(1, -1))
        self.cost_total, self.omega = res.costs[0], res.weights[0]
        self.states, self.actions = c.last_states, c.last_actions
        action = self.get_action_sequence()[: self.u_per_command]
        return action[0] if self.u_per_command == 1 else action

    def _specific_actions(self, state):
        """The specific action sampler's ``(n, T, nu)`` sequences for this command (or None)."""
        sampler = self.specific_action_sampler
        if sampler is None:
            return None
        a = sampler.sample_trajectories(state, self.info)
        a = torch.as_tensor(a, dtype=self.dtype, device=self.d)
        if a.numel() % (self.T * self.nu):
            raise ValueError(
                "specific_action_sampler.sample_trajectories must return (n, T, nu) = "
                f"(n, {self.T}, {self.nu}) action sequences, got shape {tuple(a.shape)}"
            )
        a = a.reshape(-1, self.T, self.nu)
        start = int(self.sample_null_action)
        if start + a.shape[0] > self.K:
            raise ValueError(
                f"specific_action_sampler returned {a.shape[0]} sequences, but only "
                f"{self.K - start} of num_samples={self.K} samples are free"
                + (" (sample 0 is the null action)" if start else "")
            )
        sampler.register_sample_start_end(start, start + a.shape[0])
        return a

    def _load_specific_actions(self, a) -> None:
        """Into the core's buffer: refilled in place, so a compiled round is not recompiled."""
        c = self.controller
        old = c._buffers.get("specific_actions")
        if a is not None and old is not None and old.shape == a.shape:
            old.copy_(a)
        elif a is not None or old is not None:
            c.register_buffer("specific_actions", a, persistent=False)

    def compile(self, **kwargs) -> None:
        """Compile the planner's hot path with ``torch.compile`` (pytorch_mppi's ``compile``).

        Each optimisation round (candidates, the horizon loop through ``dynamics`` and
        ``running_cost``, the costs, weights and update) becomes one compiled graph; the random
        draw stays outside, so the global generator gives the same samples as before. The first
        ``command`` pays the compilation. The functions must be traceable by ``torch.compile``
        (graph breaks only cost speed).

        Parameters
        ----------
        **kwargs
            Passed to :func:`torch.compile` (``mode``, ``backend``, ``fullgraph``, ...);
            ``dynamic`` defaults to False (every shape is fixed by the constructor).

        Examples
        --------
        >>> import torch
        >>> from torch_lpmppi.compat.pytorch_mppi import MPPI
        >>> _ = torch.manual_seed(0)
        >>> ctrl = MPPI(lambda x, u: x + u, lambda x, u: (x**2).sum(1), 1, torch.eye(1),
        ...             num_samples=64, horizon=8)
        >>> ctrl.compile(backend="eager")  # the default backend (inductor) needs a C++ compiler
        >>> ctrl.command(torch.tensor([1.0])).shape
        torch.Size([1])
        """
        _compile(self.controller, kwargs)

    def change_horizon(self, horizon: int) -> None:
        """Truncate the plan, or extend it with ``u_init``."""
        self.controller.change_horizon(int(horizon))

    def reset(self) -> None:
        """Start over: a new noise draw as the plan."""
        self._initial_plan(None)

    def get_rollouts(self, state, num_rollouts=1, U=None):
        """States ``(num_rollouts, T, nx)`` after each step of ``U`` (default the plan) from
        ``state`` (``(nx,)``, or ``(num_rollouts, nx)`` start states)."""
        state = torch.as_tensor(state, dtype=self.dtype, device=self.d).reshape(-1, self.nx)
        if state.shape[0] == 1:
            state = state.expand(num_rollouts, -1)
        U = (
            self.get_action_sequence()
            if U is None
            else torch.as_tensor(U, dtype=self.dtype, device=self.d)
        )
        step = _scaled(self.F, self.u_scale, self.step_dependency)
        zero = (
            (lambda x, u, t: x.new_zeros(x.shape[0]))
            if self.step_dependency
            else (lambda x, u: x.new_zeros(x.shape[0]))
        )
        roll = StepRollout(step, zero, cost_timing="after", step_dependent=self.step_dependency)
        _, states = roll(
            state.unsqueeze(0),
            U.expand(1, num_rollouts, *U.shape),
            state_per_sample=True,
            return_states=True,
        )
        return states[0, :, 1:, : self.nx]


class SMPPI(MPPI):
    """pytorch_mppi's ``SMPPI`` (smooth MPPI by input lifting, Kim et al., 2022).

    As in pytorch_mppi, ``U`` is the lifted control (the action's derivative), ``action_min``/
    ``action_max`` bound the action, ``w_action_seq_cost`` weighs the action-sequence smoothness
    cost and ``delta_t`` integrates ``U``; both plans start at 0 unless ``U_init`` (the *action*
    sequence) is given.

    ``u_min``/``u_max`` are meant to bound the derivative, but pytorch_mppi 0.9 integrates the
    *unbounded* perturbed derivative (it bounds a copy it does not use), so they change nothing;
    this layer reproduces that to give the same results. To bound the derivative, use
    :class:`torch_lpmppi.SMPPI` (``dv_max``; its ``u_min``/``u_max`` bound the action).

    Examples
    --------
    >>> import torch
    >>> def f(x, u):  # double integrator, dt = 0.1 s: x = (position, velocity)
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> one = torch.tensor([1.0])
    >>> from torch_lpmppi.compat.pytorch_mppi import SMPPI
    >>> _ = torch.manual_seed(0)
    >>> ctrl = SMPPI(f, c, 2, torch.eye(1), num_samples=64, horizon=20, action_min=-one,
    ...              action_max=one, delta_t=0.1)
    >>> x = torch.tensor([1.0, 0.0])
    >>> ctrl.command(x).shape  # (nu,)
    torch.Size([1])
    >>> for _ in range(40):
    ...     x = f(x[None], ctrl.command(x)[None])[0]
    >>> bool(abs(x[0]) < 0.2)  # from 1 to the origin
    True
    """

    _core_class = _SMPPICore

    def __init__(
        self,
        *args,
        w_action_seq_cost=1.0,
        delta_t=1.0,
        U_init=None,
        action_min=None,
        action_max=None,
        **kwargs,
    ):
        self.w_action_seq_cost, self.delta_t = float(w_action_seq_cost), float(delta_t)
        self._action_bounds = _bounds(action_min, action_max)
        super().__init__(*args, U_init=U_init, **kwargs)

    def _core_kwargs(self) -> dict:
        lo, hi = self._action_bounds
        return dict(
            u_min=_cpu(lo),
            u_max=_cpu(hi),
            dt=self.delta_t,
            smoothness_weight=self.w_action_seq_cost * float(self.u_scale) ** 2,
        )

    @property
    def u_min(self):
        """The derivative bounds as given (stored, not applied: see the class docstring)."""
        return self._u_bounds[0]

    @property
    def u_max(self):
        return self._u_bounds[1]

    @property
    def action_min(self) -> torch.Tensor:
        return self.controller.u_min

    @property
    def action_max(self) -> torch.Tensor:
        return self.controller.u_max

    def _initial_plan(self, U_init) -> None:
        c = self.controller
        with torch.no_grad():
            c.nominal.zero_()
            a = (
                torch.zeros_like(c.actions[0])
                if U_init is None
                else torch.as_tensor(U_init, dtype=self.dtype, device=self.d)
            )
            c.actions.copy_(a.reshape(c.actions.shape))

    def change_horizon(self, horizon: int) -> None:
        """Truncate both plans, or extend the action sequence with its last action and ``U``
        (the derivative) with ``u_init``, as pytorch_mppi does."""
        old = self.T
        super().change_horizon(horizon)
        c = self.controller
        if self.T > old:
            with torch.no_grad():
                c.actions[:, old:] = c.actions[:, old - 1 : old]
                c.nominal[:, old:] = c.shift_value

    def reset(self) -> None:
        """Both plans back to 0."""
        with torch.no_grad():
            self.controller.nominal.zero_()
            self.controller.actions.zero_()

    @property
    def action_sequence(self) -> torch.Tensor:
        """The nominal action sequence ``(T, nu)``, the integral of ``U``.

        A view of the planner's plan (the same tensor object until the horizon changes), as
        ``get_action_sequence()`` returns it; assigning copies into it.

        Examples
        --------
        >>> import torch
        >>> from torch_lpmppi.compat.pytorch_mppi import SMPPI
        >>> ctrl = SMPPI(lambda x, u: x + u, lambda x, u: (x**2).sum(1), 1, torch.eye(1),
        ...              num_samples=32, horizon=6, delta_t=0.5)
        >>> ctrl.action_sequence = torch.linspace(0, 1, 6)[:, None]
        >>> ctrl.get_action_sequence() is ctrl.action_sequence
        True
        >>> ctrl.action_sequence[:, 0]
        tensor([0.0000, 0.2000, 0.4000, 0.6000, 0.8000, 1.0000])
        """
        buf = self.controller.actions
        view = getattr(self, "_action_view", None)
        if view is None or view._base is not buf:
            view = self._action_view = buf[0]
        return view

    @action_sequence.setter
    def action_sequence(self, value) -> None:
        a = torch.as_tensor(value, dtype=self.dtype, device=self.d)
        if a.numel() != self.T * self.nu:
            raise ValueError(
                f"action_sequence must have shape (T, nu) = ({self.T}, {self.nu}), "
                f"got {tuple(a.shape)}"
            )
        with torch.no_grad():
            self.controller.actions[0] = a.reshape(self.T, self.nu)

    def get_action_sequence(self) -> torch.Tensor:
        return self.action_sequence

    def get_params(self) -> str:
        return f"{super().get_params()} w={self.w_action_seq_cost} t={self.delta_t}"


class TimeKernel:
    """A kernel on the time axis, ``k(t: (n, d), tk: (m, d)) -> (n, m)``, for :class:`KMPPI`'s
    interpolation between support points (pytorch_mppi's ``TimeKernel``): subclass it and
    implement ``__call__``.

    Examples
    --------
    >>> import torch
    >>> from torch_lpmppi.compat.pytorch_mppi import TimeKernel
    >>> class Laplace(TimeKernel):
    ...     def __call__(self, t, tk):
    ...         return torch.exp(-torch.cdist(t, tk, p=1) / 2.0)
    >>> Laplace()(torch.zeros(1, 1), torch.tensor([[0.0], [2.0]]))
    tensor([[1.0000, 0.3679]])
    """

    def __call__(self, t: torch.Tensor, tk: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError(f"{type(self).__name__} must implement __call__(t, tk)")


class RBFKernel(TimeKernel):
    r"""pytorch_mppi's RBF time kernel, ``k(t, t') = exp(-|t - t'|^2 / (1e-8 + 2 sigma^2))``.

    Parameters
    ----------
    sigma : float
        Length scale in steps (the ``1e-8`` keeps ``sigma = 0`` finite, as in pytorch_mppi).

    Examples
    --------
    >>> import torch
    >>> from torch_lpmppi.compat.pytorch_mppi import RBFKernel
    >>> t = torch.tensor([[0.0], [1.0]], dtype=torch.float64)
    >>> RBFKernel(sigma=1.0)(t, t)  # exp(-1/2) off the diagonal
    tensor([[1.0000, 0.6065],
            [0.6065, 1.0000]], dtype=torch.float64)
    """

    def __init__(self, sigma=1):
        self.sigma = sigma

    def __repr__(self) -> str:
        return f"RBFKernel(sigma={self.sigma})"

    def __call__(self, t: torch.Tensor, tk: torch.Tensor) -> torch.Tensor:
        """``(n, m)`` kernel values between the rows of ``t: (n, d)`` and ``tk: (m, d)``."""
        sq = ((t[:, None] - tk) ** 2).sum(dim=-1)
        return torch.exp(-sq / (1e-8 + 2 * self.sigma**2))


class _KernelInterpolation:
    """A :class:`TimeKernel` seen as ``_KMPPICore.setup`` reads a kernel (support times,
    kernel matrices and the ``(H, S)`` interpolation ``W = K(t, t_s) K(t_s, t_s)^-1``), in
    float64."""

    def __init__(self, kernel, num_support: int):
        self.kernel, self.num_support = kernel, num_support

    def support(self, horizon: int) -> np.ndarray:
        return np.linspace(0.0, horizon - 1.0, self.num_support)

    def _rbf(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        ta, tb = (torch.as_tensor(v, dtype=torch.float64)[:, None] for v in (a, b))
        k = torch.as_tensor(self.kernel(ta, tb), dtype=torch.float64)
        if tuple(k.shape) != (len(a), len(b)):
            raise ValueError(
                f"kernel {self.kernel!r} must return (n, m) = ({len(a)}, {len(b)}) values for "
                f"t: ({len(a)}, 1) and tk: ({len(b)}, 1), got shape {tuple(k.shape)}"
            )
        return k.detach().cpu().numpy()

    def unit_matrix(self, horizon: int) -> np.ndarray:
        tk = self.support(horizon)
        kss = self._rbf(tk, tk)
        cond = np.linalg.cond(kss)
        if not np.isfinite(cond) or cond > 1e10:
            raise ValueError(
                f"the kernel matrix of num_support_pts={len(tk)} support points over {horizon} "
                f"steps with kernel={self.kernel!r} is ill-conditioned (condition number "
                f"{cond:.3g} > 1e10); use fewer support points or a shorter length scale"
            )
        return np.linalg.solve(kss, self._rbf(np.arange(horizon, dtype=np.float64), tk).T).T


class KMPPI(MPPI):
    """pytorch_mppi's ``KMPPI``: MPPI over ``num_support_pts`` support points of the plan,
    interpolated with a time kernel.

    The plan is ``U = W theta``: ``theta (S, nu)`` at the support times ``Tk`` (S evenly spaced
    over ``[0, T-1]``), ``W = K(t, t_s) K(t_s, t_s)^-1`` (``kernel``, default
    :class:`RBFKernel`).

    Parameters
    ----------
    num_support_pts : int, optional
        S, ``2 <= S <= T``; default ``T // 2``.
    kernel : TimeKernel, optional
        Any ``k(t (n, 1), tk (m, 1)) -> (n, m)``; default ``RBFKernel(sigma=1)``.
    *args, **kwargs
        As :class:`MPPI` (``sampler=`` excepted: the support points are sampled white).

    Examples
    --------
    >>> import torch
    >>> def f(x, u):  # double integrator, dt = 0.1 s: x = (position, velocity)
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> one = torch.tensor([1.0])
    >>> from torch_lpmppi.compat.pytorch_mppi import KMPPI
    >>> _ = torch.manual_seed(0)
    >>> ctrl = KMPPI(f, c, 2, torch.eye(1), num_samples=64, horizon=20, num_support_pts=5,
    ...              u_min=-one, u_max=one)
    >>> x = torch.tensor([1.0, 0.0])
    >>> ctrl.command(x).shape  # (nu,)
    torch.Size([1])
    >>> for _ in range(40):
    ...     x = f(x[None], ctrl.command(x)[None])[0]
    >>> bool(abs(x[0]) < 0.2)  # from 1 to the origin
    True
    >>> ctrl.theta.shape, ctrl.U.shape  # S = 5 support values make T = 20 controls
    (torch.Size([5, 1]), torch.Size([20, 1]))
    """

    _core_class = _KMPPICore

    def __init__(self, *args, num_support_pts=None, kernel: TimeKernel | None = None, **kwargs):
        kernel = RBFKernel() if kernel is None else kernel
        if not callable(kernel):
            raise ValueError(
                "kernel must be a TimeKernel, callable as kernel(t, tk), "
                f"got {type(kernel).__name__}"
            )
        self._kmppi = (num_support_pts, kernel)
        super().__init__(*args, **kwargs)

    def _sampler(self, cov, noise_mu, sampler):
        if sampler is not None:
            raise ValueError(
                "KMPPI samples its support points white; sampler= is not supported here"
            )
        return _spec(cov, noise_mu, None)

    def _setup(self) -> None:
        c = self.controller
        n_support, kernel = self._kmppi
        self.num_support_pts = int(n_support or self.T // 2)
        if not 2 <= self.num_support_pts <= self.T:
            raise ValueError(
                f"num_support_pts must be an integer in [2, horizon={self.T}], got {n_support!r}"
            )
        self.interpolation_kernel = kernel
        c.setup(_KernelInterpolation(kernel, self.num_support_pts))
        # pytorch_mppi's support and step times, (K, S) and (K, T); K(Hs, Tk) for deparameterize
        tk = torch.linspace(0, self.T - 1, self.num_support_pts, dtype=self.dtype, device=self.d)
        hs = torch.linspace(0, self.T - 1, self.T, dtype=self.dtype, device=self.d)
        self.Tk, self.Hs = tk.expand(self.K, -1), hs.expand(self.K, -1)
        k = kernel(hs[:, None], tk[:, None])
        self._k_hs_tk = torch.as_tensor(k, dtype=self.dtype, device=self.d)
        # the core's noise samples the S support points
        c.noise = c.noise.spec.bind(self.num_support_pts, self.nu, dtype=self.dtype, device=self.d)

    @property
    def theta(self) -> torch.Tensor:
        return self.controller.theta[0]

    def _support_values(self, theta, shape: tuple) -> torch.Tensor:
        theta = torch.as_tensor(theta, dtype=self.dtype, device=self.d)
        if tuple(theta.shape) != shape:
            k = f", num_samples={self.K}" if len(shape) == 3 else ""
            raise ValueError(
                f"theta must have shape {shape} (num_support_pts={self.num_support_pts}, "
                f"nu={self.nu}{k}), got {tuple(theta.shape)}"
            )
        return theta

    def deparameterize_to_trajectory_single(self, theta):
        """The control sequence of support values ``theta``: ``U = W theta`` with the
        interpolation ``W = K(t, t_s) K(t_s, t_s)^-1`` the planner uses.

        Parameters
        ----------
        theta : (num_support_pts, nu) tensor

        Returns
        -------
        U : (T, nu) tensor
        K : (T, num_support_pts) tensor
            The kernel matrix ``K(t, t_s)`` between the steps and the support times.

        Examples
        --------
        >>> import torch
        >>> from torch_lpmppi.compat.pytorch_mppi import KMPPI
        >>> _ = torch.manual_seed(0)
        >>> ctrl = KMPPI(lambda x, u: x + u, lambda x, u: (x**2).sum(1), 1, torch.eye(1),
        ...              num_samples=32, horizon=9, num_support_pts=3)
        >>> _ = ctrl.command(torch.tensor([1.0]))
        >>> U, K = ctrl.deparameterize_to_trajectory_single(ctrl.theta)
        >>> U.shape, K.shape, bool(torch.allclose(U, ctrl.U))
        (torch.Size([9, 1]), torch.Size([9, 3]), True)
        """
        theta = self._support_values(theta, (self.num_support_pts, self.nu))
        return self.controller.interp @ theta, self._k_hs_tk.clone()

    def deparameterize_to_trajectory_batch(self, theta):
        """:meth:`deparameterize_to_trajectory_single` for the K samples' support values.

        Parameters
        ----------
        theta : (K, num_support_pts, nu) tensor
            K = ``num_samples``.

        Returns
        -------
        U : (K, T, nu) tensor
        K : (K, T, num_support_pts) tensor
            The kernel matrix ``K(t, t_s)`` once per sample.

        Examples
        --------
        >>> import torch
        >>> from torch_lpmppi.compat.pytorch_mppi import KMPPI
        >>> ctrl = KMPPI(lambda x, u: x + u, lambda x, u: (x**2).sum(1), 1, torch.eye(1),
        ...              num_samples=32, horizon=9, num_support_pts=3)
        >>> U, K = ctrl.deparameterize_to_trajectory_batch(torch.ones(32, 3, 1))
        >>> U.shape, K.shape
        (torch.Size([32, 9, 1]), torch.Size([32, 9, 3]))
        """
        theta = self._support_values(theta, (self.K, self.num_support_pts, self.nu))
        return self.controller.interp @ theta, self._k_hs_tk.expand(self.K, -1, -1).clone()

    def do_kernel_interpolation(self, t, tk, c):
        """Kernel interpolation of values ``c: (..., m, nu)`` at times ``tk: (m,)`` to times
        ``t: (n,)``: ``K(t, tk) K(tk, tk)^-1 c`` with this controller's kernel; returns it and
        ``K(t, tk)`` (pytorch_mppi's ``do_kernel_interpolation``).

        Examples
        --------
        >>> import torch
        >>> from torch_lpmppi.compat.pytorch_mppi import KMPPI
        >>> ctrl = KMPPI(lambda x, u: x + u, lambda x, u: (x**2).sum(1), 1, torch.eye(1),
        ...              num_samples=8, horizon=9, num_support_pts=3)
        >>> tk = torch.tensor([0.0, 4.0, 8.0])
        >>> u, _ = ctrl.do_kernel_interpolation(tk, tk, torch.tensor([[1.0], [2.0], [3.0]]))
        >>> [round(v, 4) for v in u.flatten().tolist()]  # it passes through the support values
        [1.0, 2.0, 3.0]
        """
        k = self.interpolation_kernel(t.unsqueeze(-1), tk.unsqueeze(-1))
        kss = self.interpolation_kernel(tk.unsqueeze(-1), tk.unsqueeze(-1))
        return torch.linalg.solve(kss, k, left=False) @ c, k

    def reset(self) -> None:
        super().reset()
        self.controller.theta.zero_()

    def change_horizon(self, horizon: int) -> None:
        raise NotImplementedError(
            "KMPPI.change_horizon: build a new KMPPI (the support points depend on the horizon)"
        )

    def get_params(self) -> str:
        return (
            f"{super().get_params()} num_support_pts={self.num_support_pts} "
            f"kernel={self.interpolation_kernel}"
        )


class MPPI_Batched:
    """pytorch_mppi's ``MPPI_Batched``: ``num_envs`` problems in one dynamics call per step,
    sharing one noise draw per command (the core plans B = num_envs problems).

    Examples
    --------
    Three double integrators from three starts, one ``(num_envs, nx)`` state per command:

    >>> import torch
    >>> def f(x, u):  # double integrator, dt = 0.1 s: x = (position, velocity)
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> one = torch.tensor([1.0])
    >>> from torch_lpmppi.compat.pytorch_mppi import MPPI_Batched
    >>> _ = torch.manual_seed(0)
    >>> ctrl = MPPI_Batched(f, c, 2, torch.eye(1), num_envs=3, num_samples=64, horizon=20,
    ...                     u_min=-one, u_max=one)
    >>> x = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.5, 0.0]])
    >>> ctrl.command(x).shape  # (num_envs, nu)
    torch.Size([3, 1])
    >>> for _ in range(40):
    ...     x = f(x, ctrl.command(x))
    >>> bool(x[:, 0].abs().max() < 0.2), ctrl.U.shape
    (True, torch.Size([3, 20, 1]))
    """

    def __init__(
        self,
        dynamics,
        running_cost,
        nx,
        noise_sigma,
        num_envs,
        num_samples=100,
        horizon=15,
        device="cpu",
        lambda_=1.0,
        noise_mu=None,
        u_min=None,
        u_max=None,
        u_init=None,
        u_scale=1,
        u_per_command=1,
        step_dependent_dynamics=False,
        noise_abs_cost=False,
        sampler: Sampler | None = None,
    ):
        self.d = torch.device(device)
        cov = _covariance(noise_sigma).to(self.d)
        self.dtype, self.nx, self.nu = cov.dtype, int(nx), cov.shape[0]
        self.N, self.K, self.u_scale, self.u_per_command = (
            int(num_envs),
            int(num_samples),
            u_scale,
            int(u_per_command),
        )
        self.noise_sigma = cov
        self.noise_mu = (
            (
                torch.zeros(self.nu, dtype=self.dtype)
                if noise_mu is None
                else torch.as_tensor(noise_mu, dtype=self.dtype)
            )
            .reshape(-1)
            .to(self.d)
        )
        self.noise_abs_cost = bool(noise_abs_cost)
        u_min, u_max = _bounds(u_min, u_max)
        fill = (
            torch.zeros(self.nu, dtype=self.dtype)
            if u_init is None
            else torch.as_tensor(u_init, dtype=self.dtype)
        )
        sd = bool(step_dependent_dynamics)
        self.controller = _MPPICore(
            _scaled(dynamics, u_scale, sd),
            _scaled(running_cost, u_scale, sd),
            nu=self.nu,
            horizon=int(horizon),
            num_samples=self.K,
            batch_size=self.N,
            sampler=_spec(cov, noise_mu, sampler),
            temperature=float(lambda_),
            u_min=_cpu(u_min),
            u_max=_cpu(u_max),
            shift_fill=_cpu(fill.reshape(-1)),
            control_cost="abs" if noise_abs_cost else "quadratic",
            cost_timing="after",
            step_dependent=sd,
            generator=_global_generator(self.d),
            dtype=self.dtype,
            device=self.d,
        )
        self.controller.shared_noise = True
        self.reset()

    @property
    def U(self) -> torch.Tensor:
        """The N nominal sequences ``(N, T, nu)``."""
        return self.controller.nominal

    @U.setter
    def U(self, value) -> None:
        with torch.no_grad():
            self.controller.nominal.copy_(torch.as_tensor(value, dtype=self.dtype, device=self.d))

    @property
    def T(self) -> int:
        return self.controller.horizon

    @property
    def u_init(self) -> torch.Tensor:
        return self.controller.shift_value

    @property
    def lambda_(self) -> float:
        return float(self.controller.temperature)

    @property
    def u_min(self) -> torch.Tensor:
        return self.controller.u_min

    @property
    def u_max(self) -> torch.Tensor:
        return self.controller.u_max

    def reset(self) -> None:
        with torch.no_grad():
            self.controller.nominal.copy_(_draw((self.N, self.T), self.noise_sigma, self.noise_mu))

    def compile(self, **kwargs) -> None:
        """Compile the hot path with ``torch.compile``: as :meth:`MPPI.compile`, one graph for
        the round of all ``num_envs`` problems.

        Examples
        --------
        >>> import torch
        >>> from torch_lpmppi.compat.pytorch_mppi import MPPI_Batched
        >>> ctrl = MPPI_Batched(lambda x, u: x + u, lambda x, u: (x**2).sum(1), 1, torch.eye(1),
        ...                     num_envs=3, num_samples=16, horizon=5)
        >>> ctrl.compile(backend="eager")
        >>> ctrl.command(torch.ones(3, 1)).shape
        torch.Size([3, 1])
        """
        _compile(self.controller, kwargs)

    def command(self, states, shift_nominal_trajectory=True):
        """``(N, nu)`` actions (``(N, u_per_command, nu)``) for ``states: (N, nx)``."""
        states = torch.as_tensor(np.asarray(states) if not torch.is_tensor(states) else states).to(
            dtype=self.dtype, device=self.d
        )
        if shift_nominal_trajectory:
            with torch.no_grad():
                self.controller.shift()
        res = self.controller.plan(states)
        self.omega = res.weights
        action = self.U[:, : self.u_per_command]
        return action[:, 0] if self.u_per_command == 1 else action


def run_mppi(mppi, env, retrain_dynamics, retrain_after_iter=50, iter=1000, render=True):
    """Closed loop with a gym-style environment, collecting data to refit a learned model:
    pytorch_mppi's ``run_mppi``.

    Each of ``iter`` steps reads ``env.unwrapped.state``, plans ``mppi.command(state)``, steps
    the environment with the action (as numpy) and sums its reward; the (state, action) pairs fill
    a ``(retrain_after_iter, nx + nu)`` dataset, and every ``retrain_after_iter`` steps (not at
    step 0) ``retrain_dynamics(dataset)`` is called before the dataset is overwritten.

    Parameters
    ----------
    mppi : MPPI, SMPPI or KMPPI
    env : gym environment
        ``env.unwrapped.state`` (a numpy array) and ``env.step(action)`` returning
        ``(observation, reward, ...)``; ``env.render()`` if ``render``.
    retrain_dynamics : callable
        ``retrain_dynamics(dataset)`` with ``dataset: (retrain_after_iter, nx + nu)``.
    retrain_after_iter, iter : int
    render : bool

    Returns
    -------
    total_reward : float
    dataset : (retrain_after_iter, nx + nu) tensor
        The last (partly overwritten) window of state-action pairs.

    Examples
    --------
    >>> import numpy as np, torch
    >>> from types import SimpleNamespace
    >>> from torch_lpmppi.compat.pytorch_mppi import MPPI, run_mppi
    >>> class Integrator:  # x' = x + u, reward -x^2
    ...     unwrapped = SimpleNamespace(state=np.array([1.0]))
    ...     def step(self, u):
    ...         self.unwrapped.state = self.unwrapped.state + u
    ...         return self.unwrapped.state, -float(self.unwrapped.state[0] ** 2), False, {}
    >>> _ = torch.manual_seed(0)
    >>> ctrl = MPPI(lambda x, u: x + u, lambda x, u: (x**2).sum(1), 1, torch.eye(1),
    ...             num_samples=64, horizon=5)
    >>> fits = []
    >>> total, data = run_mppi(ctrl, Integrator(), fits.append, retrain_after_iter=4, iter=9,
    ...                        render=False)
    >>> len(fits), tuple(data.shape)
    (2, (4, 2))
    """
    dtype = mppi.U.dtype
    dataset = torch.zeros((retrain_after_iter, mppi.nx + mppi.nu), dtype=dtype, device=mppi.d)
    total_reward = 0
    for i in range(iter):
        state = env.unwrapped.state.copy()
        start = time.perf_counter()
        action = mppi.command(state)
        elapsed = time.perf_counter() - start
        out = env.step(action.cpu().numpy())
        reward = out[1]
        total_reward += reward
        _log.debug("action %s, cost %.4f, planned in %.5f s", action, -reward, elapsed)
        if render:
            env.render()
        row = i % retrain_after_iter
        if row == 0 and i > 0:
            retrain_dynamics(dataset)
            dataset.zero_()
        dataset[row, : mppi.nx] = torch.as_tensor(state, dtype=dtype)
        dataset[row, mppi.nx :] = action
    return total_reward, dataset


def _compile(core, kwargs: dict) -> None:
    """Compile ``core``'s optimisation round, as its ``compile=True`` does (kept when pickled)."""
    core.compile_rounds(**kwargs)


def _cpu(v):
    """Bounds and fills as plain Python values (the core casts them to its dtype and device)."""
    return None if v is None else torch.as_tensor(v).detach().cpu().to(torch.float64).tolist()
