"""DDPG networks, the soft update and the losses."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from drl.ddpg import (
    FINAL_INIT,
    actor_loss,
    critic_loss,
    gaussian_exploration,
    make_networks,
    polyak_update,
    td_target,
)
from drl.replay import ReplayBatch


def _batch(seed: int = 0, size: int = 32) -> ReplayBatch:
    g = torch.Generator().manual_seed(seed)
    return ReplayBatch(
        obs=torch.randn(size, 19, generator=g),
        actions=torch.rand(size, 76, generator=g) * 2 - 1,
        rewards=-torch.rand(size, generator=g),
        next_obs=torch.randn(size, 19, generator=g),
        terminated=(torch.rand(size, generator=g) < 0.2).float(),
        weights=torch.rand(size, generator=g),
        indices=np.arange(size),
    )


def test_shapes_and_initial_policy_near_zero() -> None:
    torch.manual_seed(0)
    nets = make_networks(19, 76, hidden=64, actor_lr=1e-4, critic_lr=1e-4)
    a = nets.actor(torch.randn(7, 19))
    assert a.shape == (7, 76)
    assert a.abs().max().item() < 1.0
    # output layer in +-3e-3: the first policy is K ~ 0 (PSS only)
    assert nets.actor.out.weight.abs().max().item() <= FINAL_INIT
    assert nets.critic(torch.randn(7, 19), a).shape == (7,)
    assert nets.actor.hidden.weight.shape == (64, 19)
    assert nets.critic.hidden.weight.shape == (64, 19 + 76)
    # targets start equal to the learned networks and are never optimized
    for p, tp in zip(nets.critic.parameters(), nets.critic_target.parameters(), strict=True):
        assert torch.equal(p, tp) and not tp.requires_grad


def test_actor_is_eq_14_of_eq_12() -> None:
    torch.manual_seed(1)
    nets = make_networks(3, 2, hidden=4, actor_lr=1e-4, critic_lr=1e-4)
    s = torch.randn(5, 3)
    h = torch.relu(s @ nets.actor.hidden.weight.T + nets.actor.hidden.bias)
    expected = torch.tanh(h @ nets.actor.out.weight.T + nets.actor.out.bias)
    torch.testing.assert_close(nets.actor(s), expected)
    a = torch.randn(5, 2)
    hc = torch.relu(torch.cat([s, a], 1) @ nets.critic.hidden.weight.T + nets.critic.hidden.bias)
    q = (hc @ nets.critic.out.weight.T + nets.critic.out.bias).squeeze(-1)
    torch.testing.assert_close(nets.critic(s, a), q)


def test_polyak_update_math() -> None:
    params = [torch.tensor([1.0, 2.0]), torch.tensor([[4.0]])]
    target = [torch.tensor([0.0, 0.0]), torch.tensor([[8.0]])]
    polyak_update(params, target, tau=0.1)
    torch.testing.assert_close(target[0], torch.tensor([0.1, 0.2]))
    torch.testing.assert_close(target[1], torch.tensor([[7.6]]))  # 0.1 * 4 + 0.9 * 8
    assert params[0].tolist() == [1.0, 2.0]
    polyak_update(params, target, tau=1.0)
    assert target[1].item() == 4.0
    with pytest.raises(ValueError, match="tau"):
        polyak_update(params, target, tau=1.5)
    with pytest.raises(ValueError):
        polyak_update(params, target[:1], tau=0.5)


def test_td_target_bootstraps_unless_terminated() -> None:
    torch.manual_seed(2)
    nets = make_networks(19, 76, hidden=8, actor_lr=1e-4, critic_lr=1e-4)
    b = _batch()
    y = td_target(b, nets.actor_target, nets.critic_target, gamma=0.95)
    q_next = nets.critic_target(b.next_obs, nets.actor_target(b.next_obs)).detach()
    torch.testing.assert_close(y, b.rewards + 0.95 * (1 - b.terminated) * q_next)
    done = b.terminated.bool()
    torch.testing.assert_close(y[done], b.rewards[done])


def test_critic_loss_is_importance_weighted() -> None:
    torch.manual_seed(3)
    nets = make_networks(19, 76, hidden=8, actor_lr=1e-4, critic_lr=1e-4)
    b = _batch()
    target = torch.zeros(32)
    loss, td = critic_loss(nets.critic, b, target)
    q = nets.critic(b.obs, b.actions).detach()
    assert loss.item() == pytest.approx((b.weights * q**2).mean().item(), rel=1e-6)
    torch.testing.assert_close(td, q)


def test_one_update_reduces_the_critic_loss_on_a_fixed_batch() -> None:
    torch.manual_seed(4)
    nets = make_networks(19, 76, hidden=64, actor_lr=1e-4, critic_lr=1e-3)
    b = _batch()
    target = td_target(b, nets.actor_target, nets.critic_target, gamma=0.95)
    before, _ = critic_loss(nets.critic, b, target)
    nets.critic_opt.zero_grad()
    before.backward()
    nets.critic_opt.step()
    after, _ = critic_loss(nets.critic, b, target)
    assert after.item() < before.item()


def test_one_actor_update_raises_q() -> None:
    torch.manual_seed(5)
    nets = make_networks(19, 76, hidden=64, actor_lr=1e-3, critic_lr=1e-4)
    obs = _batch().obs
    before = actor_loss(nets.actor, nets.critic, obs)
    nets.actor_opt.zero_grad()
    before.backward()
    nets.actor_opt.step()
    assert actor_loss(nets.actor, nets.critic, obs).item() < before.item()


def test_gaussian_exploration() -> None:
    rng = np.random.default_rng(0)
    a = gaussian_exploration(np.zeros((2000, 76)), sigma=0.1, rng=rng)
    assert a.std() == pytest.approx(0.1, rel=0.02)
    assert abs(a.mean()) < 1e-3
    clipped = gaussian_exploration(np.full(1000, 0.99), sigma=0.5, rng=rng)
    assert clipped.max() == 1.0 and clipped.min() >= -1.0
    with pytest.raises(ValueError, match="sigma"):
        gaussian_exploration(np.zeros(2), sigma=-1.0, rng=rng)


def test_make_networks_errors() -> None:
    with pytest.raises(ValueError, match="hidden"):
        make_networks(19, 76, hidden=0, actor_lr=1e-4, critic_lr=1e-4)
    with pytest.raises(ValueError, match="critic_lr"):
        make_networks(19, 76, hidden=8, actor_lr=1e-4, critic_lr=0.0)


def test_state_dict_round_trip() -> None:
    torch.manual_seed(6)
    a = make_networks(19, 76, hidden=8, actor_lr=1e-4, critic_lr=1e-4)
    torch.manual_seed(7)
    b = make_networks(19, 76, hidden=8, actor_lr=1e-4, critic_lr=1e-4)
    b.load_state_dict(a.state_dict())
    s = torch.randn(3, 19)
    torch.testing.assert_close(a.actor(s), b.actor(s))
    torch.testing.assert_close(a.critic_target(s, a.actor(s)), b.critic_target(s, b.actor(s)))


def test_action_l2_adds_the_mean_squared_action() -> None:
    torch.manual_seed(6)
    nets = make_networks(19, 76, hidden=16, actor_lr=1e-3, critic_lr=1e-3)
    obs = _batch().obs
    plain = actor_loss(nets.actor, nets.critic, obs)
    a = nets.actor(obs)
    penalized = actor_loss(nets.actor, nets.critic, obs, action_l2=2.0)
    want = plain + 2.0 * a.pow(2).sum(dim=-1).mean()
    assert penalized.item() == pytest.approx(want.item(), rel=1e-6)
