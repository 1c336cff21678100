"""Perturbation samplers: every noise family of the paper as one linear Gaussian map.

Each sampler draws control perturbations ``eps = sigma * (M @ z)`` with ``z ~ N(0, I)``, where
``M`` is a fixed ``(H, K)`` mixing matrix over time and ``sigma`` a scalar or per-dimension
``(nu,)`` std applied after it; optionally a mean ``mu`` and a
full ``(nu, nu)`` covariance ``cov`` across dimensions (``eps = mu + (M @ z) @ cholesky(cov).T``):

===========  =========================================================  ==================
sampler      mixing matrix ``M``                                        used by
===========  =========================================================  ==================
``White``    identity                                                   MPPI
``LowPass``  Butterworth impulse-response Toeplitz (or its stationary   LP-MPPI
             autocovariance square root)
``Colored``  real Fourier basis scaled by ``f**(-beta/2)`` (the          ColoredMPPI
             construction of the ``colorednoise`` package)
``Spline``   natural cubic spline interpolation from K knots to H steps  SCP-MPPI
``Kernel``   RBF kernel interpolation from S support points to H steps  KMPPI
===========  =========================================================  ==================

Because the map is linear, each sampler knows exactly its time covariance ``M M^T``, its
per-step variance and its power spectral density, which :mod:`spectral` fits to the action
spectra of trained policies. Design (filter coefficients, matrices) happens once, in float64
numpy; applying it is one batched matmul in torch (no loop over time, runs on any device).
``LowPass(draw="recursion")`` instead runs the Butterworth filter itself over the horizon (the
same distribution; see :meth:`LowPass.recursion`).

A :class:`Sampler` is the specification (parameters, float64 design); ``sampler.bind(H, nu,
dtype=, device=)`` returns the :class:`BoundSampler` module that owns the derived tensors and
the one sampling method ``sample(batch_shape, generator)`` (what a controller holds as ``noise``).

Spectra are one-sided densities in ``unit**2 / Hz`` with ``fs = 1 / dt``, the convention of
``scipy.signal.welch(..., scaling="density")``.
"""

from __future__ import annotations

import copy
import functools
from typing import Sequence

import numpy as np
import scipy.interpolate
import scipy.signal
import torch
from torch import nn

from ._validation import check_frequency, check_int_at_least, check_positive

__all__ = ["Sampler", "BoundSampler", "White", "LowPass", "Colored", "Spline", "Kernel"]


def _family_name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _is_numeric(value) -> bool:
    try:
        torch.as_tensor(value, dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError):
        return False
    return True


class Sampler:
    """Base class: a Gaussian perturbation family ``eps = sigma * (M @ z)`` over H steps.

    A ``Sampler`` is the *specification* of a noise family (like a ``torch.distributions``
    class with its parameters): it holds the parameters (``sigma``, ``dt`` and the family's
    own, see :meth:`config`) and derives everything else from them in float64 numpy: the
    mixing matrix, covariance, per-step variance and spectrum. To draw, :meth:`bind` it to a
    horizon, control dimension, dtype and device: the result is a :class:`BoundSampler`, a small
    ``nn.Module`` that owns the derived tensors and has the one sampling method,
    :meth:`BoundSampler.sample`. The controller holds exactly one bound sampler (``ctrl.noise``)
    and nothing else about the noise.

    Subclasses implement :meth:`unit_matrix` and extend :meth:`config` with their constructor
    arguments.

    Parameters
    ----------
    sigma : float or sequence of float, shape () or (nu,)
        Standard deviation per control dimension (> 0). Not a covariance matrix.
    dt : float
        Control period in seconds (> 0); sets the frequency axis of :meth:`psd`.
    mu : float or (nu,) sequence, optional
        Noise mean, constant over the horizon (biases the samples): ``eps = mu + ...``.
    cov : (nu, nu) array_like, optional
        Full covariance across control dimensions, instead of ``sigma`` (leave sigma at 1):
        ``eps = mu + (M @ z) @ L.T`` with ``L = cholesky(cov)`` applied after the time mixing,
        so the covariance of the flattened sequence is ``kron(M M^T, cov)``. ``sigma`` then
        reads ``sqrt(diag(cov))`` (what :meth:`psd` uses per dimension).

    Examples
    --------
    A family is a unit mixing matrix ``M: (H, K)``; here one normal scaled by a ramp, so the
    perturbation grows linearly over the horizon (covariance and variance are per unit sigma):

    >>> import numpy as np, torch
    >>> from torch_lpmppi import BoundSampler, LowPass, Sampler
    >>> class Ramp(Sampler):
    ...     def unit_matrix(self, horizon):
    ...         return np.linspace(0.0, 1.0, horizon)[:, None]
    >>> ramp = Ramp(sigma=0.5)
    >>> ramp.variance(4).round(3).tolist()
    [0.0, 0.111, 0.444, 1.0]
    >>> bound = ramp.bind(4, nu=1)
    >>> eps = bound.sample((3,), torch.Generator().manual_seed(0))  # (N, H, nu)
    >>> isinstance(bound, BoundSampler), tuple(eps.shape)
    (True, (3, 4, 1))
    >>> isinstance(LowPass(), Sampler)
    True
    """

    #: True when ``M`` is the identity (sampling then skips the matmul).
    is_identity = False

    _families: dict[str, type] = {}

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        Sampler._families[_family_name(cls)] = cls

    def __init__(
        self,
        sigma: float | Sequence[float] | torch.Tensor = 1.0,
        dt: float = 1.0,
        *,
        mu=None,
        cov=None,
    ):
        self.cov = None
        if cov is not None:
            sigma = self._set_cov(cov, sigma)
        if not _is_numeric(sigma):
            raise ValueError(
                f"sigma must be a number or a (nu,) sequence of numbers, got {sigma!r}"
            )
        s = torch.as_tensor(sigma, dtype=torch.float64).detach().clone()
        if s.ndim == 2 and s.shape[0] == s.shape[1]:
            raise ValueError(
                "sigma is the per-dimension standard deviation, a scalar or a (nu,) vector, "
                f"got a {tuple(s.shape)} matrix; for a diagonal covariance C pass "
                "sigma=C.diagonal().sqrt()"
            )
        check_positive("sigma", sigma)
        check_positive("dt", dt)
        if s.ndim > 1:
            raise ValueError(
                f"sigma must be a scalar or a (nu,) vector, got shape {tuple(s.shape)}"
            )
        self.sigma = s
        self.dt = float(dt)
        self.mu = None
        if mu is not None:
            if not _is_numeric(mu):
                raise ValueError(f"mu must be a number or a (nu,) sequence of numbers, got {mu!r}")
            m = torch.as_tensor(mu, dtype=torch.float64).detach().clone()
            if m.ndim > 1 or not bool(torch.isfinite(m).all()):
                raise ValueError(f"mu must be a finite scalar or (nu,) vector, got {m.tolist()}")
            if m.ndim == 1 and self.sigma.ndim == 1 and m.numel() != self.sigma.numel():
                raise ValueError(f"mu has {m.numel()} entries but sigma/cov {self.sigma.numel()}")
            self.mu = m

    def _set_cov(self, cov, sigma) -> torch.Tensor:
        if not (isinstance(sigma, (int, float)) and float(sigma) == 1.0):
            raise ValueError(
                "give either sigma (a std) or cov (a covariance matrix), not both; "
                f"got sigma={sigma!r}"
            )
        if not _is_numeric(cov):
            raise ValueError(f"cov must be a (nu, nu) matrix of numbers, got {cov!r}")
        c = torch.as_tensor(cov, dtype=torch.float64).detach().clone()
        if (
            c.ndim != 2
            or c.shape[0] != c.shape[1]
            or not bool(torch.isfinite(c).all())
            or not torch.allclose(c, c.T)
        ):
            raise ValueError(
                f"cov must be a finite symmetric (nu, nu) matrix, got shape {tuple(c.shape)}"
            )
        if torch.linalg.cholesky_ex(c).info != 0:
            raise ValueError(
                "cov must be positive definite, got eigenvalues "
                f"{torch.linalg.eigvalsh(c).tolist()}"
            )
        self.cov = c
        return c.diagonal().sqrt()

    # -- parameters -----------------------------------------------------------------------
    def config(self) -> dict:
        """The constructor arguments as plain Python values: ``type(self)(**self.config())`` is an
        equal sampler. This is what a controller's ``state_dict`` stores about its noise."""
        out = {"sigma": 1.0 if self.cov is not None else self.sigma.tolist(), "dt": self.dt}
        if self.mu is not None:
            out["mu"] = self.mu.tolist()
        if self.cov is not None:
            out["cov"] = self.cov.tolist()
        return out

    @staticmethod
    def from_config(family: str, config: dict) -> "Sampler":
        """Rebuild a sampler from ``family`` (``"module.QualName"``, see :meth:`family`) and
        :meth:`config`."""
        cls = Sampler._families.get(family)
        if cls is None:
            raise ValueError(
                f"unknown sampler family {family!r}; import the module that defines it first"
            )
        try:
            return cls(**config)
        except TypeError as err:
            raise ValueError(
                f"cannot rebuild sampler {family} from config {config!r}: {err}"
            ) from err

    @classmethod
    def family(cls) -> str:
        """Registry key of this class, ``"module.QualName"``."""
        return _family_name(cls)

    def __eq__(self, other) -> bool:
        return type(self) is type(other) and self.config() == other.config()

    def __hash__(self) -> int:
        return hash((self.family(), repr(self.config())))

    # -- design ---------------------------------------------------------------------------
    def unit_matrix(self, horizon: int) -> np.ndarray:
        """Mixing matrix for unit sigma, ``(H, K)`` float64 numpy."""
        raise NotImplementedError

    def _checked_matrix(self, horizon: int) -> np.ndarray:
        horizon = check_int_at_least("horizon", horizon, 2)
        return self.unit_matrix(horizon)

    #: Draw through a factor truncated at the dtype's epsilon (only :class:`LowPass` offers it).
    truncate = False
    #: How bound samplers draw: ``"matrix"`` (the draw factor) or ``"recursion"`` (LowPass).
    draw = "matrix"

    def draw_factor(self, horizon: int, rtol: float = 0.0) -> np.ndarray:
        """The ``(H, K')`` factor ``F`` that bound samplers draw with, float64.

        ``F F^T`` equals :meth:`covariance` to within ``rtol`` times its largest eigenvalue (in
        spectral norm), with as few columns (standard normals per draw) as the family allows for
        that tolerance. Here: the mixing matrix itself, exact. :class:`LowPass` with the
        stationary start drops the eigen-directions whose variance is below the tolerance.
        """
        return self._checked_matrix(horizon)

    def matrix(
        self, horizon: int, dtype: torch.dtype = torch.float32, device=None
    ) -> torch.Tensor | None:
        """Mixing matrix ``(H, K)`` as a torch tensor, or ``None`` for the identity."""
        m = self._checked_matrix(horizon)
        if self.is_identity:
            return None
        return torch.as_tensor(m, dtype=dtype, device=device)

    @property
    def nu(self) -> int | None:
        """Control dimension fixed by a vector sigma (or mu, or cov), or None if all are scalars."""
        if self.sigma.ndim == 1:
            return int(self.sigma.numel())
        if self.mu is not None and self.mu.ndim == 1:
            return int(self.mu.numel())
        return None

    # -- statistics -----------------------------------------------------------------------
    def covariance(self, horizon: int) -> np.ndarray:
        """Time covariance ``M M^T`` for unit sigma, ``(H, H)``; multiply by ``sigma_d**2``."""
        m = self._checked_matrix(horizon)
        return m @ m.T

    def variance(self, horizon: int) -> np.ndarray:
        """Per-step variance for unit sigma, ``(H,)``."""
        m = self._checked_matrix(horizon)
        return np.einsum("hk,hk->h", m, m)

    def psd(self, freqs_hz, horizon: int | None = None) -> np.ndarray:
        """One-sided power spectral density in ``unit**2 / Hz``.

        Parameters
        ----------
        freqs_hz : array_like, shape (F,)
            Frequencies in Hz, within ``[0, 1 / (2 dt)]``.
        horizon : int, optional
            ``None`` gives the analytic spectrum of the infinite-length process (where the family
            has one). An integer H gives the exact *expected periodogram* of H-step draws
            (boxcar window, ``scipy.signal.periodogram`` convention), computed from the
            covariance, so it is comparable with the empirical spectrum of sampled sequences.

        Returns
        -------
        ndarray, shape (F,) for scalar sigma or (F, nu) for vector sigma
        """
        f = np.atleast_1d(np.asarray(freqs_hz, dtype=np.float64))
        if not np.all(np.isfinite(f)) or np.any(f < 0) or np.any(f > 0.5 / self.dt + 1e-12):
            raise ValueError(
                f"freqs_hz must be finite and lie in [0, {0.5 / self.dt:g}] Hz for dt={self.dt:g}"
            )
        unit = self._unit_psd(f) if horizon is None else self._expected_periodogram(f, horizon)
        s2 = self.sigma.numpy() ** 2
        return unit * s2 if s2.ndim == 0 else unit[:, None] * s2[None, :]

    def _unit_psd(self, f: np.ndarray) -> np.ndarray:
        raise NotImplementedError(
            f"{type(self).__name__} has no infinite-horizon spectrum; pass horizon=H for the "
            "expected spectrum of H-step draws"
        )

    def _expected_periodogram(self, f: np.ndarray, horizon: int) -> np.ndarray:
        c = self.covariance(horizon)
        t = np.arange(horizon) * self.dt
        phase = 2 * np.pi * f[:, None] * t[None, :]
        a, b = np.cos(phase), np.sin(phase)
        power = np.einsum("ft,tu,fu->f", a, c, a) + np.einsum("ft,tu,fu->f", b, c, b)
        return _onesided(f, self.dt) * power * self.dt / horizon

    # -- sampling -------------------------------------------------------------------------
    def bind(
        self,
        horizon: int,
        nu: int | None = None,
        *,
        dtype: torch.dtype = torch.float32,
        device=None,
    ) -> "BoundSampler":
        """This family at horizon H with control dimension ``nu``, as a :class:`BoundSampler`
        module.

        ``nu`` may be left out when ``sigma`` is a vector. The bound sampler keeps its own copy
        of this specification (later changes to ``self`` do not reach it).
        """
        return BoundSampler(self, horizon, nu, dtype=dtype, device=device)

    def transform(self, z: torch.Tensor, horizon: int | None = None) -> torch.Tensor:
        """Map standard normal ``z: (..., K, nu)`` to perturbations ``(..., H, nu)``.

        Shorthand for ``self.bind(H, nu, dtype=z.dtype, device=z.device).transform(z)``. ``K``
        equals H for every sampler but :class:`Spline` (``K = num_knots``); ``horizon``
        defaults to ``z.shape[-2]``.
        """
        horizon = z.shape[-2] if horizon is None else horizon
        return self.bind(horizon, z.shape[-1], dtype=z.dtype, device=z.device).transform(z)

    def sample(
        self,
        batch_shape: Sequence[int],
        horizon: int,
        nu: int | None = None,
        generator: torch.Generator | None = None,
        dtype: torch.dtype = torch.float32,
        device=None,
    ) -> torch.Tensor:
        """Draw perturbations ``(*batch_shape, H, nu)``: shorthand for
        ``self.bind(horizon, nu, dtype=dtype, device=device).sample(batch_shape, generator)``.

        Binding designs the mixing matrix; a loop that draws repeatedly should bind once.
        """
        return self.bind(horizon, nu, dtype=dtype, device=device).sample(batch_shape, generator)

    def _resolve_nu(self, nu: int | None) -> int:
        if self.nu is not None:
            if nu is not None and nu != self.nu:
                raise ValueError(f"nu={nu} does not match sigma of length {self.nu}")
            return self.nu
        if nu is None:
            raise ValueError("nu is required when sigma is a scalar")
        return check_int_at_least("nu", nu, 1)

    def _params(self) -> str:
        out = f"cov={self.cov.tolist()}" if self.cov is not None else f"sigma={self.sigma.tolist()}"
        return out if self.mu is None else f"{out}, mu={self.mu.tolist()}"

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._params()}, dt={self.dt:g})"


class BoundSampler(nn.Module):
    """A :class:`Sampler` bound to horizon H, control dimension ``nu``, dtype and device.

    Made by :meth:`Sampler.bind`. Like a ``torch.distributions`` object, its state is the
    specification :attr:`spec` (the parameters); the tensors it samples with are derived from
    it and never saved: the buffers ``mix`` (``(H, K)`` unit mixing matrix, ``None`` for white
    noise) and ``scale`` (``(nu,)`` per-dimension std) are recomputed from :attr:`spec` in the
    module's dtype and device after ``.to(...)`` and after loading a ``state_dict``.

    ``state_dict`` stores the specification (family, :meth:`Sampler.config`, H, nu) as extra
    state. Loading one with another family or other parameters (sigma, cutoff, ...) rebinds this
    module to *that* specification, so the noise drawn, :attr:`spec` and the repr always agree;
    a different horizon or control dimension is refused with a ``ValueError``.

    Attributes
    ----------
    spec : Sampler
        The specification (a private copy).
    horizon, nu, num_factors : int
        H, the control dimension and K (the columns of ``mix``: the standard normals per
        dimension that :meth:`transform` maps).
    num_normals : int
        The standard normals per dimension that a draw takes: K, or fewer for a sampler made with
        ``truncate=True`` (:meth:`Sampler.draw_factor` at the dtype's epsilon,
        ``torch.finfo(dtype).eps``) where the covariance has eigen-directions below the dtype's
        resolution (steep stationary low-pass filters). The covariance of the draws then differs
        from the exact one by at most ``eps * ||C||_2``. For ``LowPass(draw="recursion")``:
        ``J + H``, the ``J`` normals of the start state first (:meth:`filter_normals`).

    Examples
    --------
    Draws ``(*batch_shape, H, nu)``; their covariance over time is exactly ``sigma**2`` times
    the specification's unit covariance (``mix @ mix.T``):

    >>> import numpy as np, torch
    >>> from torch_lpmppi import LowPass
    >>> spec = LowPass(sigma=0.5, cutoff_hz=2.0, order=2, dt=0.05)
    >>> noise = spec.bind(30, nu=2)
    >>> noise
    BoundSampler(LowPass(sigma=0.5, cutoff_hz=2, order=2, init='stationary', dt=0.05),
                 horizon=30, nu=2, dtype=torch.float32)
    >>> eps = noise.sample((4000,), torch.Generator().manual_seed(0))
    >>> tuple(eps.shape), noise.num_factors, noise.scale.tolist()
    ((4000, 30, 2), 30, [0.5, 0.5])
    >>> mix = noise.mix.double().numpy()
    >>> bool(np.allclose(mix @ mix.T, spec.covariance(30), atol=1e-5))
    True
    >>> empirical = torch.cov(eps[:, :, 0].T.double()).numpy()
    >>> bool(np.abs(empirical - 0.5 ** 2 * spec.covariance(30)).max() < 0.03)
    True
    """

    def __init__(
        self,
        spec: Sampler,
        horizon: int,
        nu: int | None = None,
        *,
        dtype: torch.dtype = torch.float32,
        device=None,
    ):
        super().__init__()
        if not isinstance(spec, Sampler):
            raise ValueError(f"spec must be a torch_lpmppi Sampler, got {type(spec).__name__}")
        if not (isinstance(dtype, torch.dtype) and dtype.is_floating_point):
            raise ValueError(f"dtype must be a floating torch dtype, got {dtype!r}")
        self.horizon = check_int_at_least("horizon", horizon, 2)
        self.nu = spec._resolve_nu(nu)
        self._configure(
            copy.deepcopy(spec),
            dtype,
            torch.device("cpu") if device is None else torch.device(device),
        )

    def _configure(self, spec: Sampler, dtype: torch.dtype, device: torch.device) -> None:
        """Derive every tensor from ``spec`` (the one place that does)."""
        m = spec._checked_matrix(self.horizon)
        spec._resolve_nu(self.nu)
        self.spec = spec
        self.num_factors = int(m.shape[1])
        mix = None if spec.is_identity else torch.as_tensor(m, dtype=dtype, device=device)
        self.register_buffer("mix", mix, persistent=False)
        scale = spec.sigma.to(dtype=dtype, device=device).expand(self.nu).clone()
        self.register_buffer("scale", scale, persistent=False)
        full = spec.cov is not None and not torch.equal(spec.cov, torch.diag(spec.cov.diagonal()))
        tril = torch.linalg.cholesky(spec.cov).to(dtype=dtype, device=device) if full else None
        self.register_buffer("scale_tril", tril, persistent=False)  # (nu, nu) or None (diagonal)
        loc = (
            None
            if spec.mu is None
            else spec.mu.to(dtype=dtype, device=device).expand(self.nu).clone()
        )
        self.register_buffer("loc", loc, persistent=False)  # (nu,) or None (zero mean)
        self._precisions = {}
        # A scale equal in every dimension (and no cross-dimension factor) is one scalar: white
        # noise draws with it as the normals' std; mixed noise multiplies after the mixing.
        uniform = tril is None and bool((scale == scale[0]).all())
        self._scalar_scale = float(scale[0]) if uniform else None
        factor, self._sections, start = None, None, None
        if spec.draw == "recursion":  # the filter run step by step (LowPass.recursion)
            sos, state_factor = spec.recursion(self.horizon)
            self._sections = [tuple(float(c) for c in row[[0, 1, 2, 4, 5]]) for row in sos]
            start = torch.as_tensor(state_factor, dtype=dtype, device=device)
            self.num_normals = int(start.shape[1]) + self.horizon
        elif not spec.is_identity:
            f = spec.draw_factor(
                self.horizon, rtol=torch.finfo(dtype).eps if spec.truncate else 0.0
            )
            factor = torch.as_tensor(f, dtype=dtype, device=device)
            self.num_normals = int(factor.shape[1])
        else:
            self.num_normals = self.num_factors
        self.register_buffer("_draw_mix", factor, persistent=False)  # (H, num_normals) or None
        self.register_buffer("_start_factor", start, persistent=False)  # (2 S, J) or None
        self._reused = None  # (batch_shape, views) of sample_reused

    @property
    def dtype(self) -> torch.dtype:
        return self.scale.dtype

    @property
    def device(self) -> torch.device:
        return self.scale.device

    def _apply(self, fn, recurse=True):
        super()._apply(fn, recurse)
        # Re-derive in the new dtype/device from the float64 specification, not from the
        # converted tensors (a round trip through float16 must not degrade the noise).
        self._configure(self.spec, self.scale.dtype, self.scale.device)
        return self

    # -- sampling -------------------------------------------------------------------------
    def sample(
        self, batch_shape: Sequence[int] = (), generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Draw perturbations ``eps = scale * (F @ z)``, ``z ~ N(0, I)`` (:attr:`num_normals` rows).

        ``F`` is the draw factor (see :attr:`num_normals`): ``mix`` itself unless the covariance
        has eigen-directions below the dtype's resolution, which are then left out.

        Parameters
        ----------
        batch_shape : tuple of int
            Leading shape, e.g. ``(B, N)``.
        generator : torch.Generator, optional
            Random source (on this module's device); ``None`` uses torch's global generator.

        Returns
        -------
        ``(*batch_shape, H, nu)`` tensor
            A time-major view (memory laid out as ``(H, *batch_shape, nu)``), so that a rollout
            reading one time step at a time gets contiguous slices, and the time mixing is a
            single ``(H, K) @ (K, prod(batch_shape) * nu)`` matrix product.
        """
        return self._fill(self._views(tuple(batch_shape)), generator)

    def sample_reused(
        self, batch_shape: Sequence[int] = (), generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """:meth:`sample` into memory this module keeps and reuses: valid until the next call.

        The same numbers as :meth:`sample` for the same generator state, without allocating
        (the controller draws every round this way). Clone the result to keep it.
        """
        batch_shape = tuple(batch_shape)
        if self._reused is None or self._reused[0] != batch_shape:
            self._reused = (batch_shape, self._views(batch_shape))
        return self._fill(self._reused[1], generator)

    def _views(self, batch_shape: tuple) -> tuple:
        """New memory for one draw: the normals, and (unless white) their 2-D view, the 2-D
        view of the perturbations and the perturbations as returned."""
        dtype, device = self.scale.dtype, self.scale.device
        k = self.num_normals
        z = torch.empty((k, *batch_shape, self.nu), dtype=dtype, device=device)
        if self.mix is None:
            return z, None, None, z.movedim(0, -2)
        eps = torch.empty((self.horizon, *batch_shape, self.nu), dtype=dtype, device=device)
        return z, z.view(k, -1), eps.view(self.horizon, -1), eps.movedim(0, -2)

    def _fill(self, views: tuple, generator) -> torch.Tensor:
        z, z2d, eps2d, out = views
        s = self._scalar_scale
        if eps2d is None and s is not None:
            z.normal_(
                0.0, s, generator=generator
            )  # = s * torch.randn(...) from the same generator state
        else:
            z.normal_(generator=generator)  # the numbers torch.randn draws
            if self._sections is not None:
                self.filter_normals(z2d, out=eps2d)
            elif eps2d is not None:
                torch.mm(self._draw_mix, z2d, out=eps2d)
            if self.scale_tril is not None:  # correlated dimensions: new memory, still time-major
                out = (out.movedim(-2, 0) @ self.scale_tril.mT).movedim(0, -2)
            elif s is None:
                out.mul_(self.scale)
            else:  # scaled after the mixing, so the draws equal sigma * (M @ z) to the last bit
                eps2d.mul_(s)
        return out if self.loc is None else out.add_(self.loc)

    def filter_normals(self, z: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
        """The unit draw of ``draw="recursion"``: standard normals ``z: (J + H, M)`` to ``(H, M)``.

        The first ``J`` rows of ``z`` draw the start state (``L z[:J]``, :meth:`LowPass.recursion`),
        the other ``H`` drive the filter, which runs over the steps in transposed direct form II.
        With ``out`` the steps are written into it in place (eager: few allocations); without,
        the result is built functionally (what ``torch.compile`` fuses into one kernel).
        """
        if self._sections is None:
            raise ValueError(
                f"filter_normals needs a sampler made with draw='recursion', not {self.spec!r}"
            )
        j = self._start_factor.shape[1]
        if z.ndim != 2 or z.shape[0] != j + self.horizon:
            raise ValueError(
                f"z must have shape (J + H = {j + self.horizon}, M), got {tuple(z.shape)}"
            )
        m = z.shape[1]
        state = self._start_factor @ z[:j] if j else z.new_zeros((2 * len(self._sections), m))
        st = list(state.unbind(0))
        rows = []
        last = len(self._sections) - 1
        for t in range(self.horizon):
            x = z[j + t]
            for i, (b0, b1, b2, a1, a2) in enumerate(self._sections):
                s1, s2 = st[2 * i], st[2 * i + 1]
                if out is None:
                    y = s1 + b0 * x
                    st[2 * i] = s2 + b1 * x - a1 * y
                    st[2 * i + 1] = b2 * x - a2 * y
                else:  # in place: the state rows of `state`, the output row of `out`
                    y = torch.add(s1, x, alpha=b0, out=out[t]) if i == last else s1 + b0 * x
                    torch.add(s2, x, alpha=b1, out=s1).add_(y, alpha=-a1)
                    torch.mul(x, b2, out=s2).add_(y, alpha=-a2)
                x = y
            rows.append(x)
        return torch.stack(rows) if out is None else out

    def across_dims(self, x: torch.Tensor) -> torch.Tensor:
        """Give unit noise ``x: (..., nu)`` this sampler's scale, covariance and mean (across dims).

        ``x * scale`` (or ``x @ scale_tril.T`` for a full covariance), plus ``loc`` if the mean
        is not zero: the step :meth:`sample` applies after mixing in time. New memory; the
        layout of ``x`` is kept.
        """
        x = x * self.scale if self.scale_tril is None else x @ self.scale_tril.mT
        return x if self.loc is None else x + self.loc

    def sample_mixed(
        self,
        mix: torch.Tensor,
        batch_shape: Sequence[int] = (),
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Draw with another unit mixing matrix: ``eps = across_dims(mix @ z)``, ``z ~ N(0, I)``.

        For variants that reshape the time structure of the noise from round to round (e.g.
        Dial-MPC's annealing: ``mix = diag(s_i) M``), keeping this sampler's scale, covariance
        and mean across dimensions.

        Parameters
        ----------
        mix : (H', K) tensor
            Unit mixing matrix, in this module's dtype and device; any K.
        batch_shape : tuple of int
            Leading shape, e.g. ``(B, N)``.
        generator : torch.Generator, optional
            Random source; ``z`` is ``torch.randn((K, *batch_shape, nu), generator=generator)``.

        Returns
        -------
        tensor of shape ``(*batch_shape, H', nu)``
            Time-major in memory, as :meth:`sample`.
        """
        if mix.ndim != 2:
            raise ValueError(f"mix must be a (H, K) matrix, got shape {tuple(mix.shape)}")
        k, shape = mix.shape[-1], (*tuple(batch_shape), self.nu)
        z = torch.randn((k, *shape), generator=generator, dtype=mix.dtype, device=mix.device)
        x = (mix @ z.reshape(k, -1)).reshape(mix.shape[0], *shape)
        return self.across_dims(x).movedim(0, -2)

    def transform(self, z: torch.Tensor) -> torch.Tensor:
        """The deterministic half of :meth:`sample`: standard normal ``z: (..., K, nu)`` to
        ``(..., H, nu)``."""
        if z.shape[-2:] != (self.num_factors, self.nu):
            raise ValueError(
                f"z must have shape (..., K={self.num_factors}, nu={self.nu}), got {tuple(z.shape)}"
            )
        z = z.to(dtype=self.scale.dtype, device=self.scale.device)
        return self.across_dims(z if self.mix is None else torch.matmul(self.mix, z))

    def precision(self, rcond: float = 1e-2) -> tuple[torch.Tensor, torch.Tensor]:
        """Inverse covariance of the noise, as its two Kronecker factors.

        The flattened ``(H * nu)`` perturbation has covariance ``kron(C, S)`` with ``C = M M^T``
        the unit time covariance (:meth:`Sampler.covariance`) and ``S`` the covariance across
        dimensions (``diag(sigma**2)`` or ``cov``), so its inverse is ``kron(C^+, S^-1)``.

        ``C`` is singular for samplers with fewer factors than steps (:class:`Spline`,
        :class:`Kernel`: rank K) and ill-conditioned for smooth noise (low cutoffs: the
        high-frequency eigenvalues of a Butterworth covariance fall like ``(f / f_c)**(-2 order)``).
        So ``C^+`` is the *eigen-truncated pseudo-inverse*: eigen-directions with variance below
        ``rcond`` times the largest are dropped (the noise hardly moves there; inverting them lets
        the plan's components there, divided by tiny variances, dominate every sample's cost),
        the others inverted exactly. For white noise ``C^+ = I``. The default 1e-2 drops enough
        of a smooth sampler's tiny-variance directions for the term not to dominate the plan
        (docs/design.md, "Control-cost term").

        Returns
        -------
        time : (H, H) tensor
            ``C^+``, computed in float64 from the specification, returned in this module's dtype.
        dims : (nu, nu) tensor
            ``S^-1``.
        """
        if rcond not in self._precisions:  # a cache hit is traced by torch.compile without a break
            check_positive("rcond", rcond)
            c = self.spec.covariance(self.horizon)
            w, v = np.linalg.eigh(c)
            keep = w > float(rcond) * w.max()
            time = (v[:, keep] / w[keep]) @ v[:, keep].T
            cov = (
                self.spec.cov
                if self.spec.cov is not None
                else torch.diag(self.spec.sigma.expand(self.nu) ** 2)
            )
            dims = torch.linalg.inv(cov)
            kw = dict(dtype=self.scale.dtype, device=self.scale.device)
            self._precisions[rcond] = (torch.as_tensor(time, **kw), dims.to(**kw))
        return self._precisions[rcond]

    # -- state ----------------------------------------------------------------------------
    def get_extra_state(self) -> dict:
        return {
            "family": self.spec.family(),
            "config": self.spec.config(),
            "horizon": self.horizon,
            "nu": self.nu,
        }

    def set_extra_state(self, state: dict) -> None:
        for key in ("horizon", "nu"):
            if state[key] != getattr(self, key):
                raise ValueError(
                    f"the state_dict's noise was bound to {key}={state[key]}, "
                    f"this sampler to {key}={getattr(self, key)}; "
                    f"build the controller with {key}={state[key]} to load it"
                )
        if state["family"] != self.spec.family() or state["config"] != self.spec.config():
            self._configure(
                Sampler.from_config(state["family"], state["config"]),
                self.scale.dtype,
                self.scale.device,
            )

    def extra_repr(self) -> str:
        return f"{self.spec!r}, horizon={self.horizon}, nu={self.nu}, dtype={self.scale.dtype}"


class White(Sampler):
    """White Gaussian noise, i.i.d. over time: the perturbation of the original MPPI.

    ``M = I``; the spectrum is flat, ``2 sigma**2 dt``.

    Examples
    --------
    >>> from torch_lpmppi import White
    >>> w = White(sigma=0.5, dt=0.1)
    >>> w.covariance(3).tolist()  # per unit sigma: independent steps
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    >>> w.psd([0.5, 2.0, 4.0]).round(4).tolist()  # flat: 2 * 0.5**2 * 0.1
    [0.05, 0.05, 0.05]
    """

    is_identity = True

    def unit_matrix(self, horizon: int) -> np.ndarray:
        return np.eye(horizon)

    def _unit_psd(self, f: np.ndarray) -> np.ndarray:
        return _onesided(f, self.dt) * self.dt


class LowPass(Sampler):
    """Butterworth low-pass filtered white noise: the perturbation of LP-MPPI (Algorithm 2).

    The filter is designed once with ``scipy.signal.butter(order, cutoff_hz, fs=1/dt,
    output="sos")``. Filtering a whole ``(..., H, nu)`` batch is one matmul with the
    lower-triangular Toeplitz matrix of its impulse response ``h``.

    Parameters
    ----------
    sigma : float or (nu,) sequence
        Target per-step standard deviation.
    cutoff_hz : float
        -3 dB cutoff frequency in Hz, ``0 < cutoff_hz < 1 / (2 dt)``.
    order : int
        Butterworth order (>= 1): the stop-band roll-off is ``-20 * order`` dB per decade.
    dt : float
        Control period in seconds.
    init : {"stationary", "zero"}
        Default ``"stationary"``: every step explores with std sigma, the control applied next
        included (docs/design.md, "Low-pass initial state"). ``"zero"`` (the paper's
        implementation): the filter starts at rest; one scalar gain ``c`` (analytic, from ``h``)
        makes the *mean* per-step std equal sigma (the mean per-step variance is then somewhat
        above sigma**2; docs/design.md, "Spline and zero-init low-pass normalisation", says why
        not the variance), so the first steps explore less than the last. ``"stationary"``: the
        filter as if it had run forever; every step has std sigma and the covariance is the
        normalised stationary autocovariance Toeplitz matrix (sampled through its symmetric square
        root).
    truncate : bool
        Stationary start only: draw through the truncated eigen-factor (:meth:`draw_factor` at
        the controller dtype's epsilon), which takes fewer than H normals for steep filters
        (18 of 30 for order 4 at 1 Hz, dt 0.05 s) with a covariance error of at most
        ``eps * ||C||_2``. Default False: the exact factor, :meth:`draw_factor` at ``rtol=0``
        (the symmetric square root, or for a covariance with round-off-null directions its
        eigen-factor without them: the same covariance with fewer normals per draw).
    draw : {"matrix", "recursion"}
        How a bound sampler draws; both give exactly this covariance (the distribution, not the
        same numbers). ``"matrix"`` (default): one ``(H, K) @ (K, M)`` product of the draw
        factor with ``K`` standard normals per sample and dimension. ``"recursion"``: the
        Butterworth filter itself, run step by step over the horizon in transposed direct form II
        (second-order sections, ``5`` multiply-adds per section and step instead of ``K``), driven
        by ``H`` white normals and started at rest (``init="zero"``) or from a state drawn from
        the filter's stationary state covariance (the discrete Lyapunov solution, ``init=
        "stationary"``; a few more normals per draw): see :meth:`recursion`. It is a loop over
        the H steps, so eagerly it costs H small kernel launches per section; it pays only where
        a compiler fuses it (inside ``torch.compile``).

    Examples
    --------
    >>> import torch
    >>> from torch_lpmppi import LowPass
    >>> s = LowPass(sigma=0.5, cutoff_hz=3.0, order=2, dt=0.05, draw="recursion")
    >>> eps = s.bind(30, 1).sample((1000,), torch.Generator().manual_seed(0))
    >>> tuple(eps.shape)
    (1000, 30, 1)
    >>> import numpy as np
    >>> bool(np.allclose(s.recursion_covariance(30), s.covariance(30), atol=1e-10))
    True

    The spectrum is flat below the cutoff, at half power at it, and rolls off above it:

    >>> p = LowPass(sigma=1.0, cutoff_hz=2.0, order=2, dt=0.05).psd([0.1, 2.0, 8.0])
    >>> (p / p[0]).round(4).tolist()
    [1.0, 0.5, 0.0001]
    """

    def __init__(
        self,
        sigma=1.0,
        cutoff_hz: float = 2.0,
        order: int = 2,
        dt: float = 0.05,
        init: str = "stationary",
        *,
        truncate: bool = False,
        draw: str = "matrix",
        mu=None,
        cov=None,
    ):
        super().__init__(sigma, dt, mu=mu, cov=cov)
        if not isinstance(truncate, bool):
            raise ValueError(f"truncate must be True or False, got {truncate!r}")
        self.truncate = truncate
        if draw not in ("matrix", "recursion"):
            raise ValueError(f"draw must be 'matrix' or 'recursion', got {draw!r}")
        if draw == "recursion" and truncate:
            raise ValueError(
                "draw='recursion' runs the filter itself and has no factor to truncate; "
                "use truncate=True with draw='matrix' only"
            )
        self.draw = draw
        self.cutoff_hz = check_frequency("cutoff_hz", cutoff_hz, self.dt)
        self.order = check_int_at_least("order", order, 1)
        if init not in ("zero", "stationary"):
            raise ValueError(f"init must be 'zero' or 'stationary', got {init!r}")
        self.init = init
        self.sos = scipy.signal.butter(self.order, self.cutoff_hz, fs=1.0 / self.dt, output="sos")

    def impulse_response(self, length: int) -> np.ndarray:
        """First ``length`` samples of the filter's impulse response, float64."""
        delta = np.zeros(length)
        delta[0] = 1.0
        return scipy.signal.sosfilt(self.sos, delta)

    def recursion(self, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """The filter as ``draw="recursion"`` runs it: its sections and its start-state factor.

        Returns
        -------
        sos : ndarray, shape (S, 6)
            The second-order sections of :attr:`sos`, each numerator scaled to unit gain at 0 Hz
            and the product of those gains and :meth:`gain` folded into the first, so that the
            filtered unit noise has this sampler's normalisation and no section's state is large.
            Section ``s`` maps its input ``x_t`` to ``y_t = b0 x_t + s1`` and updates its state
            ``s1 <- b1 x_t - a1 y_t + s2``, ``s2 <- b2 x_t - a2 y_t`` (transposed direct form II,
            as ``scipy.signal.sosfilt``); its output feeds section ``s + 1``.
        state_factor : ndarray, shape (2 S, J)
            ``L`` with ``L L^T`` the covariance of the start state ``(s1, s2)`` of every section:
            zero columns (``J = 0``) for ``init="zero"``; for ``init="stationary"`` the
            eigen-factor of the stationary state covariance ``P = A P A^T + B B^T`` (summed by
            doubling), leaving out a state that stays zero (``s2`` of a section with ``b2 = a2 =
            0``) and any direction that round-off puts at or below zero: ``J <= 2 S`` (``2 S =
            order + order % 2``), and a draw takes ``J + H`` standard normals.
        """
        horizon = check_int_at_least("horizon", horizon, 2)
        sos = np.array(self.sos, dtype=np.float64)
        dc = sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1)  # each section's gain at 0 Hz
        sos[:, :3] /= dc[:, None]  # unit gain per section: no section's state grows large
        sos[0, :3] *= np.prod(dc) * self.gain(horizon)
        if self.init == "zero":
            return sos, np.zeros((2 * len(sos), 0))
        a, b, _, _ = _sos_state_space(sos)
        # P = sum_k A^k B B^T A^kT by doubling (Smith's iteration): accurate to round-off where the
        # Bartels-Stewart solver loses digits for poles near the unit circle (1e-10 at order 5)
        p, ak = np.outer(b, b), a.copy()
        for _ in range(64):
            p = p + ak @ p @ ak.T
            ak = ak @ ak
            if not np.abs(ak).max() > 1e-300:
                break
        live = np.ones(len(b), dtype=bool)  # s2 of a first-order section (b2 = a2 = 0) stays 0
        live[1::2] = (sos[:, 2] != 0) | (sos[:, 5] != 0)
        w, v = np.linalg.eigh((p[np.ix_(live, live)] + p[np.ix_(live, live)].T) / 2)
        keep = w > 0
        factor = np.zeros((len(b), int(keep.sum())))
        factor[live] = v[:, keep] * np.sqrt(w[keep])
        return sos, factor

    def recursion_covariance(self, horizon: int) -> np.ndarray:
        """Closed-form time covariance ``(H, H)`` of the ``draw="recursion"`` draws, unit sigma.

        Propagates the start-state covariance ``L L^T`` of :meth:`recursion` and the white input
        through the state-space form ``(A, B, C, D)`` of the cascade: ``y = O x_0 + T w`` with
        ``O[t] = C A^t`` and the lower-triangular Toeplitz ``T`` of ``D, CB, CAB, ...``, so the
        covariance is ``O L L^T O^T + T T^T``. Equal to :meth:`covariance` up to round-off.
        """
        sos, factor = self.recursion(horizon)
        a, b, c, d = _sos_state_space(sos)
        obs = np.empty((horizon, a.shape[0]))
        row = c.copy()
        markov = np.empty(horizon)
        markov[0] = d
        for t in range(horizon):
            obs[t] = row
            if t + 1 < horizon:
                markov[t + 1] = row @ b
            row = row @ a
        toeplitz = _toeplitz_lower(markov)
        of = obs @ factor
        return of @ of.T + toeplitz @ toeplitz.T

    @functools.cached_property
    def stationary_autocovariance(self) -> np.ndarray:
        """Autocovariance ``r[k] = sum_j h[j] h[j+k]`` of the filter driven by unit white noise.

        Computed from an impulse response long enough that the neglected tail energy is below
        ``1e-15`` of the total; at least 1024 lags (see :meth:`autocovariance` for more).
        """
        return self.autocovariance(1024)

    def autocovariance(self, length: int) -> np.ndarray:
        """At least ``length`` (and >= 1024) lags of :attr:`stationary_autocovariance`, float64."""
        n = 1 << max(10, int(np.ceil(np.log2(max(int(length), 1)))))
        cache = self.__dict__.setdefault("_autocovariance_cache", {})
        if n in cache:
            return cache[n]
        n0 = n
        while True:
            h = self.impulse_response(n)
            energy = np.cumsum(h[::-1] ** 2)[::-1]  # tail energy from each index on
            if energy[n // 2] <= 1e-15 * energy[0] or n >= 2**22:
                break
            n *= 2
        spec = np.fft.rfft(h, 2 * n)
        cache[n0] = np.fft.irfft(np.abs(spec) ** 2, 2 * n)[:n]
        return cache[n0]

    def gain(self, horizon: int) -> float:
        """Scalar gain ``c`` applied to the filtered unit noise (see ``init``)."""
        if self.init == "stationary":
            return 1.0 / np.sqrt(self.stationary_autocovariance[0])
        h = self.impulse_response(horizon)
        return 1.0 / np.mean(np.sqrt(np.cumsum(h**2)))

    def unit_matrix(self, horizon: int) -> np.ndarray:
        if self.init == "zero":
            h = self.impulse_response(horizon)
            return self.gain(horizon) * _toeplitz_lower(h)
        w, v = self._stationary_eig(horizon)
        return (v * np.sqrt(w)) @ v.T

    def draw_factor(self, horizon: int, rtol: float = 0.0) -> np.ndarray:
        """Stationary start: the truncated eigen-factor (Karhunen-Loeve) ``V_K sqrt(L_K)``.

        Keeps the K eigen-directions of the stationary covariance ``C`` whose variance exceeds
        ``rtol * max(L)``, so ``||V_K L_K V_K^T - C||_2 <= rtol * ||C||_2``; when none is dropped,
        the exact symmetric square root (:meth:`unit_matrix`). Low-pass noise has few effective
        degrees of freedom only for steep filters: at ``rtol`` = float32 epsilon, K = 30 of H = 30
        for order 2 at 3 Hz (dt 0.05 s), 18 for order 4 at 1 Hz, 12 of 15 for order 9 at 3.5 Hz.

        At ``rtol=0`` (the default draw) the directions whose eigenvalue round-off puts at or below
        zero (clipped to 0) are dropped: they carry no variance, so ``F F^T`` equals the symmetric
        square root's ``C`` exactly, but a draw takes K < H normals and its numbers differ from
        the symmetric square root's for the same generator state. Only very steep filters have
        such directions, and how many is itself round-off: it moves with the last digits of the
        cutoff and with the LAPACK build (docs/design.md, "Round-off-null directions").
        """
        if self.init == "zero":
            return super().draw_factor(horizon, rtol)
        w, v = self._stationary_eig(check_int_at_least("horizon", horizon, 2))
        keep = w > float(rtol) * w[-1]
        if keep.all():
            return self.unit_matrix(horizon)
        return v[:, keep] * np.sqrt(w[keep])

    def _stationary_eig(self, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """Eigenvalues (ascending, clipped at 0) and eigenvectors of the normalised stationary
        covariance."""
        w, v = np.linalg.eigh(self._stationary_covariance(horizon))
        return np.clip(w, 0.0, None), v

    def _stationary_covariance(self, horizon: int) -> np.ndarray:
        r = self.autocovariance(horizon)
        lags = np.arange(horizon)
        return r[np.abs(lags[:, None] - lags[None, :])] / r[0]

    def covariance(self, horizon: int) -> np.ndarray:
        if self.init == "stationary":  # exact Toeplitz, without the square root's round trip
            return self._stationary_covariance(check_int_at_least("horizon", horizon, 2))
        return super().covariance(horizon)

    def frequency_response(self, freqs_hz) -> np.ndarray:
        """Complex frequency response ``H(f)`` of the designed filter (not normalised)."""
        _, resp = scipy.signal.sosfreqz(self.sos, worN=np.atleast_1d(freqs_hz), fs=1.0 / self.dt)
        return resp

    def _unit_psd(self, f: np.ndarray) -> np.ndarray:
        mag2 = np.abs(self.frequency_response(f)) ** 2
        return _onesided(f, self.dt) * self.dt * mag2 / self.stationary_autocovariance[0]

    def config(self) -> dict:
        out = {
            **super().config(),
            "cutoff_hz": self.cutoff_hz,
            "order": self.order,
            "init": self.init,
        }
        if self.truncate:
            out["truncate"] = True
        if self.draw != "matrix":
            out["draw"] = self.draw
        return out

    def _params(self) -> str:
        trunc = ", truncate=True" if self.truncate else ""
        draw = f", draw={self.draw!r}" if self.draw != "matrix" else ""
        return (
            f"{super()._params()}, cutoff_hz={self.cutoff_hz:g}, order={self.order}, "
            f"init={self.init!r}{trunc}{draw}"
        )


class Colored(Sampler):
    """Colored Gaussian noise with power spectrum ``~ 1 / f**beta``: the ColoredMPPI perturbation.

    Exactly the distribution that ``colorednoise.powerlaw_psd_gaussian(beta, H)`` draws: a
    random real spectrum with amplitude ``f**(-beta/2)`` (frequencies below ``fmin``, default
    ``1/H`` cycles per sample, clamped to it) transformed by an inverse real FFT. Written here as
    the linear map of its ``H`` independent normal coefficients, normalised analytically so that
    every step has variance sigma**2 (the process is circulant, so all steps are alike).

    Parameters
    ----------
    beta : float
        Spectral exponent (>= 0). 0 is white, 1 pink, 2 brown.
    fmin : float
        Low-frequency cut-off in cycles per sample (``0 <= fmin <= 0.5``); 0 means ``1/H``.

    Examples
    --------
    Brown noise (beta 2): every step has variance sigma**2, and the spectrum falls by 4 per
    octave:

    >>> import numpy as np
    >>> from torch_lpmppi import Colored
    >>> c = Colored(sigma=1.0, beta=2.0, dt=0.05)
    >>> bool(np.allclose(c.variance(16), 1.0))
    True
    >>> p = c.psd([1.0, 2.0, 4.0])
    >>> (p[:-1] / p[1:]).round(6).tolist()
    [4.0, 4.0]
    """

    def __init__(
        self, sigma=1.0, beta: float = 1.0, dt: float = 1.0, fmin: float = 0.0, *, mu=None, cov=None
    ):
        super().__init__(sigma, dt, mu=mu, cov=cov)
        b = float(beta)
        if not np.isfinite(b) or b < 0:
            raise ValueError(f"beta must be finite and >= 0, got {beta!r}")
        if not 0.0 <= float(fmin) <= 0.5:
            raise ValueError(f"fmin must lie in [0, 0.5] cycles per sample, got {fmin!r}")
        self.beta = b
        self.fmin = float(fmin)

    def unit_matrix(self, horizon: int) -> np.ndarray:
        n = horizon
        f = np.fft.rfftfreq(n)
        fmin = max(self.fmin, 1.0 / n)
        scale = np.maximum(f, fmin) ** (-self.beta / 2.0)
        real_gain = scale.copy()
        real_gain[0] *= np.sqrt(2.0)
        imag_gain = scale.copy()
        imag_gain[0] = 0.0
        if n % 2 == 0:
            real_gain[-1] *= np.sqrt(2.0)
            imag_gain[-1] = 0.0
        eye = np.eye(len(f))
        cols_r = np.fft.irfft(
            eye * real_gain[None, :], n=n, axis=1
        )  # (F, n): one row per coefficient
        cols_i = np.fft.irfft(1j * eye * imag_gain[None, :], n=n, axis=1)
        cols = np.concatenate([cols_r, cols_i[imag_gain > 0]], axis=0).T  # (n, K)
        var = np.einsum("hk,hk->h", cols, cols).mean()
        return cols / np.sqrt(var)

    def _unit_psd(self, f: np.ndarray) -> np.ndarray:
        # Pure power law, normalised to equal the unit-variance white level at Nyquist.
        nyq = 0.5 / self.dt
        with np.errstate(divide="ignore"):
            shape = np.where(f > 0, (f / nyq) ** (-self.beta), np.inf if self.beta > 0 else 1.0)
        return _onesided(f, self.dt) * self.dt * shape

    def config(self) -> dict:
        return {**super().config(), "beta": self.beta, "fmin": self.fmin}

    def _params(self) -> str:
        return f"{super()._params()}, beta={self.beta:g}"


class Spline(Sampler):
    """Perturbations through ``num_knots`` knots, interpolated by a natural cubic spline (SCP-MPPI).

    Knot values are i.i.d. normal; knots sit evenly over the horizon ``[0, H-1]``, first and
    last step included. ``M`` is the ``(H, K)`` interpolation matrix; one scalar factor
    (analytic) makes the mean per-step variance sigma**2 (steps between knots vary less).

    Parameters
    ----------
    num_knots : int
        Number of knots K, ``2 <= K <= H``.

    Examples
    --------
    Four knot values make ten steps: the covariance has rank 4, and the mean per-step variance
    is sigma**2:

    >>> import numpy as np
    >>> from torch_lpmppi import Spline
    >>> s = Spline(sigma=1.0, num_knots=4)
    >>> tuple(s.matrix(10).shape), int(np.linalg.matrix_rank(s.covariance(10)))
    ((10, 4), 4)
    >>> round(float(s.variance(10).mean()), 6)
    1.0
    """

    def __init__(self, sigma=1.0, num_knots: int = 4, dt: float = 1.0, *, mu=None, cov=None):
        super().__init__(sigma, dt, mu=mu, cov=cov)
        self.num_knots = check_int_at_least("num_knots", num_knots, 2)

    def unit_matrix(self, horizon: int) -> np.ndarray:
        if self.num_knots > horizon:
            raise ValueError(f"num_knots must be <= horizon={horizon}, got {self.num_knots}")
        knots = np.linspace(0.0, horizon - 1.0, self.num_knots)
        spline = scipy.interpolate.CubicSpline(
            knots, np.eye(self.num_knots), bc_type="natural", axis=0
        )
        m = spline(np.arange(horizon, dtype=np.float64))  # (H, K)
        return m / np.sqrt(np.einsum("hk,hk->h", m, m).mean())

    def transform(self, z: torch.Tensor, horizon: int | None = None) -> torch.Tensor:
        """Map knot values ``z: (..., K, nu)`` to perturbations ``(..., H, nu)``; ``horizon`` is
        required."""
        if horizon is None:
            raise ValueError(
                "Spline.transform needs horizon=H: z holds the K knot values, not H steps"
            )
        if z.shape[-2] != self.num_knots:
            raise ValueError(
                f"z must have shape (..., num_knots={self.num_knots}, nu), got {tuple(z.shape)}"
            )
        return super().transform(z, horizon)

    def config(self) -> dict:
        return {**super().config(), "num_knots": self.num_knots}

    def _params(self) -> str:
        return f"{super()._params()}, num_knots={self.num_knots}"


class Kernel(Sampler):
    """Perturbations at ``num_support`` support points, interpolated with an RBF kernel (KMPPI).

    Support points sit evenly over ``[0, H-1]`` (first and last step included); their values are
    i.i.d. ``N(0, sigma**2)``; step ``t`` gets ``sum_j W[t, j] theta_j`` with the kernel
    interpolation weights ``W = K(t, t_s) K(t_s, t_s)^-1`` and ``K(a, b) = exp(-(a - b)**2 /
    (2 length_scale**2))`` (the kernel interpolation of KMPPI, Miura et al.). ``M = W``: it passes
    through the support values, so ``sigma`` is the std *at the support points* (no rescaling,
    as in KMPPI; between them the variance is lower).

    Parameters
    ----------
    num_support : int, optional
        Number of support points S, ``2 <= S <= H``; default ``max(2, H // 2)`` (KMPPI's default).
    length_scale : float
        RBF length scale in *steps* (> 0); KMPPI's ``RBFKernel(sigma=...)``.

    Raises
    ------
    ValueError
        From :meth:`unit_matrix` when ``K(t_s, t_s)`` is too ill-conditioned to invert (condition
        number above 1e10: support points too dense for the length scale).

    Examples
    --------
    Three support points over nine steps: the variance is sigma**2 at them and lower between:

    >>> from torch_lpmppi import Kernel
    >>> k = Kernel(sigma=1.0, num_support=3, length_scale=2.0)
    >>> k.variance(9).round(3).tolist()
    [1.0, 0.775, 0.583, 0.795, 1.0, 0.795, 0.583, 0.775, 1.0]
    >>> tuple(k.matrix(9).shape)
    (9, 3)
    """

    def __init__(
        self,
        sigma=1.0,
        num_support: int | None = None,
        length_scale: float = 1.0,
        dt: float = 1.0,
        *,
        mu=None,
        cov=None,
    ):
        super().__init__(sigma, dt, mu=mu, cov=cov)
        self.num_support = (
            None if num_support is None else check_int_at_least("num_support", num_support, 2)
        )
        check_positive("length_scale", length_scale)
        self.length_scale = float(length_scale)

    def support(self, horizon: int) -> np.ndarray:
        """Support-point times in steps, ``(S,)``."""
        s = max(2, horizon // 2) if self.num_support is None else self.num_support
        if s > horizon:
            raise ValueError(f"num_support must be <= horizon={horizon}, got {s}")
        return np.linspace(0.0, horizon - 1.0, s)

    def _rbf(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.exp(-((a[:, None] - b[None, :]) ** 2) / (2.0 * self.length_scale**2))

    def unit_matrix(self, horizon: int) -> np.ndarray:
        tk = self.support(horizon)
        kss = self._rbf(tk, tk)
        cond = np.linalg.cond(kss)
        if not np.isfinite(cond) or cond > 1e10:
            raise ValueError(
                f"the kernel matrix of {len(tk)} support points over {horizon} steps with "
                f"length_scale={self.length_scale:g} is ill-conditioned (condition number "
                f"{cond:.3g} > 1e10); use fewer support points or a smaller length_scale"
            )
        kts = self._rbf(np.arange(horizon, dtype=np.float64), tk)
        return np.linalg.solve(kss, kts.T).T  # (H, S) = K(t, t_s) K(t_s, t_s)^-1

    def transform(self, z: torch.Tensor, horizon: int | None = None) -> torch.Tensor:
        """Map support values ``z: (..., S, nu)`` to perturbations ``(..., H, nu)``; ``horizon``
        is required."""
        if horizon is None:
            raise ValueError(
                "Kernel.transform needs horizon=H: z holds the S support values, not H steps"
            )
        return super().transform(z, horizon)

    def config(self) -> dict:
        return {
            **super().config(),
            "num_support": self.num_support,
            "length_scale": self.length_scale,
        }

    def _params(self) -> str:
        return (
            f"{super()._params()}, num_support={self.num_support}, "
            f"length_scale={self.length_scale:g}"
        )


def _onesided(f: np.ndarray, dt: float) -> np.ndarray:
    """2 for interior frequencies, 1 at DC and Nyquist (one-sided density convention)."""
    return np.where((f == 0) | np.isclose(f, 0.5 / dt), 1.0, 2.0)


def _sos_state_space(sos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """State-space form ``x' = A x + B u, y = C x + D u`` of a cascade of sections run in
    transposed direct form II (state ``(s1, s2)`` per section, in section order), read off by
    stepping the recursion once from each unit state and from the unit input."""
    n = 2 * len(sos)

    def step(state, u):
        state = state.copy()
        x = u
        for i, (b0, b1, b2, _, a1, a2) in enumerate(sos):
            s1, s2 = state[2 * i], state[2 * i + 1]
            y = b0 * x + s1
            state[2 * i], state[2 * i + 1] = b1 * x - a1 * y + s2, b2 * x - a2 * y
            x = y
        return state, x

    a, c = np.empty((n, n)), np.empty(n)
    for j in range(n):
        a[:, j], c[j] = step(np.eye(n)[j], 0.0)
    b, d = step(np.zeros(n), 1.0)
    return a, b, c, float(d)


def _toeplitz_lower(h: np.ndarray) -> np.ndarray:
    n = len(h)
    idx = np.arange(n)
    lag = idx[:, None] - idx[None, :]
    return np.where(lag >= 0, h[np.clip(lag, 0, None)], 0.0)
