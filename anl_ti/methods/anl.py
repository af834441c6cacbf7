"""A trained policy as a localization method: the most probable action at every step."""
import numpy as np
import torch

from anl_ti.perception.known_map import Setting
from anl_ti.pipeline import Policy, policy_inputs, push_history, run_policy, start_history


class PolicyAgent:
    """Acts with a policy (`anl_ti.pipeline.Policy`): its most probable action."""

    name = "anl"
    setting = Setting.PAPER  # sees the map only through its belief and the map design

    def __init__(self, policy: Policy):
        self.policy = policy

    def begin(self, env, episode_ids: np.ndarray, seed: int) -> None:
        self._history = start_history(env.batch_size)  # (B, 5)

    @torch.no_grad()
    def act(self, env, observation, belief, info) -> torch.Tensor:
        logits, _ = run_policy(self.policy, policy_inputs(env, belief, observation, self._history))
        actions = logits.argmax(dim=1)
        self._history = push_history(self._history, actions)
        return actions.to(torch.int32)
