"""Learned world models: a probabilistic ensemble of MLPs and trajectory sampling through it.

A PETS-style model (Chua et al., 2018, "Deep Reinforcement Learning in a Handful of Trials using
Probabilistic Dynamics Models"):

* :class:`GaussianEnsemble`: ``E`` independent MLPs evaluated together, each with a mean and a
  log-variance head; the log-variance is soft-bounded between learned limits.
* :class:`DynamicsEnsemble`: the dynamics model ``s_{k+1} = s_k + delta``, ``delta ~ N(mu, var)``
  per member, with input and output normalisation, trained by Gaussian negative log-likelihood on
  bootstrap resamples (:meth:`DynamicsEnsemble.fit`).
* :class:`TrajectorySampling`: the step dynamics ``f(x: (M, nx), u: (M, nu)) -> (M, nx)`` that
  the controller's step form calls, each row propagated by one ensemble member (TS-1: the same
  member for the whole horizon; TS-inf: a fresh member every step).

The controller's rows are laid out batch-major, ``M = R * B * N`` with row
``i = r * (B * N) + b * N + n`` (``r`` the rollout of ``rollout_samples = R``, ``b`` the problem,
``n`` the sample): TS-1 gives row ``i`` the member ``(n + r) % E``, so the N samples of every
problem are spread evenly over the members and, with ``R = E``, the R particles of a sample
visit every member once (PETS's particles; the controller then averages their costs).

Examples
--------
>>> import torch
>>> from torch_lpmppi.models.ensemble import DynamicsEnsemble, TrajectorySampling
>>> x = torch.randn(256, 2); u = torch.randn(256, 1)
>>> x_next = x + 0.1 * torch.cat([x[:, 1:], u], dim=1)
>>> model = DynamicsEnsemble(nx=2, nu=1, num_members=3, hidden=32, seed=0)
>>> fit = model.fit(x, u, x_next, epochs=5, seed=0)
>>> f = TrajectorySampling(model, num_samples=6, seed=0)
>>> f(torch.zeros(12, 2), torch.zeros(12, 1)).shape   # B = 2 problems of N = 6 samples
torch.Size([12, 2])
>>> f.members(12).tolist()
[0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2]
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from .._validation import check_int_at_least

__all__ = [
    "gaussian_nll",
    "GaussianEnsemble",
    "DynamicsEnsemble",
    "FitResult",
    "TrajectorySampling",
]

_LOG_2PI = math.log(2.0 * math.pi)


def gaussian_nll(mean: torch.Tensor, logvar: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Negative log-likelihood of ``target`` under ``N(mean, exp(logvar))``, per element.

    ``0.5 * (logvar + (target - mean)**2 / exp(logvar) + log(2 pi))``.

    Parameters
    ----------
    mean, logvar, target : (...) tensors (broadcastable)

    Returns
    -------
    (...) tensor

    Examples
    --------
    >>> import torch
    >>> zero, one = torch.tensor(0.0), torch.tensor(1.0)
    >>> float(gaussian_nll(zero, zero, one))  # 0.5 + log(2 pi) / 2
    1.4189385175704956
    """
    return 0.5 * (logvar + (target - mean) ** 2 * torch.exp(-logvar) + _LOG_2PI)


class GaussianEnsemble(nn.Module):
    """``E`` independent MLPs with a mean and a soft-bounded log-variance head, run as one batch.

    Member ``e`` maps ``x: (K, in_dim)`` through ``depth`` hidden layers of width ``hidden`` to
    ``mean: (K, out_dim)`` and ``logvar: (K, out_dim)``; all members run in one batched matrix
    product per layer. The raw log-variance ``v`` is bounded smoothly (PETS):
    ``v = max_logvar - softplus(max_logvar - v)``, then
    ``v = min_logvar + softplus(v - min_logvar)``,
    with ``max_logvar`` and ``min_logvar`` learned ``(out_dim,)`` parameters.

    Parameters
    ----------
    in_dim, out_dim : int
    num_members : int
        E >= 1.
    hidden : int
        Width of every hidden layer.
    depth : int
        Number of hidden layers (>= 1).
    activation : {"silu", "relu", "tanh"}
        Hidden nonlinearity (PETS used swish = silu).
    min_logvar, max_logvar : float
        Initial log-variance limits (``min_logvar < max_logvar``).
    dtype, device
        Of the parameters.
    seed : int, optional
        Seed of the weight initialisation (else the global torch generator).

    Examples
    --------
    >>> import torch
    >>> net = GaussianEnsemble(3, 2, num_members=4, hidden=16, seed=0)
    >>> mean, logvar = net(torch.randn(4, 10, 3))
    >>> mean.shape, bool((logvar > net.min_logvar - 1e-6).all())
    (torch.Size([4, 10, 2]), True)
    """

    _ACTIVATIONS = {"silu": F.silu, "relu": F.relu, "tanh": torch.tanh}

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        num_members: int = 5,
        hidden: int = 200,
        depth: int = 3,
        activation: str = "silu",
        min_logvar: float = -10.0,
        max_logvar: float = 0.5,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
        seed: int | None = None,
    ):
        super().__init__()
        self.in_dim = check_int_at_least("in_dim", in_dim, 1)
        self.out_dim = check_int_at_least("out_dim", out_dim, 1)
        self.num_members = check_int_at_least("num_members", num_members, 1)
        self.hidden = check_int_at_least("hidden", hidden, 1)
        self.depth = check_int_at_least("depth", depth, 1)
        if activation not in self._ACTIVATIONS:
            raise ValueError(
                f"activation must be one of {sorted(self._ACTIVATIONS)}, got {activation!r}"
            )
        if not (
            math.isfinite(min_logvar) and math.isfinite(max_logvar) and min_logvar < max_logvar
        ):
            raise ValueError(
                f"need finite min_logvar < max_logvar, got min_logvar={min_logvar!r}, "
                f"max_logvar={max_logvar!r}"
            )
        self.activation = activation
        gen = torch.Generator().manual_seed(int(seed)) if seed is not None else None
        sizes = [self.in_dim] + [self.hidden] * self.depth + [2 * self.out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            # truncated-normal-like init, std 1 / (2 sqrt(fan_in)) as PETS; drawn on the CPU for
            # the same numbers on every device
            w = torch.randn(self.num_members, fan_in, fan_out, generator=gen, dtype=torch.float64)
            w = (w.clamp(-2.0, 2.0) / (2.0 * math.sqrt(fan_in))).to(dtype=dtype, device=device)
            self.weights.append(nn.Parameter(w))
            self.biases.append(
                nn.Parameter(torch.zeros(self.num_members, 1, fan_out, dtype=dtype, device=device))
            )
        self.max_logvar = nn.Parameter(
            torch.full((self.out_dim,), float(max_logvar), dtype=dtype, device=device)
        )
        self.min_logvar = nn.Parameter(
            torch.full((self.out_dim,), float(min_logvar), dtype=dtype, device=device)
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x: (E, K, in_dim) -> (mean, logvar)``, each ``(E, K, out_dim)``."""
        if x.ndim != 3 or x.shape[0] != self.num_members or x.shape[2] != self.in_dim:
            raise ValueError(
                f"x must have shape (E, K, in_dim) = ({self.num_members}, K, {self.in_dim}), "
                f"got {tuple(x.shape)}"
            )
        act = self._ACTIVATIONS[self.activation]
        h = x
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = act(h)
        mean, raw = h.split(self.out_dim, dim=-1)
        logvar = self.max_logvar - F.softplus(self.max_logvar - raw)
        logvar = self.min_logvar + F.softplus(logvar - self.min_logvar)
        return mean, logvar

    def extra_repr(self) -> str:
        return (
            f"in_dim={self.in_dim}, out_dim={self.out_dim}, num_members={self.num_members}, "
            f"hidden={self.hidden}, "
            f"depth={self.depth}, activation={self.activation!r}"
        )


@dataclass
class FitResult:
    """What :meth:`DynamicsEnsemble.fit` measured, one entry per epoch.

    Attributes
    ----------
    train_nll : list of float
        Mean Gaussian NLL per element of the normalised deltas over the epoch's batches (all
        members).
    holdout_mse : list of float
        Mean squared error of the members' mean next states on the held-out transitions
        (original units, mean over members, rows and state dimensions); empty without holdout.
    holdout_nll : list of float
        Mean Gaussian NLL per element of the normalised held-out deltas; empty without holdout.
    best_epoch : int
        Epoch (0-based) whose parameters were kept: lowest ``holdout_mse`` (the last epoch
        without holdout).

    Examples
    --------
    >>> import torch
    >>> x, u = torch.randn(200, 2, generator=torch.Generator().manual_seed(0)), torch.zeros(200, 1)
    >>> model = DynamicsEnsemble(nx=2, nu=1, num_members=2, hidden=16, seed=0)
    >>> result = model.fit(x, u, 0.9 * x, epochs=3, seed=0)
    >>> len(result.train_nll), len(result.holdout_mse), 0 <= result.best_epoch < 3
    (3, 3, True)
    """

    train_nll: list = field(default_factory=list)
    holdout_mse: list = field(default_factory=list)
    holdout_nll: list = field(default_factory=list)
    best_epoch: int = -1


class DynamicsEnsemble(nn.Module):
    """A probabilistic ensemble dynamics model ``s' = s + delta``, ``delta ~ N(mu_e, var_e)(s, u)``.

    The network of member ``e`` sees the normalised input
    ``[s[keep], sin s[angles], cos s[angles], u]`` (``keep``: every state dimension neither
    ignored nor an angle) and predicts the normalised delta ``(s' - s - m) / d``, with ``m, d``
    the mean and standard deviation of the training deltas (PETS's preprocessing). Ignoring a
    state dimension makes the model invariant to it, e.g. HalfCheetah's x position, which the
    reward needs but the physics does not depend on (its delta is still predicted); an angle
    enters through its sine and cosine, so the model is periodic in it (a pendulum's angle,
    HalfCheetah's body pitch ``qpos[2]``).

    Parameters
    ----------
    nx, nu : int
        State and control dimensions.
    num_members : int
        Ensemble size E.
    hidden, depth, activation, min_logvar, max_logvar
        Of the :class:`GaussianEnsemble`.
    ignore_state_dims : sequence of int
        State dimensions the networks do not see.
    angle_state_dims : sequence of int
        State dimensions (angles in radians) the networks see as their sine and cosine.
    dtype, device
        Of the parameters and of the tensors :meth:`predict` expects.
    seed : int, optional
        Seed of the weight initialisation.

    Examples
    --------
    >>> import torch
    >>> model = DynamicsEnsemble(nx=4, nu=2, num_members=2, hidden=8, ignore_state_dims=[0], seed=0)
    >>> mean, var = model.predict(torch.zeros(5, 4), torch.zeros(5, 2))
    >>> mean.shape, var.shape        # (E, M, nx) next-state means and variances
    (torch.Size([2, 5, 4]), torch.Size([2, 5, 4]))
    """

    def __init__(
        self,
        nx: int,
        nu: int,
        num_members: int = 5,
        hidden: int = 200,
        depth: int = 3,
        activation: str = "silu",
        min_logvar: float = -10.0,
        max_logvar: float = 0.5,
        ignore_state_dims: Sequence[int] = (),
        angle_state_dims: Sequence[int] = (),
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
        seed: int | None = None,
    ):
        super().__init__()
        self.nx = check_int_at_least("nx", nx, 1)
        self.nu = check_int_at_least("nu", nu, 1)
        ignored = sorted({int(i) for i in ignore_state_dims})
        if any(not 0 <= i < self.nx for i in ignored):
            raise ValueError(
                f"ignore_state_dims must lie in [0, nx={self.nx}), got {list(ignore_state_dims)}"
            )
        angles = sorted({int(i) for i in angle_state_dims})
        if any(not 0 <= i < self.nx for i in angles) or set(angles) & set(ignored):
            raise ValueError(
                f"angle_state_dims must lie in [0, nx={self.nx}) and not be ignored, "
                f"got {list(angle_state_dims)} "
                f"(ignore_state_dims={ignored})"
            )
        self.ignore_state_dims, self.angle_state_dims = tuple(ignored), tuple(angles)
        keep = [i for i in range(self.nx) if i not in ignored and i not in angles]
        in_dim = len(keep) + 2 * len(angles) + self.nu
        self.net = GaussianEnsemble(
            in_dim,
            self.nx,
            num_members,
            hidden,
            depth,
            activation,
            min_logvar,
            max_logvar,
            dtype=dtype,
            device=device,
            seed=seed,
        )
        self.num_members = self.net.num_members
        self.register_buffer("keep", torch.tensor(keep, dtype=torch.long, device=device))
        self.register_buffer("angles", torch.tensor(angles, dtype=torch.long, device=device))
        self.register_buffer("in_mean", torch.zeros(in_dim, dtype=dtype, device=device))
        self.register_buffer("in_std", torch.ones(in_dim, dtype=dtype, device=device))
        self.register_buffer("out_mean", torch.zeros(self.nx, dtype=dtype, device=device))
        self.register_buffer("out_std", torch.ones(self.nx, dtype=dtype, device=device))

    # -- evaluation ------------------------------------------------------------------------
    def _features(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        parts = [x.index_select(-1, self.keep)]
        if self.angle_state_dims:
            a = x.index_select(-1, self.angles)
            parts += [torch.sin(a), torch.cos(a)]
        return torch.cat(parts + [u], dim=-1)

    def _inputs(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return (self._features(x, u) - self.in_mean) / self.in_std

    def _check(self, x: torch.Tensor, u: torch.Tensor) -> None:
        if x.shape[-1] != self.nx or u.shape[-1] != self.nu or x.shape[:-1] != u.shape[:-1]:
            raise ValueError(
                f"x must be (..., nx={self.nx}) and u (..., nu={self.nu}) with the same leading "
                "shape, "
                f"got {tuple(x.shape)} and {tuple(u.shape)}"
            )

    def normalized(self, x: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every member's normalised delta distribution at ``x: (M, nx), u: (M, nu)`` (or
        ``(E, M, .)``,
        one row set per member): ``(mean, logvar)``, each ``(E, M, nx)``."""
        self._check(x, u)
        z = self._inputs(x, u)
        if z.ndim == 2:
            z = z.unsqueeze(0).expand(self.num_members, *z.shape)
        return self.net(z)

    def predict(self, x: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every member's next-state mean and variance, in original units.

        Parameters
        ----------
        x : (M, nx) or (E, M, nx) tensor
        u : (M, nu) or (E, M, nu) tensor

        Returns
        -------
        mean, var : (E, M, nx) tensors
        """
        mean, logvar = self.normalized(x, u)
        return x + self.out_mean + self.out_std * mean, torch.exp(logvar) * self.out_std**2

    def nll(self, x: torch.Tensor, u: torch.Tensor, x_next: torch.Tensor) -> torch.Tensor:
        """Mean Gaussian NLL per element of the normalised deltas of transitions, per member.

        Parameters
        ----------
        x, x_next : (M, nx) or (E, M, nx) tensors
        u : (M, nu) or (E, M, nu) tensor
        """
        mean, logvar = self.normalized(x, u)
        target = (x_next - x - self.out_mean) / self.out_std
        if target.ndim == 2:
            target = target.unsqueeze(0)
        return gaussian_nll(mean, logvar, target).mean(dim=(1, 2))

    # -- training --------------------------------------------------------------------------
    @torch.no_grad()
    def set_normalization(self, x: torch.Tensor, u: torch.Tensor, x_next: torch.Tensor) -> None:
        """Set input and output normalisation from transitions ``(n, nx), (n, nu), (n, nx)``
        (standard deviations below 1e-6 are set to 1: a constant input carries nothing)."""
        z = self._features(x, u)
        d = x_next - x
        for buf, std, data in ((self.in_mean, self.in_std, z), (self.out_mean, self.out_std, d)):
            buf.copy_(data.mean(0))
            s = data.std(0)
            std.copy_(torch.where(s > 1e-6, s, torch.ones_like(s)))

    def fit(
        self,
        x,
        u,
        x_next,
        *,
        epochs: int = 50,
        batch_size: int = 256,
        lr: float = 1e-3,
        weight_decay: float = 1e-5,
        holdout: float = 0.1,
        logvar_bound_weight: float = 0.01,
        bootstrap: bool = True,
        seed: int | None = None,
        progress: bool = False,
    ) -> FitResult:
        """Train every member by Gaussian NLL on its own bootstrap resample of the transitions.

        Normalisation is set from the training split first (:meth:`set_normalization`). The loss
        of a batch is the mean NLL per element summed over members plus
        ``logvar_bound_weight * (sum(max_logvar) - sum(min_logvar))`` (PETS's term that keeps the
        learned limits tight). Adam; the parameters of the epoch with the lowest held-out MSE are
        kept.

        Parameters
        ----------
        x, x_next : (n, nx) array-like
            States and next states.
        u : (n, nu) array-like
            Controls applied between them.
        epochs : int
            Passes over the data (>= 1).
        batch_size : int
            Transitions per member per step (>= 1).
        lr, weight_decay : float
            Adam's learning rate and L2 weight decay.
        holdout : float
            Fraction in ``[0, 0.5]`` of the transitions held out (random) for :class:`FitResult`
            and early stopping; 0 for none.
        logvar_bound_weight : float
            Weight (>= 0) of the log-variance limit term.
        bootstrap : bool
            Resample the training split with replacement for every member (else every member sees
            it all, in its own order).
        seed : int, optional
            Seed of the split, the resamples and the batch order.
        progress : bool
            Show a progress bar over epochs.

        Returns
        -------
        FitResult
        """
        epochs = check_int_at_least("epochs", epochs, 1)
        batch_size = check_int_at_least("batch_size", batch_size, 1)
        if not 0.0 <= float(holdout) <= 0.5:
            raise ValueError(f"holdout must lie in [0, 0.5], got {holdout!r}")
        if not float(lr) > 0:
            raise ValueError(f"lr must be > 0, got {lr!r}")
        if not float(logvar_bound_weight) >= 0:
            raise ValueError(f"logvar_bound_weight must be >= 0, got {logvar_bound_weight!r}")
        p = self.in_mean
        x, u, x_next = (torch.as_tensor(a, dtype=p.dtype).to(p.device) for a in (x, u, x_next))
        if x.ndim != 2 or x.shape != x_next.shape or u.ndim != 2 or u.shape[0] != x.shape[0]:
            raise ValueError(
                f"x, x_next must be (n, nx) and u (n, nu) with the same n, got "
                f"{tuple(x.shape)}, {tuple(x_next.shape)}, {tuple(u.shape)}"
            )
        self._check(x, u)
        if not bool(
            torch.isfinite(x).all() and torch.isfinite(u).all() and torch.isfinite(x_next).all()
        ):
            raise ValueError("the transitions contain NaN or inf")
        n = x.shape[0]
        gen = (
            torch.Generator().manual_seed(int(seed))
            if seed is not None
            else torch.Generator().manual_seed(int(torch.randint(0, 2**62, (1,))))
        )
        perm = torch.randperm(n, generator=gen)
        n_hold = int(round(float(holdout) * n))
        if n - n_hold < 1:
            raise ValueError(
                f"need at least one training transition, got n={n} with holdout={holdout}"
            )
        hold, train = perm[:n_hold].to(p.device), perm[n_hold:].to(p.device)
        self.set_normalization(x[train], u[train], x_next[train])
        E, n_train = self.num_members, train.numel()
        if bootstrap:
            members_idx = train[torch.randint(0, n_train, (E, n_train), generator=gen).to(p.device)]
        else:
            members_idx = train.unsqueeze(0).expand(E, n_train)
        opt = torch.optim.Adam(self.parameters(), lr=float(lr), weight_decay=float(weight_decay))
        result = FitResult()
        best, best_state = math.inf, None
        epoch_iter = range(epochs)
        bar = None
        if progress:
            from .._progress import progress as tqdm

            bar = tqdm(total=epochs, desc="fit ensemble", unit="epoch")
        try:
            for epoch in epoch_iter:
                self.train()
                order = torch.argsort(torch.rand(E, n_train, generator=gen), dim=1).to(p.device)
                idx = torch.gather(members_idx, 1, order)
                total, count = 0.0, 0
                for start in range(0, n_train, batch_size):
                    b = idx[:, start : start + batch_size]  # (E, bs)
                    loss_members = self.nll(x[b], u[b], x_next[b])
                    loss = loss_members.sum() + float(logvar_bound_weight) * (
                        self.net.max_logvar.sum() - self.net.min_logvar.sum()
                    )
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
                    total += float(loss_members.detach().mean()) * b.shape[1]
                    count += b.shape[1]
                result.train_nll.append(total / count)
                self.eval()
                if n_hold:
                    with torch.no_grad():
                        mean, _ = self.predict(x[hold], u[hold])
                        mse = float(((mean - x_next[hold]) ** 2).mean())
                        result.holdout_mse.append(mse)
                        result.holdout_nll.append(
                            float(self.nll(x[hold], u[hold], x_next[hold]).mean())
                        )
                    if mse < best:
                        best, result.best_epoch = mse, epoch
                        best_state = copy.deepcopy(self.state_dict())
                if bar is not None:
                    bar.update(1)
                    post = {"nll": f"{result.train_nll[-1]:.3f}"}
                    if n_hold:
                        post["holdout_mse"] = f"{result.holdout_mse[-1]:.4g}"
                    bar.set_postfix(**post)
        finally:
            if bar is not None:
                bar.close()
        if best_state is not None:
            self.load_state_dict(best_state)
        else:
            result.best_epoch = epochs - 1
        self.eval()
        return result

    def extra_repr(self) -> str:
        return (
            f"nx={self.nx}, nu={self.nu}, ignore_state_dims={list(self.ignore_state_dims)}, "
            f"angle_state_dims={list(self.angle_state_dims)}"
        )


class TrajectorySampling:
    """Step dynamics through a :class:`DynamicsEnsemble` for the controller, one member per row.

    ``f(x: (M, nx), u: (M, nu)) -> (M, nx)`` with ``M = R * B * N`` rows laid out as the
    controller's step form lays them out (row ``i = r * (B * N) + b * N + n``). Each row follows
    one member:

    * ``"ts1"``: row ``i`` uses member ``(n + r) % E`` at every step of the horizon (PETS's TS-1;
      deterministic, so every problem's samples are split evenly over the members);
    * ``"tsinf"``: every row draws a member uniformly at every step (PETS's TS-inf).

    With ``sample=True`` the next state is drawn from that member's Gaussian (PETS), otherwise it
    is the member's mean.

    Parameters
    ----------
    model : DynamicsEnsemble
    num_samples : int
        N, the controller's ``num_samples``.
    rollout_samples : int
        R, the controller's ``rollout_samples`` (particles per sample).
    mode : {"ts1", "tsinf"}
    sample : bool
        Draw from the predicted Gaussian (else propagate the mean).
    seed : int, optional
        Seed of the private generator of the draws (members for TS-inf, Gaussian noise).
    generator : torch.Generator, optional
        Instead of ``seed`` (on the model's device).

    Examples
    --------
    >>> import torch
    >>> model = DynamicsEnsemble(nx=2, nu=1, num_members=2, hidden=8, seed=0)
    >>> f = TrajectorySampling(model, num_samples=3, rollout_samples=2)
    >>> f.members(12).tolist()   # B = 2 problems, N = 3, R = 2: rows (r, b, n)
    [0, 1, 0, 0, 1, 0, 1, 0, 1, 1, 0, 1]
    """

    def __init__(
        self,
        model: DynamicsEnsemble,
        num_samples: int,
        rollout_samples: int = 1,
        mode: str = "ts1",
        sample: bool = True,
        seed: int | None = None,
        generator: torch.Generator | None = None,
    ):
        if not isinstance(model, DynamicsEnsemble):
            raise ValueError(f"model must be a DynamicsEnsemble, got {type(model).__name__}")
        if mode not in ("ts1", "tsinf"):
            raise ValueError(f"mode must be 'ts1' or 'tsinf', got {mode!r}")
        self.model = model
        self.num_samples = check_int_at_least("num_samples", num_samples, 1)
        self.rollout_samples = check_int_at_least("rollout_samples", rollout_samples, 1)
        self.mode = mode
        self.sample = bool(sample)
        if generator is None:
            generator = torch.Generator(device=model.in_mean.device)
            if seed is None:
                generator.seed()
            else:
                generator.manual_seed(int(seed))
        self.generator = generator
        self._ts1_cache: dict = {}

    def _check_rows(self, rows: int) -> None:
        per = self.num_samples * self.rollout_samples
        if rows % per:
            raise ValueError(
                f"the number of rows M={rows} must be a multiple of num_samples * "
                f"rollout_samples = {per} (M = R * B * N); build TrajectorySampling with the "
                "controller's num_samples and rollout_samples"
            )

    def ts1_members(self, rows: int) -> torch.Tensor:
        """TS-1's member of each of ``rows = R * B * N`` rows, ``(rows,)`` long: ``(n + r) % E``."""
        self._check_rows(rows)
        cached = self._ts1_cache.get(rows)
        if cached is None:
            i = torch.arange(rows, device=self.model.in_mean.device)
            n = i % self.num_samples
            r = i // (rows // self.rollout_samples)
            cached = self._ts1_cache[rows] = (n + r) % self.model.num_members
        return cached

    def members(self, rows: int) -> torch.Tensor:
        """The member of each row for the next step, ``(rows,)`` long (TS-inf: a fresh draw)."""
        if self.mode == "ts1":
            return self.ts1_members(rows)
        self._check_rows(rows)
        return torch.randint(
            0,
            self.model.num_members,
            (rows,),
            generator=self.generator,
            device=self.generator.device,
        )

    @torch.no_grad()
    def __call__(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``x: (M, nx), u: (M, nu) -> (M, nx)``: every row one step through its member."""
        m = self.model
        if x.ndim != 2 or u.ndim != 2:
            raise ValueError(
                f"x must be (M, nx) and u (M, nu), got {tuple(x.shape)} and {tuple(u.shape)}"
            )
        rows, E = x.shape[0], m.num_members
        member = self.members(rows)
        if self.mode == "ts1" and self._balanced(rows):
            # rows sorted by member form (E, M / E): one batched pass, no wasted member evaluations
            order = self._ts1_order(rows)
            xs, us = x[order].reshape(E, rows // E, -1), u[order].reshape(E, rows // E, -1)
            mean, logvar = m.normalized(xs, us)
            mean, logvar = mean.reshape(rows, -1), logvar.reshape(rows, -1)
            inv = self._ts1_inverse(rows)
            mean, logvar = mean[inv], logvar[inv]
        else:  # every member on every row, then each row's own member
            mean, logvar = m.normalized(x, u)  # (E, M, nx)
            pick = member.view(1, rows, 1).expand(1, rows, m.nx)
            mean, logvar = mean.gather(0, pick)[0], logvar.gather(0, pick)[0]
        if self.sample:
            noise = torch.randn(
                mean.shape, generator=self.generator, device=mean.device, dtype=mean.dtype
            )
            mean = mean + torch.exp(0.5 * logvar) * noise
        return x + m.out_mean + m.out_std * mean

    def _balanced(self, rows: int) -> bool:
        key = ("balanced", rows)
        if key not in self._ts1_cache:
            counts = torch.bincount(self.ts1_members(rows), minlength=self.model.num_members)
            self._ts1_cache[key] = bool((counts == counts[0]).all())
        return self._ts1_cache[key]

    def _ts1_order(self, rows: int) -> torch.Tensor:
        key = ("order", rows)
        if key not in self._ts1_cache:
            self._ts1_cache[key] = torch.argsort(self.ts1_members(rows), stable=True)
        return self._ts1_cache[key]

    def _ts1_inverse(self, rows: int) -> torch.Tensor:
        key = ("inverse", rows)
        if key not in self._ts1_cache:
            self._ts1_cache[key] = torch.argsort(self._ts1_order(rows))
        return self._ts1_cache[key]

    def __repr__(self) -> str:
        return (
            f"TrajectorySampling(members={self.model.num_members}, num_samples={self.num_samples}, "
            f"rollout_samples={self.rollout_samples}, mode={self.mode!r}, sample={self.sample})"
        )
