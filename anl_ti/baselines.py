"""Localization methods that need no training: Markov Localization (random actions).

A method is anything with `begin(env, rngs)`, called once per batch of episodes
with one generator per episode, and `act(env, observation, belief, info)`,
returning (B,) int32 actions.
"""
import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS


class MarkovLocalization:
    """The Bayes filter with uniformly random actions."""

    name = "markov"

    def begin(self, env, rngs: list[np.random.Generator]) -> None:
        # Draw each episode's whole action sequence from its own generator up front.
        length = env.config.episode_length
        self._actions = torch.from_numpy(
            np.stack([rng.integers(NUM_ACTIONS, size=length) for rng in rngs]).astype(np.int32)
        )  # (B, L)

    def act(self, env, observation, belief, info) -> torch.Tensor:
        return self._actions[:, env.step_count]
