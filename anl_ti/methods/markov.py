"""Markov Localization: the Bayes filter with uniformly random actions."""
import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS
from anl_ti.perception.known_map import Setting
from anl_ti.rng import episode_integers


class MarkovLocalization:
    """The Bayes filter with uniformly random actions."""

    name = "markov"
    setting = Setting.PAPER  # knows nothing of the map beyond its filter

    def begin(self, env, episode_ids: np.ndarray, seed: int) -> None:
        actions = episode_integers(seed, episode_ids, env.config.episode_length, NUM_ACTIONS)
        self._actions = torch.from_numpy(actions.astype(np.int32).T.copy())  # (L, B)

    def act(self, env, observation, belief, info) -> torch.Tensor:
        return self._actions[env.step_count]
