"""F1TENTH car: dynamic single-track (bicycle) model with Magic-Formula tires, batched in torch.

State ``x: (M, 7)`` = ``(X, Y, psi, vx, vy, r, delta)``: position of the centre of gravity in
the world frame [m], yaw [rad], body-frame longitudinal and lateral velocity [m/s], yaw rate
[rad/s], and the front-wheel steering angle [rad] (an actuator state).
Control ``u: (M, 2)`` = ``(delta_cmd, a)``: commanded steering angle [rad] and longitudinal
acceleration [m/s^2].

Vehicle parameters (defaults of :class:`CarParams`) are the F1TENTH values of the F1TENTH gym
(``f110_gym``, ``F110Env`` default ``params``), which come from the CommonRoad vehicle models
(Althoff, Koschi, Manzinger: "CommonRoad: Vehicle Models", 2020, and the F1TENTH
identification used by the gym): mass ``m = 3.74`` kg, yaw inertia ``Iz = 0.04712`` kg m^2,
``lf = 0.15875`` m, ``lr = 0.17145`` m, friction ``mu = 1.0489``, steering limits
``+-0.4189`` rad, steering velocity limits ``+-3.2`` rad/s, maximum acceleration
``a_max = 9.51`` m/s^2, motor switching speed ``v_switch = 7.319`` m/s (above it the available
acceleration falls as ``a_max v_switch / v``), speed limits ``[-5, 20]`` m/s.

Tires: the simplified Magic Formula (Pacejka, "Tire and Vehicle Dynamics", 3rd ed. 2012, §4.3)
for the lateral force of each axle,
``F_y = D sin(C atan(B alpha - E (B alpha - atan(B alpha))))`` with ``D = mu F_z``.
The shape coefficients ``B, C`` are those identified for 1:43 scale RC cars in the ORCA
project (Liniger, Domahidi, Morari: "Optimization-based autonomous racing of 1:43 scale RC cars",
Optimal Control Applications and Methods 36(5), 2015, Table: ``B_f = 2.579, C_f = 1.2,
B_r = 3.3852, C_r = 1.2691``), with ``E = 0`` as there; the peak ``D`` is expressed per
unit normal load (``mu F_z``, ``F_z`` the static axle load) so that the coefficients carry over to
the 1:10 F1TENTH car. This is our choice, not an identification of a specific F1TENTH car:
the resulting cornering stiffness per unit load (``B C mu`` = 3.25 front and 4.51 rear per rad)
is of the order of the CommonRoad F1TENTH values ``C_Sf = 4.718``, ``C_Sr = 5.4562``.
No load transfer, no longitudinal slip (the acceleration acts at the centre of gravity), no drag.

Low speed: the slip angles ``atan2(vy + lf r, vx)`` are ill-conditioned at ``vx -> 0`` and the
lateral dynamics become stiff (their eigenvalues grow like ``1 / vx``). Below
``params.v_blend_low`` the derivatives are those of the kinematic single-track model
(``vy -> vx lr tan(delta) / L``, ``r -> vx tan(delta) / L``, with a relaxation of time constant
``params.kin_relax`` towards those values), above ``params.v_blend_high`` those of the dynamic
model, and in between a linear blend of the two (as in Kabzan et al., "AMZ Driverless", JFR 2020).
Known artifact of the blend: the two models have slightly different steady states, so inside the
band the mixture is not energy-consistent; coasting in a steady turn at 0.6 m/s with
``delta = 0.2`` gains about 6 % speed over 20 s (the pure dynamic model loses speed there, as it
should, through the ``-F_yf sin(delta)`` cornering drag). Outside the band there is no such effect.

Steering actuator: ``delta_dot = clip(k_steer (delta_cmd - delta), -sv_max, sv_max)`` with
``delta_cmd`` clipped to the steering limits and ``delta`` kept inside them.
Integration: explicit Euler on ``substeps`` equal sub-steps of one call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch

__all__ = ["CarParams", "TireParams", "SingleTrackCar"]


@dataclass(frozen=True)
class TireParams:
    """Simplified Magic-Formula coefficients of one axle (dimensionless; ``D = mu F_z``).

    Examples
    --------
    The lateral force per unit peak rises with the slip angle (slope ``B C`` at 0) and
    saturates at the peak ``D``:

    >>> import torch
    >>> from torch_lpmppi.models import TireParams
    >>> from torch_lpmppi.models.car import magic_formula
    >>> front = TireParams(B=2.579, C=1.2)
    >>> magic_formula(torch.tensor([0.0, 0.05, 0.2, 1.0]), front, peak=1.0)
    tensor([0.0000, 0.1533, 0.5409, 0.9916])
    """

    B: float
    C: float
    E: float = 0.0

    def __post_init__(self):
        for name in ("B", "C"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"tire {name} must be finite and > 0, got {v!r}")
        if not (math.isfinite(self.E) and self.E <= 1.0):
            raise ValueError(f"tire E must be finite and <= 1, got {self.E!r}")


@dataclass(frozen=True)
class CarParams:
    """F1TENTH vehicle parameters (sources in the module docstring); SI units.

    Examples
    --------
    >>> from torch_lpmppi.models import CarParams, SingleTrackCar
    >>> p = CarParams()
    >>> p.m, p.mu, round(p.wheelbase, 5), p.front
    (3.74, 1.0489, 0.3302, TireParams(B=2.579, C=1.2, E=0.0))
    >>> wet = p.with_tires(mu_scale=0.5)  # a slipperier track: half the friction
    >>> round(wet.mu, 4), SingleTrackCar(wet).u_max
    (0.5244, [0.4189, 9.51])
    """

    m: float = 3.74
    """Mass [kg]."""
    Iz: float = 0.04712
    """Yaw moment of inertia [kg m^2]."""
    lf: float = 0.15875
    """Centre of gravity to front axle [m]."""
    lr: float = 0.17145
    """Centre of gravity to rear axle [m]."""
    mu: float = 1.0489
    """Tire-road friction coefficient: peak lateral force per unit normal load."""
    g: float = 9.81
    """Gravity [m/s^2]."""
    steer_min: float = -0.4189
    steer_max: float = 0.4189
    """Steering angle limits [rad]."""
    steer_vel_max: float = 3.2
    """Steering velocity limit [rad/s]."""
    k_steer: float = 20.0
    """Gain of the steering position loop [1/s] (our choice: 50 ms time constant)."""
    a_max: float = 9.51
    """Maximum longitudinal acceleration / deceleration [m/s^2]."""
    v_switch: float = 7.319
    """Speed above which the motor limits acceleration to ``a_max v_switch / v`` [m/s]."""
    v_min: float = -5.0
    v_max: float = 20.0
    """Longitudinal speed limits [m/s]."""
    front: TireParams = field(default_factory=lambda: TireParams(B=2.579, C=1.2))
    rear: TireParams = field(default_factory=lambda: TireParams(B=3.3852, C=1.2691))
    v_blend_low: float = 0.3
    v_blend_high: float = 0.8
    """Kinematic model below ``v_blend_low``, dynamic above ``v_blend_high``, linear blend
    between [m/s]."""
    kin_relax: float = 0.05
    """Time constant [s] pulling ``vy, r`` to their kinematic values in the kinematic regime."""
    width: float = 0.31
    length: float = 0.58
    """Body size [m] (for plots)."""

    def __post_init__(self):
        for name in (
            "m",
            "Iz",
            "lf",
            "lr",
            "mu",
            "g",
            "steer_vel_max",
            "k_steer",
            "a_max",
            "v_switch",
            "kin_relax",
            "width",
            "length",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        if not self.steer_min < self.steer_max:
            raise ValueError(
                f"steer_min must be < steer_max, got {self.steer_min!r} and {self.steer_max!r}"
            )
        if not self.v_min < 0 < self.v_max:
            raise ValueError(
                f"need v_min < 0 < v_max, got v_min={self.v_min!r}, v_max={self.v_max!r}"
            )
        if not 0 < self.v_blend_low < self.v_blend_high:
            raise ValueError(
                f"need 0 < v_blend_low < v_blend_high, got v_blend_low={self.v_blend_low!r}, "
                f"v_blend_high={self.v_blend_high!r}"
            )

    @property
    def wheelbase(self) -> float:
        """``L = lf + lr`` [m]."""
        return self.lf + self.lr

    def with_tires(
        self, mu_scale: float = 1.0, b_scale: float = 1.0, c_scale: float = 1.0
    ) -> "CarParams":
        """A copy with friction and Magic-Formula stiffness/shape scaled (for model mismatch)."""
        for name, v in (("mu_scale", mu_scale), ("b_scale", b_scale), ("c_scale", c_scale)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        f = replace(self.front, B=self.front.B * b_scale, C=self.front.C * c_scale)
        r = replace(self.rear, B=self.rear.B * b_scale, C=self.rear.C * c_scale)
        return replace(self, mu=self.mu * mu_scale, front=f, rear=r)


def magic_formula(
    alpha: torch.Tensor, tire: TireParams, peak: float | torch.Tensor
) -> torch.Tensor:
    """Lateral force ``D sin(C atan(B a - E (B a - atan(B a))))``, ``D = peak``; shape of
    ``alpha``."""
    ba = tire.B * alpha
    return peak * torch.sin(tire.C * torch.atan(ba - tire.E * (ba - torch.atan(ba))))


class SingleTrackCar:
    """Batched dynamic single-track car (module docstring for the model and its sources).

    Parameters
    ----------
    params : CarParams, optional
        Vehicle and tire parameters; default F1TENTH.
    dt : float
        Duration of one :meth:`dynamics` call [s] (the planner's step; default 0.05).
    substeps : int
        Explicit-Euler sub-steps per call (default 5, i.e. 10 ms).

    Attributes
    ----------
    nx, nu : int
        7 and 2.
    u_min, u_max : list of float
        Control bounds ``[steer_min, -a_max]`` and ``[steer_max, a_max]``.

    Examples
    --------
    At 2 m/s straight ahead, full throttle for one 50 ms step:

    >>> import torch
    >>> from torch_lpmppi.models import SingleTrackCar
    >>> car = SingleTrackCar()
    >>> x = torch.zeros(1, 7)
    >>> x[0, 3] = 2.0  # vx
    >>> car.dynamics(x, torch.tensor([[0.0, 1.0]]))  # steering rate 0, acceleration 1 m/s^2
    tensor([[0.1010, 0.0000, 0.0000, 2.0500, 0.0000, 0.0000, 0.0000]])
    """

    nx = 7
    nu = 2

    def __init__(self, params: CarParams | None = None, dt: float = 0.05, substeps: int = 5):
        self.params = CarParams() if params is None else params
        if not isinstance(self.params, CarParams):
            raise ValueError(f"params must be a CarParams, got {type(self.params).__name__}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.dt = float(dt)
        self.substeps = int(substeps)
        p = self.params
        L = p.wheelbase
        self.fz_front = p.m * p.g * p.lr / L
        self.fz_rear = p.m * p.g * p.lf / L
        self.u_min = [p.steer_min, -p.a_max]
        self.u_max = [p.steer_max, p.a_max]

    # -- pieces ------------------------------------------------------------------------
    def slip_angles(self, x: torch.Tensor):
        """Front and rear tire slip angles ``(M,), (M,)`` [rad] (dynamic model; ``vx`` floored at
        0.1 m/s)."""
        p = self.params
        vx = x[:, 3].clamp_min(0.1)
        vy, r, delta = x[:, 4], x[:, 5], x[:, 6]
        alpha_f = delta - torch.atan2(vy + p.lf * r, vx)
        alpha_r = -torch.atan2(vy - p.lr * r, vx)
        return alpha_f, alpha_r

    def sideslip(self, x: torch.Tensor) -> torch.Tensor:
        """Body sideslip angle ``atan2(vy, |vx|)`` ``(M,)`` [rad]."""
        return torch.atan2(x[:, 4], x[:, 3].abs())

    def blend_weight(self, vx: torch.Tensor) -> torch.Tensor:
        """Weight of the dynamic model ``(M,)``: 0 below ``v_blend_low``, 1 above
        ``v_blend_high``."""
        p = self.params
        return ((vx - p.v_blend_low) / (p.v_blend_high - p.v_blend_low)).clamp(0.0, 1.0)

    def derivatives(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Time derivative ``(M, 7)`` of the state ``x: (M, 7)`` under control ``u: (M, 2)``."""
        p = self.params
        L = p.wheelbase
        psi, vx, vy, r, delta = x[:, 2], x[:, 3], x[:, 4], x[:, 5], x[:, 6]
        delta_cmd = u[:, 0].clamp(p.steer_min, p.steer_max)
        ddelta = (p.k_steer * (delta_cmd - delta)).clamp(-p.steer_vel_max, p.steer_vel_max)
        # Motor limits: less acceleration above v_switch, none beyond the speed limits.
        a_top = p.a_max * torch.clamp(p.v_switch / vx.abs().clamp_min(1e-6), max=1.0)
        acc = torch.minimum(torch.clamp(u[:, 1], -p.a_max, p.a_max), a_top)
        acc = torch.where((vx >= p.v_max) & (acc > 0), torch.zeros_like(acc), acc)
        acc = torch.where((vx <= p.v_min) & (acc < 0), torch.zeros_like(acc), acc)

        cos_psi, sin_psi = torch.cos(psi), torch.sin(psi)
        dX = vx * cos_psi - vy * sin_psi
        dY = vx * sin_psi + vy * cos_psi

        # Dynamic single-track model.
        alpha_f, alpha_r = self.slip_angles(x)
        fyf = magic_formula(alpha_f, p.front, p.mu * self.fz_front)
        fyr = magic_formula(alpha_r, p.rear, p.mu * self.fz_rear)
        cos_d, sin_d = torch.cos(delta), torch.sin(delta)
        dvx_dyn = acc - fyf * sin_d / p.m + vy * r
        dvy_dyn = (fyr + fyf * cos_d) / p.m - vx * r
        dr_dyn = (p.lf * fyf * cos_d - p.lr * fyr) / p.Iz

        # Kinematic single-track model in the same coordinates.
        tan_d = torch.tan(delta)
        dcurv = acc * tan_d + vx * ddelta / cos_d**2  # d/dt (vx tan(delta))
        dvx_kin = acc
        dvy_kin = p.lr / L * dcurv + (vx * tan_d * p.lr / L - vy) / p.kin_relax
        dr_kin = dcurv / L + (vx * tan_d / L - r) / p.kin_relax

        w = self.blend_weight(vx)
        dvx = w * dvx_dyn + (1 - w) * dvx_kin
        dvy = w * dvy_dyn + (1 - w) * dvy_kin
        dr = w * dr_dyn + (1 - w) * dr_kin
        return torch.stack((dX, dY, r, dvx, dvy, dr, ddelta), dim=1)

    def step(self, x: torch.Tensor, u: torch.Tensor, dt: float, substeps: int) -> torch.Tensor:
        """Integrate ``x: (M, 7)`` for ``dt`` seconds with ``substeps`` Euler steps under
        ``u: (M, 2)``."""
        p = self.params
        h = dt / substeps
        for _ in range(substeps):
            x = x + h * self.derivatives(x, u)
            x = torch.cat((x[:, :6], x[:, 6:].clamp(p.steer_min, p.steer_max)), dim=1)
        return x

    def dynamics(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """One planner step ``(M, 7), (M, 2) -> (M, 7)`` of ``self.dt`` seconds."""
        if x.ndim != 2 or x.shape[1] != self.nx:
            raise ValueError(f"x must have shape (M, {self.nx}), got {tuple(x.shape)}")
        if u.ndim != 2 or u.shape != (x.shape[0], self.nu):
            raise ValueError(
                f"u must have shape (M, {self.nu}) = ({x.shape[0]}, {self.nu}), "
                f"got {tuple(u.shape)}"
            )
        return self.step(x, u, self.dt, self.substeps)

    __call__ = dynamics
