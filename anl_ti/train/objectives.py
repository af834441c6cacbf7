"""What training optimises, shared by A3C and imitation: the critic's loss, and the one step of a rollout
that earns the step reward (anl_ti/metrics.py)."""
from typing import NamedTuple

import torch

from anl_ti.metrics import step_reward

# The value loss is half the squared error, so that its gradient is the error itself.
VALUE_LOSS_SCALE = 0.5


def value_loss(values: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """The critic's loss for (B,) values against (B,) returns: half the mean squared error."""
    return VALUE_LOSS_SCALE * (returns - values).pow(2).mean()


class RolloutStep(NamedTuple):
    observation: object  # the environment's new observation
    belief: torch.Tensor  # (B, 4, H, W) after it
    reward: torch.Tensor  # (B,) step_reward
    accurate: torch.Tensor | None  # (B,) the spec's "acc" flags at the episode's last step, else None


def final_reward(reward: torch.Tensor, accurate: torch.Tensor | None) -> torch.Tensor:
    """The reward without the step rewards: (B,) 1 where the episode ended accurate, 0 elsewhere and before
    the end (`reward` gives the dtype)."""
    return torch.zeros_like(reward) if accurate is None else accurate.to(reward.dtype)


def take_step(spec, env, updater, belief: torch.Tensor, actions: torch.Tensor) -> RolloutStep:
    """Step the environment and the belief by (B,) int32 actions, and reward the step."""
    observation, _, _ = env.step(actions)
    belief = updater.step(belief, actions, observation, env)
    accurate = spec.measure(env, updater, belief)["acc"] if env.step_count == env.config.episode_length else None
    return RolloutStep(observation, belief, step_reward(updater.peaks(belief).value, accurate), accurate)
