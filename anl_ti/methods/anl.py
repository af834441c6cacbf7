"""A trained 2D policy as a localization method for `evaluate_maze2d`."""
import numpy as np
import torch

from anl_ti.models.policy2d import Policy2D, push_history, start_history


class PolicyAgent:
    """Acts with a Policy2D: the most probable action, or a sample with `sample=True`."""

    name = "anl"

    def __init__(self, policy: Policy2D, sample: bool = False):
        self.policy = policy
        self.sample = sample

    def begin(self, env, episode_ids: np.ndarray, seed: int) -> None:
        self._history = start_history(env.batch_size)  # (B, 5)
        self._generator = torch.Generator().manual_seed(seed)

    @torch.no_grad()
    def act(self, env, observation, belief, info) -> torch.Tensor:
        time_step = torch.full((env.batch_size,), env.step_count + 1, dtype=torch.long)
        logits, _ = self.policy(belief, env.designs, self._history, observation.long(), time_step)
        if self.sample:
            actions = torch.multinomial(torch.softmax(logits, dim=1), 1, generator=self._generator).squeeze(1)
        else:
            actions = logits.argmax(dim=1)
        self._history = push_history(self._history, actions)
        return actions.to(torch.int32)
