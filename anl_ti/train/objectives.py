"""What training optimises, shared by A3C and imitation: the critic's loss, and the one step of a rollout
that earns the step reward (anl_ti/metrics.py)."""
from typing import NamedTuple

import torch

from anl_ti.errors import AnlError
from anl_ti.metrics import step_reward
from anl_ti.pipeline import flat_state_index

# The value loss is half the squared error, so that its gradient is the error itself.
VALUE_LOSS_SCALE = 0.5

# What a step pays (TrainConfig.reward), plain strings so that a checkpoint's config loads weights-only.
# belief-max: the paper's, the belief's max at every step and 1 at an accurate end; a belief confidently
#   wrong earns it too (a perception that can be: turning on the spot then pays).
# true-state: the belief's mass at the true state at every step, over the episode's length, and 1 at an
#   accurate end: the simulator knows the truth while training (supervision, not test-time information),
#   and only a right belief pays. At full weight thirty steps of it outweighed the end, and turning on the
#   spot, which concentrates the belief soonest, won (validation 0.85 -> 0.72 in 8 minutes).
# final: only the 1 of an accurate end.
BELIEF_MAX_REWARD, TRUE_STATE_REWARD, FINAL_REWARD = "belief-max", "true-state", "final"
REWARDS = (BELIEF_MAX_REWARD, TRUE_STATE_REWARD, FINAL_REWARD)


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


def true_state_mass(env, belief: torch.Tensor) -> torch.Tensor:
    """(B,) the mass of each (B, 4, H, W) belief at the environment's true state, without a graph."""
    height, width = belief.shape[-2:]
    index = flat_state_index(env.true_states(), height, width)  # (B,)
    return belief.detach().flatten(1).gather(1, index.unsqueeze(1)).squeeze(1)


def take_step(spec, env, updater, belief: torch.Tensor, actions: torch.Tensor,
              reward: str = BELIEF_MAX_REWARD) -> RolloutStep:
    """Step the environment and the belief by (B,) int32 actions, and pay the step as `reward` says (REWARDS)."""
    if reward not in REWARDS:
        raise AnlError(f"unknown reward '{reward}' (choose from {', '.join(REWARDS)})")
    observation, _, _ = env.step(actions)
    belief = updater.step(belief, actions, observation, env)
    accurate = spec.measure(env, updater, belief)["acc"] if env.step_count == env.config.episode_length else None
    if reward == TRUE_STATE_REWARD:
        paid = step_reward(true_state_mass(env, belief) / env.config.episode_length, accurate)
    elif reward == FINAL_REWARD:
        paid = final_reward(belief.new_zeros(env.batch_size), accurate)
    else:
        paid = step_reward(updater.peaks(belief).value, accurate)
    return RolloutStep(observation, belief, paid, accurate)
