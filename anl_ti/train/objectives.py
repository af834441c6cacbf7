"""What training optimises, shared by A3C and imitation: the step reward and the critic's loss."""
import torch

# The value loss is half the squared error, so that its gradient is the error itself.
VALUE_LOSS_SCALE = 0.5


def step_reward(peak: torch.Tensor, accurate: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
    """(B,) reward of a step: the belief's max, plus 1 at the episode's end where the episode is accurate
    (the spec's "acc")."""
    return peak + (accurate & done).to(peak.dtype)


def value_loss(values: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """The critic's loss for (B,) values against (B,) returns: half the mean squared error."""
    return VALUE_LOSS_SCALE * (returns - values).pow(2).mean()
