"""Localization methods that need no training: Markov Localization (random actions).

A method is anything with `begin(env, episode_ids, seed)`, called once per
batch of episodes with their global indices (B,) (draw randomness with
`anl_ti.rng` so that it does not depend on batching), and
`act(env, observation, belief, info)`, returning (B,) int32 actions.
"""
import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS
from anl_ti.rng import episode_integers


class MarkovLocalization:
    """The Bayes filter with uniformly random actions."""

    name = "markov"

    def begin(self, env, episode_ids: np.ndarray, seed: int) -> None:
        actions = episode_integers(seed, episode_ids, env.config.episode_length, NUM_ACTIONS)
        self._actions = torch.from_numpy(actions.astype(np.int32).T.copy())  # (L, B)

    def act(self, env, observation, belief, info) -> torch.Tensor:
        return self._actions[env.step_count]
