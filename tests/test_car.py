"""Single-track car and oval track: physics sanity against closed-form references."""

import math

import pytest
import torch

from torch_lpmppi.models import CarParams, OvalTrack, SingleTrackCar
from torch_lpmppi.models.car import magic_formula


def _simulate(car, x, u, seconds):
    steps = int(round(seconds / car.dt))
    traj = [x]
    for _ in range(steps):
        x = car.dynamics(x, u)
        traj.append(x)
    return torch.stack(traj)  # (T+1, M, 7)


@pytest.mark.parametrize("speed", [0.2, 3.0])  # kinematic and dynamic regime
def test_straight_coasting_keeps_speed_and_heading(speed):
    car = SingleTrackCar(dt=0.01, substeps=2)
    x = torch.zeros(1, 7, dtype=torch.float64)
    x[0, 2], x[0, 3] = 0.7, speed
    traj = _simulate(car, x, torch.zeros(1, 2, dtype=torch.float64), 5.0)
    end = traj[-1, 0]
    assert end[3].item() == pytest.approx(speed, abs=1e-12)
    assert end[2].item() == pytest.approx(0.7, abs=1e-12)
    assert end[4].abs().item() < 1e-12 and end[5].abs().item() < 1e-12
    # Straight line along the heading, covered at constant speed.
    assert end[0].item() == pytest.approx(5.0 * speed * math.cos(0.7), rel=1e-9)
    assert end[1].item() == pytest.approx(5.0 * speed * math.sin(0.7), rel=1e-9)


def _circle_radius(xy):
    """Least-squares (Kasa) circle fit to points ``xy: (T, 2)``."""
    x, y = xy[:, 0], xy[:, 1]
    A = torch.stack((x, y, torch.ones_like(x)), dim=1)
    b = x**2 + y**2
    sol = torch.linalg.lstsq(A, b[:, None]).solution[:, 0]
    cx, cy = sol[0] / 2, sol[1] / 2
    return torch.sqrt(sol[2] + cx**2 + cy**2).item()


@pytest.mark.parametrize("speed", [0.25, 0.6])  # kinematic regime and the kinematic/dynamic blend
def test_low_speed_cornering_radius_matches_kinematic_limit(speed):
    p = CarParams()
    car = SingleTrackCar(p, dt=0.01, substeps=2)
    delta = 0.2
    x = torch.zeros(1, 7, dtype=torch.float64)
    x[0, 3], x[0, 6] = speed, delta
    u = torch.tensor([[delta, 0.0]], dtype=torch.float64)
    traj = _simulate(car, x, u, 30.0)
    tail = traj[len(traj) // 2 :, 0]
    radius = _circle_radius(tail[:, :2])
    L = p.wheelbase
    rear_axle_radius = L / math.tan(delta)
    cog_radius = math.sqrt(p.lr**2 + rear_axle_radius**2)
    assert radius == pytest.approx(cog_radius, rel=0.03)
    assert radius == pytest.approx(rear_axle_radius, rel=0.03)
    if speed < p.v_blend_low:
        # Pure kinematic regime: no acceleration, no drag -> constant speed (up to the 0.5 %
        # from vy = vx lr tan(delta) / L with vx held constant).
        assert tail[-1, 3].hypot(tail[-1, 4]).item() == pytest.approx(speed, rel=0.01)


def test_dynamic_cornering_understeers_like_linear_bicycle():
    """At 1.2 m/s (fully dynamic, small slip) the radius follows R = (L + K_us v^2) / delta."""
    p = CarParams()
    car = SingleTrackCar(p, dt=0.005, substeps=1)
    delta, v = 0.1, 1.2
    x = torch.zeros(1, 7, dtype=torch.float64)
    x[0, 3], x[0, 6] = v, delta
    traj = _simulate(car, x, torch.tensor([[delta, 0.0]], dtype=torch.float64), 20.0)
    radius = _circle_radius(traj[len(traj) // 2 :, 0, :2])
    cf = p.front.B * p.front.C * p.mu * car.fz_front  # axle cornering stiffness [N/rad]
    cr = p.rear.B * p.rear.C * p.mu * car.fz_rear
    k_us = p.m / p.wheelbase * (p.lr / cf - p.lf / cr)
    expected = (p.wheelbase + k_us * v**2) / delta
    assert k_us > 0  # this tire set understeers
    assert radius == pytest.approx(expected, rel=0.03)


def test_batched_equals_unbatched():
    car = SingleTrackCar()
    g = torch.Generator().manual_seed(0)
    x = torch.randn(6, 7, generator=g, dtype=torch.float64) * 0.3
    x[:, 3] = torch.tensor([0.0, 0.2, 0.5, 1.0, 3.0, 6.0], dtype=torch.float64)
    u = torch.randn(6, 2, generator=g, dtype=torch.float64)
    batched = car.dynamics(x, u)
    for i in range(6):
        single = car.dynamics(x[i : i + 1], u[i : i + 1])
        torch.testing.assert_close(batched[i : i + 1], single, rtol=0, atol=1e-13)


def test_steering_rate_and_limits():
    p = CarParams()
    car = SingleTrackCar(p, dt=0.05, substeps=5)
    x = torch.zeros(1, 7, dtype=torch.float64)
    x[0, 3] = 2.0
    x1 = car.dynamics(
        x, torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    )  # command beyond the limit
    assert x1[0, 6].item() == pytest.approx(p.steer_vel_max * 0.05, rel=1e-9)  # rate-limited
    for _ in range(20):
        x1 = car.dynamics(x1, torch.tensor([[1.0, 0.0]], dtype=torch.float64))
    assert x1[0, 6].item() == pytest.approx(p.steer_max, abs=1e-9)


def test_acceleration_limits():
    p = CarParams()
    car = SingleTrackCar(p, dt=0.01, substeps=1)
    x = torch.zeros(2, 7, dtype=torch.float64)
    x[:, 3] = torch.tensor([1.0, 2 * p.v_switch], dtype=torch.float64)
    d = car.derivatives(x, torch.tensor([[50.0, 50.0], [0.0, 50.0]], dtype=torch.float64))
    assert d[0, 3].item() == pytest.approx(p.a_max)
    assert d[1, 3].item() == pytest.approx(p.a_max / 2)


def test_magic_formula_shape():
    p = CarParams()
    alpha = torch.linspace(-1.5, 1.5, 301, dtype=torch.float64)
    f = magic_formula(alpha, p.front, 10.0)
    assert torch.allclose(f, -f.flip(0))  # odd
    slope = (magic_formula(torch.tensor(1e-6, dtype=torch.float64), p.front, 10.0) / 1e-6).item()
    assert slope == pytest.approx(p.front.B * p.front.C * 10.0, rel=1e-6)
    assert f.abs().max().item() <= 10.0 + 1e-12


def test_params_validation():
    with pytest.raises(ValueError, match="mass|m must"):
        CarParams(m=-1.0)
    with pytest.raises(ValueError, match="v_blend_low"):
        CarParams(v_blend_low=1.0, v_blend_high=0.5)
    with pytest.raises(ValueError, match="substeps"):
        SingleTrackCar(substeps=0)
    with pytest.raises(ValueError, match="x must have shape"):
        SingleTrackCar().dynamics(torch.zeros(3, 5), torch.zeros(3, 2))


# --- track ------------------------------------------------------------------------------------
def test_track_geometry():
    tr = OvalTrack()
    assert 2 * tr.straight + 2 * math.pi * tr.radius == pytest.approx(14.2)
    s = torch.linspace(0, tr.length, 2001, dtype=torch.float64)
    x, y, theta, _ = tr.centerline(s)
    seg = torch.hypot(x.diff(), y.diff()).sum().item()
    assert seg == pytest.approx(14.2, rel=1e-4)  # arc length of the sampled polyline
    # Heading is the direction of the tangent.
    tx, ty = x.diff(), y.diff()
    mid = 0.5 * (s[1:] + s[:-1])
    th_mid = tr.centerline(mid)[2]
    err = torch.remainder(torch.atan2(ty, tx) - th_mid + math.pi, 2 * math.pi) - math.pi
    assert err.abs().max().item() < 1e-3
    # Curvature: 1/R on the two arcs (2 pi R of the length), 0 on the straights.
    kappa = tr.curvature(mid)
    assert (kappa > 0).double().mean().item() == pytest.approx(
        2 * math.pi * tr.radius / tr.length, abs=2e-3
    )


def test_frenet_round_trip():
    tr = OvalTrack()
    g = torch.Generator().manual_seed(1)
    s = torch.rand(5000, generator=g, dtype=torch.float64) * tr.length
    n = (torch.rand(5000, generator=g, dtype=torch.float64) - 0.5) * 1.2  # also slightly off track
    x, y = tr.to_cartesian(s, n)
    s2, n2, theta = tr.to_frenet(x, y)
    assert tr.progress(s, s2).abs().max().item() < 1e-6
    assert (n - n2).abs().max().item() < 1e-6
    theta_ref = tr.centerline(s)[2]
    assert (
        torch.remainder(theta - theta_ref + math.pi, 2 * math.pi) - math.pi
    ).abs().max().item() < 1e-6
    # And the other way round: cartesian -> frenet -> cartesian.
    xr, yr = tr.to_cartesian(s2, n2)
    assert torch.hypot(xr - x, yr - y).max().item() < 1e-6


def test_frenet_offset_is_a_distance_function():
    """Away from the centre, n is a signed distance: its gradient w.r.t. (x, y) has unit norm."""
    tr = OvalTrack()
    g = torch.Generator().manual_seed(3)
    s = torch.rand(300, generator=g, dtype=torch.float64) * tr.length
    n = (torch.rand(300, generator=g, dtype=torch.float64) - 0.5) * 0.9
    x, y = tr.to_cartesian(s, n)
    x.requires_grad_(True)
    y.requires_grad_(True)
    n2 = tr.to_frenet(x, y)[1]
    gx, gy = torch.autograd.grad(n2.sum(), (x, y))
    assert torch.allclose(torch.hypot(gx, gy), torch.ones_like(gx), atol=1e-9)


def test_frenet_is_nearest_point():
    tr = OvalTrack()
    g = torch.Generator().manual_seed(2)
    pts = (torch.rand(200, 2, generator=g, dtype=torch.float64) - 0.5) * torch.tensor(
        [8.0, 4.0], dtype=torch.float64
    )
    s, n, _ = tr.to_frenet(pts[:, 0], pts[:, 1])
    dense = torch.linspace(0, tr.length, 20001, dtype=torch.float64)
    cx, cy, _, _ = tr.centerline(dense)
    dist = torch.cdist(pts, torch.stack((cx, cy), 1)).min(dim=1).values
    inside = dist < tr.radius - 0.05  # away from the ambiguous centre region
    assert torch.allclose(n.abs()[inside], dist[inside], atol=1e-3)


def test_track_validation():
    with pytest.raises(ValueError, match="length"):
        OvalTrack(length=5.0, radius=1.5)
    with pytest.raises(ValueError, match="width"):
        OvalTrack(width=4.0)
