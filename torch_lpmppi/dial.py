"""Dial-MPC (Xue et al., 2024): MPPI with a diffusion-style annealing schedule, and its LP and
colored variants.

Dial-MPC is :class:`~torch_lpmppi.controller.MPPI` with four settings and one schedule:

* per control step a few "diffusion" iterations ``i = 0 .. I-1`` (the public code: 2, and 10 on
  the first step, ``first_iterations``);
* the perturbation of decision variable ``d`` (of ``D``) in iteration ``i`` has the scale
  ``traj_factor**i * horizon_factor**(D - 1 - d)`` (0.5 and 0.9), and the first decision
  variable is not perturbed (scale 0): the control applied next is the one the previous plan
  chose for this step;
* the weights are ``softmax(-(J - min J) / (std(J) * temperature))``, the costs normalised by
  their standard deviation over the samples (temperature 0.05);
* the current nominal is one of the samples (``include_nominal``), and the receding-horizon
  shift fills zeros.

The schedule is applied as one mixing matrix per iteration (``eps = sigma * M_i z``; the
per-dimension scale, mean and covariance are the bound sampler's, ``ctrl.noise``), so the
sampler, the update and the rollout are the controller's own. What "decision variable" means
depends on the sampler:

* :class:`NodeSpline` (Dial-MPC): the controls are a quadratic spline through ``num_nodes``
  nodes (5 nodes, i.e. 4 intervals, over H = 16 in the public code); the nodes are the decision
  variables and their white noise is scaled before the interpolation (``M_i = S diag(s_i)``).
  After the shift the nominal is refitted to the nodes and interpolated back (the public code's
  ``node2u(u2node(.))``: fit the spline through all H controls, read it at the nodes).
* any other sampler (LP-Dial-MPC with :class:`~torch_lpmppi.samplers.LowPass`, Colored Dial-MPC
  with :class:`~torch_lpmppi.samplers.Colored`, or :class:`~torch_lpmppi.samplers.White`): the H
  controls are the decision variables and the sampled noise of step ``h`` is scaled
  (``M_i = diag(s_i) M``).

Differences from the public code, by design: the nominal is sample 0 of the N samples (the
public code appends it as sample N + 1); the controller clips the interpolated controls to the
bounds (the public code clips the nodes); the spline nodes span steps ``0 .. H-1`` of the H
planned steps (the public code's span H + 1 points).
"""

from __future__ import annotations

import numpy as np
import scipy.interpolate
import torch
from torch.utils import _pytree as pytree

from ._validation import check_int_at_least
from .controller import MPPI, PlanResult
from .samplers import Colored, LowPass, Sampler

__all__ = ["NodeSpline", "annealing_scales", "DialMPC", "LPDialMPC", "ColoredDialMPC"]


def _spline_matrix(x_from: np.ndarray, x_to: np.ndarray, degree: int) -> np.ndarray:
    """``(len(x_to), len(x_from))`` matrix of the interpolating spline of ``degree`` through
    ``x_from``.

    ``scipy.interpolate.make_interp_spline`` with its default knots, which for these inputs is the
    spline of FITPACK's ``InterpolatedUnivariateSpline(k=degree)`` (the test compares them); the
    identity as data gives the matrix in one linear solve.
    """
    return scipy.interpolate.make_interp_spline(x_from, np.eye(len(x_from)), k=degree, axis=0)(x_to)


class NodeSpline(Sampler):
    """White noise on ``num_nodes`` nodes, interpolated to H steps by a spline of ``degree``
    (Dial-MPC).

    Nodes sit evenly over steps ``0 .. H-1``; the interpolation is FITPACK's interpolating spline
    (that of ``scipy.interpolate.InterpolatedUnivariateSpline(k=degree)``, the spline the public
    Dial-MPC code uses), written as its ``(H, K)`` matrix. Unlike
    :class:`~torch_lpmppi.samplers.Spline` it is *not* normalised: node values have std sigma,
    and steps between nodes less.

    Parameters
    ----------
    num_nodes : int
        Nodes K, ``degree < K <= H``.
    degree : int
        Spline degree (1-5; Dial-MPC: 2).

    Examples
    --------
    The spline passes through the nodes, so their steps have variance 1 (unit sigma) and the
    steps between them less:

    >>> from torch_lpmppi import NodeSpline
    >>> s = NodeSpline(sigma=1.0, num_nodes=5, degree=2)
    >>> s.node_steps(9).tolist()
    [0.0, 2.0, 4.0, 6.0, 8.0]
    >>> s.variance(9).round(3).tolist()
    [1.0, 0.835, 1.0, 0.672, 1.0, 0.672, 1.0, 0.835, 1.0]
    >>> tuple(s.matrix(9).shape)  # (H, K): K = 5 normals per draw
    (9, 5)
    """

    def __init__(self, sigma=1.0, num_nodes: int = 5, degree: int = 2, dt: float = 1.0):
        super().__init__(sigma, dt)
        self.degree = check_int_at_least("degree", degree, 1)
        if self.degree > 5:
            raise ValueError(f"degree must lie in 1..5 (FITPACK), got {degree!r}")
        self.num_nodes = check_int_at_least("num_nodes", num_nodes, self.degree + 1)

    def node_steps(self, horizon: int) -> np.ndarray:
        return np.linspace(0.0, horizon - 1.0, self.num_nodes)

    def unit_matrix(self, horizon: int) -> np.ndarray:
        if self.num_nodes > horizon:
            raise ValueError(f"num_nodes must be <= horizon={horizon}, got {self.num_nodes}")
        return _spline_matrix(
            self.node_steps(horizon), np.arange(horizon, dtype=np.float64), self.degree
        )

    def projection(self, horizon: int) -> np.ndarray:
        """``(H, H)`` refit: the spline through all H controls, read at the nodes, interpolated
        back.

        Not exactly a projection (the H-point spline has other knots), as in the public code.
        """
        steps = np.arange(horizon, dtype=np.float64)
        fit = _spline_matrix(steps, self.node_steps(horizon), self.degree)  # (K, H)
        return self.unit_matrix(horizon) @ fit

    def config(self) -> dict:
        return {**super().config(), "num_nodes": self.num_nodes, "degree": self.degree}

    def _params(self) -> str:
        return f"{super()._params()}, num_nodes={self.num_nodes}, degree={self.degree}"


def annealing_scales(
    iterations: int, num_variables: int, traj_factor: float = 0.5, horizon_factor: float = 0.9
) -> np.ndarray:
    """``(iterations, D)`` noise scales ``traj_factor**i * horizon_factor**(D - 1 - d)``,
    column 0 zero."""
    iterations = check_int_at_least("iterations", iterations, 1)
    num_variables = check_int_at_least("num_variables", num_variables, 2)
    for name, v in (("traj_factor", traj_factor), ("horizon_factor", horizon_factor)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    i = np.arange(iterations, dtype=np.float64)[:, None]
    d = np.arange(num_variables, dtype=np.float64)[None, :]
    s = float(traj_factor) ** i * float(horizon_factor) ** (num_variables - 1 - d)
    s[:, 0] = 0.0
    return s


class DialMPC(MPPI):
    """Dial-MPC: :class:`MPPI` with the annealing schedule, std-normalised weights and the nominal
    among the samples.

    Parameters
    ----------
    sampler : Sampler
        Default ``NodeSpline(1.0, num_nodes=5, degree=2)`` (Dial-MPC); ``LowPass(...)`` gives
        LP-Dial-MPC, ``Colored(...)`` Colored Dial-MPC.
    iterations : int
        Diffusion iterations per control step (default 2).
    first_iterations : int, optional
        Iterations of the first plan after construction or :meth:`reset` (the public code: 10);
        default ``iterations``.
    traj_factor, horizon_factor : float
        Annealing factors (0.5, 0.9).
    temperature : float
        Default 0.05 (in units of the costs' standard deviation).
    **kwargs
        Everything else of :class:`MPPI` (``model`` or ``dynamics``/``running_cost``, ``nu``,
        ``horizon``, ``num_samples``, bounds, seed, ...). ``include_nominal`` defaults to True and
        ``shift_fill`` to ``"zero"``.

    Examples
    --------
    >>> import torch, torch_lpmppi as lp
    >>> def f(x, u):  # double integrator, dt = 0.1 s
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> ctrl = lp.DialMPC(f, c, nu=1, horizon=20, num_samples=64, u_min=-1, u_max=1, seed=0)
    >>> ctrl.sampler
    NodeSpline(sigma=1.0, num_nodes=5, degree=2, dt=1)
    >>> x = torch.tensor([[1.0, 0.0]])
    >>> for _ in range(40):
    ...     x = f(x, ctrl(x))
    >>> bool(abs(x[0, 0]) < 0.1)
    True
    """

    def __init__(
        self,
        dynamics=None,
        running_cost=None,
        *,
        sampler: Sampler | None = None,
        iterations: int = 2,
        first_iterations: int | None = None,
        traj_factor: float = 0.5,
        horizon_factor: float = 0.9,
        temperature: float = 0.05,
        include_nominal: bool = True,
        shift_fill="zero",
        **kwargs,
    ):
        sampler = NodeSpline(1.0) if sampler is None else sampler
        super().__init__(
            dynamics,
            running_cost,
            sampler=sampler,
            iterations=iterations,
            temperature=temperature,
            include_nominal=include_nominal,
            shift_fill=shift_fill,
            **kwargs,
        )
        first = (
            self.iterations
            if first_iterations is None
            else check_int_at_least("first_iterations", first_iterations, 1)
        )
        self.first_iterations = first
        self.traj_factor = float(traj_factor)
        self.horizon_factor = float(horizon_factor)
        self.on_nodes = isinstance(self.sampler, NodeSpline)
        for name, value in self._schedule(self.horizon).items():
            self.register_buffer(name, value)
        # Rows whose next plan is their first after construction or reset (first_iterations).
        fresh = torch.ones(self.batch_size, dtype=torch.bool, device=self.nominal.device)
        self.register_buffer("fresh", fresh)
        self._round = 0
        self._frozen = None  # rows whose plan the current extra rounds must not move

    def _schedule(self, horizon: int) -> dict:
        """The ``(I, D)`` annealing ``scales``, the ``(I, H, K)`` mixing matrices ``mixes`` and the
        ``(H, H)`` post-shift ``projection`` for ``horizon``, in the controller's dtype, device."""
        dtype, device = self.nominal.dtype, self.nominal.device
        h = horizon
        base = np.eye(h) if self.sampler.is_identity else self.sampler.unit_matrix(h)
        d = base.shape[1] if self.on_nodes else h
        rounds = max(self.iterations, self.first_iterations)
        scales = annealing_scales(rounds, d, self.traj_factor, self.horizon_factor)
        mixes = (
            base[None] * scales[:, None, :] if self.on_nodes else scales[:, :, None] * base[None]
        )
        proj = self.sampler.projection(h) if self.on_nodes else np.eye(h)
        return {
            "scales": torch.as_tensor(scales, dtype=dtype, device=device),
            "mixes": torch.as_tensor(mixes, dtype=dtype, device=device),  # (I, H, K)
            "projection": torch.as_tensor(proj, dtype=dtype, device=device),
        }

    def refresh(self) -> None:
        """:meth:`MPPI.refresh`; the schedule is re-designed in the (new) dtype and device, not
        rounded from the old one."""
        super().refresh()
        if "mixes" in self._buffers:  # not while MPPI.__init__ runs
            for name, value in self._schedule(self.horizon).items():
                setattr(self, name, value)

    @torch.no_grad()
    def change_horizon(self, horizon: int) -> None:
        """:meth:`MPPI.change_horizon`, with the annealed mixing matrices and the node projection
        designed for the new H."""
        schedule = self._schedule(check_int_at_least("horizon", horizon, 2))  # validates first
        super().change_horizon(horizon)
        for name, value in schedule.items():
            setattr(self, name, value)

    def reset_plan(self, mask: torch.Tensor) -> None:
        """The reset rows' plan to the initial plan; their next plan runs ``first_iterations``."""
        super().reset_plan(mask)
        self.fresh.logical_or_(mask)

    @torch.no_grad()
    def plan(self, state, return_rollouts: bool = False):
        """``first_iterations`` (rows planning for the first time after construction or a reset)
        or ``iterations`` annealed updates; no shift. See :meth:`MPPI.plan`.

        When only some rows are fresh, all rows run the common rounds; the extra rounds move only
        the rows that need them, and each row reports the costs, weights (and rollouts) of its
        own last round.
        """
        fresh = self.fresh.clone()
        n_fresh = int(fresh.sum())
        saved = self.iterations
        self._round = 0
        try:
            if n_fresh in (0, self.batch_size) or self.first_iterations == saved:
                self.iterations = self.first_iterations if n_fresh else saved
                return super().plan(state, return_rollouts)
            lo, hi = sorted((saved, self.first_iterations))
            longer = fresh if self.first_iterations > saved else ~fresh
            self.iterations = lo
            common = super().plan(state, return_rollouts)
            self.iterations, self._frozen = hi - lo, ~longer
            extra = super().plan(state, return_rollouts)
            return _merge_rows(longer, extra, common)
        finally:
            self.iterations = saved
            self._frozen = None
            self.fresh.zero_()

    def update(self, weights, candidates, eps, valid) -> None:
        if self._frozen is not None:  # the extra rounds of a plan where only some rows are fresh
            valid = valid & ~self._frozen
        super().update(weights, candidates, eps, valid)

    def sample_perturbations(self) -> torch.Tensor:
        """This round's annealed draw ``(B, N, H, nu)`` (:meth:`BoundSampler.sample_mixed` with
        ``mixes[i]``); sample 0 is zero with ``include_nominal``."""
        mix = self.mixes[self._round]  # (H, K): this iteration's annealed unit mixing matrix
        self._round += 1
        shape = (self.batch_size, self.num_samples)
        eps = self.noise.sample_mixed(mix, shape, self.get_generator())
        if self.include_nominal:
            eps[:, 0] = 0.0
        return eps

    def weights(self, costs: torch.Tensor):
        finite = torch.isfinite(costs)
        count = finite.sum(dim=1, keepdim=True).clamp_min(1)
        c = torch.where(finite, costs, torch.zeros_like(costs))
        mean = c.sum(dim=1, keepdim=True) / count
        var = (torch.where(finite, costs - mean, torch.zeros_like(costs)) ** 2).sum(
            dim=1, keepdim=True
        ) / count
        std = var.sqrt().clamp_min(torch.finfo(costs.dtype).tiny ** 0.5)
        _, weights, valid = super().weights(costs / std)
        return torch.where(finite, costs, torch.full_like(costs, float("inf"))), weights, valid

    def shift(self, steps: int = 1) -> None:
        """Shift with zero fill (default); with nodes, refit the nominal to the nodes
        (:meth:`NodeSpline.projection`)."""
        super().shift(steps)
        if self.on_nodes:
            self.nominal.copy_(torch.einsum("hg,bgd->bhd", self.projection, self.nominal))

    def extra_repr(self) -> str:
        return (
            f"{super().extra_repr()}, first_iterations={self.first_iterations}, "
            f"traj_factor={self.traj_factor:g}, horizon_factor={self.horizon_factor:g}"
        )


def _merge_rows(rows: torch.Tensor, a, b):
    """A :class:`PlanResult` with ``a``'s rows where ``rows: (B,)`` is True, ``b``'s elsewhere."""

    def pick(x, y):
        if not torch.is_tensor(x):
            return x
        return torch.where(rows.reshape(-1, *([1] * (x.ndim - 1))), x, y)

    states = None if a.states is None else pytree.tree_map(pick, a.states, b.states)
    candidates = None if a.candidates is None else pick(a.candidates, b.candidates)
    return PlanResult(
        a.controls,
        pick(a.costs, b.costs),
        pick(a.weights, b.weights),
        pick(a.ess, b.ess),
        pick(a.all_invalid, b.all_invalid),
        candidates,
        states,
    )


def LPDialMPC(
    dynamics=None,
    running_cost=None,
    *,
    sigma=1.0,
    cutoff_hz: float,
    order: int = 2,
    dt: float,
    init: str = "stationary",
    **kwargs,
) -> DialMPC:
    """LP-Dial-MPC: :class:`DialMPC` on full-resolution controls with ``LowPass(sigma, cutoff_hz,
    order, dt, init)`` noise.

    Examples
    --------
    >>> import torch, torch_lpmppi as lp
    >>> def f(x, u):  # double integrator, dt = 0.1 s
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> ctrl = lp.LPDialMPC(f, c, nu=1, horizon=20, num_samples=64, cutoff_hz=1.0, dt=0.1,
    ...                     u_min=-1, u_max=1, seed=0)
    >>> ctrl.sampler
    LowPass(sigma=1.0, cutoff_hz=1, order=2, init='stationary', dt=0.1)
    >>> x = torch.tensor([[1.0, 0.0]])
    >>> for _ in range(40):
    ...     x = f(x, ctrl(x))
    >>> bool(abs(x[0, 0]) < 0.1)
    True
    """
    return DialMPC(
        dynamics, running_cost, sampler=LowPass(sigma, cutoff_hz, order, dt, init=init), **kwargs
    )


def ColoredDialMPC(
    dynamics=None, running_cost=None, *, sigma=1.0, beta: float = 1.0, dt: float = 1.0, **kwargs
) -> DialMPC:
    """Colored Dial-MPC: :class:`DialMPC` on full-resolution controls with ``Colored(sigma,
    beta)`` noise.

    Examples
    --------
    >>> import torch, torch_lpmppi as lp
    >>> def f(x, u):  # double integrator, dt = 0.1 s
    ...     return torch.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * u[:, 0]], -1)
    >>> def c(x, u):
    ...     return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2
    >>> ctrl = lp.ColoredDialMPC(f, c, nu=1, horizon=20, num_samples=64, beta=2.0, dt=0.1,
    ...                          u_min=-1, u_max=1, seed=0)
    >>> ctrl.sampler
    Colored(sigma=1.0, beta=2, dt=0.1)
    >>> x = torch.tensor([[1.0, 0.0]])
    >>> for _ in range(40):
    ...     x = f(x, ctrl(x))
    >>> bool(abs(x[0, 0]) < 0.1)
    True
    """
    return DialMPC(dynamics, running_cost, sampler=Colored(sigma, beta, dt=dt), **kwargs)
