"""Deployment: a trained actor as a controller of the one evaluator.

:func:`load_policy` reads a checkpoint of :func:`drl.train.train` (a run folder or the file) and
returns a :class:`toolbox.controllers.PolicyGain` whose gain is ``K(t) = k_max A_k(t) S^-1 P``
with ``A_k(t) = mu(obs(t))`` and ``obs(t) = S^-1 P y(t)`` — the observation scaling and the
action-to-gain map of the training environment (:class:`drl.env.GainScaling`), so that
``u_wac = -K(t) y(t)`` is the signal the agent applied during training. It runs unchanged in
:func:`toolbox.closedloop.evaluate_linear` and :func:`toolbox.closedloop.evaluate_nonlinear`,
alone or inside :class:`toolbox.controllers.SwitchingControl` (the paper's SCS, eq. (22)).
The learned actor ``mu`` is used, without exploration noise.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from drl.ddpg import Actor
from drl.env import GainScaling
from drl.train import TrainConfig, load_checkpoint
from toolbox.controllers import PolicyGain

__all__ = ["SHIPPED_AGENT", "ActorGain", "load_policy", "shipped_agent_path"]

FloatArray = NDArray[np.float64]

#: The trained ``paper``-preset agent shipped with the package (made by ``iao train``; its
#: ``config.json``, ``learning_curve.csv`` and ``checkpoint.pt`` sit in this folder).
SHIPPED_AGENT = Path(__file__).parent / "agents" / "paper-seed0"


def shipped_agent_path() -> Path:
    """The folder of the shipped agent (:data:`SHIPPED_AGENT`).

    Raises
    ------
    FileNotFoundError
        If the package was installed without it.
    """
    if not (SHIPPED_AGENT / "checkpoint.pt").is_file():
        raise FileNotFoundError(
            f"agent: the shipped checkpoint {os.fspath(SHIPPED_AGENT / 'checkpoint.pt')!r} is "
            "missing (reinstall the package, or pass a training folder of 'iao train')"
        )
    return SHIPPED_AGENT


@dataclass(frozen=True)
class ActorGain:
    """``y -> K``: the actor evaluated on the scaled observation, mapped to the gain.

    Attributes
    ----------
    actor : Actor
        The trained actor ``mu`` (evaluated without gradients, in float32).
    scaling : GainScaling
        Observation scaling and action-to-gain map of the training environment.
    """

    actor: Actor
    scaling: GainScaling

    def __call__(self, y: ArrayLike) -> FloatArray:
        """``K`` of shape ``(..., p, m)`` for measurements ``y`` of shape ``(..., m)``."""
        obs = self.scaling.observation(y)
        with torch.no_grad():
            action = self.actor(torch.as_tensor(obs, dtype=torch.float32)).double().numpy()
        return self.scaling.gain(action)


def load_policy(path: str | os.PathLike[str], *, name: str = "DDPG") -> PolicyGain:
    """The trained actor of a run folder or checkpoint file as a :class:`PolicyGain`.

    Parameters
    ----------
    path : path
        A folder written by :func:`drl.train.train` (its ``checkpoint.pt`` is read) or a
        checkpoint file.
    name : str
        Label in tables.

    Returns
    -------
    PolicyGain
        ``actuated`` from the run's environment config; its ``policy`` is an
        :class:`ActorGain`.

    Raises
    ------
    FileNotFoundError
        If there is no checkpoint at ``path``.

    Examples
    --------
    >>> import tempfile
    >>> from dataclasses import replace
    >>> from drl.train import preset, train
    >>> run = train(replace(preset("quick"), episodes=4), tempfile.mkdtemp())
    >>> controller = load_policy(run.out_dir)
    >>> controller.actuated, controller.policy(np.zeros(19)).shape
    ((4, 5, 6, 7), (4, 19))
    """
    state = load_checkpoint(path)
    config = TrainConfig.from_dict(json.loads(state["config"]))
    weights = state["networks"]["actor"]
    obs_dim = int(weights["hidden.weight"].shape[1])
    act_dim = int(weights["out.weight"].shape[0])
    actor = Actor(obs_dim, act_dim, config.hidden)
    actor.load_state_dict(weights)
    actor.eval()
    scaling = GainScaling.from_config(config.env, n_mac=(obs_dim + 1) // 2)
    return PolicyGain(
        policy=ActorGain(actor, scaling),
        actuated=config.env.actuated,
        n_measurements=obs_dim,
        name=name,
    )
