"""DDPG (paper §III-A): actor, critic, target networks, their losses and the soft update.

Actor ``mu`` (eqs. (11)–(14)): ``h_a = relu(W_ha s + b_ha)``, ``a = tanh(W_oa h_a + b_oa)``.
Critic ``Q`` (eqs. (15)–(17)): ``h_c = relu(W_hc (s, a) + b_hc)``, ``Q = W_oc h_c + b_oc`` (no
output activation). One hidden layer each, as in the paper; its width is not given there and is
``hidden = 64`` here (:class:`drl.train.TrainConfig`). The actor's output layer starts uniform in
``+-3e-3`` (Lillicrap et al.), so that the first policy is ``K ~ 0``, the PSS-only plant.

Learning (Lillicrap et al. 2016), on a minibatch with importance weights ``w_i`` (§III-B):

- critic: minimize ``mean_i w_i (Q(s_i, a_i) - y_i)^2`` with the target
  ``y_i = r_i + gamma (1 - d_i) Q'(s'_i, mu'(s'_i))`` (``d_i`` = terminated);
- actor: minimize ``-mean_i Q(s_i, mu(s_i))`` (the deterministic policy gradient);
- targets: ``Theta' <- tau Theta + (1 - tau) Theta'`` (:func:`polyak_update`).

Exploration: Gaussian noise ``N(0, sigma^2)`` added to each action component, then clipped to
``[-1, 1]`` (:func:`gaussian_exploration`; ``sigma = 0.02``, i.e. ``0.02 k_max`` of gain,
:class:`drl.train.TrainConfig`).

References
----------
T. P. Lillicrap, J. J. Hunt, A. Pritzel, N. Heess, T. Erez, Y. Tassa, D. Silver and D. Wierstra,
"Continuous control with deep reinforcement learning", ICLR 2016.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch import nn

from drl.replay import PrioritizedReplay, ReplayBatch

__all__ = [
    "Actor",
    "Critic",
    "DDPGNetworks",
    "actor_loss",
    "critic_loss",
    "ddpg_update",
    "gaussian_exploration",
    "make_networks",
    "polyak_update",
    "td_target",
]

#: Half-width of the uniform initialization of the actor's output layer.
FINAL_INIT = 3e-3


class Actor(nn.Module):
    """``mu(s) = tanh(W_oa relu(W_ha s + b_ha) + b_oa)``, eqs. (11)–(14).

    Parameters
    ----------
    obs_dim, act_dim, hidden : int
        Sizes of the input, output and hidden layer.
    zero_output : bool
        Start the output layer at exactly zero, so that the first policy is ``a = 0``
        everywhere: the base gain of the ``"residual"`` and ``"scheduled"`` actions
        (:class:`drl.env.ActionMap`). Otherwise uniform in ``+-3e-3`` (Lillicrap et al.).

    Examples
    --------
    >>> _ = torch.manual_seed(0)
    >>> Actor(19, 76, 64)(torch.zeros(5, 19)).shape
    torch.Size([5, 76])
    >>> float(Actor(19, 4, 64, zero_output=True)(torch.randn(3, 19)).abs().max())
    0.0
    """

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: int, *, zero_output: bool = False
    ) -> None:
        super().__init__()
        self.hidden = nn.Linear(obs_dim, hidden)
        self.out = nn.Linear(hidden, act_dim)
        if zero_output:
            nn.init.zeros_(self.out.weight)
            nn.init.zeros_(self.out.bias)
        else:
            nn.init.uniform_(self.out.weight, -FINAL_INIT, FINAL_INIT)
            nn.init.uniform_(self.out.bias, -FINAL_INIT, FINAL_INIT)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions in ``(-1, 1)`` for observations of shape ``(..., obs_dim)``."""
        return torch.tanh(self.out(torch.relu(self.hidden(obs))))


class Critic(nn.Module):
    """``Q(s, a) = W_oc relu(W_hc (s, a) + b_hc) + b_oc``, eqs. (15)–(17).

    Parameters
    ----------
    obs_dim, act_dim, hidden : int
        Sizes of the state, the action and the hidden layer.

    Examples
    --------
    >>> Critic(19, 76, 64)(torch.zeros(5, 19), torch.zeros(5, 76)).shape
    torch.Size([5])
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: int) -> None:
        super().__init__()
        self.hidden = nn.Linear(obs_dim + act_dim, hidden)
        self.out = nn.Linear(hidden, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``Q`` (shape ``(...)``) of ``obs (..., obs_dim)`` and ``action (..., act_dim)``."""
        h = torch.relu(self.hidden(torch.cat([obs, action], dim=-1)))
        return self.out(h).squeeze(-1)


@dataclass
class DDPGNetworks:
    """The four networks and two optimizers of DDPG (a mutable container of the learner's state).

    Attributes
    ----------
    actor, critic : Actor, Critic
        The learned networks ``mu`` and ``Q`` (parameters ``Theta``).
    actor_target, critic_target : Actor, Critic
        The target networks ``mu'`` and ``Q'`` (``Theta'``), never given to an optimizer.
    actor_opt, critic_opt : torch.optim.Adam
        Optimizers of ``actor`` and ``critic``.
    """

    actor: Actor
    critic: Critic
    actor_target: Actor
    critic_target: Critic
    actor_opt: torch.optim.Adam
    critic_opt: torch.optim.Adam

    def state_dict(self) -> dict[str, Any]:
        """The parameters of all four networks and both optimizer states."""
        return {name: getattr(self, name).state_dict() for name in _PARTS}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`."""
        for name in _PARTS:
            getattr(self, name).load_state_dict(state[name])


_PARTS = ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt")


def make_networks(
    obs_dim: int,
    act_dim: int,
    *,
    hidden: int,
    actor_lr: float,
    critic_lr: float,
    zero_output: bool = False,
) -> DDPGNetworks:
    """Fresh networks (targets equal to the learned ones) and Adam optimizers.

    Parameters
    ----------
    obs_dim, act_dim : int
        Observation and action sizes.
    hidden : int
        Width of the hidden layer of both networks.
    actor_lr, critic_lr : float
        Adam learning rates (the paper's 1e-4 for both).
    zero_output : bool
        Start the actor at ``a = 0`` exactly (:class:`Actor`).

    Returns
    -------
    DDPGNetworks
        Initialized from torch's global generator (seed it first).
    """
    for name, value in (("hidden", hidden), ("obs_dim", obs_dim), ("act_dim", act_dim)):
        if not (isinstance(value, int) and value >= 1):
            raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
    for name, lr in (("actor_lr", actor_lr), ("critic_lr", critic_lr)):
        if not (np.isfinite(lr) and lr > 0):
            raise ValueError(f"{name}: expected a finite value > 0, got {lr!r}")
    actor = Actor(obs_dim, act_dim, hidden, zero_output=zero_output)
    critic = Critic(obs_dim, act_dim, hidden)
    actor_target, critic_target = copy.deepcopy(actor), copy.deepcopy(critic)
    for p in (*actor_target.parameters(), *critic_target.parameters()):
        p.requires_grad_(False)
    return DDPGNetworks(
        actor=actor,
        critic=critic,
        actor_target=actor_target,
        critic_target=critic_target,
        actor_opt=torch.optim.Adam(actor.parameters(), lr=actor_lr, fused=True),
        critic_opt=torch.optim.Adam(critic.parameters(), lr=critic_lr, fused=True),
    )


def polyak_update(
    params: Iterable[torch.Tensor], target_params: Iterable[torch.Tensor], tau: float
) -> None:
    """Soft update ``Theta' <- tau Theta + (1 - tau) Theta'``, in place on ``target_params``.

    Parameters
    ----------
    params : iterable of Tensor
        ``Theta`` (unchanged).
    target_params : iterable of Tensor
        ``Theta'``, same shapes and order.
    tau : float
        In ``[0, 1]``; 1 copies ``Theta``, 0 leaves ``Theta'``.

    Examples
    --------
    >>> target = [torch.zeros(2)]
    >>> polyak_update([torch.ones(2)], target, tau=0.25)
    >>> target[0].tolist()
    [0.25, 0.25]
    """
    if not 0.0 <= tau <= 1.0:
        raise ValueError(f"tau: expected a value in [0, 1], got {tau!r}")
    with torch.no_grad():
        for p, tp in zip(params, target_params, strict=True):
            tp.mul_(1.0 - tau).add_(p, alpha=tau)


def td_target(
    batch: ReplayBatch, actor_target: Actor, critic_target: Critic, *, gamma: float
) -> torch.Tensor:
    """``y = r + gamma (1 - d) Q'(s', mu'(s'))`` (no gradient), shape ``(B,)``."""
    with torch.no_grad():
        next_q = critic_target(batch.next_obs, actor_target(batch.next_obs))
        return batch.rewards + gamma * (1.0 - batch.terminated) * next_q


def critic_loss(
    critic: Critic, batch: ReplayBatch, target: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``mean_i w_i (Q(s_i, a_i) - y_i)^2`` and the TD errors ``Q - y`` (detached).

    Examples
    --------
    >>> from drl.replay import ReplayBatch
    >>> c = Critic(1, 1, 4)
    >>> z1, z2 = torch.zeros(2, 1), torch.zeros(2)
    >>> b = ReplayBatch(obs=z1, actions=z1, rewards=z2, next_obs=z1, terminated=z2,
    ...                 weights=torch.tensor([1.0, 0.0]), indices=np.arange(2))
    >>> q = c(b.obs, b.actions)
    >>> loss, td = critic_loss(c, b, q.detach() + torch.tensor([2.0, 3.0]))
    >>> float(loss), td.tolist()        # (1 * 4 + 0 * 9) / 2
    (2.0, [-2.0, -3.0])
    """
    q = critic(batch.obs, batch.actions)
    td = q - target
    return (batch.weights * td.pow(2)).mean(), td.detach()


def actor_loss(
    actor: Actor, critic: Critic, obs: torch.Tensor, *, action_l2: float = 0.0
) -> torch.Tensor:
    """``-mean Q(s, mu(s)) + action_l2 mean |mu(s)|^2``, the deterministic policy gradient
    objective with an optional penalty on the action (the ``action_l2`` of the DDPG in OpenAI
    Baselines' HER), which keeps the tanh of the actor away from saturation."""
    action = actor(obs)
    loss = -critic(obs, action).mean()
    if action_l2 > 0.0:
        loss = loss + action_l2 * action.pow(2).sum(dim=-1).mean()
    return loss


def gaussian_exploration(
    actions: ArrayLike, *, sigma: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """``clip(a + N(0, sigma^2), -1, 1)`` componentwise.

    Examples
    --------
    >>> gaussian_exploration(np.zeros(3), sigma=0.0, rng=np.random.default_rng(0)).tolist()
    [0.0, 0.0, 0.0]
    """
    a = np.asarray(actions, dtype=np.float64)
    if not (np.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"sigma: expected a finite value >= 0, got {sigma!r}")
    return np.clip(a + rng.normal(0.0, sigma, size=a.shape), -1.0, 1.0)


def ddpg_update(
    nets: DDPGNetworks,
    buffer: PrioritizedReplay,
    *,
    batch_size: int,
    gamma: float,
    tau: float,
    action_l2: float,
    beta: float,
    rng: np.random.Generator,
) -> None:
    """One DDPG update from a prioritized minibatch (§III-A, in place on ``nets`` and the
    buffer's priorities).

    The critic follows the importance-weighted TD loss to ``y = r + gamma (1 - d) Q'(s',
    mu'(s'))`` (eq. (15) bootstrapped), the actor the deterministic policy gradient
    ``-Q(s, mu(s))`` (plus ``action_l2 |mu(s)|^2``), both targets are soft-updated with ``tau``
    (``Theta' <- tau Theta + (1 - tau) Theta'``) and the sampled transitions get the new
    priorities ``|TD| + eps``.
    """
    batch = buffer.sample(batch_size, beta=beta, rng=rng)
    target = td_target(batch, nets.actor_target, nets.critic_target, gamma=gamma)
    loss_q, td = critic_loss(nets.critic, batch, target)
    nets.critic_opt.zero_grad()
    loss_q.backward()
    nets.critic_opt.step()
    loss_pi = actor_loss(nets.actor, nets.critic, batch.obs, action_l2=action_l2)
    nets.actor_opt.zero_grad()
    loss_pi.backward()
    nets.actor_opt.step()
    polyak_update(nets.actor.parameters(), nets.actor_target.parameters(), tau)
    polyak_update(nets.critic.parameters(), nets.critic_target.parameters(), tau)
    buffer.update_priorities(batch.indices, td.numpy())
