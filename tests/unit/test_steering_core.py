"""The pure steering core on analytic flows, where the right answer is known in closed form."""

from __future__ import annotations

import math

import pytest
import torch
from lerobot.policies.common.flow_matching import euler_integrate as lerobot_euler

from lerobot_flowcontrol.core import (
    SteeredVelocity,
    SteeringConfig,
    expand_user_action,
    initial_condition,
    resolve_dims,
    steer_mask,
)

B, CHUNK, D, A = 3, 16, 32, 8
ARM_DIMS = tuple(range(A - 1))  # the default steered dims: every dim but the last (the gripper)


def euler_integrate(field, x, num_steps, steer=None):
    """LeRobot's own Euler loop, with the steering hook on each step's velocity."""
    if steer is None:
        return lerobot_euler(field, x, num_steps)
    return lerobot_euler(lambda x_t, t: steer.apply(field(x_t, t)), x, num_steps)


def _setup(cfg: SteeringConfig, u=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    noise = torch.randn(B, CHUNK, D, generator=g)
    if u is None:
        u = torch.randn(B, A, generator=g)
    mask = steer_mask(noise.shape, cfg.tau, resolve_dims(cfg, A, ARM_DIMS))
    u_full = expand_user_action(u, noise.shape)
    return noise, u, mask, u_full


def _two_mode_field(modes: torch.Tensor):
    """The exact flow-matching velocity (LeRobot convention) for data = two points, equal weight.

    x_t = t * noise + (1 - t) * a, target u = noise - a, so v(x, t) = (x - E[a | x_t = x]) / t.
    """

    def field(x, t):
        tt = t[:, None, None]
        d2 = torch.stack([((x - (1 - tt) * m) ** 2).sum(dim=(1, 2)) for m in modes], dim=1)
        w = torch.softmax(-d2 / (2 * t[:, None] ** 2), dim=1)
        mean_a = (w[:, :, None, None] * modes[None]).sum(1)
        return (x - mean_a) / tt

    return field


def test_zero_field_returns_initial_condition_exactly():
    cfg = SteeringConfig(mode="set", tau=8)
    noise, u, mask, u_full = _setup(cfg)
    x0 = initial_condition(noise, u_full, mask, cfg)
    steer = SteeredVelocity(u_full, mask, cfg, num_steps=10)
    out = euler_integrate(lambda x, t: torch.zeros_like(x), x0, 10, steer=steer)
    assert torch.equal(out, x0)
    # The IC is the user action on [:tau, arm joints] and the noise everywhere else.
    assert torch.equal(x0[:, :8, :7], u[:, None, :7].expand(-1, 8, -1))
    assert torch.equal(x0[:, 8:], noise[:, 8:])
    assert torch.equal(x0[:, :, 7:], noise[:, :, 7:])  # gripper and padding keep their noise
    d = steer.diagnostics(x0, out)
    assert torch.allclose(d.alignment, torch.ones(B))
    assert torch.equal(d.displacement, torch.zeros(B))


def test_constant_field_shifts_by_exactly_its_integral():
    cfg = SteeringConfig(mode="set", tau=4, dims=[1, 3])
    noise, u, mask, u_full = _setup(cfg)
    x0 = initial_condition(noise, u_full, mask, cfg)
    c = torch.linspace(-1, 1, D).expand(B, CHUNK, D)
    steer = SteeredVelocity(u_full, mask, cfg, num_steps=10)
    out = euler_integrate(lambda x, t: c, x0, 10, steer=steer)
    # LeRobot integrates from t=1 to t=0 (dt < 0): x_final = x_init - ∫ c dt over a unit interval.
    torch.testing.assert_close(out, x0 - c, rtol=0, atol=1e-6)
    expected_d = torch.linalg.vector_norm((c * mask).flatten(1), dim=1)
    torch.testing.assert_close(steer.displacement, expected_d, rtol=1e-5, atol=1e-6)


def test_set_vs_add():
    u = torch.full((B, A), 0.5)
    for mode in ("set", "add"):
        cfg = SteeringConfig(mode=mode, tau=5, dims=[2], scale=2.0)
        noise, _, mask, u_full = _setup(cfg, u=u)
        x0 = initial_condition(noise, u_full, mask, cfg)
        expected = torch.full((B, 5), 1.0) if mode == "set" else noise[:, :5, 2] + 1.0
        torch.testing.assert_close(x0[:, :5, 2], expected)
        assert torch.equal(x0[:, 5:, 2], noise[:, 5:, 2])
        assert torch.equal(x0[:, :, 3:], noise[:, :, 3:])


@pytest.mark.parametrize("tau", [0, 1, 8, 16, 40])
def test_tau_and_dims_mask(tau):
    cfg = SteeringConfig(tau=tau, dims=[0, 6])
    mask = steer_mask((B, CHUNK, D), cfg.tau, resolve_dims(cfg, A))
    assert mask.shape == (1, CHUNK, D)
    assert int(mask.sum()) == min(tau, CHUNK) * 2
    if tau:
        assert mask[0, : min(tau, CHUNK), 0].all() and mask[0, : min(tau, CHUNK), 6].all()
        assert not mask[0, :, 1:6].any() and not mask[0, :, 7:].any()


def test_time_varying_user_action_is_used_per_step():
    cfg = SteeringConfig(tau=4, dims=[0])
    u = torch.arange(4.0)[None, :, None].expand(B, 4, A)  # (B, T=4, A), a different value per step
    noise, _, mask, u_full = _setup(cfg, u=u)
    x0 = initial_condition(noise, u_full, mask, cfg)
    torch.testing.assert_close(x0[:, :4, 0], torch.arange(4.0).expand(B, 4))


def test_k_step_perturbation_acts_on_the_first_k_lerobot_steps():
    """x_k <- x_{k-1} + delta sqrt(|dt|) on the first K steps *from the noise end* (t = 1, 0.9, ...)."""
    n, lam, k = 10, 0.7, 3
    cfg = SteeringConfig(tau=16, dims=[0], perturb_steps=k)
    noise, u, mask, u_full = _setup(cfg)
    x0 = initial_condition(noise, u_full, mask, cfg)
    steer = SteeredVelocity(u_full, mask, cfg, num_steps=n)
    out = euler_integrate(lambda x, t: lam * x, x0, n, steer=steer)
    dt = -1.0 / n
    g = 1 + dt * lam  # one Euler step of the linear field multiplies by g
    push = (u_full * mask) * math.sqrt(-dt)
    expected = g**n * x0 + sum(g ** (n - 1 - i) * push for i in range(k))
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-6)
    # Perturbing the *last* K steps instead would give a different answer: the order is tested.
    wrong = g**n * x0 + sum(g ** (n - 1 - i) * push for i in range(n - k, n))
    assert not torch.allclose(out, wrong, atol=1e-3)


def test_no_input_is_identical_to_unsteered_loop():
    cfg = SteeringConfig(tau=0, perturb_steps=0)
    noise, u, mask, u_full = _setup(cfg)
    x0 = initial_condition(noise, u_full, mask, cfg)
    assert torch.equal(x0, noise)
    steer = SteeredVelocity(u_full, mask, cfg, 10)

    def field(x, t):
        return x * t[:, None, None] - 0.1

    assert torch.equal(
        lerobot_euler(field, noise, 10), lerobot_euler(lambda x, t: steer.apply(field(x, t)), x0, 10)
    )


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_initial_condition_selects_the_mode_in_lerobot_time(side):
    """Bimodal data: an IC on one side flows to that side's mode (the paper's basins, Appendix A)."""
    modes = torch.stack([torch.ones(CHUNK, 4), -torch.ones(CHUNK, 4)])
    field = _two_mode_field(modes)
    cfg = SteeringConfig(mode="set", tau=CHUNK, dims=[0, 1, 2, 3])
    g = torch.Generator().manual_seed(3)
    noise = 0.3 * torch.randn(64, CHUNK, 4, generator=g)
    mask = steer_mask(noise.shape, cfg.tau, resolve_dims(cfg, 4))
    u_full = expand_user_action(torch.full((64, 4), side), noise.shape)
    x0 = initial_condition(noise, u_full, mask, cfg)
    out = euler_integrate(field, x0, 10)
    assert (out.mean(dim=(1, 2)).sign() == side).all()
    # Unsteered small noise splits between the modes; steering moves all of it to one.
    free = euler_integrate(field, torch.randn(64, CHUNK, 4, generator=g), 10)
    assert 0 < int((free.mean(dim=(1, 2)) > 0).sum()) < 64


def test_bad_configs_and_inputs_fail_clearly():
    with pytest.raises(ValueError, match="mode"):
        SteeringConfig(mode="replace")
    with pytest.raises(ValueError, match="tau"):
        SteeringConfig(tau=-1)
    with pytest.raises(ValueError, match="outside the action"):
        resolve_dims(SteeringConfig(dims=[9]), A)
    with pytest.raises(ValueError, match="dims but the model"):
        expand_user_action(torch.zeros(B, 40), (B, CHUNK, D))


def test_inversion_round_trips_a_constant_velocity_field():
    from lerobot.policies.common.flow_matching import euler_integrate

    from lerobot_flowcontrol.baselines import invert

    c = torch.randn(2, 16, 8)
    target = torch.randn(2, 16, 8)
    z = invert(lambda x, t: c.expand_as(x), target, 10)
    torch.testing.assert_close(z, target + c)  # dx/dt = c from t=0 to 1
    back = euler_integrate(lambda x, t: c.expand_as(x), z, 10)
    torch.testing.assert_close(back, target)


def test_partial_noising_grid_and_limits():
    from lerobot_flowcontrol.baselines import partial_noising, partial_start

    assert partial_start(1.0, 10) == 0 and partial_start(0.5, 10) == 5 and partial_start(0.0, 10) == 10
    with pytest.raises(ValueError, match="grid"):
        partial_start(0.55, 10)
    noise, target = torch.randn(1, 4, 2), torch.randn(1, 4, 2)
    torch.testing.assert_close(partial_noising(noise, target, 1.0), noise)
    torch.testing.assert_close(partial_noising(noise, target, 0.0), target)
    with pytest.raises(ValueError, match="gamma"):
        SteeringConfig(mode="partial", gamma=1.5)
