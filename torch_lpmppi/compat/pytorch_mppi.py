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
* sampling uses torch's *global* random generator (``torch.manual_seed`` seeds it).

What this layer adds: ``sampler=`` takes any :mod:`torch_lpmppi` sampler for the time structure
of the noise (``noise_sigma`` still gives the covariance across control dimensions), e.g.
``MPPI(..., sampler=lp.LowPass(cutoff_hz=3.0, order=2, dt=0.05))`` is LP-MPPI. The controller
underneath is public as ``.controller`` (a :class:`torch_lpmppi.MPPI`).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from .. import controller as _core
from ..rollout import StepRollout
from ..samplers import Kernel, Sampler, White

__all__ = ["MPPI", "SMPPI", "KMPPI", "MPPI_Batched", "RBFKernel"]


# -- helpers ----------------------------------------------------------------------------------
def _covariance(noise_sigma) -> torch.Tensor:
    s = torch.as_tensor(noise_sigma)
    if not s.is_floating_point():
        raise ValueError(f"noise_sigma must be a floating tensor (it sets the dtype), got {s.dtype}")
    nu = 1 if s.ndim == 0 else s.shape[0]
    return s.reshape(nu, nu)


def _spec(cov: torch.Tensor, noise_mu, sampler: Sampler | None) -> Sampler:
    """``sampler``'s time structure (white by default) with covariance ``cov`` and mean ``noise_mu``."""
    base = White() if sampler is None else sampler
    if not isinstance(base, Sampler):
        raise ValueError(f"sampler must be a torch_lpmppi Sampler, got {type(base).__name__}")
    if base.cov is not None or base.mu is not None or not bool((base.sigma == 1).all()):
        raise ValueError(
            f"sampler={base!r}: leave its sigma at 1 and give no cov/mu; here noise_sigma is the covariance and noise_mu the mean"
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
        return torch.cuda.default_generators[device.index if device.index is not None else torch.cuda.current_device()]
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


class _Compat:
    """Overrides shared by the cores under the compat classes (mixed into torch_lpmppi controllers)."""

    null_action = False
    shared_noise = False
    terminal_traj = None
    u_scale = 1.0
    last_states = last_actions = None

    def sample_perturbations(self):
        if self.shared_noise:  # MPPI_Batched: one noise draw shared by all B problems
            eps = self.noise.sample((1, self.num_samples), self.get_generator())
            return eps.expand(self.batch_size, *eps.shape[1:])
        return super().sample_perturbations()

    def candidates(self, eps):
        u = super().candidates(eps)
        if self.null_action:  # pytorch_mppi's null action is the all-zero sequence (clipped)
            u[:, 0] = torch.clamp(torch.zeros_like(u[:, 0]), self.u_min, self.u_max)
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
        new_v = torch.einsum("bn,bnhd->bhd", weights, (candidates - self.actions.unsqueeze(1)) / self.dt)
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
        self.register_buffer("interp", torch.as_tensor(w, dtype=self.nominal.dtype, device=self.nominal.device))
        tk = kernel.support(self.horizon)
        shift = np.linalg.solve(kernel._rbf(tk, tk), kernel._rbf(tk + 1.0, tk).T).T  # theta values at t_s + 1
        self.register_buffer("shift_interp", torch.as_tensor(shift, dtype=self.nominal.dtype, device=self.nominal.device))
        self.register_buffer("theta", torch.zeros(self.batch_size, w.shape[1], self.nu, dtype=self.nominal.dtype,
                                                  device=self.nominal.device))

    def candidates(self, eps):
        pts = torch.clamp(self.theta.unsqueeze(1) + eps, self.u_min, self.u_max)
        self._noise_theta = pts - self.theta.unsqueeze(1)
        u = torch.clamp(self.interp @ pts, self.u_min, self.u_max)
        if self.null_action:
            u[:, 0] = torch.clamp(torch.zeros_like(u[:, 0]), self.u_min, self.u_max)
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
    noise_abs_cost : bool
        Control cost on ``|noise|``.
    sampler : torch_lpmppi Sampler, optional
        *Addition*: the noise's time structure (e.g. ``lp.LowPass(cutoff_hz=..., order=..., dt=...)``
        for LP-MPPI); keep its sigma at 1.
    """

    _core_class = _MPPICore

    def __init__(self, dynamics, running_cost, nx, noise_sigma, num_samples=100, horizon=15, device="cpu",
                 terminal_state_cost=None, lambda_=1.0, noise_mu=None, u_min=None, u_max=None, u_init=None, U_init=None,
                 u_scale=1, u_per_command=1, step_dependent_dynamics=False, rollout_samples=1, rollout_var_cost=0,
                 rollout_var_discount=0.95, sample_null_action=False, specific_action_sampler=None,
                 noise_abs_cost=False, sampler: Sampler | None = None, **core_kwargs):
        if specific_action_sampler is not None:
            raise ValueError("specific_action_sampler is not supported by torch_lpmppi.compat.pytorch_mppi")
        self.d = torch.device(device)
        cov = _covariance(noise_sigma).to(self.d)
        self.dtype = cov.dtype
        self.nx, self.nu, self.K, self.M = int(nx), cov.shape[0], int(num_samples), int(rollout_samples)
        self.u_scale = u_scale
        self.u_per_command = int(u_per_command)
        self.noise_sigma = cov
        self.noise_mu = (torch.zeros(self.nu, dtype=self.dtype) if noise_mu is None else torch.as_tensor(noise_mu, dtype=self.dtype)).reshape(-1).to(self.d)
        self.noise_sigma_inv = torch.linalg.inv(cov)
        self.step_dependency = bool(step_dependent_dynamics)
        self.F, self.running_cost, self.terminal_state_cost = dynamics, running_cost, terminal_state_cost
        self.sample_null_action, self.noise_abs_cost = bool(sample_null_action), bool(noise_abs_cost)
        u_min, u_max = _bounds(u_min, u_max)
        self._u_bounds = (u_min, u_max)
        fill = torch.zeros(self.nu, dtype=self.dtype) if u_init is None else torch.as_tensor(u_init, dtype=self.dtype)
        kw = dict(nu=self.nu, horizon=int(horizon), num_samples=self.K, sampler=self._sampler(cov, noise_mu, sampler),
                  temperature=float(lambda_), u_min=_cpu(u_min), u_max=_cpu(u_max), shift_fill=_cpu(fill.reshape(-1)),
                  control_cost="abs" if noise_abs_cost else "quadratic", cost_timing="after",
                  step_dependent=self.step_dependency, rollout_samples=self.M, rollout_var_cost=float(rollout_var_cost),
                  rollout_var_discount=float(rollout_var_discount), generator=_global_generator(self.d), dtype=self.dtype,
                  device=self.d)
        kw.update(self._core_kwargs())
        kw.update(core_kwargs)
        self.controller = self._core_class(_scaled(dynamics, u_scale, self.step_dependency),
                                           _scaled(running_cost, u_scale, self.step_dependency), **kw)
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
            u = self._noise_draw((self.T,)) if U_init is None else torch.as_tensor(U_init, dtype=self.dtype, device=self.d)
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
            self.controller.nominal[0] = torch.as_tensor(value, dtype=self.dtype, device=self.d).reshape(self.T, self.nu)

    @property
    def T(self) -> int:
        return self.controller.horizon

    @property
    def u_init(self) -> torch.Tensor:
        return self.controller.shift_value

    @u_init.setter
    def u_init(self, value) -> None:
        self.controller.shift_value.copy_(torch.as_tensor(value, dtype=self.dtype).reshape(-1).expand(self.nu))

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
        return (f"K={self.K} T={self.T} M={self.M} lambda={self.lambda_} noise_mu={self.noise_mu.cpu().numpy()} "
                f"noise_sigma={self.noise_sigma.cpu().numpy()}").replace("\n", ",")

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
        self.state = torch.as_tensor(np.asarray(state) if not torch.is_tensor(state) else state).to(dtype=self.dtype, device=self.d)
        return self._command(self.state)

    def _command(self, state):
        c = self.controller
        c.state_per_sample = state.ndim == 2 and state.shape == (self.K, self.nx)
        res = c.plan(state.unsqueeze(0) if c.state_per_sample else state.reshape(1, -1))
        self.cost_total, self.omega = res.costs[0], res.weights[0]
        self.states, self.actions = c.last_states, c.last_actions
        action = self.get_action_sequence()[: self.u_per_command]
        return action[0] if self.u_per_command == 1 else action

    def change_horizon(self, horizon: int) -> None:
        """Truncate the plan, or extend it with ``u_init``."""
        self.controller.change_horizon(int(horizon))

    def reset(self) -> None:
        """Start over: a new noise draw as the plan."""
        self._initial_plan(None)

    def get_rollouts(self, state, num_rollouts=1, U=None):
        """States ``(num_rollouts, T, nx)`` after each step of ``U`` (default the plan) from ``state``
        (``(nx,)``, or ``(num_rollouts, nx)`` start states)."""
        state = torch.as_tensor(state, dtype=self.dtype, device=self.d).reshape(-1, self.nx)
        if state.shape[0] == 1:
            state = state.expand(num_rollouts, -1)
        U = self.get_action_sequence() if U is None else torch.as_tensor(U, dtype=self.dtype, device=self.d)
        step = _scaled(self.F, self.u_scale, self.step_dependency)
        zero = (lambda x, u, t: x.new_zeros(x.shape[0])) if self.step_dependency else (lambda x, u: x.new_zeros(x.shape[0]))
        roll = StepRollout(step, zero, cost_timing="after", step_dependent=self.step_dependency)
        _, states = roll(state.unsqueeze(0), U.expand(1, num_rollouts, *U.shape), state_per_sample=True, return_states=True)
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
    """

    _core_class = _SMPPICore

    def __init__(self, *args, w_action_seq_cost=1.0, delta_t=1.0, U_init=None, action_min=None, action_max=None, **kwargs):
        self.w_action_seq_cost, self.delta_t = float(w_action_seq_cost), float(delta_t)
        self._action_bounds = _bounds(action_min, action_max)
        super().__init__(*args, U_init=U_init, **kwargs)

    def _core_kwargs(self) -> dict:
        lo, hi = self._action_bounds
        return dict(u_min=_cpu(lo), u_max=_cpu(hi), dt=self.delta_t, smoothness_weight=self.w_action_seq_cost * float(self.u_scale) ** 2)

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
            a = torch.zeros_like(c.actions[0]) if U_init is None else torch.as_tensor(U_init, dtype=self.dtype, device=self.d)
            c.actions.copy_(a.reshape(c.actions.shape))

    def reset(self) -> None:
        """Both plans back to 0."""
        with torch.no_grad():
            self.controller.nominal.zero_()
            self.controller.actions.zero_()

    def get_action_sequence(self) -> torch.Tensor:
        return self.controller.actions[0]

    def get_params(self) -> str:
        return f"{super().get_params()} w={self.w_action_seq_cost} t={self.delta_t}"


class RBFKernel:
    """pytorch_mppi's RBF time kernel ``exp(-|t - t'|^2 / (2 sigma^2))`` (sigma in steps)."""

    def __init__(self, sigma=1):
        self.sigma = sigma

    def __repr__(self) -> str:
        return f"RBFKernel(sigma={self.sigma})"


class KMPPI(MPPI):
    """pytorch_mppi's ``KMPPI``: MPPI over ``num_support_pts`` support points of the plan,
    interpolated with an RBF kernel (:class:`torch_lpmppi.Kernel` gives the interpolation)."""

    _core_class = _KMPPICore

    def __init__(self, *args, num_support_pts=None, kernel: RBFKernel | None = None, **kwargs):
        self._kmppi = (num_support_pts, RBFKernel() if kernel is None else kernel)
        super().__init__(*args, **kwargs)

    def _sampler(self, cov, noise_mu, sampler):
        if sampler is not None:
            raise ValueError("KMPPI samples its support points white; sampler= is not supported here")
        return _spec(cov, noise_mu, None)

    def _setup(self) -> None:
        c = self.controller
        n_support, kernel = self._kmppi
        self.num_support_pts = int(n_support or self.T // 2)
        self.interpolation_kernel = kernel
        c.setup(Kernel(1.0, num_support=self.num_support_pts, length_scale=float(kernel.sigma)))
        # the core's noise samples the S support points
        c.noise = c.noise.spec.bind(self.num_support_pts, self.nu, dtype=self.dtype, device=self.d)

    @property
    def theta(self) -> torch.Tensor:
        return self.controller.theta[0]

    def reset(self) -> None:
        super().reset()
        self.controller.theta.zero_()

    def change_horizon(self, horizon: int) -> None:
        raise NotImplementedError(
            "KMPPI.change_horizon: build a new KMPPI (the support points depend on the horizon)"
        )

    def get_params(self) -> str:
        return f"{super().get_params()} num_support_pts={self.num_support_pts} kernel={self.interpolation_kernel}"


class MPPI_Batched:
    """pytorch_mppi's ``MPPI_Batched``: ``num_envs`` problems in one dynamics call per step,
    sharing one noise draw per command (the core plans B = num_envs problems)."""

    def __init__(self, dynamics, running_cost, nx, noise_sigma, num_envs, num_samples=100, horizon=15, device="cpu",
                 lambda_=1.0, noise_mu=None, u_min=None, u_max=None, u_init=None, u_scale=1, u_per_command=1,
                 step_dependent_dynamics=False, noise_abs_cost=False, sampler: Sampler | None = None):
        self.d = torch.device(device)
        cov = _covariance(noise_sigma).to(self.d)
        self.dtype, self.nx, self.nu = cov.dtype, int(nx), cov.shape[0]
        self.N, self.K, self.u_scale, self.u_per_command = int(num_envs), int(num_samples), u_scale, int(u_per_command)
        self.noise_sigma = cov
        self.noise_mu = (torch.zeros(self.nu, dtype=self.dtype) if noise_mu is None else torch.as_tensor(noise_mu, dtype=self.dtype)).reshape(-1).to(self.d)
        self.noise_abs_cost = bool(noise_abs_cost)
        u_min, u_max = _bounds(u_min, u_max)
        fill = torch.zeros(self.nu, dtype=self.dtype) if u_init is None else torch.as_tensor(u_init, dtype=self.dtype)
        sd = bool(step_dependent_dynamics)
        self.controller = _MPPICore(
            _scaled(dynamics, u_scale, sd), _scaled(running_cost, u_scale, sd), nu=self.nu, horizon=int(horizon),
            num_samples=self.K, batch_size=self.N, sampler=_spec(cov, noise_mu, sampler), temperature=float(lambda_),
            u_min=_cpu(u_min), u_max=_cpu(u_max), shift_fill=_cpu(fill.reshape(-1)),
            control_cost="abs" if noise_abs_cost else "quadratic", cost_timing="after", step_dependent=sd,
            generator=_global_generator(self.d), dtype=self.dtype, device=self.d)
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

    def command(self, states, shift_nominal_trajectory=True):
        """``(N, nu)`` actions (``(N, u_per_command, nu)``) for ``states: (N, nx)``."""
        states = torch.as_tensor(np.asarray(states) if not torch.is_tensor(states) else states).to(dtype=self.dtype, device=self.d)
        if shift_nominal_trajectory:
            with torch.no_grad():
                self.controller.shift()
        res = self.controller.plan(states)
        self.omega = res.weights
        action = self.U[:, : self.u_per_command]
        return action[:, 0] if self.u_per_command == 1 else action


def _cpu(v):
    """Bounds and fills as plain Python values (the core casts them to its dtype and device)."""
    return None if v is None else torch.as_tensor(v).detach().cpu().to(torch.float64).tolist()
