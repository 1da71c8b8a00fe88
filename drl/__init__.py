"""Deep reinforcement learning (DDPG gain scheduling) for wide-area damping, built on ``toolbox``.

- :mod:`drl.reward`: the adapter to the objective ``J`` of eq. (10a) and the batched DMD
  estimate of the closed-loop eigenvalues.
- :mod:`drl.env`: the paper's MDP as the gymnasium environment ``iao/NewEngland-v0``
  (registered on import of this package).
- :mod:`drl.vec_env`: many episodes stepped at once, for training.
- :mod:`drl.replay`: proportional prioritized experience replay and the retry of failed
  initial states.
- :mod:`drl.ddpg`: actor, critic, target networks, soft update, the losses.
- :mod:`drl.train`: ``TrainConfig``, its presets, the training loop, checkpoints, resume.
- :mod:`drl.policy`: a trained actor as a :class:`toolbox.control.controllers.PolicyGain`.
"""

import gymnasium

from drl.env import ENV_ID

__all__ = ["ENV_ID"]

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="drl.env:NewEnglandEnv")
